"""Monte Carlo sweep API: any Executor, reproducible, consistent with single runs."""

from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

from codegen.pipeline import GenerateConfig, generate
from codegen.tools.simulate import import_package
from codegen.tools.sweep import draw_cases, sweep


@pytest.fixture(scope="module")
def pkg_dir(tmp_path_factory):
    return generate("unicycle", GenerateConfig(out=tmp_path_factory.mktemp("sw"))).path


def test_sweep_with_any_executor_is_reproducible(pkg_dir):
    with ThreadPoolExecutor(max_workers=2) as ex:
        a = sweep(pkg_dir, 6, T=1.0, seed=3, executor=ex, batch=2)
    with ProcessPoolExecutor(max_workers=2) as ex:
        b = sweep(pkg_dir, 6, T=1.0, seed=3, executor=ex, batch=4)
    c = sweep(pkg_dir, 6, T=1.0, seed=3, workers=2)
    for r in (b, c):
        np.testing.assert_array_equal(a.final_Z_norm, r.final_Z_norm)
        np.testing.assert_array_equal(a.max_tau, r.max_tau)
        np.testing.assert_array_equal(a.V_end, r.V_end)
    assert not a.diverged.any() and a.runs_per_second > 0
    assert "6 runs" in a.summary() and b.meta["executor"] == "ProcessPoolExecutor"


@pytest.mark.parametrize("T, dt, theta_spread", [(0.5, 1e-3, 0.5), (2.37, 1e-2, 1.5)])
def test_sweep_runs_equal_single_simulations(pkg_dir, T, dt, theta_spread):
    """Every run of a group equals pkg.simulate on the same case, divergences included.

    θ spread 1.5 makes some true masses negative, and those runs blow up; T = 2.37 s at
    dt = 10 ms ends inside a chunk.
    """
    pkg = import_package(pkg_dir)
    res = sweep(pkg_dir, 7, T=T, dt=dt, seed=1, theta_spread=theta_spread, batch=3)
    cases = draw_cases(pkg, 7, seed=1, theta_spread=theta_spread)
    for i, (q0, theta, seed) in enumerate(cases):
        try:
            r = pkg.simulate(q0=q0, theta=theta, T=T, dt=dt, seed=seed)
        except pkg.SimulationError:
            assert res.diverged[i] and np.isnan(res.final_Z_norm[i])
            continue
        assert not res.diverged[i]
        assert res.final_Z_norm[i] == pytest.approx(np.linalg.norm(r["Z"][-1]), rel=1e-13)
        assert res.max_tau[i] == np.abs(r["tau"]).max()
        assert (res.V0[i], res.V_end[i]) == (r["V"][0], r["V"][-1])
    if theta_spread > 1:
        assert 0 < res.diverged.sum() < 7


def test_sweep_verb(pkg_dir, tmp_path, capsys):
    import json

    import cli

    out = tmp_path / "sweep.json"
    rc = cli.main(["sweep", str(pkg_dir), "--runs", "4", "--T", "0.5", "--workers", "1",
                   "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0 and "4 runs in" in text and "diverged: 0" in text
    data = json.loads(out.read_text())
    assert data["runs"] == 4 and len(data["per_run"]) == 4 and "final_Z_norm" not in data
