"""The planner of the generated packages (issue 26): plan(q0, goal) -> Trajectory.

Each model is generated once (the session's shared packages); the checks evaluate the plan
at times off its sample grid and compare with the package's own functions: the chained
ODE (8) against the plan's analytic derivatives, q̇ = S v through the ``plant`` function and
dX/dq, the boundary conditions, the domain margin and the default limits.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from codegen.tools.simulate import import_package

MODELS = ["unicycle", "car", "unicycle_trailer"]
GOALS = {"goal": (2.0, -1.0, 0.5), "parallel": (0.0, 1.0, 0.0), "turn": (-2.0, 0.0, math.pi)}


@pytest.fixture(scope="module")
def pkg(shared_package):
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = import_package(shared_package(name))
        return cache[name]

    return get


@pytest.fixture(scope="module")
def plans(pkg):
    cache = {}

    def get(name, case):
        if (name, case) not in cache:
            P = pkg(name)
            cache[name, case] = P.plan(np.zeros(P.N_Q), GOALS[case])
        return cache[name, case]

    return get


def _times(tr, per_segment=9):
    """Times inside every segment, off the planner's sample grid."""
    out = []
    for s in tr.segments:
        out += list(s.t0 + (s.t1 - s.t0) * (np.arange(per_segment) + 0.37) / per_segment)
    return out


def _p_of(P, seg):
    return P.params(**P.goal_params(seg.pose))


def _segment(tr, t):
    return next(s for s in tr.segments if s.t0 <= t < s.t1)


def _dense(x):
    return np.asarray(x, dtype=float).reshape(-1)


def _chained_rhs(P, X, u):
    """F(X, u) of the chained form (8) from metadata "chains": ẋ1 = u1, ẋ_{j,i} = u1
    x_{j,i+1}, ẋ_{j,L} = u_{j+1}."""
    F = np.zeros_like(X)
    F[0] = u[0]
    for j, chain in enumerate(P.metadata["chains"]):
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            F[a] = u[0] * X[b]
        F[chain[-1]] = u[j + 1]
    return F


@pytest.mark.parametrize("case", list(GOALS))
@pytest.mark.parametrize("name", MODELS)
def test_plan_satisfies_the_chained_ode_and_the_kinematics(pkg, plans, name, case):
    P, tr = pkg(name), plans(name, case)
    fx, fj, fu, fplant = (P.functions[k] for k in ("X", "X_jacobian", "u", "plant"))
    h = 1e-5
    for t in _times(tr):
        pt = tr.at(t)
        p = _p_of(P, _segment(tr, t))
        # X is T1(q) in the segment's frame: Newton's tolerance
        assert np.max(np.abs(_dense(fx(pt.q, p)) - pt.X)) <= 1e-12
        # the chained ODE (8) with the plan's u, against its analytic Ẋ
        F = _chained_rhs(P, pt.X, pt.u)
        assert np.max(np.abs(F - pt.Xdot)) <= 1e-9 * max(1.0, np.max(np.abs(F)))
        # ... and against a numerical derivative of X(t)
        num = (tr.at(t + h).X - tr.at(t - h).X) / (2 * h)
        assert np.max(np.abs(num - pt.Xdot)) <= 1e-5 * max(1.0, np.max(np.abs(F)))
        # q̇ = S v (the plant's q̇ at the plan's v) moves X as the plan says
        qdot = _dense(fplant(q=pt.q, v=pt.v, tau=np.zeros(P.N_TAU), d=np.zeros(P.N_V),
                             theta=P.THETA_TRUE, p=p)["qdot"])
        J = np.asarray(fj(pt.q, p))
        assert np.max(np.abs(J @ qdot - pt.Xdot)) <= 1e-9 * max(1.0, np.max(np.abs(F)))
        numq = (tr.at(t + h).q - tr.at(t - h).q) / (2 * h)
        assert np.max(np.abs(numq - qdot)) <= 1e-5 * max(1.0, np.max(np.abs(qdot)))
        # u = T2⁻¹ v (the package's u function) and back
        assert np.max(np.abs(_dense(fu(pt.q, pt.v, p)) - pt.u)) <= 1e-9 * max(
            1.0, np.max(np.abs(pt.u)))


@pytest.mark.parametrize("case", list(GOALS))
@pytest.mark.parametrize("name", MODELS)
def test_plan_boundary_conditions_and_rest(pkg, plans, name, case):
    P, tr = pkg(name), plans(name, case)
    q0, qg = np.zeros(P.N_Q), P.goal_q(GOALS[case])
    for t in (-1.0, 0.0):
        pt = tr.at(t)
        assert np.max(np.abs(pt.q - q0)) <= 1e-12
        assert np.max(np.abs(pt.v)) == 0.0 and np.max(np.abs(pt.u)) == 0.0
    for t in (tr.duration, tr.duration + 5.0):
        pt = tr.at(t)
        assert np.max(np.abs(pt.q - qg)) <= 1e-12
        assert np.max(np.abs(pt.X)) <= 1e-12
        assert np.max(np.abs(pt.v)) == 0.0 and np.max(np.abs(pt.du)) == 0.0
    goal, x_ref, u_ref, du_ref = tr.reference(tr.duration + 1.0)
    assert np.array_equal(goal, np.array(GOALS[case]))
    assert not np.any(x_ref) and not np.any(u_ref) and not np.any(du_ref)
    # rest at every junction: u, u̇ vanish; q is continuous
    eps = 1e-7
    for s in tr.segments:
        for t in (s.t0, s.t1 - 1e-12):
            pt = tr.at(t)
            assert np.max(np.abs(pt.u)) <= 1e-9 and np.max(np.abs(pt.du)) <= 1e-6
        if s.t0 > 0:
            assert np.max(np.abs(tr.at(s.t0 - eps).q - tr.at(s.t0).q)) <= 1e-6
    assert tr.segments[-1].t1 == tr.duration
    assert all(a.t1 == b.t0 for a, b in zip(tr.segments[:-1], tr.segments[1:], strict=False))


@pytest.mark.parametrize("case", list(GOALS))
@pytest.mark.parametrize("name", MODELS)
def test_plan_stays_in_the_domain_and_the_default_limits(pkg, plans, name, case):
    P, tr = pkg(name), plans(name, case)
    lim = P.metadata["limits"]
    dom0 = np.array(P.metadata["domain_origin"])
    (ix, iy), = [[P.metadata["coordinates"].index(c) for c in pr]
                 for pr in P.metadata["planar"]["positions"]]
    worst_speed = worst_lat = 0.0
    for t in np.linspace(0, tr.duration, 401)[1:-1]:
        pt = tr.at(t)
        p = _p_of(P, _segment(tr, t))
        if dom0.size:
            assert np.min(np.abs(_dense(P.functions["domain"](pt.q, p))) / dom0) >= 0.1
        out = P.functions["plan_rates"](q=pt.q, u=pt.u, du=pt.du, p=p)
        qd, qdd = _dense(out["qdot"]), _dense(out["qddot"])
        speed = math.hypot(qd[ix], qd[iy])
        worst_speed = max(worst_speed, speed)
        if speed > 1e-9:
            worst_lat = max(worst_lat, abs(qd[ix] * qdd[iy] - qd[iy] * qdd[ix]) / speed)
    assert worst_speed <= lim["speed"] and worst_lat <= lim["lateral_acceleration"]
    # the duration is the shortest the limits allow: one of them is nearly reached
    assert max(worst_speed / lim["speed"], worst_lat / lim["lateral_acceleration"]) >= 0.9


def test_parallel_parking_and_turn_around_need_segments_forward_and_back(plans):
    for name in MODELS:
        tr = plans(name, "parallel")
        if name != "unicycle_trailer":  # its flat output (the trailer axle) can move on
            assert len(tr.segments) >= 2
            assert {s.direction for s in tr.segments} == {1, -1}
    assert len(plans("car", "turn").segments) >= 3  # |θ| < π/2 in each segment's frame


def test_given_T_is_kept_and_a_short_T_is_refused(pkg, plans):
    P, tr = pkg("car"), plans("car", "goal")
    slow = P.plan(np.zeros(4), GOALS["goal"], T=2 * tr.duration)
    assert slow.duration == pytest.approx(2 * tr.duration, rel=1e-12)
    assert np.max(np.abs(slow.at(slow.duration).q - P.goal_q(GOALS["goal"]))) <= 1e-12
    mid = slow.at(slow.duration / 2)  # the same path, half the speed
    ref = tr.at(tr.duration / 2)
    assert np.max(np.abs(mid.q - ref.q)) <= 1e-9
    assert np.max(np.abs(mid.v - ref.v / 2)) <= 1e-9
    with pytest.raises(ValueError) as exc:
        P.plan(np.zeros(4), GOALS["goal"], T=0.5)
    msg = str(exc.value)
    assert "\n" not in msg
    assert re.fullmatch(r"car: plan: T = 0\.5 s is too short for the limit "
                        r"(speed|lateral_acceleration) \(it needs T >= [0-9.]+ s\)", msg), msg
    with pytest.raises(ValueError, match=r"^car: plan: T must be a positive finite number"):
        P.plan(np.zeros(4), GOALS["goal"], T=-1.0)


def test_a_start_outside_every_frame_domain_is_refused(pkg):
    P = pkg("unicycle_trailer")
    q0 = np.array([0.0, 0.0, math.pi / 2, 0.0])  # jack-knifed: θ0 − θ1 = π/2
    with pytest.raises(ValueError) as exc:
        P.plan(q0, GOALS["goal"])
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith("unicycle_trailer: no plan to the goal [2.0, -1.0, 0.5] within the "
                          "domain and [limits]: segment 1 of ")
    assert "domain: cos(theta0 - theta1) comes within 0.1 of its value at the goal" in msg


def test_q_from_X_is_newton_to_the_stated_tolerance(pkg):
    P = pkg("car")
    p = P.params(goal_x=0.3, goal_y=-0.2, goal_theta=0.4)
    q = np.array([1.0, 0.5, 0.2, -0.3])
    X = _dense(P.functions["X"](q, p))
    got = P.q_from_X(X, q + np.array([0.05, -0.05, 0.1, 0.1]), p)
    assert np.max(np.abs(_dense(P.functions["X"](got, p)) - X)) <= 1e-12
    assert np.max(np.abs(got - q)) <= 1e-9
    with pytest.raises(ValueError, match=r"^car: T1 inverse: Newton from q_start did not reach "
                                         r"\|X\(q\) - X\*\| <= 1e-12 for X\* = .* in 1 steps"):
        P.q_from_X(X, q + 0.3, p, max_iter=1)


def test_plan_needs_planar_symmetry_in_its_message(pkg):
    P = pkg("unicycle")
    with pytest.raises(ValueError, match=r"^unicycle: goal has no key 'z'"):
        P.plan(np.zeros(3), {"z": 1.0})


CAR_LIMITS = """
[limits]
phi = 0.02
"""


@pytest.fixture(scope="module")
def limited_car(tmp_path_factory):
    from codegen.pipeline import GenerateConfig, generate
    from codegen.spec.reader import MODELS_DIR

    base = tmp_path_factory.mktemp("planner")
    spec = base / "car_limited.toml"
    spec.write_text((MODELS_DIR / "car.toml").read_text().replace(
        'name = "car"', 'name = "car_limited"') + CAR_LIMITS)
    generate(spec, GenerateConfig(out=base / "gen"))
    return import_package(base / "gen" / "car_limited")


def test_a_goal_out_of_reach_within_the_limits_is_refused(limited_car):
    P = limited_car
    assert P.metadata["limits"]["coordinates"] == {"phi": 0.02}
    with pytest.raises(ValueError) as exc:
        P.plan(np.zeros(4), GOALS["goal"])
    msg = str(exc.value)
    assert "\n" not in msg
    assert re.fullmatch(r"car_limited: no plan to the goal \[2\.0, -1\.0, 0\.5\] within the "
                        r"domain and \[limits\]: segment 1 of \d: limit phi = 0\.02", msg), msg
    # a straight move stays within |φ| ≤ 0.02
    tr = P.plan(np.zeros(4), (1.0, 0.0, 0.0))
    assert max(abs(tr.at(t).q[3]) for t in np.linspace(0, tr.duration, 50)) <= 0.02
