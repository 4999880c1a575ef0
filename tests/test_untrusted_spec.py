"""A spec is untrusted input: its text is escaped wherever it lands, its names pass one
check, gains never merge with spec names, and generate replaces only what it made."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import codegen
from codegen import escape
from codegen.errors import GenerationError, SpecError
from codegen.pipeline import BuildOptions, GenerateConfig, generate
from codegen.spec.names import name_problem
from codegen.spec.reader import MODELS_DIR

ROOT = Path(__file__).resolve().parents[1]
UNICYCLE = (MODELS_DIR / "unicycle.toml").read_text()
CC = shutil.which("cc")

#: every payload of the issue: ends a docstring, ends a C comment, starts a line, Jinja,
#: a bad Python escape, NUL; each would write the canary file if it were executed
PAYLOAD = ('""" ; open(CANARY, "w") ; """ */ #include <stdlib.h>\n# {{ 7 * 7 }} {% raw %} '
           '\\N \\ C:\\Nav\\robot \x00 ??/ \u2028 end')


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args, "--quiet"],
                          capture_output=True, text=True, cwd=cwd)


def toml_string(text: str) -> str:
    """A TOML basic string holding ``text`` (escapes per the TOML spec)."""
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F or ch == "\u2028":
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def with_summary(text: str) -> str:
    new, n = re.subn(r'(?m)^summary = .*$', lambda _m: "summary = " + toml_string(text),
                     UNICYCLE)
    assert n == 1
    return new


# ---- escaping ------------------------------------------------------------------------


@pytest.mark.parametrize("text", [PAYLOAD, "a\\", "x??/", "*/*/", "\r\n\t\x0b\x0c", 'end"'])
def test_escapes_stay_inside_their_construct(text):
    # the Python forms round-trip exactly: the text can neither end the string nor escape
    assert eval(escape.py_literal(text)) == text  # noqa: S307 - the literal we generated
    doc = escape.py_docstring_text(text)
    assert "\n" not in doc and doc.isascii()
    assert eval('"""' + doc + '"""') == text  # noqa: S307
    # comments: one printable ASCII line, no line splice, no trigraph, no end of comment
    for body in (escape.line_comment(text), escape.c_comment(text)):
        assert body.isascii() and body.isprintable()
        assert not body.endswith("\\") and "??" not in body
    assert "*/" not in escape.c_comment(text) and "/*" not in escape.c_comment(text)


def test_c_string_is_one_literal_of_the_utf8_bytes():
    assert escape.c_string('a"\\?\n\x00é') == r'"a\"\\\?\012\000\303\251"'


@pytest.fixture(scope="module")
def hostile_package(tmp_path_factory):
    """The unicycle with the payload as summary, from a file whose name holds it too."""
    d = tmp_path_factory.mktemp("hostile")
    spec = d / 'evil"""\n# {{ 1 }} \\N ??= \\.toml'  # no / in a file name
    spec.write_text(with_summary(PAYLOAD))
    out = d / "out"
    return generate(str(spec), GenerateConfig(out=out)).path


def test_hostile_text_imports_and_runs_nothing(hostile_package, tmp_path):
    canary = tmp_path / "canary"
    code = (f"CANARY = {str(canary)!r}\n"
            "import builtins; builtins.CANARY = CANARY\n"
            "from codegen.tools.simulate import import_package\n"
            f"pkg = import_package({str(hostile_package)!r})\n"
            "print(repr(pkg.metadata['summary']))\n"
            "print(pkg.__doc__.splitlines()[0])\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert not canary.exists()
    assert eval(res.stdout.splitlines()[0]) == PAYLOAD  # noqa: S307
    assert "open(CANARY" in res.stdout.splitlines()[1]  # shown, as text
    assert "SyntaxWarning" not in res.stderr and "DeprecationWarning" not in res.stderr


def test_hostile_text_leaves_every_header_one_comment_line(hostile_package):
    for f in sorted(hostile_package.iterdir()):
        if f.suffix not in (".py", ".c", ".h"):
            continue
        lines = f.read_text().splitlines()
        mark = "#" if f.suffix == ".py" else "//"
        assert all(ln.startswith(mark) for ln in lines[:4]), f.name
        assert lines[1].startswith(f"{mark} from model spec evil")
        assert lines[3].startswith(f"{mark} SPDX-License-Identifier: MIT-0 "), f.name
        assert lines[4].startswith(('"""', "/*", "#include", "// ", "#ifndef", "#ifdef ")), f.name


def test_hostile_text_c_compiles_with_werror(hostile_package, tmp_path):
    assert CC is not None, "the standalone C needs a C compiler 'cc' on PATH"
    name = "unicycle"
    exe = tmp_path / "example"
    cmd = [CC, "-std=c99", "-Wall", "-Werror", "-Wcomment", "-Wtrigraphs", "-o", str(exe),
           "main.c", f"{name}_controller.c", "-lm"]
    res = subprocess.run(cmd, cwd=hostile_package, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    res = subprocess.run([str(exe), "2"], capture_output=True, text=True)
    assert res.returncode == 0 and len(res.stdout.splitlines()) == 2


def test_summary_with_backslash_imports(tmp_path):
    spec = tmp_path / "unicycle.toml"
    spec.write_text(with_summary("robot at C:\\Nav\\robot"))
    pkg_dir = generate(str(spec), GenerateConfig(out=tmp_path / "out", build=BuildOptions(compile=False))).path
    res = subprocess.run([sys.executable, "-W", "error::SyntaxWarning", "-W", "error::DeprecationWarning", "-c",
                          "from codegen.tools.simulate import import_package; "
                          f"print(import_package({str(pkg_dir)!r}).metadata['summary'])"],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "robot at C:\\Nav\\robot"


# ---- one identifier check --------------------------------------------------------------


@pytest.mark.parametrize(("table", "key"), [
    ("parameters.known", '"R */ #include <stdio.h>"'),
    ("parameters.known", '"R\\n#"'),
    ("parameters.known", '"Ｒ"'),
    ("parameters.unknown", '"m0 */"'),
])
def test_parameter_keys_pass_the_identifier_check(tmp_path, table, key):
    if table == "parameters.known":
        text = UNICYCLE.replace("L = 1.0", f"L = 1.0\n{key} = 2.0")
    else:
        text = UNICYCLE.replace("m0 = { true", f"{key} = {{ true = 1.0, estimate = 1.0 }}\nm0 = "
                                "{ true")
    spec = tmp_path / "u.toml"
    spec.write_text(text)
    res = cli("generate", str(spec), "--out", str(tmp_path / "out"))
    assert res.returncode == 2
    err = res.stderr.strip()
    assert "\n" not in err and table in err, err
    assert not (tmp_path / "out").exists()


def test_fullwidth_name_is_refused_naming_its_nfkc_form():
    assert "NFKC" in name_problem("Ｒ") and "'R'" in name_problem("Ｒ")
    assert name_problem("R") is None


@pytest.mark.parametrize(("name", "problem"), [
    ("x" * 65, "longer than 64"), ("lambda", "keyword"), ("9x", "not a valid name"),
    ("z1", "reserved"), ("x_dot", "reserved"), ("_x", "not a valid name"), ("sin", "reserved"),
])
def test_name_problems(name, problem):
    assert problem in name_problem(name)


def test_every_kind_of_name_is_checked(tmp_path):
    cases = {
        "name": UNICYCLE.replace('name = "unicycle"', f'name = "{"u" * 250}"'),
        "coordinates.q": UNICYCLE.replace('q = ["x", "y", "theta"]', 'q = ["x", "y", "Ｔ"]'),
        "inputs.names": UNICYCLE.replace('names = ["tau1", "tau2"]',
                                         'names = ["tau1", "if"]'),
    }
    for key, text in cases.items():
        spec = tmp_path / f"{len(key)}.toml"
        spec.write_text(text)
        with pytest.raises(SpecError) as e:
            codegen.load_model(spec)
        assert e.value.key == key and "\n" not in str(e.value)
    text = UNICYCLE.replace('name = "unicycle"', 'name = "casadi_x"')
    spec = tmp_path / "c.toml"
    spec.write_text(text)
    with pytest.raises(SpecError, match="prefix of CasADi"):
        codegen.load_model(spec)


# ---- gains live in their own namespace -------------------------------------------------


@pytest.mark.parametrize("gain", ["c", "phi", "k_u1", "rho_1_1", "Gamma_1", "sigma",
                                  "Lambda_1_1"])
def test_known_constant_named_like_a_gain_is_refused(tmp_path, gain):
    spec = tmp_path / "u.toml"
    spec.write_text(UNICYCLE.replace("L = 1.0", f"L = 1.0\n{gain} = 3.0"))
    with pytest.raises(SpecError, match=f"'{gain}' is also a gain of the control law") as e:
        codegen.load_model(spec)
    assert e.value.key == "parameters.known"


def renamed_unicycle(tmp_path: Path) -> Path:
    """The unicycle with the unknown mass called ``c`` and the heading ``phi``: the names of
    two gains. The law must be the unicycle's, number for number."""
    text = UNICYCLE.replace('name = "unicycle"', 'name = "renamed"')
    text = re.sub(r"\bm0\b", "c", text)
    text = re.sub(r"\btheta\b", "phi", text)
    text = text.replace('switching = "sign"', 'switching = "sat"')
    spec = tmp_path / "renamed.toml"
    spec.write_text(text)
    return spec


@pytest.mark.slow  # derives and generates a spec
def test_unknown_and_coordinate_named_like_gains_do_not_merge(tmp_path, shared_package):
    from codegen.tools.simulate import import_package

    spec = renamed_unicycle(tmp_path)
    d = codegen.derive(str(spec))
    assert d.ok
    ref_text = UNICYCLE.replace('switching = "sign"', 'switching = "sat"')
    ref_spec = tmp_path / "unicycle.toml"
    ref_spec.write_text(ref_text)
    a = import_package(generate(d, GenerateConfig(out=tmp_path / "a")).path)
    b = import_package(generate(str(ref_spec), GenerateConfig(out=tmp_path / "b")).path)
    # c and phi are the gains, once each; the goal's entries follow the heading's name
    ga, gb = a.P_NAMES.index("goal_x"), b.P_NAMES.index("goal_x")
    assert a.P_NAMES[:ga] == b.P_NAMES[:gb] and a.P_NAMES[ga + 3:] == b.P_NAMES[gb + 3:]
    assert (a.P_NAMES[ga:ga + 3], b.P_NAMES[gb:gb + 3]) == (("goal_x", "goal_y", "goal_phi"),
                                                            ("goal_x", "goal_y", "goal_theta"))
    ca_, cb = a.Controller(p={"c": 0.7, "phi": 0.3}), b.Controller(p={"c": 0.7, "phi": 0.3})
    rng = np.random.default_rng(1)
    for k in range(20):
        q, v = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 2)
        np.testing.assert_array_equal(ca_.step(0.01 * k, q, v, 0.01),
                                      cb.step(0.01 * k, q, v, 0.01))
    np.testing.assert_array_equal(ca_.theta_hat, cb.theta_hat)


# ---- generate replaces only what it made ------------------------------------------------


def test_user_directory_named_like_the_model_is_not_removed(tmp_path):
    user = tmp_path / "unicycle"
    user.mkdir()
    (user / "thesis.tex").write_text("years of work")
    res = cli("generate", "unicycle", "--out", str(tmp_path))
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and str(user) in res.stderr
    assert (user / "thesis.tex").read_text() == "years of work"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["unicycle"]


def test_foreign_metadata_is_not_ours(tmp_path):
    user = tmp_path / "unicycle"
    user.mkdir()
    (user / "metadata.json").write_text('{"name": "unicycle", "generator": "other"}')
    with pytest.raises(GenerationError, match="no metadata.json of a package"):
        generate("unicycle", GenerateConfig(out=tmp_path))
    assert (user / "metadata.json").is_file()


@pytest.mark.parametrize("kind", ["file", "symlink", "dangling"])
def test_file_or_symlink_at_the_target_is_refused(tmp_path, kind):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep").write_text("x")
    target = tmp_path / "out" / "unicycle"
    target.parent.mkdir()
    if kind == "file":
        target.write_text("mine")
    elif kind == "symlink":
        target.symlink_to(victim, target_is_directory=True)
    else:
        target.symlink_to(tmp_path / "nowhere")
    with pytest.raises(GenerationError, match="not a directory this generator made"):
        generate("unicycle", GenerateConfig(out=target.parent))
    assert (victim / "keep").read_text() == "x"
    assert os.path.lexists(target)


def test_symlinked_lock_file_does_not_truncate_its_target(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "out"
    out.mkdir()
    (out / ".unicycle.lock").symlink_to(victim)
    with pytest.raises(GenerationError, match="lock file"):
        generate("unicycle", GenerateConfig(out=out, build=BuildOptions(compile=False)))
    assert victim.read_text() == "precious"


@pytest.mark.slow  # two CLI generations
def test_generate_into_the_current_directory_twice(tmp_path):
    for _ in range(2):
        res = cli("generate", "unicycle", "--out", ".", "--no-compile", cwd=tmp_path)
        assert res.returncode == 0, res.stderr
    assert (tmp_path / "unicycle" / "metadata.json").is_file()
    # the lock is removed by its holder: nothing but the package is left (issue 17)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["unicycle"]


def test_empty_directory_at_the_target_is_replaced(tmp_path):
    (tmp_path / "unicycle").mkdir()
    g = generate("unicycle", GenerateConfig(out=tmp_path, build=BuildOptions(compile=False)))
    assert (g.path / "metadata.json").is_file()
