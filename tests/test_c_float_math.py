"""The float build of the standalone C without <tgmath.h> (issue 30 §1): every libm call of
the CasADi code goes through the controller's own macro (``NAME_SIN(x)``: ``sinf`` for
``-DNAME_REAL=float``, ``sin`` for double), a call without a macro is refused, and the
float object of every bundled model compiles clean and calls only the float functions."""

import re
import shutil
import subprocess

import casadi as ca
import pytest
from conftest import GENERATED_MODELS

from codegen.backends.c import internal_only
from codegen.backends.c.libm import LIBM, use_math_macros
from codegen.errors import GenerationError

CC, NM = shutil.which("cc"), shutil.which("nm")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2"]
FLOAT = ["-Wdouble-promotion", "-fsingle-precision-constant"]
#: libm's double functions (and GCC's fusion of sin and cos of one argument) / the float ones
DOUBLE_NAMES = set(LIBM) | {"sincos"}
FLOAT_NAMES = {f + "f" for f in DOUBLE_NAMES}
_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)


def _casadi_c(*exprs) -> str:
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("f", [x, y], [e(x, y) for e in exprs])
    cg = ca.CodeGenerator("f.c", {"with_header": False})
    cg.add(f)
    return internal_only(cg.dump(), "f")  # as the C backend emits it: f alone, static


def _calls(src: str) -> set[str]:
    """The names called in ``src`` outside comments."""
    return set(re.findall(r"\b([A-Za-z_]\w*)\s*\(", _COMMENT.sub("", src)))


def test_libm_calls_become_the_macros():
    src = _casadi_c(lambda x, y: ca.sin(x) * ca.sqrt(y), lambda x, y: ca.atan2(x, y),
                    lambda x, y: ca.fmin(x, y) + ca.fabs(x))
    out, used = use_math_macros(src, "uni", "f")
    assert [u["macro"] for u in used] == ["UNI_ATAN2", "UNI_FABS", "UNI_FMIN", "UNI_SIN",
                                          "UNI_SQRT"]
    assert used[0] == {"macro": "UNI_ATAN2", "double": "atan2", "float": "atan2f",
                       "args": "x, y"}
    assert used[3]["args"] == "x"
    # CasADi's helpers (casadi_fabs, casadi_fmin) call libm too: renamed as well
    assert not _calls(out) & DOUBLE_NAMES
    assert "UNI_FMIN(x, y)" in out and "UNI_FABS(x)" in out and "UNI_SIN(a" in out
    # nothing else changed: the macro names back are CasADi's source
    back = re.sub(r"\bUNI_([A-Z0-9]+)\(", lambda m: m.group(1).lower() + "(", out)
    assert back == src


def test_every_libm_function_casadi_calls_has_a_macro():
    """CasADi's unary and binary math (erfinv aside: no libm function) calls exactly the
    functions of LIBM, so the table is complete for this CasADi and holds nothing extra."""
    un = [ca.sin, ca.cos, ca.tan, ca.asin, ca.acos, ca.atan, ca.sinh, ca.cosh, ca.tanh,
          ca.asinh, ca.acosh, ca.atanh, ca.exp, ca.log, ca.sqrt, ca.fabs, ca.floor, ca.ceil,
          ca.erf, ca.sign, ca.log10, ca.log1p, ca.expm1, lambda a: a ** 3.5]
    bi = [ca.atan2, ca.fmin, ca.fmax, ca.fmod, ca.copysign, ca.hypot, ca.remainder,
          lambda a, b: a ** b]
    src = _casadi_c(*[lambda x, y, f=f: f(x) for f in un], *bi)
    out, used = use_math_macros(src, "m", "f")
    assert {u["double"] for u in used} == set(LIBM)
    assert not _calls(out) & DOUBLE_NAMES


def test_a_call_without_a_macro_is_refused():
    src = _casadi_c(lambda x, y: ca.erfinv(x))
    with pytest.raises(GenerationError) as exc:
        use_math_macros(src, "uni", "f")
    assert str(exc.value) == (
        "C backend: CasADi's C of the step calls erfinv(), which has no math macro for the "
        "float build (NAME_REAL=float; codegen/backends/c/libm.py LIBM)")
    # a name in a comment or a string is no call
    text = '/* erfinv(x) */ const char* s = "exp2(x)"; // cbrt(x)\nr = sin(x);'
    assert use_math_macros(text, "u", "f")[0] == (
        '/* erfinv(x) */ const char* s = "exp2(x)"; // cbrt(x)\nr = U_SIN(x);')


def _compile(src_dir, name, out, flags) -> set[str]:
    """The undefined symbols of NAME_controller.c compiled with ``flags`` (must be clean)."""
    res = subprocess.run([CC, *STRICT, *flags, "-c", str(src_dir / f"{name}_controller.c"),
                          "-o", str(out)], capture_output=True, text=True)
    assert res.returncode == 0 and not res.stderr, res.stderr
    syms = subprocess.run([NM, "-u", str(out)], capture_output=True, text=True, check=True)
    return {ln.split()[-1] for ln in syms.stdout.splitlines() if ln.strip()}


@pytest.mark.slow  # compiles every bundled model's controller twice
@pytest.mark.parametrize("name", GENERATED_MODELS)
def test_float_build_calls_only_float_libm(shared_package, tmp_path, name):
    assert CC and NM, "a C compiler 'cc' and 'nm' are needed"
    path = shared_package(name)
    src = (path / f"{name}_controller.c").read_text()
    # libm by the plain header alone: no <tgmath.h>, also not for -DNAME_REAL=float
    assert set(re.findall(r"#include\s*<([^>]+)>", src)) == {"math.h", "string.h"}
    code = src.split("---- CasADi-generated code")[1].split("---- end of CasADi")[0]
    assert not _calls(code) & DOUBLE_NAMES
    assert f"{name.upper()}_FABS(x)" in code  # casadi_fabs: every law has |s| or sgn
    flt = _compile(path, name, tmp_path / "f.o", [*FLOAT, f"-D{name.upper()}_REAL=float"])
    dbl = _compile(path, name, tmp_path / "d.o", [])
    assert not flt & DOUBLE_NAMES, flt
    assert flt & FLOAT_NAMES, flt  # the float functions are called, not optimised away
    assert {f[:-1] for f in flt & FLOAT_NAMES} == dbl & DOUBLE_NAMES
    # beyond libm only the copy of p (string.h)
    assert flt - FLOAT_NAMES <= {"memcmp", "memcpy"}, flt


def test_float_build_refuses_another_type(shared_package, tmp_path):
    path = shared_package("unicycle")
    res = subprocess.run([CC, "-std=c99", "-DUNICYCLE_REAL=int", "-c",
                          str(path / "unicycle_controller.c"), "-o", str(tmp_path / "x.o")],
                         capture_output=True, text=True)
    assert res.returncode != 0
    assert '#error "UNICYCLE_REAL must be float or double"' in res.stderr
