"""The regressor (22): base parameters merged through the known constants, identifiability."""

from __future__ import annotations

from pathlib import Path

import pytest
import sympy as sp

import codegen
from codegen.errors import PropertyError
from codegen.model.regressor import _rank_check, base_value

MODELS = Path(__file__).resolve().parent / "models"


@pytest.fixture(scope="module")
def wheel():
    return codegen.derive(str(MODELS / "rolling_wheel.toml"))


def test_column_dependent_through_a_known_constant_is_merged(wheel):
    """col_Iw = col_m0 / R**2: one base parameter m0 + Iw/R**2, not two drifting ones."""
    spec = wheel.spec
    R, Iw, m0, I0 = (next(s for s in syms if s.name == nm) for syms, nm in (
        ([s for s, _ in spec.known], "R"), (spec.theta_physical, "Iw"),
        (spec.theta_physical, "m0"), (spec.theta_physical, "I0")))
    defs = [b.definition for b in wheel.base]
    assert defs == [m0 + Iw / R**2, I0]
    assert [base_value(b, spec) for b in wheel.base] == pytest.approx([1.0 + 0.002 / 0.01, 1.0])
    assert [base_value(b, spec, "estimate") for b in wheel.base] == pytest.approx(
        [0.5 + 0.001 / 0.01, 0.5])
    checks = {c.name: c for c in wheel.checks}
    rank = checks["Phi has full column rank (identifiable)"]
    assert rank.ok and rank.detail == "rank 2 of 2" and rank.how.startswith("numeric")
    recon = checks["Phi theta + Y0 reconstructs M3 xi' + C3 xi + G3"]
    assert "true 1.2, initial 0.6" in recon.detail and "Iw merged into m0" in recon.detail


def test_rank_check_fails_on_columns_dependent_at_the_known_values():
    x, R = sp.symbols("x R", positive=True)
    col = sp.Matrix([sp.sin(x), x])
    bad = _rank_check(sp.Matrix.hstack(col, R**2 * col), {R: 0.1})
    assert not bad.ok and bad.detail == "rank 1 of 2"
    good = _rank_check(sp.Matrix.hstack(col, sp.Matrix([x, 1])), {R: 0.1})
    assert good.ok and good.detail == "rank 2 of 2"


def test_dependency_not_through_a_monomial_is_refused(tmp_path):
    text = (MODELS / "rolling_wheel.toml").read_text().replace("Iw/R**2", "Iw*(R + L)")
    spec = tmp_path / "wheel2.toml"
    spec.write_text(text)
    with pytest.raises(PropertyError, match="Phi identifiable: the regressor column of Iw "
                       "depends on those of m0"):
        codegen.derive(str(spec))


def test_scalar_gamma_sizes_itself_to_the_base_parameters(wheel):
    from codegen.laws.paper import control_law

    law = control_law(wheel)
    assert law.gains.Gamma_inv.shape == (2, 2)


def test_rank_is_relative_and_scale_free():
    """The merge of dependent columns and the identifiability check share one criterion:
    singular values relative to the largest, columns of unit length. An absolute tolerance
    kept a dependent column of trailers:3 (samples of order 1e6, rounding 1e-7), and the
    identifiability check then failed with rank 4 of 5."""
    import numpy as np

    from codegen.model.regressor import _rank

    rng = np.random.default_rng(0)
    v = rng.uniform(1e5, 1e6, 24)
    dependent = np.column_stack([v, 3 * v * (1 + 1e-13 * rng.standard_normal(24))])
    assert np.linalg.matrix_rank(dependent, tol=1e-9) == 2  # the old criterion
    assert _rank(dependent) == 1
    w = rng.uniform(-1, 1, 24)
    assert _rank(np.column_stack([v, 1e-6 * w])) == 2  # kg next to g m²: still rank 2
    assert _rank(np.column_stack([v, 0 * w])) == 1  # a zero column


def test_merge_coefficients_of_columns_of_very_different_scales():
    """Four trailers: a column depends on two of three earlier ones whose samples differ by
    orders of magnitude; unscaled least squares gave the third a coefficient of about
    1e-9, which matched no monomial, and the merge was refused."""
    import numpy as np
    import sympy as sp

    from codegen.model.regressor import _combination, _known_settings

    d = sp.Symbol("d", positive=True)
    settings = _known_settings({d: 0.7})
    rng = np.random.default_rng(3)
    base = rng.normal(size=(40, 3)) * np.array([1e6, 1.0, 10.0])
    samples = []
    for kv in settings:
        dv = kv[d]
        k = base[:, 0] / dv**2 - 3 * base[:, 2]  # col_k = col_0 / d^2 - 3 col_2
        k = k * (1 + 1e-15 * rng.normal(size=k.shape))  # rounding of the sampled columns
        samples.append(np.column_stack([base, k]))
    assert _combination(samples, [0, 1, 2], 3, settings) == [d**-2, 0, -3]
