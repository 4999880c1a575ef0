"""Summaries of runs: an estimate that must be positive and went below zero is reported
(simulate and sweep agree run by run), with the hint to use projection."""

from __future__ import annotations

import numpy as np
import pytest

from codegen.model.regressor import must_be_positive
from codegen.pipeline import GenerateConfig, generate
from codegen.spec.reader import MODELS_DIR
from codegen.tools.simulate import import_package, summary, unphysical_estimates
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
