"""The controller loop on a robot (codegen/backends/python/shipped/_controller.py and the C step):
monitoring (``ctl.last``, the C struct), actuator limits with anti-windup, v from q̇, and
the goal in C."""

import shutil
import subprocess

import numpy as np
import pytest

import codegen
from codegen.pipeline import GenerateConfig, generate
from codegen.spec.variant import controller_variant
from codegen.tools.simulate import import_package

CC = shutil.which("cc")
LIMIT = 0.05


@pytest.fixture(scope="module")
def pkg(shared_package):
    return import_package(shared_package("unicycle"))


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    """The unicycle with tau_limit = [LIMIT, LIMIT] (the paper law's max |τ| is 0.2)."""
    base = tmp_path_factory.mktemp("limited")
    spec = base / "unicycle_lim.toml"
    spec.write_text(controller_variant("unicycle", "lim", tau_limit=[LIMIT, LIMIT]))
    return import_package(generate(codegen.load_model(spec), GenerateConfig(out=base)).path)


def _v(x) -> np.ndarray:
    return np.array(x, dtype=float).ravel()


def _states(rng, n=50):
    for _ in range(n):
        yield rng.uniform(0, 30), rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 2)


def test_last_holds_the_monitored_values_of_the_step(pkg):
    ctl = pkg.Controller()
    assert np.array_equal(ctl.last.Z, np.zeros(3)) and not ctl.last.saturated
    rng = np.random.default_rng(2)
    p = pkg.params()
    for t, q, v in _states(rng):
        th, ew = ctl.theta_hat, ctl.e_w
        ctl.step(t, q, v, 1e-3)
        ref = pkg.functions["controller"](t=t, q=q, v=v, theta_hat=th, e_w=ew, p=p)
        assert np.allclose(ctl.last.Z, _v(pkg.functions["Z"](q=q, p=p)["Z"]), rtol=1e-14)
        assert np.allclose(ctl.last.u_d, _v(ref["u_d"]), rtol=1e-13, atol=1e-15)
        assert np.allclose(ctl.last.s, _v(ref["s"]), rtol=1e-13, atol=1e-15)
        z = ctl.last.Z  # V2 (35) of the unicycle: ½ (z2² + z3²/ρ1), ρ1 = 1
        assert ctl.last.V2 == pytest.approx(0.5 * (z[1] ** 2 + z[2] ** 2), rel=1e-13)
        V = pkg.functions["V"](t=t, q=q, v=v, theta_hat=th, e_w=ew, theta=pkg.THETA_TRUE, p=p)
        assert ctl.last.V() == pytest.approx(float(V["V"]), rel=1e-13)
        assert not ctl.last.saturated


def test_a_refused_step_keeps_the_last_values(pkg):
    ctl = pkg.Controller()
    ctl.step(0.0, [0.3, -0.2, 0.5], [0.1, 0.2], 1e-3)
    before = ctl.last.as_dict()
    with pytest.raises(ValueError):
        ctl.step(0.0, [1e200, 0.0, 0.0], [0.1, 0.2], 1e-3)
    after = ctl.last.as_dict()
    assert all(np.array_equal(before[k], after[k]) for k in before)
    ctl.reset()
    assert np.array_equal(ctl.last.Z, np.zeros(3))


def test_tau_limit_saturates_and_freezes_the_adaptation(pkg, limited):
    # the shared entries after the law's: tau limits, the goal pose, the tracking gains
    at = list(limited.P_NAMES).index("tau_limit1")
    assert limited.P_NAMES[at:at + 5] == ("tau_limit1", "tau_limit2", "goal_x", "goal_y",
                                         "goal_theta")
    rng = np.random.default_rng(7)
    n_sat = n_free = 0
    free, lim = pkg.Controller(), limited.Controller()
    for t, q, v in _states(rng, 200):
        q = q * 0.3
        free.reset()
        tau_free = free.step(t, q, v, 1e-3)
        lim.reset()
        th, ew = lim.theta_hat, lim.e_w
        tau = lim.step(t, q, v, 1e-3)
        assert np.all(np.abs(tau) <= LIMIT)
        if np.any(np.abs(tau_free) > LIMIT):
            n_sat += 1
            assert lim.last.saturated
            assert np.array_equal(tau, np.clip(tau_free, -LIMIT, LIMIT))
            # anti-windup: θ̂ and e_w did not move
            assert np.array_equal(lim.theta_hat, th) and np.array_equal(lim.e_w, ew)
        else:
            n_free += 1
            assert not lim.last.saturated
            assert np.array_equal(tau, tau_free)
            assert np.array_equal(lim.theta_hat, free.theta_hat)
    assert n_sat > 0 and n_free > 0, (n_sat, n_free)
    res = limited.simulate(T=5.0)
    assert np.abs(res["tau"]).max() <= LIMIT
    with pytest.raises(ValueError, match="parameter tau_limit1: must be positive"):
        limited.params(tau_limit1=-1.0)


def test_spec_tau_limit_is_checked(tmp_path):
    spec = tmp_path / "bad.toml"
    spec.write_text(controller_variant("unicycle", "bad", tau_limit=[0.1]))
    with pytest.raises(codegen.SpecError, match=r"controller\.tau_limit: expected 2 numbers"):
        codegen.load_model(spec)


@pytest.mark.parametrize("name", ["unicycle", "car", "parallel_carts"])
def test_v_of_qdot_inverts_the_kinematics(shared_package, name):
    pkg = import_package(shared_package(name))
    rng = np.random.default_rng(1)
    p = pkg.params()
    for _ in range(20):
        q = rng.uniform(-1, 1, pkg.N_Q)
        v = rng.uniform(-1, 1, pkg.N_V)
        out = pkg.functions["plant"](q=q, v=v, tau=np.zeros(pkg.N_TAU), d=np.zeros(pkg.N_V),
                                     theta=pkg.THETA_TRUE, p=p)
        qdot = _v(out["qdot"])
        got = _v(pkg.functions["v_of_qdot"](q=q, qdot=qdot, p=p)["v"])
        assert np.allclose(got, v, rtol=1e-12, atol=1e-13)
        # a measured q̇ off the constraint: the least-squares v (normal equations)
        noisy = qdot + rng.normal(scale=1e-3, size=qdot.size)
        got = _v(pkg.functions["v_of_qdot"](q=q, qdot=noisy, p=p)["v"])
        S = np.array(pkg.functions["plant"](q=q, v=np.eye(pkg.N_V)[0], tau=np.zeros(pkg.N_TAU),
                                            d=np.zeros(pkg.N_V), theta=pkg.THETA_TRUE,
                                            p=p)["qdot"])
        cols = [_v(pkg.functions["plant"](q=q, v=e, tau=np.zeros(pkg.N_TAU),
                                                d=np.zeros(pkg.N_V), theta=pkg.THETA_TRUE,
                                                p=p)["qdot"]) for e in np.eye(pkg.N_V)]
        S = np.column_stack(cols)
        assert np.allclose(got, np.linalg.lstsq(S, noisy, rcond=None)[0], rtol=1e-10,
                           atol=1e-12)


C_GOAL = r"""
#include <stdio.h>
#include "unicycle_controller.h"
int main(void) {
  unicycle_controller_t c;
  double q[3] = {2.3, -0.8, 0.9}, v[2] = {0.1, -0.2}, tau[2];
  int k, i, rc;
  unicycle_controller_init(&c);
  unicycle_controller_set_goal(&c, 2.0, -1.0, 0.5);
  for (k = 0; k < 3; ++k) {
    rc = unicycle_controller_step(&c, 0.001 * k, q, v, 1e-3, tau);
    printf("%d %d %.17g %.17g", k, rc, tau[0], tau[1]);
    for (i = 0; i < 3; ++i) printf(" %.17g", c.Z[i]);
    printf(" %.17g %.17g %.17g %.17g %.17g %.17g\n", c.u_d[0], c.u_d[1], c.s[0], c.s[1],
           c.V2, c.saturated);
  }
  return 0;
}
"""


def test_c_goal_and_monitoring_equal_python(pkg, shared_package, tmp_path):
    assert CC is not None, "no C compiler 'cc' on PATH"
    d = shared_package("unicycle")
    (tmp_path / "goal.c").write_text(C_GOAL)
    exe = tmp_path / "goal"
    cmd = [CC, "-O2", "-std=c99", "-Wall", "-Werror", f"-I{d}", "-o", str(exe),
           str(tmp_path / "goal.c"), str(d / "unicycle_controller.c"), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60).stdout
    ctl = pkg.Controller(goal=(2.0, -1.0, 0.5))
    q, v = np.array([2.3, -0.8, 0.9]), np.array([0.1, -0.2])
    for k, line in enumerate(out.splitlines()):
        row = [float(x) for x in line.split()]
        assert row[:2] == [k, 0]
        tau = ctl.step(0.001 * k, q, v, 1e-3)
        last = ctl.last
        want = [*tau, *last.Z, *last.u_d, *last.s, last.V2, float(last.saturated)]
        assert np.allclose(row[2:], want, rtol=1e-12, atol=1e-15), (row, want)


def test_plant_rhs_equals_the_plant_function(pkg):
    plant = pkg.Plant()
    rng = np.random.default_rng(4)
    p = pkg.params()
    for _ in range(20):
        q, v, tau = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        d = rng.uniform(-0.1, 0.1, 2)
        for dist in (None, d):
            qdot, vdot = plant.rhs(q, v, tau, dist)
            ref = pkg.functions["plant"](q=q, v=v, tau=tau, d=np.zeros(2) if dist is None
                                         else dist, theta=pkg.THETA_TRUE, p=p)
            assert np.array_equal(qdot, _v(ref["qdot"])) and np.array_equal(vdot, _v(ref["vdot"]))
    # lists and other dtypes take the slow path with the same result
    a = plant.rhs([0.1, 0.2, 0.3], (0.5, 0.1), np.array([1, 2]))
    b = plant.rhs(np.array([0.1, 0.2, 0.3]), np.array([0.5, 0.1]), np.array([1.0, 2.0]))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    plant.theta = [2.0, 1.0]  # twice the mass: half the forward acceleration
    slow = plant.rhs(np.zeros(3), np.zeros(2), np.array([1.0, 1.0]))[1]
    plant.theta = pkg.THETA_TRUE
    fast = plant.rhs(np.zeros(3), np.zeros(2), np.array([1.0, 1.0]))[1]
    assert slow[0] == pytest.approx(fast[0] / 2, rel=1e-15)
    with pytest.raises(ValueError, match=r"^unicycle: rhs needs q with 3, v with 2 and tau "
                                         r"with 2 numbers"):
        plant.rhs("abc", [0, 0], [0, 0])
    with pytest.raises(ValueError, match="theta must have 2 entries"):
        pkg.Plant(theta=[1.0])


def test_plant_drives_scipy_like_integration_to_the_compiled_loop(pkg):
    """RK4 in Python with Plant.rhs and Controller.step (tau held over the step) equals
    simulate(sampled=True) without disturbance: the same arithmetic; Plant.rk4 is that
    step bit for bit."""
    plant, ctl = pkg.Plant(), pkg.Controller()
    res = pkg.simulate(T=0.2, dt=1e-3, disturbance=None, sampled=True)
    q, v = res["q"][0].copy(), res["v"][0].copy()
    for k in range(200):
        tau = ctl.step(k * 1e-3, q, v, 1e-3)
        h = 1e-3

        def f(qq, vv, tau=tau):
            return plant.rhs(qq, vv, tau)

        k1 = f(q, v)
        k2 = f(q + h / 2 * k1[0], v + h / 2 * k1[1])
        k3 = f(q + h / 2 * k2[0], v + h / 2 * k2[1])
        k4 = f(q + h * k3[0], v + h * k3[1])
        step = plant.rk4(q, v, tau, h)  # the shipped step: the same arithmetic
        q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        assert np.array_equal(step[0], q) and np.array_equal(step[1], v)
    assert np.allclose(q, res["q"][-1], rtol=1e-9, atol=1e-12)
    assert np.allclose(v, res["v"][-1], rtol=1e-9, atol=1e-12)
