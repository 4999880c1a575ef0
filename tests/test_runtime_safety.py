"""The running controller is robust (issue 11): assigned parameters reach the compiled
code, a non-finite step is refused without touching the controller state (Python and C),
a package regenerated in the same process runs the new code, TARGET resolution follows
TARGET_RULES, and the runtime arguments are checked like the spec."""

from __future__ import annotations

import gc
import re
import shutil
import subprocess
import sys
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

import codegen
import codegen.tools.simulate as simulate_mod
from codegen.errors import SpecError
from codegen.numeric.functions import (
    STEP_BAD_DT,
    STEP_BAD_INPUT,
    STEP_EVAL_FAILED,
    STEP_NOT_FINITE,
    STEP_OK,
)
from codegen.pipeline import GENERATED_BY, GenerateConfig, Generated, generate
from codegen.spec.reader import MODELS_DIR, load_model
from codegen.tools.simulate import (
    TARGET_RULES,
    ensure_package,
    import_package,
    library_sha256,
    read_metadata,
)

UNICYCLE_TOML = MODELS_DIR / "unicycle.toml"
Q, V, DT = [0.3, -0.2, 0.5], [0.1, 0.2], 1e-3
#: measured states that the unicycle's law cannot take: τ is NaN, or τ is finite but the
#: next θ̂ is inf (the heat function overflows)
BAD_Q = {"tau-nan": [1e200, 0.0, 0.0], "state-inf": [0.0, 0.0, 1e200]}


@pytest.fixture(scope="module")
def unicycle_dir(shared_package) -> Path:
    return shared_package("unicycle")


@pytest.fixture(scope="module")
def pkg(unicycle_dir):
    return import_package(unicycle_dir)


def _modified_spec(tmp: Path, old: str, new: str, name: str = "unicycle.toml") -> Path:
    text = UNICYCLE_TOML.read_text()
    assert text.count(old) == 1, old
    path = tmp / name
    path.write_text(text.replace(old, new))
    return path


@pytest.fixture(scope="module")
def l2(tmp_path_factory):
    """The unicycle with L = 2.0 (still named "unicycle"): its spec, derivation and a
    reference package generated into a directory of its own."""
    tmp = tmp_path_factory.mktemp("l2")
    spec = _modified_spec(tmp, "\nL = 1.0\n", "\nL = 2.0\n")
    d = codegen.derive(str(spec))
    ref = generate(d, GenerateConfig(out=tmp / "ref")).path
    return {"spec": spec, "derivation": d, "ref": ref, "sha": d.spec.sha256}


# ---------------------------------------------------------------------------------------
# 1. assigning p (and theta_hat0)
# ---------------------------------------------------------------------------------------

def test_assigned_p_reaches_the_compiled_step(pkg):
    ctl = pkg.Controller()
    new = pkg.params(c=0.7, k_u1=0.3, Lambda_2_2=2.0)
    ctl.p = new
    del new
    gc.collect()
    junk = [np.full(pkg.N_P, 1e3 + k) for k in range(2000)]  # reuse any freed memory
    fresh = pkg.Controller(p=pkg.params(c=0.7, k_u1=0.3, Lambda_2_2=2.0))
    for k in range(5):
        np.testing.assert_array_equal(ctl.step(k * DT, Q, V, DT), fresh.step(k * DT, Q, V, DT))
    np.testing.assert_array_equal(ctl.p, fresh.p)
    assert len(junk) == 2000
    # the property hands out a copy: writing into it changes nothing
    ctl.p[pkg.P_NAMES.index("c")] = 100.0
    np.testing.assert_array_equal(ctl.p, fresh.p)


def test_assigned_p_is_checked_and_a_refusal_keeps_the_old_values(pkg):
    ctl = pkg.Controller(p={"c": 0.7})
    before = ctl.p
    with pytest.raises(ValueError, match=r"^unicycle: parameter c: c = 0.1 must exceed "
                                         r"tau_max = 0.15"):
        ctl.p = {"c": 0.1}
    with pytest.raises(ValueError, match="p must have 22 entries"):
        ctl.p = np.ones(3)
    np.testing.assert_array_equal(ctl.p, before)
    # a dict starts from the defaults, like params()
    ctl.p = {"k_u1": 0.3}
    np.testing.assert_array_equal(ctl.p, pkg.params(k_u1=0.3))


def test_theta_hat0_assignment_is_checked_and_used_by_reset(pkg):
    ctl = pkg.Controller()
    with pytest.raises(ValueError, match="theta_hat0 must have 2 entries"):
        ctl.theta_hat0 = [1.0]  # used to broadcast silently at the next reset()
    with pytest.raises(ValueError, match="theta_hat0 must be finite"):
        ctl.theta_hat0 = [1.0, np.nan]
    np.testing.assert_array_equal(ctl.theta_hat0, pkg.THETA_HAT0)
    ctl.theta_hat0 = [0.8, 1.2]
    np.testing.assert_array_equal(ctl.theta_hat, pkg.THETA_HAT0)  # until reset()
    ctl.reset()
    np.testing.assert_array_equal(ctl.theta_hat, [0.8, 1.2])
    # the bound buffers are not reachable by a typo: no new attributes
    with pytest.raises(AttributeError):
        ctl.theta_hat_0 = [0.8, 1.2]
    with pytest.raises(AttributeError):
        ctl.theta_hat = [0.8, 1.2]


# ---------------------------------------------------------------------------------------
# 2. a non-finite step is refused and not committed
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("case", sorted(BAD_Q))
def test_non_finite_step_is_refused_and_the_state_kept(pkg, case):
    ctl = pkg.Controller()
    th0, ew0 = ctl.theta_hat, ctl.e_w
    with pytest.raises(ValueError, match=r"^unicycle: step gave a non-finite tau or next "
                                         r"state at t=0.0, q=\[") as e:
        ctl.step(0.0, BAD_Q[case], V, DT)
    assert "\n" not in str(e.value)
    np.testing.assert_array_equal(ctl.theta_hat, th0)
    np.testing.assert_array_equal(ctl.e_w, ew0)
    fresh = pkg.Controller()
    for k in range(3):
        np.testing.assert_array_equal(ctl.step(k * DT, Q, V, DT), fresh.step(k * DT, Q, V, DT))
        np.testing.assert_array_equal(ctl.theta_hat, fresh.theta_hat)
        np.testing.assert_array_equal(ctl.e_w, fresh.e_w)


def test_compiled_step_status_codes(pkg):
    f = pkg.functions["step"]
    assert f.name_out() == ["tau", "theta_hat_next", "e_w_next", "status", "Z", "u_d", "s",
                            "V2", "saturated"]
    th, ew, p = pkg.THETA_HAT0, np.zeros(2), pkg.P_DEFAULT

    def status(t=0.0, q=Q, v=V, dt=DT):
        return float(f(t, q, v, th, ew, p, dt)[3])

    assert status() == STEP_OK == pkg.STEP_OK == 0
    assert status(q=[0.3, np.nan, 0.5]) == STEP_BAD_INPUT == pkg.STEP_BAD_INPUT
    assert status(t=np.inf) == STEP_BAD_INPUT
    assert status(dt=np.nan) == STEP_BAD_INPUT
    assert status(dt=0.0) == STEP_BAD_DT == pkg.STEP_BAD_DT
    assert status(dt=-1e-3) == STEP_BAD_DT
    for q in BAD_Q.values():
        assert status(q=q) == STEP_NOT_FINITE == pkg.STEP_NOT_FINITE
    assert len({STEP_OK, STEP_EVAL_FAILED, STEP_BAD_INPUT, STEP_BAD_DT, STEP_NOT_FINITE}) == 5


@pytest.mark.parametrize("dt", [0.0, -1e-3, -np.inf])
def test_step_refuses_non_positive_dt(pkg, dt):
    ctl = pkg.Controller()
    ctl.step(0.0, Q, V, DT)
    th, ew = ctl.theta_hat, ctl.e_w
    with pytest.raises(ValueError, match=r"^unicycle: step (needs dt > 0|got a non-finite)"):
        ctl.step(DT, Q, V, dt)
    np.testing.assert_array_equal(ctl.theta_hat, th)
    np.testing.assert_array_equal(ctl.e_w, ew)


@pytest.mark.parametrize("q, v", [
    ("123", V), (b"123", V), (Q, "12"), (np.str_("123"), V), (bytearray(b"123"), V),
    (np.array([1, 2, 3]), V),  # an int array is converted, not refused
], ids=["str", "bytes", "v-str", "np-str", "bytearray", "int-array"])
def test_step_refuses_text_for_q_and_v(pkg, q, v):
    ctl = pkg.Controller()
    if isinstance(q, np.ndarray):
        np.testing.assert_array_equal(ctl.step(0.0, q, v, DT),
                                      pkg.Controller().step(0.0, [1.0, 2.0, 3.0], v, DT))
        return
    with pytest.raises(ValueError, match=r"^unicycle: step needs numbers"):
        ctl.step(0.0, q, v, DT)
    np.testing.assert_array_equal(ctl.theta_hat, pkg.THETA_HAT0)


def test_step_takes_float64_views_and_other_sequences(pkg):
    """The buffer-protocol fast path and the conversion path give the same τ."""
    ref = pkg.Controller().step(0.0, Q, V, DT)
    qs = np.array([[0.3, 9.0], [-0.2, 9.0], [0.5, 9.0]])[:, 0]  # a strided view
    for q, v in ((np.array(Q), np.array(V)), (qs, tuple(V)), (tuple(Q), np.array(V)),
                 (qs, np.array(V)[::-1][::-1])):
        np.testing.assert_array_equal(pkg.Controller().step(0.0, q, v, DT), ref)
    with pytest.raises(ValueError, match="q with 3 and v with 2"):
        pkg.Controller().step(0.0, np.zeros(4), np.array(V), DT)
    with pytest.raises(ValueError, match="q with 3 and v with 2"):
        pkg.Controller().step(0.0, np.zeros((3, 1)), np.array(V), DT)


CC = shutil.which("cc")

C_REFUSALS = r"""
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "unicycle_controller.h"

static unicycle_controller_t before;
static int kept(const unicycle_controller_t* c) { return !memcmp(c, &before, sizeof *c); }

int main(void) {
  unicycle_controller_t c, fresh;
  double q[3] = {0.3, -0.2, 0.5}, v[2] = {0.1, 0.2};
  double nan_q[3] = {0.3, NAN, 0.5}, tau_nan_q[3] = {1e200, 0.0, 0.0};
  double state_inf_q[3] = {0.0, 0.0, 1e200};
  double tau[2], tf[2];
  int rc, rf;
  unicycle_controller_init(&c);
  unicycle_controller_init(&fresh);
  before = c;
  rc = unicycle_controller_step(&c, 0.0, tau_nan_q, v, 1e-3, tau);
  printf("tau-nan %d %d\n", rc, kept(&c));
  rc = unicycle_controller_step(&c, 0.0, state_inf_q, v, 1e-3, tau);
  printf("state-inf %d %d\n", rc, kept(&c));
  rc = unicycle_controller_step(&c, 0.0, nan_q, v, 1e-3, tau);
  printf("nan-input %d %d\n", rc, kept(&c));
  rc = unicycle_controller_step(&c, 0.0, q, v, 0.0, tau);
  printf("dt-zero %d %d\n", rc, kept(&c));
  rc = unicycle_controller_step(&c, 0.0, q, v, 1e-3, tau);
  rf = unicycle_controller_step(&fresh, 0.0, q, v, 1e-3, tf);
  printf("good %d %d %d %.17g %.17g\n", rc, rf,
         !memcmp(tau, tf, sizeof tau) && !memcmp(&c, &fresh, sizeof c), tau[0], tau[1]);
  printf("codes %d %d %d %d %d\n", UNICYCLE_STEP_OK, UNICYCLE_STEP_EVAL_FAILED,
         UNICYCLE_STEP_BAD_INPUT, UNICYCLE_STEP_BAD_DT, UNICYCLE_STEP_NOT_FINITE);
  return 0;
}
"""


def _cc(tmp_path: Path, exe: str, sources: list[Path], include: Path) -> Path:
    assert CC is not None, "no C compiler 'cc' on PATH"
    cmd = [CC, "-O2", "-std=c99", "-Wall", "-Werror", f"-I{include}", "-o", str(tmp_path / exe),
           *map(str, sources), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 0 and not res.stderr.strip(), res.stderr
    return tmp_path / exe


def test_c_controller_refuses_non_finite_steps_and_keeps_its_state(pkg, unicycle_dir,
                                                                   tmp_path):
    main = tmp_path / "refusals.c"
    main.write_text(C_REFUSALS)
    exe = _cc(tmp_path, "refusals", [main, unicycle_dir / "unicycle_controller.c"],
              unicycle_dir)
    res = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    out = {ln.split()[0]: ln.split()[1:] for ln in res.stdout.splitlines()}
    assert out["tau-nan"] == [str(STEP_NOT_FINITE), "1"]
    assert out["state-inf"] == [str(STEP_NOT_FINITE), "1"]
    assert out["nan-input"] == [str(STEP_BAD_INPUT), "1"]
    assert out["dt-zero"] == [str(STEP_BAD_DT), "1"]
    rc, rf, same, *tau = out["good"]
    assert (rc, rf, same) == ("0", "0", "1")
    exp = pkg.Controller().step(0.0, Q, V, DT)
    np.testing.assert_allclose([float(x) for x in tau], exp, rtol=1e-12, atol=0)
    assert out["codes"] == [str(c) for c in (STEP_OK, STEP_EVAL_FAILED, STEP_BAD_INPUT,
                                             STEP_BAD_DT, STEP_NOT_FINITE)]
    # the header documents each code
    header = (unicycle_dir / "unicycle_controller.h").read_text()
    for name in ("OK", "EVAL_FAILED", "BAD_INPUT", "BAD_DT", "NOT_FINITE"):
        assert re.search(rf"#define UNICYCLE_STEP_{name} \d+\s+/\* \w", header), name


def test_c_example_prints_the_return_code(unicycle_dir, tmp_path):
    exe = _cc(tmp_path, "example", [unicycle_dir / "main.c",
                                    unicycle_dir / "unicycle_controller.c"], unicycle_dir)
    res = subprocess.run([str(exe), "3", "0.0"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 1
    assert f"failed at step 0: code {STEP_BAD_DT}" in res.stderr, res.stderr
    res = subprocess.run([str(exe), "2", "1e-3", "1e200", "0", "0"], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 1
    assert f"failed at step 0: code {STEP_NOT_FINITE}" in res.stderr, res.stderr


# ---------------------------------------------------------------------------------------
# 3. regenerating into the same path in one process
# ---------------------------------------------------------------------------------------

@pytest.mark.slow  # two generations with compiles
def test_regenerated_package_runs_the_new_code_in_the_same_process(l2, derived, tmp_path):
    out = tmp_path / "same"
    generate(derived("unicycle"), GenerateConfig(out=out))
    old = import_package(out / "unicycle")
    tau_old = old.Controller().step(0.0, Q, V, DT)
    assert old.metadata["known"]["L"] == 1.0
    assert import_package(out / "unicycle") is old  # unchanged on disk: the cached module
    generate(l2["derivation"], GenerateConfig(out=out))
    new = import_package(out / "unicycle")
    assert new is not old and new.compiled is True
    assert new.metadata["spec_sha256"] == l2["sha"] != old.metadata["spec_sha256"]
    assert new.metadata["known"]["L"] == 2.0
    ref = import_package(l2["ref"])
    tau_new = new.Controller().step(0.0, Q, V, DT)
    np.testing.assert_array_equal(tau_new, ref.Controller().step(0.0, Q, V, DT))
    assert not np.allclose(tau_new, tau_old)
    # the compiled closed loop (mapaccum inside the private copy) is the new one too
    np.testing.assert_array_equal(new.simulate(T=0.2)["Z"], ref.simulate(T=0.2)["Z"])
    assert library_sha256(l2["ref"], "unicycle") == l2["sha"]
    # the old module keeps running the code it was imported with
    np.testing.assert_array_equal(old.Controller().step(0.0, Q, V, DT), tau_old)
    assert not [p.name for p in (out / "unicycle").iterdir() if p.name.startswith(".")]


def test_a_library_of_another_spec_is_never_run_silently(unicycle_dir, l2, tmp_path):
    pkg_dir = tmp_path / "mixed" / "unicycle"
    shutil.copytree(unicycle_dir, pkg_dir, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy2(l2["ref"] / "unicycle_functions.so", pkg_dir / "unicycle_functions.so")
    with pytest.warns(UserWarning, match="built from another spec"):
        mod = import_package(pkg_dir)
    assert mod.compiled is False  # the serialized functions, which match metadata.json
    ref = import_package(unicycle_dir)
    np.testing.assert_allclose(mod.Controller().step(0.0, Q, V, DT),
                               ref.Controller().step(0.0, Q, V, DT), rtol=1e-12)
    # with the serialized functions of the other spec too, the import is refused
    shutil.rmtree(pkg_dir / "casadi")
    shutil.copytree(l2["ref"] / "casadi", pkg_dir / "casadi")
    (pkg_dir / "metadata.json").write_text((pkg_dir / "metadata.json").read_text() + " ")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ImportError, match="inconsistent: its functions were built from"):
            import_package(pkg_dir)


def test_import_package_checks_the_expected_sha256(unicycle_dir, l2):
    sha = load_model("unicycle").sha256
    assert import_package(unicycle_dir, expected_sha256=sha).metadata["spec_sha256"] == sha
    with pytest.raises(SpecError, match=r"metadata.json: generated from the spec with sha256 "
                                        rf"{sha[:12]}\.\.\., not the expected") as e:
        import_package(unicycle_dir, expected_sha256=l2["sha"])
    assert str(unicycle_dir.resolve()) in str(e.value) and "\n" not in str(e.value)


# ---------------------------------------------------------------------------------------
# 4. TARGET resolution (TARGET_RULES)
# ---------------------------------------------------------------------------------------

def _fake_package(path: Path, sha: str = "0" * 64) -> Path:
    path.mkdir(parents=True)
    (path / "metadata.json").write_text(f'{{"name": "unicycle", "spec_sha256": "{sha}", '
                                        f'"generator": "{GENERATED_BY}"}}')
    return path


@pytest.fixture
def no_generate(monkeypatch):
    """generate() replaced by a recorder: which targets ensure_package regenerates."""
    calls: list[Path] = []

    def fake(spec, cfg=None, *, progress=None):
        calls.append(Path(cfg.out) / spec.name)
        return Generated(path=Path(cfg.out) / spec.name, compiled=True)

    monkeypatch.setattr("codegen.pipeline.generate", fake)
    return calls


@pytest.fixture
def up_to_date_out(unicycle_dir, tmp_path) -> Path:
    """OUT holding an up-to-date unicycle package (a copy of the shared one)."""
    out = tmp_path / "gen"
    shutil.copytree(unicycle_dir, out / "unicycle", ignore=shutil.ignore_patterns("__pycache__"))
    return out


def test_target_rules_text():
    assert "\n" not in TARGET_RULES and "bundled" in TARGET_RULES and ".toml" in TARGET_RULES
    assert simulate_mod.TARGET_RULES is TARGET_RULES


@pytest.mark.parametrize("shadow", ["package", "file", "empty-dir"])
def test_bare_bundled_name_is_not_shadowed_by_the_current_directory(
        shadow, up_to_date_out, no_generate, tmp_path, monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    if shadow == "package":
        _fake_package(cwd / "unicycle")
    elif shadow == "file":
        (cwd / "unicycle").write_text('name = "unicycle"\n')
    else:
        (cwd / "unicycle").mkdir()
    monkeypatch.chdir(cwd)
    got = ensure_package("unicycle", out=up_to_date_out)
    assert got == up_to_date_out / "unicycle" and no_generate == []
    assert read_metadata(got)["spec_sha256"] == load_model("unicycle").sha256


def test_path_targets_are_paths(up_to_date_out, no_generate, tmp_path, monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    local = _fake_package(cwd / "unicycle")
    # with a separator: the package directory itself, as it is
    assert ensure_package("./unicycle", out=up_to_date_out) == Path("./unicycle")
    assert ensure_package(str(local), out=up_to_date_out) == local
    # a path that does not exist is an error, never the bundled model of the same stem
    shutil.rmtree(local)
    with pytest.raises(SpecError, match=r"unicycle: no such spec file or package directory"):
        ensure_package("./unicycle", out=up_to_date_out)
    with pytest.raises(SpecError, match="no such spec file"):
        ensure_package("unicycle.toml", out=up_to_date_out)
    (cwd / "plain").mkdir()
    with pytest.raises(SpecError, match="not a generated package"):
        ensure_package("./plain", out=up_to_date_out)
    # a spec file by path (the bundled bytes: the same sha, so OUT/unicycle is reused)
    shutil.copy(UNICYCLE_TOML, cwd / "mine.toml")
    assert ensure_package("mine.toml", out=up_to_date_out) == up_to_date_out / "unicycle"
    assert no_generate == []


def test_bare_word_without_bundled_model_is_a_path(up_to_date_out, no_generate, tmp_path,
                                                   monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    _fake_package(cwd / "mypkg")
    assert ensure_package("mypkg", out=up_to_date_out) == Path("mypkg")
    shutil.copy(UNICYCLE_TOML, cwd / "myspec")
    assert ensure_package("myspec", out=up_to_date_out) == up_to_date_out / "unicycle"
    with pytest.raises(SpecError, match="not a spec file nor a bundled model.*did you mean "
                                        "'unicycle'"):
        ensure_package("unicycel", out=up_to_date_out)
    assert no_generate == []


@pytest.mark.parametrize("stale", ["spec-sha", "generator", "library", "no-library"])
def test_stale_package_in_out_is_regenerated(stale, up_to_date_out, no_generate, l2):
    pkg = up_to_date_out / "unicycle"
    meta_file = pkg / "metadata.json"
    if stale == "spec-sha":
        meta_file.write_text(meta_file.read_text().replace(load_model("unicycle").sha256,
                                                           l2["sha"]))
    elif stale == "generator":
        meta_file.write_text(meta_file.read_text().replace(GENERATED_BY, "nhcodegen 0.0.1"))
    elif stale == "library":  # metadata up to date, the compiled code of another spec
        shutil.copy2(l2["ref"] / "unicycle_functions.so", pkg / "unicycle_functions.so")
    else:
        (pkg / "unicycle_functions.so").unlink()
    assert ensure_package("unicycle", out=up_to_date_out) == pkg
    assert no_generate == [pkg]


def test_up_to_date_package_is_reused(up_to_date_out, no_generate):
    pkg = up_to_date_out / "unicycle"
    assert library_sha256(pkg, "unicycle") == load_model("unicycle").sha256
    assert ensure_package("unicycle", out=up_to_date_out) == pkg
    assert no_generate == []


# ---------------------------------------------------------------------------------------
# 5. runtime argument checks
# ---------------------------------------------------------------------------------------

def test_simulate_refuses_dt_longer_than_T(pkg):
    with pytest.raises(ValueError, match=r"^unicycle: dt = 0.01 is longer than T = 0.001: "
                                         "no step to simulate$"):
        pkg.simulate(T=0.001, dt=0.01)


def test_simulate_rounds_T_to_a_multiple_of_dt_and_says_so(pkg):
    with pytest.warns(UserWarning, match=r"T = 0.1004 is not a multiple of dt = 0.001: "
                                         r"simulating T = 0.1 \(100 steps\)"):
        r = pkg.simulate(T=0.1004, dt=0.001, disturbance=None)
    assert len(r.t) == 101 and r.t[-1] == pytest.approx(0.1, abs=1e-15)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(pkg.simulate(T=0.3, dt=0.001, disturbance=None).t) == 301


def test_simulate_refuses_runs_above_the_memory_budget_before_allocating(pkg):
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=r"^unicycle: simulate\(T=1e\+07, dt=0.001\) "
                                             r"needs 10000000000 steps, about 1714 GiB of "
                                             r"trajectory arrays, above max_bytes = 2147483648 "
                                             r"\(2 GiB\): .* raise max_bytes$") as e:
            pkg.simulate(T=1e7)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 50 * 2 ** 20, peak
    assert "\n" not in str(e.value)
    assert pkg.MAX_BYTES == 2 * 2 ** 30
    with pytest.raises(ValueError, match=r"above max_bytes = 10000 \(9.313e-06 GiB\)"):
        pkg.simulate(T=1.0, max_bytes=10_000)
    assert len(pkg.simulate(T=1.0, max_bytes=10 ** 7, disturbance=None).t) == 1001
    with pytest.raises(ValueError, match="max_bytes must be a positive number"):
        pkg.simulate(T=1.0, max_bytes=0)
    with pytest.raises(ValueError, match="T and dt must be numbers"):
        pkg.simulate(T="long")


#: (spec line, replacement, runtime overrides): each breaks one rule of _parse_controller
RULES = {
    "c-below-tau_max": ("\nc = 0.5\n", "\nc = 0.1\n", {"c": 0.1}),
    "c-zero": ("\nc = 0.5\n", "\nc = 0.0\n", {"c": 0.0}),
    "k_u": ("k_u = [0.2, 1.0]", "k_u = [0.0, 1.0]", {"k_u1": 0.0}),
    "rho": ("rho = [[1.0]]", "rho = [[-1.0]]", {"rho_1_1": -1.0}),
    "Lambda": ("Lambda = [1.0, 1.0]", "Lambda = [[0.0, 1.0], [-1.0, 0.0]]",
               {"Lambda_1_1": 0.0, "Lambda_1_2": 1.0, "Lambda_2_1": -1.0,
                "Lambda_2_2": 0.0}),
    "Gamma": ("Gamma = [10.0, 10.0]", "Gamma = [10.0, 0.0]", {"Gamma_2": 0.0}),
    "phi": ('switching = "sign"', 'switching = "sign"\nphi = -0.5', {"phi": -0.5}),
    "sigma": ('adaptation = "plain"', 'adaptation = "plain"\nsigma = -0.1', {"sigma": -0.1}),
}


@pytest.mark.parametrize("rule", sorted(RULES))
def test_runtime_p_follows_the_spec_rules_with_the_same_messages(pkg, rule, tmp_path):
    old, new, overrides = RULES[rule]
    with pytest.raises(SpecError) as spec_err:
        load_model(_modified_spec(tmp_path, old, new))
    problem = spec_err.value.problem
    key = next(iter(overrides)) if len(overrides) == 1 else "Lambda"
    if rule == "Gamma":
        key = "Gamma"
    expected = f"unicycle: parameter {key}: {problem}"
    for call in (lambda: pkg.params(**overrides), lambda: pkg.params(overrides),
                 lambda: pkg.Controller(p=overrides),
                 lambda: pkg.simulate(T=0.01, p=overrides)):
        with pytest.raises(ValueError) as e:
            call()
        assert str(e.value) == expected


def test_runtime_p_rules_accept_what_the_spec_accepts(pkg):
    # eigenvalues 1 ± 5i: Re > 0, not symmetric, fine
    pkg.params(Lambda_1_2=5.0, Lambda_2_1=-5.0)
    pkg.params(sigma=0.0, sliding_scale=0.0, adapt_scale=0.0, c=0.1501)
    with pytest.raises(ValueError, match="parameter sliding_scale: must be non-negative"):
        pkg.params(sliding_scale=-1.0)
    with pytest.raises(ValueError, match="parameter adapt_scale: must be non-negative"):
        pkg.params(adapt_scale=-1e-9)
    with pytest.raises(ValueError, match="parameter c: expected a number, got str"):
        pkg.params(c="0.7")
    with pytest.raises(ValueError, match="parameter k_u1: expected a number, got bool"):
        pkg.Controller(p={"k_u1": True})
    assert pkg.TAU_MAX == load_model("unicycle").controller.tau_max
    for nm in ("k_u1", "k_u2", "rho_1_1", "phi", "c"):
        with pytest.raises(ValueError, match=rf"^unicycle: parameter {nm}: must be positive"):
            pkg.params(**{nm: 0.0})
    # the known constants have no rule but finiteness
    pkg.params(R=-1.0, L=0.0)


@pytest.fixture(scope="module")
def gamma_heat_pkg(tmp_path_factory):
    """The unicycle with a full Gamma matrix and the sin_sum heat function: the runtime
    parameters Gamma_i_j, heat_a*, heat_beta*."""
    tmp = tmp_path_factory.mktemp("gamma_heat")
    text = UNICYCLE_TOML.read_text()
    text = text.replace("Gamma = [10.0, 10.0]", "Gamma = [[10.0, 1.0], [1.0, 10.0]]")
    text = text.replace('heat = "norm2_sin"',
                        'heat = { kind = "sin_sum", a = [1.0, 0.5], beta = [1.0, 2.0] }')
    spec = tmp / "unicycle.toml"
    spec.write_text(text)
    return import_package(generate(str(spec), GenerateConfig(out=tmp / "out")).path)


@pytest.mark.parametrize("overrides, message", [
    ({"Gamma_1_2": 20.0}, "parameter Gamma: must be symmetric positive definite "
     "[Gamma.posdef]"),
    ({"Gamma_2_2": -1.0}, "parameter Gamma: must be symmetric positive definite "
     "[Gamma.posdef]"),
    ({"heat_a2": 0.0}, "parameter heat: a_j, b_j and beta_j must be non-zero (Remark 3.1) "
     "[heat.nonzero]"),
    ({"heat_beta1": 2.0}, "parameter heat.beta: beta_j must be distinct (Remark 3.1) "
     "[heat.beta.distinct]"),
])
def test_runtime_gamma_matrix_and_heat_rules(gamma_heat_pkg, overrides, message):
    pkg = gamma_heat_pkg
    pkg.params(Gamma_1_2=-3.0, heat_beta1=3.0)  # still positive definite, distinct
    with pytest.raises(ValueError) as e:
        pkg.Controller(p=overrides)
    assert str(e.value) == f"unicycle: {message}"


def test_the_checks_do_not_import_the_generator(unicycle_dir, tmp_path):
    """The package alone (numpy, casadi) refuses bad p and non-finite steps."""
    script = tmp_path / "alone.py"
    script.write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(unicycle_dir.parent)!r})\n"
        "import unicycle\n"
        "c = unicycle.Controller()\n"
        "for call in (lambda: unicycle.params(c=0.1),\n"
        "             lambda: c.step(0.0, [1e200, 0.0, 0.0], [0.1, 0.2], 1e-3)):\n"
        "    try:\n"
        "        call()\n"
        "    except ValueError as exc:\n"
        "        print(str(exc).split(':')[1].strip())\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('codegen', 'sympy')))\n")
    res = subprocess.run([sys.executable, "-I", str(script)], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines() == ["parameter c", "step gave a non-finite tau or next state "
                                       "at t=0.0, q=[1e+200, 0.0, 0.0], v=[0.1, 0.2], dt=0.001 "
                                       "(tau = [nan, nan]); theta_hat and e_w were kept", "[]"]
