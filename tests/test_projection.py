"""Projection keeps θ̂ in its bounds (issue 24 A2): the continuous projection of (33) plus a
clamp after every step, in the Python Controller, simulate (both loops), C, the FMU and
the batched engine; the bounds of a lumped base parameter by exact interval arithmetic
(codegen/model/bounds.py); the run's warning says something true when projection is on."""

from __future__ import annotations

import math
import shutil
import subprocess
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

import codegen
from codegen.build import BuildOptions
from codegen.errors import SpecError
from codegen.laws.paper.law import theta_bounds
from codegen.model.bounds import base_bounds, interval
from codegen.pipeline import GenerateConfig, generate
from codegen.spec.reader import MODELS_DIR
from codegen.tools.batched import _ptr, library
from codegen.tools.simulate import PROJECTION_HINT, import_package, projection_hint, summary
from codegen.tools.sweep import draw_cases

pytestmark = pytest.mark.slow  # C, batched and sweep runs of bounded estimates

TESTS = Path(__file__).parent / "models"
CC = shutil.which("cc")
STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror",
          "-Wmissing-prototypes"]
#: bounds of the heavy car's estimates m, Ib, Iw (tests/models/heavy_car.toml)
LO, HI = np.array([500.0, 500.0, 0.001]), np.array([2000.0, 3000.0, 0.1])


@pytest.fixture(scope="module")
def heavy(tmp_path_factory) -> Path:
    """The 1000 kg car with bounds and projection, generated once with its FMU."""
    out = tmp_path_factory.mktemp("heavy")
    return generate(str(TESTS / "heavy_car.toml"),
                    GenerateConfig(out=out, build=BuildOptions(fmu=True))).path


def _inside(th: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    return bool(np.all((th >= lo) & (th <= hi)))


# --------------------------------------------------------------------------------------
# the interval of a base parameter


def test_interval_arithmetic_is_exact_on_hand_computed_cases():
    a, b, k = sp.symbols("a b k", positive=True)
    F = Fraction
    # a + b/k**2 with k = 0.1 (not a binary fraction): the exact rationals of the floats
    lo, hi = interval(a + b / k**2, {a: (0.5, 2.0), b: (0.001, 0.004)}, {k: 0.1})
    assert lo == sp.Rational(F(0.5) + F(0.001) / F(0.1) ** 2)
    assert hi == sp.Rational(F(2.0) + F(0.004) / F(0.1) ** 2)
    # a sign change: a - b, a * b with a around 0, an even power of an interval around 0
    assert interval(a - b, {a: (1.0, 2.0), b: (0.5, 3.0)}, {}) == (-2, sp.Rational(3, 2))
    assert interval(a * b, {a: (-1.0, 2.0), b: (0.5, 3.0)}, {}) == (-3, 6)
    assert interval(a**2, {a: (-3.0, 2.0)}, {}) == (0, 9)
    assert interval(1 / a**2, {a: (-4.0, -2.0)}, {}) == (sp.Rational(1, 16), sp.Rational(1, 4))
    # one side open: the bound on that side does not follow
    assert interval(a + b, {a: (0.5, None), b: (1.0, 2.0)}, {}) == (sp.Rational(3, 2), sp.oo)
    assert interval(-3 * a, {a: (0.5, None)}, {}) == (-sp.oo, -sp.Rational(3, 2))


def test_no_bound_follows_without_bounds_or_through_a_divisor_of_either_sign():
    a, b = sp.symbols("a b", positive=True)
    assert interval(a + b, {a: (0.5, 1.0)}, {}) == (-sp.oo, sp.oo)  # b has no bounds
    assert interval(a / b, {a: (0.5, 1.0), b: (-1.0, 2.0)}, {}) == (-sp.oo, sp.oo)
    assert interval(a / b, {a: (0.5, 1.0), b: (0.0, 2.0)}, {}) == (-sp.oo, sp.oo)
    assert interval(sp.sqrt(a), {a: (1.0, 4.0)}, {}) == (-sp.oo, sp.oo)  # not evaluated
    assert base_bounds(a + b, (), {}) == (-math.inf, math.inf)


def test_float_bounds_are_rounded_outward():
    a, k = sp.symbols("a k", positive=True)
    exact = Fraction(0.001) / Fraction(0.1) ** 2
    from codegen.spec.schema import UnknownParam

    lo, hi = base_bounds(a / k**2, (UnknownParam(a, 0.002, 0.002, 0.001, 0.001),),
                         {k: 0.1})
    assert Fraction(lo) <= exact <= Fraction(hi)
    assert math.nextafter(lo, math.inf) > exact and math.nextafter(hi, -math.inf) < exact


@pytest.fixture(scope="module")
def rolling_wheel_projected(tmp_path_factory) -> Path:
    """rolling_wheel (base parameters m0 + Iw/R**2 and I0) with bounds on m0 and Iw only."""
    text = (TESTS / "rolling_wheel.toml").read_text()
    for old, new in (('m0 = { true = 1.0, estimate = 0.5 }',
                      'm0 = { true = 1.0, estimate = 0.5, lower = 0.5, upper = 2.0 }'),
                     ('Iw = { true = 0.002, estimate = 0.001 }',
                      'Iw = { true = 0.002, estimate = 0.001, lower = 0.001, upper = 0.004 }'),
                     ('adaptation = "plain"', 'adaptation = "projection"')):
        assert text.count(old) == 1
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("rw") / "rolling_wheel.toml"
    path.write_text(text)
    return path


def test_a_lumped_parameter_gets_the_interval_of_its_definition(rolling_wheel_projected):
    d = codegen.derive(str(rolling_wheel_projected))
    defs = {str(b.symbol): b.definition for b in d.base}
    R = next(s for s, _ in d.spec.known if s.name == "R")
    m0, Iw = (p.symbol for p in d.spec.unknown if p.symbol.name in ("m0", "Iw"))
    lumped = next(k for k, v in defs.items() if v.has(Iw))
    assert sp.expand(defs[lumped] - (m0 + Iw / R**2)) == 0
    lo, hi = theta_bounds(d)
    i = list(defs).index(lumped)
    j = list(defs).index("I0")
    exact_lo = Fraction(0.5) + Fraction(0.001) / Fraction(0.1) ** 2  # R = 0.1 exactly as read
    exact_hi = Fraction(2.0) + Fraction(0.004) / Fraction(0.1) ** 2
    assert Fraction(lo[i]) <= exact_lo < Fraction(math.nextafter(lo[i], math.inf))
    assert Fraction(math.nextafter(hi[i], -math.inf)) < exact_hi <= Fraction(hi[i])
    assert (lo[i], hi[i]) == pytest.approx((0.6, 2.4), rel=1e-15)
    assert (lo[j], hi[j]) == (-math.inf, math.inf)  # I0 has no bounds: stays unbounded


def test_the_package_carries_the_bounds_and_an_unbounded_one_is_null(rolling_wheel_projected,
                                                                     tmp_path):
    g = generate(str(rolling_wheel_projected), GenerateConfig(out=tmp_path))
    pkg = import_package(g.path)
    block = next(b for b in pkg.metadata["state_layout"]["x"] if b["name"] == "theta_hat")
    names = pkg.metadata["theta_names"]
    d = codegen.derive(str(rolling_wheel_projected))
    lo, hi = theta_bounds(d)
    assert block["lower"] == [None if math.isinf(x) else x for x in lo]
    assert block["upper"] == [None if math.isinf(x) else x for x in hi]
    assert block["lower"][names.index("I0")] is None
    header = (g.path / "rolling_wheel_controller.h").read_text()
    assert "extern const rolling_wheel_real rolling_wheel_theta_hat_lower[2];" in header
    src = (g.path / "rolling_wheel_controller.c").read_text()
    k = names.index("I0")
    low = ["-HUGE_VAL" if i == k else f"{lo[i]:.17g}" for i in range(2)]
    assert f"rolling_wheel_theta_hat_lower[2] = {{ {', '.join(low)} }};" in src
    # a fast adaptation drives the lumped estimate onto its bounds; the clamp holds it
    ctl = pkg.Controller(p={"Gamma_1": 1e-3, "Gamma_2": 1e-3})
    i = 1 - k
    seen = []
    for step in range(100):
        ctl.step(step * 1e-2, [0.3, -0.2, 0.5], [0.4, 0.3], 1e-2)
        seen.append(ctl.theta_hat[i])
    assert min(seen) >= lo[i] and max(seen) <= hi[i]
    assert lo[i] in seen or hi[i] in seen


# --------------------------------------------------------------------------------------
# the heavy car: every backend keeps θ̂ inside [lower, upper]


def test_heavy_car_bounds_in_the_metadata(heavy):
    pkg = import_package(heavy)
    block = next(b for b in pkg.metadata["state_layout"]["x"] if b["name"] == "theta_hat")
    assert block["lower"] == LO.tolist() and block["upper"] == HI.tolist()


@pytest.mark.parametrize("sampled", [False, True])
def test_simulate_keeps_the_estimates_in_their_bounds(heavy, sampled):
    """Without the clamp θ̂_Iw reached 4.08e-4 and 0.1056 in this run (measured)."""
    pkg = import_package(heavy)
    res = pkg.simulate(sampled=sampled)
    th = res.theta_hat
    assert _inside(th, LO, HI), (th.min(axis=0), th.max(axis=0))
    # the clamp acted on both sides of Iw (the continuous projection alone overshoots)
    assert th[:, 2].min() == LO[2] and th[:, 2].max() == HI[2]
    assert "physical region" not in summary(res, pkg.metadata)


def test_controller_step_is_the_euler_step_clamped(heavy):
    """θ̂ after each step is clip(θ̂ + dt θ̂̇, lower, upper), θ̂̇ from the ``controller``
    function: an independent numpy clamp of the unclamped step, exact."""
    pkg = import_package(heavy)
    ctl = pkg.Controller()
    q, v, dt = np.array([-1.0, 0.5, 0.3, 0.1]), np.array([0.5, 0.3]), 1e-2
    hits = 0
    for k in range(200):
        th, ew = ctl.theta_hat, ctl.e_w
        out = pkg.functions["controller"](t=k * dt, q=q, v=v, theta_hat=th, e_w=ew, p=ctl.p)
        raw = th + dt * np.asarray(out["theta_hat_dot"]).ravel()
        ctl.step(k * dt, q, v, dt)
        assert np.array_equal(ctl.theta_hat, np.clip(raw, LO, HI)), k
        hits += int(np.any((raw < LO) | (raw > HI)))
    # the first step overshoots Iw's upper bound; from the bound on, the continuous
    # projection stops θ̂̇ from pushing outward
    assert hits >= 1 and ctl.theta_hat[2] == HI[2]


C_DRIVER = r"""
#include <stdio.h>
#include "heavy_car_controller.h"

int main(void) {
  heavy_car_controller_t c;
  double q[HEAVY_CAR_NQ] = {-1.0, 0.5, 0.3, 0.1}, v[HEAVY_CAR_NV] = {0.5, 0.3};
  double tau[HEAVY_CAR_NTAU];
  int i, k;
  for (i = 0; i < HEAVY_CAR_NTHETA; ++i)
    printf("%.17g %.17g\n", heavy_car_theta_hat_lower[i], heavy_car_theta_hat_upper[i]);
  heavy_car_controller_init(&c);
  for (k = 0; k < 200; ++k) {
    if (heavy_car_controller_step(&c, k * 1e-2, q, v, 1e-2, tau)) return 1;
    printf("%.17g %.17g %.17g\n", c.theta_hat[0], c.theta_hat[1], c.theta_hat[2]);
  }
  return 0;
}
"""


def test_c_step_keeps_the_estimates_in_their_bounds(heavy, tmp_path):
    assert CC is not None, "this test needs a C compiler 'cc' on PATH"
    (tmp_path / "drive.c").write_text(C_DRIVER)
    exe = tmp_path / "drive"
    res = subprocess.run([CC, *STRICT, f"-I{heavy}", "-o", str(exe), str(tmp_path / "drive.c"),
                          str(heavy / "heavy_car_controller.c"), "-lm"],
                         capture_output=True, text=True)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, check=True, timeout=60)
    rows = np.array([[float(x) for x in ln.split()] for ln in run.stdout.splitlines()[3:]])
    bounds = np.array([[float(x) for x in ln.split()] for ln in run.stdout.splitlines()[:3]])
    assert np.array_equal(bounds[:, 0], LO) and np.array_equal(bounds[:, 1], HI)
    assert rows.shape == (200, 3) and _inside(rows, LO, HI)
    assert np.any(rows[:, 2] == HI[2])
    ctl = import_package(heavy).Controller()
    for k in range(200):
        ctl.step(k * 1e-2, [-1.0, 0.5, 0.3, 0.1], [0.5, 0.3], 1e-2)
        np.testing.assert_allclose(rows[k], ctl.theta_hat, rtol=1e-12, atol=0)


def test_fmu_keeps_the_estimates_in_their_bounds(heavy, tmp_path):
    fmu = heavy / "heavy_car_controller.fmu"
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp_path)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="t")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    inputs = dict(zip(["x", "y", "theta", "phi", "v1", "v2"], [-1.0, 0.5, 0.3, 0.1, 0.5, 0.3],
                      strict=True))
    s.setReal([vr[k] for k in inputs], list(inputs.values()))
    names = ["state.m_hat", "state.Ib_hat", "state.Iw_hat"]
    rows = []
    for k in range(200):
        s.doStep(currentCommunicationPoint=k * 1e-2, communicationStepSize=1e-2)
        rows.append(s.getReal([vr[n] for n in names]))
    s.terminate()
    s.freeInstance()
    rows = np.array(rows)
    assert _inside(rows, LO, HI) and np.any(rows[:, 2] == HI[2])


def test_the_warning_does_not_suggest_projection_when_it_is_on(heavy):
    pkg = import_package(heavy)
    res = pkg.simulate(T=0.01)
    res["theta_hat"] = res["theta_hat"].copy()
    res["theta_hat"][-1, 0] = -1.0  # as if m had no lower bound >= 0
    text = summary(res, pkg.metadata)
    assert "m estimate -1 at t = 0.01 s" in text
    assert PROJECTION_HINT not in text and 'use adaptation = "projection"' not in text
    assert text.endswith(projection_hint(pkg.metadata))
    assert 'adaptation = "projection" is on, but these estimates have no lower bound or ' \
           "one below zero" in text
    assert projection_hint({"adaptation": "plain"}) == PROJECTION_HINT


# --------------------------------------------------------------------------------------
# the batched engine (the car has no loop in chained coordinates: the unicycle)


@pytest.fixture(scope="module")
def unicycle_projected(tmp_path_factory) -> Path:
    """The unicycle with projection and bounds tight enough that θ̂ reaches them."""
    text = (MODELS_DIR / "unicycle.toml").read_text()
    for old, new in (('name = "unicycle"', 'name = "unicycle_proj"'),
                     ('m0 = { true = 1.0, estimate = 0.5 }',
                      'm0 = { true = 1.0, estimate = 0.5, lower = 0.45, upper = 0.52 }'),
                     ('I0 = { true = 1.0, estimate = 0.5 }',
                      'I0 = { true = 1.0, estimate = 0.5, lower = 0.45, upper = 0.52 }'),
                     ('adaptation = "plain"', 'adaptation = "projection"')):
        assert text.count(old) == 1
        text = text.replace(old, new)
    d = tmp_path_factory.mktemp("uproj")
    (d / "unicycle_proj.toml").write_text(text)
    return generate(str(d / "unicycle_proj.toml"), GenerateConfig(out=d / "out")).path


def test_batched_lanes_keep_the_estimates_in_their_bounds(unicycle_projected):
    assert CC is not None, "the batched engine needs a C compiler 'cc' on PATH"
    pkg = import_package(unicycle_projected)
    rt = pkg._runtime
    fn, _ = library(pkg)
    lo, hi = np.array([0.45, 0.45]), np.array([0.52, 0.52])
    cases = draw_cases(pkg, 4, seed=2)
    K, R, dt = 2000, len(cases), 1e-3
    gains = {"Gamma_1": 1.0, "Gamma_2": 1.0}  # faster adaptation than the spec's 10
    pv = pkg.params(gains)
    xb = rt.block_slices(pkg.metadata["state_layout"]["x_z"])
    x0 = np.ascontiguousarray(np.array(
        [pkg._simulate._to_xz(rt.initial_state(c[0], np.zeros(rt.N_V)), pv) for c in cases]).T)
    nx, ny = x0.shape[0], rt.NY
    theta = np.ascontiguousarray(np.array([c[1] for c in cases], dtype=float).T)
    W = np.ascontiguousarray(np.stack([pkg.disturbance_signal(K, dt, c[2]) for c in cases],
                                      axis=-1))
    tk = np.ascontiguousarray(np.arange(K) * dt)
    XS, YS = np.empty((K, nx, R)), np.empty((K, ny, R))
    fn(K, R, _ptr(x0), _ptr(tk), _ptr(W), _ptr(theta), _ptr(pv), dt, _ptr(XS), _ptr(YS))
    th = XS[:, xb["theta_hat"], :]  # (K, 2, R)
    assert np.all((th >= lo[None, :, None]) & (th <= hi[None, :, None]))
    assert np.any(th == hi[None, :, None]) and np.any(th == lo[None, :, None])  # clamped
    for i, (q0, th_true, seed) in enumerate(cases):  # each lane is the scalar loop in z
        r = pkg.simulate(q0=q0, theta=th_true, seed=seed, T=K * dt, coordinates="z",
                         p=gains)
        assert _inside(r.theta_hat, lo, hi)
        np.testing.assert_allclose(th[:, :, i], r.theta_hat[1:], rtol=1e-9, atol=0)


# --------------------------------------------------------------------------------------
# the spec: bounds that make an interval holding the estimate


@pytest.mark.parametrize("entry, message", [
    ("{ true = 1.0, estimate = 0.5, lower = 2.0, upper = 1.0 }",
     "parameters.unknown.m0.lower: 2 is above upper = 1"),
    ("{ true = 1.0, estimate = 0.5, lower = 0.6 }",
     "parameters.unknown.m0.estimate: 0.5 is outside [lower, upper] = [0.6, inf] "
     "[theta_hat0.in_bounds]"),
])
def test_bounds_that_exclude_the_estimate_are_refused_in_one_line(tmp_path, entry, message):
    text = (MODELS_DIR / "unicycle.toml").read_text().replace(
        "m0 = { true = 1.0, estimate = 0.5 }", f"m0 = {entry}")
    (tmp_path / "u.toml").write_text(text)
    with pytest.raises(SpecError) as exc:
        codegen.load_model(tmp_path / "u.toml")
    assert str(exc.value).endswith(message)
    assert "\n" not in str(exc.value)


def test_sweep_says_projection_is_on_when_it_is(tmp_path):
    """The fast-adapting unicycle (Γ = 0.1 I, estimates below zero in some runs) with
    projection but no bounds: the sweep's summary does not tell the user to turn it on."""
    from codegen.tools.sweep import sweep

    text = (MODELS_DIR / "unicycle.toml").read_text()
    for old, new in (('name = "unicycle"', 'name = "unicycle_pnb"'),
                     ("Gamma = [10.0, 10.0]", "Gamma = [0.1, 0.1]"),
                     ('adaptation = "plain"', 'adaptation = "projection"')):
        assert text.count(old) == 1
        text = text.replace(old, new)
    (tmp_path / "u.toml").write_text(text)
    path = generate(str(tmp_path / "u.toml"), GenerateConfig(out=tmp_path / "out")).path
    res = sweep(path, 6, T=3.0, dt=1e-3, seed=3, workers=1)
    assert res.unphysical.any()
    text = res.summary()
    assert text.endswith(projection_hint({"adaptation": "projection"}))
    assert PROJECTION_HINT not in text
