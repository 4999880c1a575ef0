"""Summaries of runs: an estimate that must be positive and went below zero is reported
(simulate and sweep agree run by run), with the hint to use projection. Saved results
(named columns, the run's metadata) and the reuse of a serialized package without a C
compiler."""

from __future__ import annotations

import shutil
import types
import warnings

import numpy as np
import pytest

import codegen.tools.simulate as simulate_tools
from codegen.model.regressor import must_be_positive
from codegen.pipeline import BuildOptions, GenerateConfig, generate
from codegen.spec.reader import MODELS_DIR
from codegen.tools.simulate import (
    RESULT_KEYS,
    ensure_package,
    import_package,
    load_result,
    result_metadata,
    save_result,
    summary,
    unphysical_estimates,
)
from codegen.tools.sweep import draw_cases, sweep


def test_which_base_parameters_must_be_positive(derived):
    d = derived("unicycle_trailer")
    # m0 + I1/d1^2 and I0 are positive for every physical value, m1 - I1/d1^2 is not
    assert [must_be_positive(b, d.spec) for b in d.base] == [True, True, False]
    d = derived("unicycle_offset")
    assert [str(b.definition) for b in d.base] == ["m", "Ic + d**2*m", "d*m"]
    assert [must_be_positive(b, d.spec) for b in d.base] == [True, True, True]


def test_simulate_summary_reports_a_negative_mass_estimate(shared_package):
    pkg = import_package(shared_package("unicycle"))
    assert pkg.metadata["theta_positive"] == [True, True]
    fast = pkg.simulate(T=3.0, p={"Gamma_1": 0.1, "Gamma_2": 0.1})
    i = int(np.argmin(fast.theta_hat[:, 0]))
    assert fast.theta_hat[i, 0] < 0
    text = summary(fast, pkg.metadata)
    assert f"m0 estimate {fast.theta_hat[i, 0]:.4g} at t = {fast.t[i]:.4g} s" in text
    assert 'adaptation = "projection"' in text
    paper = pkg.simulate(T=3.0)
    assert "physical region" not in summary(paper, pkg.metadata)


def test_unphysical_estimates_ignores_parameters_of_either_sign():
    meta = {"theta_names": ["a", "b"], "theta_positive": [True, False]}
    th = np.array([[1.0, -2.0], [0.5, -3.0]])
    assert unphysical_estimates(th, meta) == []
    th[1, 0] = -0.25
    assert unphysical_estimates(th, meta, np.array([0.0, 0.5])) == ["a estimate -0.25 at t = 0.5 s"]


@pytest.fixture(scope="module")
def fast_adapting(tmp_path_factory):
    """The unicycle with Γ = 0.1 I: the estimates overshoot below zero in some runs."""
    d = tmp_path_factory.mktemp("fast")
    spec = d / "unicycle.toml"
    text = (MODELS_DIR / "unicycle.toml").read_text()
    assert "Gamma = [10.0, 10.0]" in text
    spec.write_text(text.replace("Gamma = [10.0, 10.0]", "Gamma = [0.1, 0.1]"))
    return generate(str(spec), GenerateConfig(out=d / "out")).path


def test_sweep_counts_the_runs_with_unphysical_estimates(fast_adapting):
    pkg = import_package(fast_adapting)
    res = sweep(fast_adapting, 6, T=3.0, dt=1e-3, seed=3, workers=1)
    expected = []
    for q0, theta, s in draw_cases(pkg, 6, seed=3):
        r = pkg.simulate(q0=q0, theta=theta, T=3.0, dt=1e-3, seed=s)
        expected.append(bool((r.theta_hat < 0).any()))
    assert res.unphysical.tolist() == expected
    assert any(expected)
    assert f"in {sum(expected)} runs" in res.summary() and "projection" in res.summary()


# --------------------------------------------------------------------------------------
# saved results: named columns and the run's metadata (issue 17 §4)


@pytest.fixture(scope="module")
def short_run(shared_package):
    """A 0.5 s disturbed run of the unicycle, its theta_base filled in as the CLI does."""
    pkg = import_package(shared_package("unicycle"))
    res = dict(pkg.simulate(T=0.5, seed=3, p={"k_u1": 0.3}))
    res["theta_base"] = np.asarray(pkg.functions["theta_base"](res["theta"], res["p"])).ravel()
    return res, pkg.metadata


def test_saved_result_names_columns_and_carries_the_run(short_run, tmp_path):
    res, meta = short_run
    for suffix in (".npz", ".csv"):
        path = save_result(res, tmp_path / f"run{suffix}", meta, seed=3, disturbance="paper")
        back = load_result(path)
        for k in RESULT_KEYS:
            np.testing.assert_array_equal(back[k], np.asarray(res[k], dtype=float))
            assert back[k].shape == np.asarray(res[k]).shape
        rec = back["meta"]
        assert rec == result_metadata(res, meta, seed=3, disturbance="paper")
        assert rec["model"] == "unicycle" and rec["spec_sha256"] == meta["spec_sha256"]
        assert rec["generator"] == meta["generator"]
        assert (rec["seed"], rec["dt"], rec["T"], rec["steps"]) == (3, 1e-3, 0.5, 500)
        assert rec["disturbance"] == "paper" and rec["disturbance_amplitude"] == 0.1
        assert rec["p"]["k_u1"] == 0.3 and rec["p"]["R"] == 0.1
        assert list(rec["p"]) == meta["p_names"]
        assert rec["theta_true"] == {"m0": 1.0, "I0": 1.0}
        assert rec["theta_base"] == {"m0": 1.0, "I0": 1.0}
        assert rec["units"] == {"t": "s", "q.x": "m", "q.y": "m", "q.theta": "rad",
                                "tau.tau1": "N·m", "tau.tau2": "N·m"}
        assert rec["columns"][:6] == ["t", "q.x", "q.y", "q.theta", "v.v1", "v.v2"]
        assert {"Z.z1", "u.u2", "tau.tau1", "theta_hat.m0", "theta_hat.I0", "e_w.e_w1",
                "V"} <= set(rec["columns"])


def test_saved_result_without_disturbance_says_so(short_run, tmp_path):
    res, meta = short_run
    back = load_result(save_result(res, tmp_path / "r.csv", meta, disturbance=None,
                                   goal={"x": 1.0}))
    assert back["meta"]["disturbance"] == "none" and back["meta"]["goal"] == {"x": 1.0}
    assert back["meta"]["seed"] == meta["simulation"]["seed"]  # the spec's default
    header = (tmp_path / "r.csv").read_text(encoding="utf-8").splitlines()[:6]
    assert header[0].startswith("t,q.x,q.y,q.theta,")
    assert header[1].startswith("# nhcodegen simulate: model=unicycle, spec_sha256=")
    assert "disturbance=none" in header[1] and "seed=0" in header[1]
    assert header[2].startswith("# p: R=0.1 L=1.0 ")


def test_csv_result_reads_with_numpy(short_run, tmp_path):
    res, meta = short_run
    path = save_result(res, tmp_path / "r.csv", meta)
    a = np.genfromtxt(path, names=True, comments="#", delimiter=",", deletechars="",
                      encoding="utf-8")
    assert a.dtype.names[:4] == ("t", "q.x", "q.y", "q.theta")
    np.testing.assert_array_equal(a["tau.tau2"], np.asarray(res["tau"])[:, 1])
    plain = np.genfromtxt(path, names=True, comments="#", delimiter=",", encoding="utf-8")
    assert plain.dtype.names[:2] == ("t", "qx")  # numpy's default drops the dots
    np.testing.assert_array_equal(np.loadtxt(path, delimiter=",", skiprows=1)[:, 0], res["t"])


def test_npz_result_loads_without_pickle(short_run, tmp_path):
    import json

    res, meta = short_run
    path = save_result(res, tmp_path / "r.npz", meta)
    with np.load(path, allow_pickle=False) as z:
        assert "q.theta" in z.files and "tau.tau1" in z.files and "meta" in z.files
        assert json.loads(str(z["meta"][()]))["model"] == "unicycle"
        np.testing.assert_array_equal(z["q.theta"], np.asarray(res["q"])[:, 2])


# --------------------------------------------------------------------------------------
# no C compiler: the serialized package is reused, and said so once


def no_compiler(tmp_path, monkeypatch):
    """PATH without a C compiler; ensure_package's once-per-process memory emptied. (Not
    a fixture: a session fixture that generates must not run under it.)"""
    empty = tmp_path / "empty-path"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.setattr(simulate_tools, "_SAID_SERIALIZED", set())
    assert simulate_tools.c_compiler() is None


def test_without_compiler_the_serialized_package_is_reused(derived, tmp_path, monkeypatch,
                                                           capsys):
    out = tmp_path / "gen"
    pkg = generate(derived("unicycle"), GenerateConfig(
        out=out, build=BuildOptions(compile=False))).path
    no_compiler(tmp_path, monkeypatch)
    stamp = (pkg / "metadata.json").stat()

    def no_generate(*a, **k):
        raise AssertionError("regenerated")

    monkeypatch.setattr("codegen.pipeline.generate", no_generate)
    capsys.readouterr()
    assert ensure_package("unicycle", out=out) == pkg
    assert ensure_package("unicycle", out=out) == pkg
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("warning: no C compiler") and "serialized package" in err[0]
    assert str(pkg) in err[0]
    after = (pkg / "metadata.json").stat()
    assert (after.st_ino, after.st_mtime_ns) == (stamp.st_ino, stamp.st_mtime_ns)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mod = import_package(pkg)
    assert not mod.compiled
    assert not [w for w in caught if "no compiled library" in str(w.message)]


def _recording_generate(monkeypatch, pkg):
    calls = []

    def fake(spec, cfg=None, progress=None):
        calls.append(cfg)
        return types.SimpleNamespace(path=pkg)

    monkeypatch.setattr("codegen.pipeline.generate", fake)
    return calls


def test_a_library_that_does_not_load_is_rebuilt_even_without_compiler(
        shared_package, tmp_path, monkeypatch, capsys):
    out = tmp_path / "gen"
    pkg = out / "unicycle"
    shutil.copytree(shared_package("unicycle"), pkg)
    no_compiler(tmp_path, monkeypatch)
    (pkg / "unicycle_functions.so").write_bytes(b"not a library")
    calls = _recording_generate(monkeypatch, pkg)
    assert ensure_package("unicycle", out=out) == pkg
    assert len(calls) == 1 and calls[0].build.compile is False
    assert capsys.readouterr().err.count("warning: no C compiler") == 1


def test_with_compiler_a_package_without_library_is_compiled(derived, tmp_path, monkeypatch):
    assert simulate_tools.c_compiler() is not None, "this test needs the C compiler 'cc'"
    out = tmp_path / "gen"
    pkg = generate(derived("unicycle"), GenerateConfig(
        out=out, build=BuildOptions(compile=False))).path
    calls = _recording_generate(monkeypatch, pkg)
    assert ensure_package("unicycle", out=out) == pkg
    assert len(calls) == 1 and calls[0].build.compile is True
