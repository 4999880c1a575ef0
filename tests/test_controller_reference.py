"""``Controller(reference=...)``: the package's step_ref in the Python controller; the
closed loop on the unicycle tracks a circle and hands over to the spec's law at rest
without a kick."""

from __future__ import annotations

import numpy as np
import pytest

from codegen.tools.simulate import import_package

R, V = 2.0, 0.5
W = V / R


class Circle:
    """The unicycle on a circle of radius R at speed V from the origin, heading 0, in the
    chained coordinates X = (θ, x sinθ − y cosθ, x cosθ + y sinθ) of the world frame."""

    def reference(self, t):
        th = W * t
        return ((0.0, 0.0, 0.0), [th, R * (1 - np.cos(th)), R * np.sin(th)],
                [W, V * np.cos(th)], [0.0, -V * W * np.sin(th)])

    def xy(self, t):
        return np.array([R * np.sin(W * t), R * (1 - np.cos(W * t))])


class Line:
    """Rest to rest along x from 0 to 1 in T s (quintic), in the frame of the goal (1, 0, 0):
    X_r = (0, 0, x − 1), w_r = (0, ẋ)."""

    T = 6.0

    def _s(self, t):
        s = min(max(t / self.T, 0.0), 1.0)
        inside = 0.0 < t < self.T
        ds = 30 * s**2 * (1 - s) ** 2 / self.T if inside else 0.0
        dds = 60 * s * (1 - s) * (1 - 2 * s) / self.T**2 if inside else 0.0
        return 10 * s**3 - 15 * s**4 + 6 * s**5, ds, dds

    def reference(self, t):
        x, dx, ddx = self._s(t)
        return (1.0, 0.0, 0.0), [0.0, 0.0, x - 1.0], [0.0, dx], [0.0, ddx]


def _run(pkg, ref, q0, T, dt=1e-3, dist=False):
    ctl = pkg.Controller(reference=ref)
    plant = pkg.Plant()
    q, v = np.array(q0, dtype=float), np.zeros(pkg.N_V)
    rng = np.random.default_rng(1)
    d = np.zeros(pkg.N_V)
    qs, taus = [], []
    for k in range(int(round(T / dt))):
        if dist and k % 10 == 0:  # the paper's τ_d: uniform in [-0.1, 0.1], held 0.01 s
            d = rng.uniform(-0.1, 0.1, pkg.N_V)
        tau = ctl.step(k * dt, q, v, dt)
        q, v = plant.rk4(q, v, tau, dt, d if dist else None)
        qs.append(q)
        taus.append(tau)
    return np.array(qs), np.array(taus)


@pytest.mark.parametrize("dist, bound", [(False, 1e-3), (True, 2e-2)])
def test_circle_from_half_a_metre_off(dist, bound, shared_package):
    pkg = import_package(shared_package("unicycle"))
    T, dt = 50.0, 1e-3
    qs, _ = _run(pkg, Circle(), [0.0, -0.5, 0.0], T, dt, dist)
    t = dt * np.arange(1, len(qs) + 1)
    err = np.linalg.norm(qs[:, :2] - np.array([Circle().xy(s) for s in t]), axis=1)
    assert err[0] > 0.49
    assert err[t >= T - 10].max() <= bound  # the steady error over the last 10 s


def _b(ref, t, eps):
    """The handover blend b of the reference alone (the law's formula, by hand)."""
    _, x, w, _ = ref.reference(t)
    r2 = float(np.sum(np.square(x)) + np.sum(np.square(w)))
    if r2 <= eps**2 / 4:
        return 1.0
    if r2 >= eps**2:
        return 0.0
    s = (eps**2 - r2) / (0.75 * eps**2)
    return 6 * s**5 - 15 * s**4 + 10 * s**3


def test_handover_at_rest_does_not_kick(shared_package):
    pkg = import_package(shared_package("unicycle"))
    dt, ref = 1e-3, Line()
    eps = float(pkg.params()[list(pkg.metadata["p_names"]).index("track_eps")])
    qs, taus = _run(pkg, ref, [0.0, 0.0, 0.0], ref.T + 2.0, dt)
    bs = np.array([_b(ref, k * dt, eps) for k in range(len(taus))])
    k = int(np.argmax(bs >= 0.5))  # the step where b crosses 1/2
    assert 0 < k and bs[k - 1] < 0.5
    jumps = np.abs(np.diff(taus, axis=0)).max(axis=1)  # jumps[i] = |τ_{i+1} − τ_i|
    assert jumps[k - 1] <= jumps[k - 101:k - 1].max()
    np.testing.assert_allclose(qs[-1, :2], [1.0, 0.0], atol=5e-3)


def test_reference_assignment_and_refusals(shared_package):
    pkg = import_package(shared_package("unicycle"))
    ctl = pkg.Controller()
    assert ctl.reference is None
    q, v = np.array([0.1, -0.2, 0.05]), np.array([0.1, 0.0])
    plain = pkg.Controller().step(0.0, q, v, 1e-3)
    ref = Circle()
    ctl.reference = ref
    assert ctl.reference is ref
    tracked = ctl.step(0.0, q, v, 1e-3)
    assert not np.allclose(tracked, plain)
    ctl.reset()
    ctl.reference = None  # back to the spec's law: exactly the plain step
    np.testing.assert_array_equal(ctl.step(0.0, q, v, 1e-3), plain)
    with pytest.raises(ValueError, match=r"unicycle: a reference needs a method reference\(t\)"):
        ctl.reference = object()

    class Bad(Circle):
        def reference(self, t):
            goal, x, w, dw = super().reference(t)
            return goal, [np.nan, 0.0, 0.0], w, dw

    ctl.reference = Bad()
    with pytest.raises(ValueError, match="unicycle: step got a non-finite input"):
        ctl.step(0.0, q, v, 1e-3)


def test_reference_sets_the_goal(shared_package):
    pkg = import_package(shared_package("unicycle"))
    ctl = pkg.Controller(reference=Line())
    ctl.step(0.0, np.zeros(3), np.zeros(2), 1e-3)
    assert ctl.goal == {"x": 1.0, "y": 0.0, "theta": 0.0}
