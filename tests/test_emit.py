"""The generated package: reproducible bytes, headers, self-containment, API, golden copy,
fallback without a compiler, the controller loop, simulate() and the RK4 step."""

from __future__ import annotations

import ast
import hashlib
import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import codegen
from codegen.pipeline import GENERATED_BY, BuildOptions, GenerateConfig, generate
from codegen.spec.reader import MODELS_DIR
from codegen.tools.simulate import RESULT_KEYS, import_package

REPO = Path(__file__).resolve().parent.parent
GOLDEN = REPO / "generated" / "unicycle"
TEXT_WITH_HEADER = (".py", ".c", ".h")


def _generate_cached(derived, name: str, cfg: GenerateConfig):
    """generate() handed the session's cached derivation of the bundled spec."""
    return generate(derived(name), cfg)


def _files(root: Path, *, skip_so: bool = False) -> dict[str, bytes]:
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if p.is_dir() or "__pycache__" in rel.parts:
            continue
        if skip_so and (p.suffix == ".so" or p.name.endswith(".build.json")):
            continue  # the library and its build record are machine-specific
        out[rel.as_posix()] = p.read_bytes()
    return out


def _decode_casadi(raw: bytes) -> bytes:
    """CasADi's text serialization writes each byte as two letters 'a'+nibble, low first."""
    s = raw.strip()
    return bytes(((s[i + 1] - 97) << 4) | (s[i] - 97) for i in range(0, len(s) - 1, 2))


@pytest.fixture(scope="session")
def pkg_dir(shared_package) -> Path:
    return shared_package("unicycle")


@pytest.fixture(scope="session")
def pkg(pkg_dir):
    return import_package(pkg_dir)


@pytest.fixture(scope="session")
def paper_run(pkg):
    return pkg.simulate()


def _rel(a, b) -> float:
    a = np.asarray(a, dtype=float).reshape(-1)
    b = np.asarray(b, dtype=float).reshape(-1)
    return float(np.max(np.abs(a - b))) / max(float(np.max(np.abs(b))), 1e-300)


def _random_inputs(rng, pkg):
    t = rng.uniform(0, 10)
    q = rng.uniform(-1.5, 1.5, pkg.N_Q)
    v = rng.uniform(-1, 1, pkg.N_V)
    th = rng.uniform(0.3, 2, pkg.N_THETA)
    ew = rng.uniform(-0.5, 0.5, pkg.N_V)
    return t, q, v, th, ew


# ---------------------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------------------

def test_generating_twice_gives_identical_bytes(pkg_dir, derived, tmp_path):
    again = _generate_cached(derived, "unicycle", GenerateConfig(out=tmp_path)).path
    a, b = _files(pkg_dir), _files(again)
    assert sorted(a) == sorted(b)
    assert "unicycle_functions.so" in a, "the shared generation was not compiled"
    differ = [k for k in a if a[k] != b[k]]
    assert not differ, f"files differ between two generations: {differ}"


def test_package_layout(pkg_dir):
    names = set(_files(pkg_dir))
    for f in ("__init__.py", "metadata.json", "unicycle_functions.c", "unicycle_simulation.c",
              "unicycle_functions.so",
              "unicycle_controller.c", "unicycle_controller.h", "main.c"):
        assert f in names, f
    for k in ("Z", "u", "M3", "C3", "G3", "B3", "Phi", "N", "controller", "plant", "V",
              "step", "sim_step", "sim_step_sampled", "sim_chunk", "sim_chunk_sampled"):
        assert f"casadi/{k}.casadi" in names, k


def test_headers_hash_and_no_machine_paths(pkg_dir, tmp_path_factory):
    spec_bytes = (MODELS_DIR / "unicycle.toml").read_bytes()
    sha = hashlib.sha256(spec_bytes).hexdigest()
    meta = json.loads((pkg_dir / "metadata.json").read_text())
    assert meta["spec_sha256"] == sha == codegen.load_model("unicycle").sha256
    assert meta["generator"] == GENERATED_BY
    forbidden = {str(tmp_path_factory.getbasetemp()), str(pkg_dir), str(REPO), "/work/",
                 "/tmp/"}
    files = _files(pkg_dir)
    n_text = 0
    for rel, raw in files.items():
        if rel.endswith(TEXT_WITH_HEADER):
            n_text += 1
            head = raw.decode("utf-8").splitlines()[:5]
            assert "GENERATED" in head[0], f"{rel}: first line {head[0]!r}"
            assert any(sha in line for line in head), f"{rel}: no spec sha256 in {head}"
            assert any(GENERATED_BY in line for line in head), rel
            # the output is the user's (LICENSE, second part)
            assert any("SPDX-License-Identifier: MIT-0" in line for line in head), rel
        blob = _decode_casadi(raw) if rel.endswith(".casadi") else raw
        for bad in forbidden:
            assert bad.encode() not in blob, f"{rel} contains the machine path {bad!r}"
    # __init__.py, _rules.py, every shipped module (SHIPPED_MODULES), two CasADi C files,
    # the batched loop's C, controller .c/.h, main.c
    from codegen.backends.python import SHIPPED_MODULES
    assert n_text == 2 + len(SHIPPED_MODULES) + 6
    # metadata.json (JSON has no comments) carries the same provenance as keys
    assert meta["spec_source"] == "unicycle.toml"


def test_metadata_keys(pkg, pkg_dir):
    meta = pkg.metadata
    assert meta == json.loads((pkg_dir / "metadata.json").read_text())
    for k in ("name", "coordinates", "inputs", "chains", "theta_names", "known", "p_names",
              "p_default", "spec_sha256", "generator"):
        assert k in meta, k
    assert meta["name"] == "unicycle"
    assert meta["coordinates"] == ["x", "y", "theta"]
    assert meta["inputs"] == ["tau1", "tau2"]
    assert meta["chains"] == [[1, 2]]
    assert meta["theta_names"] == ["m0", "I0"]
    assert meta["known"] == {"R": 0.1, "L": 1.0}
    assert len(meta["p_names"]) == len(meta["p_default"]) == pkg.N_P
    assert len(set(meta["p_names"])) == len(meta["p_names"])
    assert meta["generator"] == GENERATED_BY


FUNCTION_IO = {
    "Z": (["q", "p"], ["Z"]),
    "u": (["q", "v", "p"], ["u"]),
    "M3": (["q", "theta", "p"], ["M3"]),
    "C3": (["q", "v", "theta", "p"], ["C3"]),
    "G3": (["q", "theta", "p"], ["G3"]),
    "B3": (["q", "p"], ["B3"]),
    "Phi": (["q", "v", "xi", "xidot", "p"], ["Phi"]),
    "N": (["q", "v", "theta", "p"], ["N"]),
    "controller": (["t", "q", "v", "theta_hat", "e_w", "p"],
                   ["tau", "s", "u_d", "theta_hat_dot", "e_w_dot"]),
    "plant": (["q", "v", "tau", "d", "theta", "p"], ["qdot", "vdot"]),
    "plant_rk4": (["q", "v", "tau", "d", "theta", "p", "h"], ["q_next", "v_next"]),
    "V": (["t", "q", "v", "theta_hat", "e_w", "theta", "p"], ["V"]),
    "sim_step": (["x", "t", "w", "theta", "p", "h"], ["x_next", "y"]),
}


def test_function_names_inputs_outputs(pkg):
    assert pkg.compiled is True
    for key, (ins, outs) in FUNCTION_IO.items():
        f = pkg.functions[key]
        assert f.name() == f"unicycle_{key}"
        assert f.name_in() == ins, key
        assert f.name_out() == outs, key
    # the fused step of Controller and of the standalone C (extra outputs may follow)
    f = pkg.functions["step"]
    assert f.name_in() == ["t", "q", "v", "theta_hat", "e_w", "p", "dt"]
    assert f.name_out()[:3] == ["tau", "theta_hat_next", "e_w_next"]
    f = pkg.functions["controller"]
    assert [f.size1_in(i) for i in range(6)] == [1, 3, 2, 2, 2, pkg.N_P]
    assert [f.size1_out(i) for i in range(5)] == [2, 2, 2, 2, 2]


# ---------------------------------------------------------------------------------------
# golden copy in the repository
# ---------------------------------------------------------------------------------------

#: set to 1 to rewrite the golden files instead of failing (see the test below)
UPDATE_GOLDEN = "NHCODEGEN_UPDATE_GOLDEN"
GOLDEN_HINT = (f"generated/unicycle is stale: run `{UPDATE_GOLDEN}=1 python -m pytest "
               "tests/test_emit.py -k golden` and commit it, saying why in the commit")
DIFF_LINES = 80   # of each differing file's diff
DIFF_WIDTH = 160  # characters of one diff line (the generated C has long lines)


def _golden_diff(rel: str, old: bytes, new: bytes) -> str:
    """The unified diff of one golden file against the fresh one (its first DIFF_LINES
    lines); for a file that is not line-oriented text (a one-line CasADi serialization),
    the sizes and the first byte that differs."""
    import difflib

    try:
        a, b = old.decode("utf-8"), new.decode("utf-8")
    except UnicodeDecodeError:
        a = b = None
    if a is None or b is None or rel.endswith(".casadi"):
        at = next((i for i, (x, y) in enumerate(zip(old, new, strict=False)) if x != y),
                  min(len(old), len(new)))
        return (f"--- generated/unicycle/{rel}\n+++ fresh/{rel}\n"
                f"(not line-oriented text: {len(old)} -> {len(new)} bytes, first difference "
                f"at byte {at})")
    lines = list(difflib.unified_diff(a.splitlines(), b.splitlines(),
                                      f"generated/unicycle/{rel}", f"fresh/{rel}", lineterm=""))
    shown = [ln if len(ln) <= DIFF_WIDTH else ln[:DIFF_WIDTH] + " [...]"
             for ln in lines[:DIFF_LINES]]
    if len(lines) > DIFF_LINES:
        shown.append(f"[... {len(lines) - DIFF_LINES} more diff lines]")
    return "\n".join(shown)


def _update_golden(committed: dict[str, bytes], fresh: dict[str, bytes]) -> list[str]:
    """Make GOLDEN the fresh generation: write changed and new files, remove stale ones."""
    done = []
    for rel in sorted(set(committed) | set(fresh)):
        path = GOLDEN / rel
        if rel not in fresh:
            path.unlink()
            done.append(f"removed {rel}")
        elif committed.get(rel) != fresh[rel]:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(fresh[rel])
            done.append(f"{'rewrote' if rel in committed else 'added'} {rel}")
    for d in sorted((p for p in GOLDEN.rglob("*") if p.is_dir()), reverse=True):
        if not any(d.iterdir()):  # a folder emptied by a removal
            d.rmdir()
    return done


def test_committed_unicycle_package_is_golden(pkg_dir, capsys):
    """The committed ``generated/unicycle`` is byte for byte a fresh generation of the bundled
    unicycle (the compiled library aside, which git ignores).

    On a difference the failure names the files and prints the unified diff of each (its
    first 80 lines). To accept a change of the generated code, rewrite the golden files with
    the update flag and commit them, saying why::

        NHCODEGEN_UPDATE_GOLDEN=1 python -m pytest tests/test_emit.py -k golden

    With ``NHCODEGEN_UPDATE_GOLDEN=1`` the test writes the changed and new files, removes the
    stale ones, prints what it rewrote and passes. ``generated/README.md`` says the same.
    """
    fresh = _files(pkg_dir, skip_so=True)
    committed = _files(GOLDEN, skip_so=True) if GOLDEN.is_dir() else {}
    if os.environ.get(UPDATE_GOLDEN) == "1":
        done = _update_golden(committed, fresh)
        with capsys.disabled():  # shown without -s: the point of the run
            print(f"\n{UPDATE_GOLDEN}=1: {len(done)} golden files changed in {GOLDEN}"
                  + "".join(f"\n  {line}" for line in done))
        assert _files(GOLDEN, skip_so=True) == fresh
        return
    assert GOLDEN.is_dir(), f"no {GOLDEN}: {GOLDEN_HINT}"
    only_committed = sorted(set(committed) - set(fresh))
    only_fresh = sorted(set(fresh) - set(committed))
    differ = [k for k in sorted(fresh) if k in committed and committed[k] != fresh[k]]
    if not (only_committed or only_fresh or differ):
        return
    report = [f"{len(differ)} files differ from a fresh generation: {differ}"]
    if only_committed or only_fresh:
        report.append(f"file lists differ (only committed: {only_committed}, only fresh: "
                      f"{only_fresh})")
    report += [_golden_diff(k, committed[k], fresh[k]) for k in differ]
    report.append(GOLDEN_HINT)
    pytest.fail("\n".join(report), pytrace=False)


# ---------------------------------------------------------------------------------------
# self-contained: numpy + casadi only, relocatable
# ---------------------------------------------------------------------------------------

ISOLATED = r"""
import importlib.abc, importlib.util, json, sys

BLOCKED = {"sympy", "codegen", "jinja2", "matplotlib", "mpmath"}

class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"blocked import of {name}")
        return None

sys.meta_path.insert(0, Refuse())
path = sys.argv[1]
spec = importlib.util.spec_from_file_location("genpkg", path + "/__init__.py",
                                              submodule_search_locations=[path])
mod = importlib.util.module_from_spec(spec)
sys.modules["genpkg"] = mod
spec.loader.exec_module(mod)
c = mod.Controller()
tau = [list(c.step(0.01 * k, [0.3, -0.2, 0.5], [0.1, 0.2], 0.01)) for k in range(5)]
res = mod.simulate(T=0.5)
loaded = sorted({m.split(".")[0] for m in sys.modules} & BLOCKED)
print(json.dumps({"compiled": mod.compiled, "tau": tau, "V_end": float(res["V"][-1]),
                  "loaded": loaded}))
"""


def test_imports_with_only_numpy_and_casadi_after_relocation(pkg, pkg_dir, tmp_path):
    stage = tmp_path / "stage" / "unicycle"
    shutil.copytree(pkg_dir, stage, ignore=shutil.ignore_patterns("__pycache__"))
    moved = tmp_path / "elsewhere" / "robot_pkg"
    shutil.copytree(stage, moved)
    shutil.rmtree(stage.parent)
    script = tmp_path / "isolated.py"
    script.write_text(ISOLATED)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    res = subprocess.run([sys.executable, "-I", str(script), str(moved)], capture_output=True,
                         text=True, cwd=tmp_path, env=env, timeout=120)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["compiled"] is True
    assert out["loaded"] == []
    c = pkg.Controller()
    exp = [c.step(0.01 * k, [0.3, -0.2, 0.5], [0.1, 0.2], 0.01) for k in range(5)]
    np.testing.assert_allclose(np.array(out["tau"]), np.array(exp), rtol=1e-14, atol=0)
    assert out["V_end"] == pytest.approx(float(pkg.simulate(T=0.5)["V"][-1]), rel=1e-14)
    # and in this process, by path
    mod = import_package(moved)
    assert mod is not pkg and mod.compiled
    rng = np.random.default_rng(0)
    for _ in range(10):
        args = (*_random_inputs(rng, pkg), pkg.P_DEFAULT)
        for a, b in zip(mod.functions["controller"](*args), pkg.functions["controller"](*args),
                        strict=True):
            np.testing.assert_array_equal(np.array(a), np.array(b))


# ---------------------------------------------------------------------------------------
# without a compiler: the serialized functions
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("how", ["no-compile", "bad-cc", "compile-error"])
def test_fallback_to_serialized_functions(how, pkg, pkg_dir, derived, tmp_path):
    if how == "no-compile":
        cfg = GenerateConfig(out=tmp_path, build=BuildOptions(compile=False))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            g = _generate_cached(derived, "unicycle", cfg)
    elif how == "bad-cc":
        cfg = GenerateConfig(out=tmp_path, build=BuildOptions(cc="definitely-not-a-compiler"))
        with pytest.warns(UserWarning, match="definitely-not-a-compiler"):
            g = _generate_cached(derived, "unicycle", cfg)
    else:  # the compiler runs and fails on both sources
        cfg = GenerateConfig(out=tmp_path, build=BuildOptions(
            cflags=("-O3", "-fPIC", "--no-such-flag")))
        with pytest.warns(UserWarning, match=r"unicycle_\w+\.c failed: .*no-such-flag"):
            g = _generate_cached(derived, "unicycle", cfg)
    assert g.compiled is False
    assert not (g.path / "unicycle_functions.so").exists()
    assert not list(g.path.glob("*.o"))
    assert _files(g.path) == _files(pkg_dir, skip_so=True)
    with pytest.warns(UserWarning, match="serialized"):
        mod = import_package(g.path)
    assert mod.compiled is False
    rng = np.random.default_rng(1)
    for _ in range(20):
        args = (*_random_inputs(rng, pkg), pkg.P_DEFAULT)
        for a, b in zip(mod.functions["controller"](*args), pkg.functions["controller"](*args),
                        strict=True):
            assert _rel(np.array(a), np.array(b)) <= 1e-12
    c1, c2 = mod.Controller(), pkg.Controller()
    for k in range(20):
        q, v = [0.3, -0.2, 0.5 + 0.01 * k], [0.1, 0.2]
        assert _rel(c1.step(k * 1e-3, q, v, 1e-3), c2.step(k * 1e-3, q, v, 1e-3)) <= 1e-12
    r1, r2 = mod.simulate(T=0.2), pkg.simulate(T=0.2)
    assert _rel(r1["Z"], r2["Z"]) <= 1e-10


# ---------------------------------------------------------------------------------------
# Controller
# ---------------------------------------------------------------------------------------

def test_controller_step_is_euler_on_the_controller_function(pkg):
    f = pkg.functions["controller"]
    p = pkg.params(c=0.7, k_u1=0.3)
    th0 = np.array([0.8, 1.3])
    c = pkg.Controller(p={"c": 0.7, "k_u1": 0.3}, theta_hat0=th0)
    np.testing.assert_array_equal(c.p, p)
    np.testing.assert_array_equal(c.theta_hat, th0)
    np.testing.assert_array_equal(c.e_w, [0.0, 0.0])
    th, ew = th0.copy(), np.zeros(2)
    rng = np.random.default_rng(2)
    q, v = np.array([0.4, -0.3, 0.7]), np.array([0.2, -0.1])
    dt = 2e-3
    for k in range(100):
        q = q + dt * rng.normal(size=3)
        v = v + dt * rng.normal(size=2)
        t = k * dt
        tau = c.step(t, q, v, dt)
        out = [np.array(a).ravel() for a in f(t, q, v, th, ew, p)]
        assert _rel(tau, out[0]) <= 1e-12, k
        th = th + dt * out[3]
        ew = ew + dt * out[4]
        assert _rel(c.theta_hat, th) <= 1e-12, k
        assert _rel(c.e_w, ew) <= 1e-12 or np.abs(c.e_w - ew).max() <= 1e-15, k
    # the properties are copies
    c.theta_hat[:] = 99.0
    assert _rel(c.theta_hat, th) <= 1e-12
    # reset: back to θ̂(0), e_w = 0; the first step repeats exactly
    c.reset()
    np.testing.assert_array_equal(c.theta_hat, th0)
    np.testing.assert_array_equal(c.e_w, [0.0, 0.0])
    fresh = pkg.Controller(p=p, theta_hat0=th0)
    q0, v0 = [0.4, -0.3, 0.7], [0.2, -0.1]
    np.testing.assert_array_equal(c.step(0.0, q0, v0, dt), fresh.step(0.0, q0, v0, dt))


def test_controller_defaults(pkg):
    c = pkg.Controller()
    np.testing.assert_array_equal(c.p, pkg.metadata["p_default"])
    np.testing.assert_array_equal(c.theta_hat, pkg.metadata["theta_hat0"])
    np.testing.assert_array_equal(pkg.params(), pkg.metadata["p_default"])


@pytest.mark.parametrize("t, q, v, dt", [
    (0.0, [0.1, 0.2], [0.1, 0.2], 1e-3),
    (0.0, [0.1, 0.2, 0.3, 0.4], [0.1, 0.2], 1e-3),
    (0.0, [0.1, 0.2, 0.3], [0.1], 1e-3),
    (0.0, [[0.1, 0.2, 0.3]], [0.1, 0.2], 1e-3),
    (0.0, [0.1, float("nan"), 0.3], [0.1, 0.2], 1e-3),
    (0.0, [0.1, 0.2, 0.3], [float("inf"), 0.2], 1e-3),
    (float("nan"), [0.1, 0.2, 0.3], [0.1, 0.2], 1e-3),
    (0.0, [0.1, 0.2, 0.3], [0.1, 0.2], float("nan")),
    ("0.1", [0.1, 0.2, 0.3], [0.1, 0.2], 1e-3),
    (0.0, [0.1, 0.2, 0.3], [0.1, 0.2], None),
    (0.0, [0.1, "a", 0.3], [0.1, 0.2], 1e-3),
], ids=["q-short", "q-long", "v-short", "q-2d", "q-nan", "v-inf", "t-nan", "dt-nan", "t-str",
        "dt-none", "q-str"])
def test_controller_step_rejects_bad_input(pkg, t, q, v, dt):
    c = pkg.Controller()
    th0, ew0 = c.theta_hat, c.e_w
    with pytest.raises(ValueError, match=r"^unicycle: step (needs numbers|got a non-finite)"):
        c.step(t, q, v, dt)
    # a rejected step leaves the controller state alone
    np.testing.assert_array_equal(c.theta_hat, th0)
    np.testing.assert_array_equal(c.e_w, ew0)


def test_controller_rejects_bad_parameters(pkg):
    with pytest.raises(ValueError):
        pkg.Controller(p=np.ones(pkg.N_P + 1))
    with pytest.raises(ValueError, match="unknown parameter"):
        pkg.Controller(p={"no_such_gain": 1.0})
    with pytest.raises(ValueError):
        pkg.Controller(theta_hat0=[1.0])
    with pytest.raises(ValueError):
        pkg.Controller(theta_hat0=[1.0, float("nan")])
    with pytest.raises(ValueError):
        pkg.params(c=float("inf"))


# ---------------------------------------------------------------------------------------
# simulate()
# ---------------------------------------------------------------------------------------

def test_simulate_paper_case(pkg, paper_run):
    res = paper_run
    N = int(round(30.0 / 1e-3))
    for k in RESULT_KEYS:
        assert k in res, k
        assert len(res[k]) == N + 1, (k, len(res[k]))
    assert res["t"][0] == 0.0 and res["t"][-1] == pytest.approx(30.0)
    Zn = np.linalg.norm(res["Z"], axis=1)
    assert Zn[0] == pytest.approx(np.sqrt(3.0), rel=1e-9)          # Z(0) = (1, 1, 1)
    np.testing.assert_allclose(res["Z"][0], [1.0, 1.0, 1.0], atol=1e-9)
    np.testing.assert_array_equal(res["u"][0], [0.0, 0.0])          # v(0) = 0
    np.testing.assert_array_equal(res["theta_hat"][0], [0.5, 0.5])
    np.testing.assert_array_equal(res["e_w"][0], [0.0, 0.0])
    assert Zn[-1] < 0.5 * Zn[0], Zn[-1]
    assert np.mean(Zn[-1000:]) < np.mean(Zn[:1000])
    assert res["V"][-1] < res["V"][0]
    assert np.all(np.isfinite(res["tau"])) and np.all(np.isfinite(res["theta_hat"]))
    # V is the V function at the states of the run
    th_true = pkg.THETA_TRUE
    for k in (0, 1, 1234, N // 2, N):
        Vk = float(pkg.functions["V"](res["t"][k], res["q"][k], res["v"][k],
                                      res["theta_hat"][k], res["e_w"][k], th_true, res["p"]))
        assert Vk == pytest.approx(res["V"][k], rel=1e-12, abs=1e-14), k
        Zk = np.array(pkg.functions["Z"](res["q"][k], res["p"])).ravel()
        np.testing.assert_allclose(res["Z"][k], Zk, rtol=1e-12, atol=1e-14)


def test_simulate_sampled_is_close_to_continuous(pkg, paper_run):
    res = pkg.simulate(sampled=True)
    assert res["sampled"] is True and paper_run["sampled"] is False
    assert len(res["t"]) == len(paper_run["t"])
    dZ = np.abs(res["Z"] - paper_run["Z"]).max()
    assert 0.0 < dZ < 1e-2, dZ
    assert res["V"][-1] < res["V"][0]


def test_simulate_is_deterministic(pkg):
    a = pkg.simulate(T=1.0, disturbance=None)
    b = pkg.simulate(T=1.0, disturbance=None)
    for k in RESULT_KEYS:
        np.testing.assert_array_equal(a[k], b[k])
    c = pkg.simulate(T=1.0, disturbance="paper", seed=7)
    d = pkg.simulate(T=1.0, disturbance="paper", seed=7)
    for k in RESULT_KEYS:
        np.testing.assert_array_equal(c[k], d[k])
    e = pkg.simulate(T=1.0, disturbance="paper", seed=8)
    assert not np.array_equal(c["q"], e["q"])
    assert not np.array_equal(a["q"], c["q"])
    # the paper's disturbance: uniform in [-0.1, 0.1], held 0.01 s (10 steps at 1 ms)
    W = c["disturbance"]
    assert W.shape == (1000, 2) and np.abs(W).max() <= 0.1
    assert np.all(W[:10] == W[0]) and not np.all(W[:20] == W[0])


def test_simulate_disturbance_arrays(pkg):
    N = 500
    none = pkg.simulate(T=0.5, disturbance=None)
    zeros = pkg.simulate(T=0.5, disturbance=np.zeros((N, 2)))
    for k in RESULT_KEYS:
        np.testing.assert_array_equal(none[k], zeros[k])
    paper = pkg.simulate(T=0.5, disturbance="paper", seed=3)
    again = pkg.simulate(T=0.5, disturbance=paper["disturbance"].copy())
    for k in RESULT_KEYS:
        np.testing.assert_array_equal(paper[k], again[k])
    for bad in (np.zeros((N + 1, 2)), np.zeros((N, 3)), np.zeros(N), np.zeros((2, N))):
        with pytest.raises(ValueError):
            pkg.simulate(T=0.5, disturbance=bad)


# ---------------------------------------------------------------------------------------
# the RK4 step, written out independently
# ---------------------------------------------------------------------------------------

def _T2inv(pkg, q, p):
    """T2⁻¹(q) column by column from u = T2⁻¹ v."""
    return np.column_stack([np.array(pkg.functions["u"](q, e, p)).ravel()
                            for e in np.eye(pkg.N_V)])


def _split(pkg, x):
    n, m, pt = pkg.N_Q, pkg.N_V, pkg.N_THETA
    return x[:n], x[n:n + m], x[n + m:n + m + pt], x[n + m + pt:]


def _f(pkg, t, x, w, theta, p, tau_fixed=None):
    q, v, th, ew = _split(pkg, x)
    out = [np.array(a).ravel() for a in pkg.functions["controller"](t, q, v, th, ew, p)]
    tau = out[0] if tau_fixed is None else tau_fixed
    d = _T2inv(pkg, q, p).T @ w                     # τ_d1 = T2⁻ᵀ τ_d3
    qd, vd = (np.array(a).ravel() for a in pkg.functions["plant"](q, v, tau, d, theta, p))
    return np.concatenate([qd, vd, out[3], out[4]]), out[0]


def _rk4(pkg, t, x, w, theta, p, h, sampled=False):
    k1, tau0 = _f(pkg, t, x, w, theta, p)
    fix = tau0 if sampled else None
    if sampled:
        k1s, _ = _f(pkg, t, x, w, theta, p, fix)
    else:
        k1s = k1
    k2, _ = _f(pkg, t + h / 2, x + h / 2 * k1s, w, theta, p, fix)
    k3, _ = _f(pkg, t + h / 2, x + h / 2 * k2, w, theta, p, fix)
    k4, _ = _f(pkg, t + h, x + h * k3, w, theta, p, fix)
    xn = x + h / 6 * (k1s + 2 * k2 + 2 * k3 + k4)
    if sampled:  # the controller states advance by Euler, the plant by RK4 with τ held
        n = pkg.N_Q + pkg.N_V
        xn[n:] = x[n:] + h * k1[n:]
    return xn, tau0


@pytest.mark.parametrize("sampled", [False, True], ids=["continuous", "sampled"])
def test_sim_step_is_an_rk4_step(pkg, sampled):
    f = pkg.functions["sim_step_sampled" if sampled else "sim_step"]
    rng = np.random.default_rng(4)
    p = pkg.P_DEFAULT
    for _ in range(20):
        t, q, v, th, ew = _random_inputs(rng, pkg)
        x = np.concatenate([q, v, th, ew])
        w = rng.uniform(-0.1, 0.1, pkg.N_V)
        theta = rng.uniform(0.5, 2.0, pkg.N_PHYS)
        for h in (1e-3, 0.05):
            xn, y = (np.array(a).ravel() for a in f(x, t, w, theta, p, h))
            exp, tau0 = _rk4(pkg, t, x, w, theta, p, h, sampled)
            assert _rel(xn, exp) <= 1e-12, (t, x, w, h)
            assert _rel(xn - x, exp - x) <= 1e-9, (t, x, w, h)
            # y = (Z, u, τ, V) at the start of the step
            Z = np.array(pkg.functions["Z"](q, p)).ravel()
            u = np.array(pkg.functions["u"](q, v, p)).ravel()
            V = float(pkg.functions["V"](t, q, v, th, ew, theta, p))
            assert _rel(y, np.concatenate([Z, u, tau0, [V]])) <= 1e-12


def test_disturbance_enters_through_T2_inverse_transpose(pkg):
    """With a disturbance only, the step differs from the undisturbed one by exactly the
    effect of d = T2⁻ᵀ τ_d3 on v̇ = M1⁻¹(B1 τ − C1 v − G1 − d)."""
    p = pkg.P_DEFAULT
    theta = pkg.THETA_TRUE
    q, v = np.array([0.4, -0.9, 0.6]), np.array([0.3, -0.2])
    x = np.concatenate([q, v, [0.5, 0.5], [0.0, 0.0]])
    w = np.array([0.07, -0.03])
    h = 1e-6
    x0 = np.array(pkg.functions["sim_step"](x, 0.0, np.zeros(2), theta, p, h)[0]).ravel()
    x1 = np.array(pkg.functions["sim_step"](x, 0.0, w, theta, p, h)[0]).ravel()
    dv = (x1 - x0)[3:5] / h
    m0, I0 = theta
    z2 = q[0] * np.sin(q[2]) - q[1] * np.cos(q[2])
    T2 = np.array([[z2, 1.0], [1.0, 0.0]])          # v = T2 u (Section 4)
    d = np.linalg.solve(T2.T, w)
    np.testing.assert_allclose(dv, -np.array([d[0] / m0, d[1] / I0]), rtol=1e-5)


def test_simulate_equals_a_loop_of_sim_steps(pkg):
    res = pkg.simulate(T=0.05, disturbance="paper", seed=5)
    x = np.concatenate([res["q"][0], res["v"][0], res["theta_hat"][0], res["e_w"][0]])
    for k in range(50):
        x = np.array(pkg.functions["sim_step"](x, res["t"][k], res["disturbance"][k],
                                               res["theta"], res["p"], 1e-3)[0]).ravel()
        got = np.concatenate([res["q"][k + 1], res["v"][k + 1], res["theta_hat"][k + 1],
                              res["e_w"][k + 1]])
        assert _rel(got, x) <= 1e-12, k


def test_generated_init_has_no_generator_imports(pkg_dir):
    """The package's modules import the standard library, numpy and casadi only (and one
    another: ``from . import _rules``), never the generator."""
    from codegen.backends.python import SHIPPED_MODULES

    for rel in ("__init__.py", "_rules.py", *SHIPPED_MODULES):
        src = (pkg_dir / rel).read_text()
        imports = set()
        for node in ast.walk(ast.parse(src)):  # the imports themselves, not text
            if isinstance(node, ast.ImportFrom):
                imports.add("." if node.level else node.module.split(".")[0])
            elif isinstance(node, ast.Import):
                imports.update(a.name.split(".")[0] for a in node.names)
        assert imports <= {"__future__", "collections", "csv", "dataclasses", "json", "math", "types",
                           "os", "sys",
                           "tempfile", "typing", "warnings", "pathlib", "casadi", "numpy",
                           "."}, (rel, imports)
