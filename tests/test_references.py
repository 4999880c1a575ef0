"""The package references (issue 26, user references): ``circle``, ``figure8``,
``from_samples`` and ``from_csv`` are feasible motions (q̇ = S(q) v, Ẋ = F(X, u) of the
chained form (8)), their frames keep the chained domain, a bad CSV is refused in one line,
and the closed loop ``Controller(reference=...)`` + ``Plant.rk4`` tracks them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from codegen.tools.simulate import import_package

MODELS = ("unicycle", "car", "unicycle_trailer")
R, V = 2.0, 0.5


def _qdot_fd(ref, t, h=1e-3):
    """q̇ by the fourth-order central difference of ref.at(t).q (independent of the code's
    own derivatives)."""
    q = [ref.at(t + k * h).q for k in (-2, -1, 1, 2)]
    return (q[0] - 8 * q[1] + 8 * q[2] - q[3]) / (12 * h)


def _S_v(pkg, q, v):
    """S(q) v from the package's plant (its q̇ output does not depend on τ)."""
    out = pkg.functions["plant"](q, v, np.zeros(pkg.N_TAU), np.zeros(pkg.N_V),
                                 pkg.THETA_TRUE, pkg.params())[0]
    return np.asarray(out, dtype=float).reshape(-1)


def _F(pkg, X, u):
    """The chained form (8): ẋ1 = u1, ẋ_{j,i} = u1 x_{j,i+1}, ẋ_{j,L} = u_{j+1}."""
    out = np.zeros_like(X)
    out[0] = u[0]
    for j, chain in enumerate(pkg.metadata["chains"]):
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            out[a] = u[0] * X[b]
        out[chain[-1]] = u[j + 1]
    return out


def _inside(ref, t, h):
    """t at least 3h away from every frame switch (the finite differences stay in one
    segment)."""
    lap = getattr(ref, "period", math.inf)
    tt = t % lap if math.isfinite(lap) else t
    return all(abs(tt - s.t0) > 3 * h and abs(tt - s.t1) > 3 * h for s in ref.segments)


def _check_feasible(pkg, ref, times, tol_q=1e-9):
    h = 1e-3
    n = 0
    for t in times:
        if not _inside(ref, t, h):
            continue
        pt = ref.at(t)
        np.testing.assert_allclose(_qdot_fd(ref, t, h), _S_v(pkg, pt.q, pt.v), rtol=0,
                                   atol=tol_q)
        # Ẋ and u̇ of the point against differences of X and u (one frame: inside a segment)
        pts = [ref.at(t + k * h) for k in (-2, -1, 1, 2)]
        dX = (pts[0].X - 8 * pts[1].X + 8 * pts[2].X - pts[3].X) / (12 * h)
        du = (pts[0].u - 8 * pts[1].u + 8 * pts[2].u - pts[3].u) / (12 * h)
        np.testing.assert_allclose(dX, _F(pkg, pt.X, pt.u), rtol=0, atol=1e-8)
        np.testing.assert_allclose(pt.Xdot, _F(pkg, pt.X, pt.u), rtol=0, atol=1e-10)
        np.testing.assert_allclose(du, pt.du, rtol=0, atol=1e-8)
        goal, X, u, du_ref = ref.reference(t)
        np.testing.assert_array_equal(X, pt.X)
        np.testing.assert_array_equal(du_ref, pt.du)
        n += 1
    assert n >= len(times) // 2


@pytest.mark.parametrize("model", MODELS)
def test_builtins_are_feasible(model, shared_package):
    pkg = import_package(shared_package(model))
    times = np.linspace(0.3, 61.7, 23)
    for ref in (pkg.circle(R, V), pkg.figure8(2.0, V)):
        _check_feasible(pkg, ref, times)
        assert ref.duration == math.inf and 20 < ref.period < 60


def test_circle_closed_forms(shared_package):
    """The relative equilibria against their closed forms: the unicycle's q(t) and v, the
    car's steering tan φ = l / r, the trailer's hitch angle sin(θ0 − θ1) = d1 / r."""
    w = V / R
    uni = import_package(shared_package("unicycle")).circle(R, V)
    for t in (0.0, 3.7, 30.1):
        pt = uni.at(t)
        np.testing.assert_allclose(pt.q, [R * math.sin(w * t), R * (1 - math.cos(w * t)), w * t],
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(pt.v, [V, w], rtol=0, atol=1e-12)
    car = import_package(shared_package("car"))
    l_ = float(car.named_params()["l"])
    pt = car.circle(R, V).at(5.0)
    assert abs(math.tan(pt.q[3]) - l_ / R) <= 1e-12
    tr = import_package(shared_package("unicycle_trailer"))
    d1 = float(tr.named_params()["d1"])
    pt = tr.circle(R, V).at(5.0)
    assert abs(math.sin(pt.q[2] - pt.q[3]) - d1 / R) <= 1e-12
    # clockwise around a given centre: it starts above the centre, moving along +x
    cw = tr.circle(1.5, V, center=(1.0, 2.0), ccw=False)
    np.testing.assert_allclose(cw.at(0.0).q[:2], [1.0, 3.5], atol=1e-15)
    assert cw.at(0.0).v[0] > 0


@pytest.mark.parametrize("model", MODELS)
def test_frames_keep_the_domain(model, shared_package):
    """Every segment's frame is the reference pose at its middle; on the segment the first
    heading stays within MAX_TURN of it and every domain value above the margin."""
    pkg = import_package(shared_package(model))
    from importlib import import_module

    mod = import_module(pkg.__name__ + "._reference")
    dom0 = np.array(pkg.metadata["domain_origin"] or [], dtype=float)
    for ref in (pkg.circle(R, V), pkg.figure8(2.0, V)):
        assert len(ref.segments) >= 4
        for seg in ref.segments:
            mid = ref.at(0.5 * (seg.t0 + seg.t1)).q
            np.testing.assert_array_equal(seg.pose, [mid[0], mid[1], mid[2]])
            for t in np.linspace(seg.t0 + 1e-9, seg.t1 - 1e-9, 9):
                goal, *_ = ref.reference(t)
                np.testing.assert_array_equal(goal, seg.pose)
                q = ref.at(t).q
                assert abs(q[2] - seg.pose[2]) <= mod.MAX_TURN
                if dom0.size:  # against the same q in the frame of its own pose
                    d, d_own = (np.abs(np.asarray(pkg.functions["domain"](q, _p_at(pkg, g)))
                                       .reshape(-1)) for g in (seg.pose, q[:3]))
                    assert np.all(d / d_own >= mod.REF_DOMAIN_MARGIN)
                    assert np.all(d_own / dom0 >= 0.1)


def _p_at(pkg, pose):
    return pkg.params(**dict(zip(pkg.metadata["goal"]["p_names"], np.asarray(pose).tolist(),
                                 strict=True)))


def _samples(ref, T, dt):
    t = np.arange(0.0, T + dt / 2, dt)
    return t, np.array([ref.at(s).q for s in t])


@pytest.mark.parametrize("model", MODELS)
def test_samples_and_csv(model, shared_package, tmp_path):
    pkg = import_package(shared_package(model))
    fig = pkg.figure8(2.0, V)
    t, q = _samples(fig, 20.0, 0.01)
    ref = pkg.from_samples(t, q)
    assert ref.duration == 20.0
    mid = t[:-1] + 0.37 * 0.01
    for s in (t[123], t[1500], mid[777], mid[1800]):  # samples and between them
        np.testing.assert_allclose(ref.at(s).q, fig.at(s).q, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(ref.at(t[400]).q, q[400])  # a sample is interpolated
    _check_feasible(pkg, ref, np.linspace(1.0, 19.0, 11))
    # the same samples in a CSV, the angles wrapped to (−π, π] and the columns reordered
    coords = list(pkg.metadata["coordinates"])
    qa = q.copy()
    for a in pkg.metadata["angles"]:
        k = coords.index(a)
        qa[:, k] = np.angle(np.exp(1j * qa[:, k]))
    cols = [*coords[::-1], "t"]
    table = np.column_stack([qa[:, ::-1], t])
    path = tmp_path / "ref.csv"
    path.write_text(",".join(cols) + "\n" + "\n".join(",".join(repr(float(x)) for x in row)
                                                       for row in table) + "\n")
    got = pkg.from_csv(path)
    for s in (mid[100], mid[1234]):
        np.testing.assert_allclose(got.at(s).q, ref.at(s).q, rtol=0, atol=1e-12)
    # outside the samples: the end samples at rest
    end = got.at(25.0)
    np.testing.assert_allclose(end.q, q[-1], atol=1e-12)
    assert not np.any(end.v) and not np.any(end.u) and not np.any(end.du)


def test_csv_refusals(shared_package, tmp_path):
    pkg = import_package(shared_package("unicycle"))
    rows = [f"{0.1 * k},{0.01 * k},0.0,0.0" for k in range(8)]

    def bad(text, message):
        path = tmp_path / "bad.csv"
        path.write_text(text)
        with pytest.raises(ValueError) as exc:
            pkg.from_csv(path)
        assert str(exc.value) == message.format(path=path)

    bad("t,x,y,theta\n" + "\n".join(rows[:3] + ["0.3,0.03,abc,0.0"] + rows[4:]),
        "{path}: line 5, column 3 (y): not a number: 'abc'")
    bad("t,x,y,phi\n" + "\n".join(rows),
        "{path}: line 1, column 4: unknown column 'phi' (expected t, x, y, theta)")
    bad("t,x,y\n" + "\n".join(rows), "{path}: line 1: missing column 'theta'")
    bad("t,x,x,theta\n" + "\n".join(rows), "{path}: line 1, column 3: column 'x' repeated")
    bad("t,x,y,theta\n" + "\n".join(rows[:5] + ["0.1,0.0,0.0,0.0"] + rows[6:]),
        "{path}: line 7, column 1 (t): t must increase")
    bad("t,x,y,theta\n" + "\n".join(rows[:2] + ["0.2,0.0,0.0"] + rows[3:]),
        "{path}: line 4: 3 columns, the header has 4")
    bad("t,x,y,theta\n" + "\n".join(rows[:3] + ["0.3,inf,0.0,0.0"]),
        "{path}: line 5, column 2 (x): not finite: 'inf'")
    bad("t,x,y,theta\n" + "\n".join(rows[:4]), "{path}: line 5: needs at least 6 samples, got 4")
    bad("", "{path}: line 1: empty file (expected a header t, x, y, theta)")


def test_argument_refusals(shared_package):
    tr = import_package(shared_package("unicycle_trailer"))
    with pytest.raises(ValueError, match=r"^unicycle_trailer: circle: r must be a positive "
                                         r"finite number, got 0$"):
        tr.circle(0, V)
    with pytest.raises(ValueError, match=r"^unicycle_trailer: circle: v must be a finite "
                                         r"nonzero speed, got 0.0$"):
        tr.circle(R, 0.0)
    # the trailer cannot follow a circle tighter than its hitch length d1 = 0.8
    with pytest.raises(ValueError, match=r"^unicycle_trailer: circle: no relative equilibrium "
                                         r"on the circle r = 0.5 at v = 0.5 \(Newton"):
        tr.circle(0.5, V)
    with pytest.raises(ValueError, match=r"^unicycle_trailer: from_samples: t must increase "
                                         r"\(sample 3"):
        tr.from_samples([0, 1, 2, 2, 3, 4], np.zeros((6, 4)))


def _loop(pkg, ref, T, dt, dist):
    """Controller(reference=ref) and Plant.rk4 by hand from 0.5 m to the right of the
    reference's start, at rest; the position point's error and τ per step."""
    ctl, plant = pkg.Controller(reference=ref), pkg.Plant()
    q = ref.at(0.0).q.copy()
    h = q[2]  # 0.5 m to the right of the start, the same heading and shape
    q[0] += 0.5 * math.sin(h)
    q[1] -= 0.5 * math.cos(h)
    v = np.zeros(pkg.N_V)
    N = int(round(T / dt))
    W = pkg.disturbance_signal(N, dt) if dist else None
    err, taus = np.zeros(N), np.zeros((N, pkg.N_TAU))
    for k in range(N):
        taus[k] = ctl.step(k * dt, q, v, dt)
        q, v = plant.rk4(q, v, taus[k], dt, None if W is None else W[k])
        err[k] = np.hypot(*(q[:2] - ref.at((k + 1) * dt).q[:2]))
    return err, taus


@pytest.mark.slow
@pytest.mark.parametrize("model, kind", [("unicycle", "circle"), ("unicycle", "figure8"),
                                         ("car", "circle")])
def test_closed_loop_tracks(model, kind, shared_package):
    """The figure-eight on the car and the trailer, and the circle on unicycle_trailer (it
    diverges at t = 22.6 s of a 40 s run), are left out: with today's
    tracking law those loops diverge at dt = 1 ms (bench/tracking.py; issue 26's note)."""
    pkg = import_package(shared_package(model))
    ref = pkg.circle(R, V) if kind == "circle" else pkg.figure8(2.0, V)
    T, dt = 25.0, 1e-3  # bench/tracking.py runs 40 s and reports the last 10 s
    for dist, bound in ((False, 1e-3), (True, 2e-2)):
        err, _ = _loop(pkg, ref, T, dt, dist)
        assert err[0] > 0.45
        assert err[-int(5.0 / dt):].max() <= bound  # the steady error: the last 5 s
