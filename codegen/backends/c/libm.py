"""The libm calls of the standalone C controller, by its type ``NAME_real`` (issue 30 §1).

CasADi's generated C calls libm by the double names (``sin(a0)``). The standalone
controller is built in double or, with ``-DNAME_REAL=float``, in float; there every call
must be the float function (``sinf``), or the arithmetic goes back to double (a software
helper on an FPU with single precision only). ``<tgmath.h>`` would pick the function by
type, but not on every libm (newlib's expands ``cos`` to the complex ``ccosl``, which it
lacks). So each call is renamed to a macro of the controller's own (``NAME_SIN(a0)``) that
the preprocessor maps to ``sinf`` or ``sin`` (``templates/c/controller.c.j2``); no reserved
name is redefined. A call of a function without such a macro is refused, so that a newer
CasADi cannot bring a double call back unnoticed.
"""

from __future__ import annotations

import re

from codegen.errors import GenerationError

#: every C99 libm function CasADi's generated C calls (CasADi 3.8's operations: the
#: unary and binary math, its helpers casadi_fabs/fmin/fmax/hypot/log1p/expm1 included),
#: with its number of arguments; the float function is the name with an ``f``
LIBM: dict[str, int] = {
    "acos": 1, "acosh": 1, "asin": 1, "asinh": 1, "atan": 1, "atan2": 2, "atanh": 1,
    "ceil": 1, "copysign": 2, "cos": 1, "cosh": 1, "erf": 1, "exp": 1, "expm1": 1,
    "fabs": 1, "floor": 1, "fmax": 2, "fmin": 2, "fmod": 2, "hypot": 2, "log": 1,
    "log1p": 1, "pow": 2, "remainder": 2, "sin": 1, "sinh": 1, "sqrt": 1, "tan": 1,
    "tanh": 1,
}
#: the names followed by ``(`` in CasADi's C that are no function of libm: C keywords and
#: the preprocessor's ``defined``, the DLL attributes of its export macro
_NOT_CALLS = frozenset({"if", "for", "while", "switch", "return", "sizeof", "defined",
                        "__attribute__", "__declspec", "visibility"})
#: a comment or a string literal (left as they are), or a name followed by ``(``
_TOKEN = re.compile(r'(/\*.*?\*/|//[^\n]*|"(?:\\.|[^"\\\n])*")|\b([A-Za-z_]\w*)(?=\s*\()',
                    re.S)
#: CasADi's own helpers and macros (casadi_sq, CASADI_PREFIX, _CASADI_NAMESPACE_CONCAT)
_CASADI_OWN = re.compile(r"_?(casadi|CASADI)_\w*\Z")


def macro(prefix: str, fn: str) -> str:
    """The controller's macro name of the libm function ``fn``: ``UNICYCLE_SIN``."""
    return f"{prefix.upper()}_{fn.upper()}"


def use_math_macros(src: str, prefix: str, own: str | tuple[str, ...]
                    ) -> tuple[str, list[dict]]:
    """CasADi's C ``src`` with every libm call ``fn(`` renamed to :func:`macro` of
    ``prefix``, and the functions it calls, sorted by name (per function its ``macro``,
    the double and float names and the argument list of the macro: ``x`` or ``x, y``).
    ``own`` is the name of the evaluation function the source defines (or the names, when
    it defines several). A call of any other function is a :class:`GenerationError`."""
    used: set[str] = set()
    owns = {own} if isinstance(own, str) else set(own)

    def one(m: re.Match) -> str:
        fn = m.group(2)
        if fn is None or fn in _NOT_CALLS or fn in owns or _CASADI_OWN.match(fn):
            return m.group(0)
        if fn not in LIBM:
            raise GenerationError("C backend", f"CasADi's C of the step calls {fn}(), which "
                                  "has no math macro for the float build (NAME_REAL=float; "
                                  "codegen/backends/c/libm.py LIBM)")
        used.add(fn)
        return macro(prefix, fn)

    out = _TOKEN.sub(one, src)
    return out, [{"macro": macro(prefix, fn), "double": fn, "float": fn + "f",
                  "args": ", ".join("xy"[:LIBM[fn]])} for fn in sorted(used)]
