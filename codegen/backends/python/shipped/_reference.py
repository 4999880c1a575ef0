"""References of a generated package for ``Controller(reference=...)`` (issue 26): the
built-ins :func:`circle` and :func:`figure8` and the user's :func:`from_samples` and
:func:`from_csv`. The same file in every package (copied verbatim as ``_reference.py``);
needs only numpy and casadi.

Every reference is a motion q(t) with q̇(t) and q̈(t); from them, in the chained
coordinates of a frame, X = T1(q'), Ẋ = dT1/dq q̇, v = (SᵀS)⁻¹Sᵀ q̇ (the package function
``v_of_qdot``), v̇ by the chain rule, u = T2⁻¹ v (``u``) and u̇ by the chain rule (the
chained form (8) of the paper; CasADi derivatives of the package's serialized functions).

**Frames.** A reference is split into K segments of equal duration, K the smallest (up
to MAX_SEGMENTS) for which on every segment, sampled at CHECK_SAMPLES + 1 points, the
first heading stays within MAX_TURN of the frame's and every value of the transform's
domain set (metadata "domain") keeps |value| ≥ REF_DOMAIN_MARGIN times its value at the
same q in the frame of q's own pose (what no frame improves, e.g. a hitch angle; the car:
|θ − θ_frame| ≤ 36.9°, leaving room for the robot's own error). A motion whose own values
come within the planner's DOMAIN_MARGIN of the boundary is refused.
The frame of a segment is the reference pose (x, y, first heading) at its middle;
``reference(t)`` returns the frame of the segment that holds t. At a switch X, X_ref, u,
u_ref all change together (one physical state in two frames), so the error is continuous
to first order; τ jumps by an amount of the order of the tracking error.

**Protocol.** ``reference(t)`` → (frame pose, X_ref, u_ref, u̇_ref); ``at(t)`` → a
``Point`` (q, v, X, Ẋ, u, u̇ like ``Trajectory.at``); ``duration``: ``math.inf`` for the
periodic built-ins (their ``period`` is the time of one lap), the time of the last sample
for sampled references; ``segments``: the segments (of one period for periodic ones).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ._planner import _DOM0, _HEAD_IDX, _POS_IDX, DOMAIN_MARGIN, pose_of
from ._runtime import _NAME, GOAL, N_Q, N_V, P_NAMES, THETA_TRUE, _load_serialized, metadata, params
from ._trajectory import Point, Segment

#: the first heading stays within MAX_TURN of its segment frame's heading
MAX_TURN = math.pi / 4
#: |domain value| ≥ REF_DOMAIN_MARGIN · (its value in the frame of q's own pose)
REF_DOMAIN_MARGIN = 0.8
#: samples per segment for the frame checks, and the most segments tried
CHECK_SAMPLES = 32
MAX_SEGMENTS = 64
#: the figure-eight's collocation: FOURIER_N points per lap (odd: no Nyquist mode), the
#: Gauss-Newton tolerance on ‖q̇ − S(q) v‖∞ at them and its most steps
FOURIER_N = 255
COLLOCATION_TOL = 1e-11
COLLOCATION_MAX_ITER = 40

_COORDS: list[str] = list(metadata["coordinates"])
_ANGLE_IDX = [_COORDS.index(a) for a in metadata.get("angles", [])]
_GOAL_IDX = [P_NAMES.index(k) for k in GOAL["p_names"]] if GOAL else []


def _planar(what: str) -> None:
    if GOAL is None or not _POS_IDX:
        raise ValueError(f"{_NAME}: {what} needs the spec's planar symmetry ([coordinates] "
                         "position and headings); this spec declares none")


class _Kin:
    """The compiled kinematics of a reference point: (q, q̇, q̈, p) → v, v̇, X, Ẋ, u, u̇
    and the domain values; and (q, v, p) → S(q) v with its Jacobians in q and v."""

    def __init__(self) -> None:
        fX, fJ, fu, fvq, fdom, fpl = (_load_serialized(k) for k in (
            "X", "X_jacobian", "u", "v_of_qdot", "domain", "plant"))
        n, m, npar = N_Q, N_V, len(P_NAMES)
        q, qd, qdd = (ca.SX.sym(s, n) for s in ("q", "qd", "qdd"))
        p = ca.SX.sym("p", npar)
        vs, dvs = ca.SX.sym("vs", m), ca.SX.sym("dvs", m)
        v = fvq(q, qd, p)
        dv = ca.jtimes(v, q, qd) + ca.jtimes(v, qd, qdd)
        uu = fu(q, vs, p)
        ud = ca.Function("ud", [q, vs, dvs, qd, p],
                         [uu, ca.jtimes(uu, q, qd) + ca.jtimes(uu, vs, dvs)])
        u, du = ud(q, v, dv, qd, p)
        dom = fdom(q, p)
        self.f = ca.Function("kin", [q, qd, qdd, p],
                             [v, dv, fX(q, p), ca.mtimes(fJ(q, p), qd), u, du])
        self.dom = ca.Function("dom", [q, p], [dom])
        zero_tau, zero_d = ca.SX.zeros(fpl.size1_in(2)), ca.SX.zeros(fpl.size1_in(3))
        qdot = fpl(q, vs, zero_tau, zero_d, ca.DM(THETA_TRUE), p)[0]  # S(q) v
        self.sv = ca.Function("sv", [q, vs, p], [qdot, ca.jacobian(qdot, q),
                                                 ca.jacobian(qdot, vs)])

    def __call__(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, p: np.ndarray
                 ) -> list[np.ndarray]:
        return [np.asarray(a, dtype=float).reshape(-1) for a in self.f(q, qd, qdd, p)]


_KIN: list[_Kin] = []


def _kin() -> _Kin:
    if not _KIN:  # built on first use: it loads and differentiates six functions
        _KIN.append(_Kin())
    return _KIN[0]


def _positive(x: Any, what: str) -> float:
    try:
        val = float(x)
    except (TypeError, ValueError):
        val = math.nan
    if not (math.isfinite(val) and val > 0):
        raise ValueError(f"{_NAME}: {what} must be a positive finite number, got {x!r}")
    return val


class Reference:
    """A reference motion (see the module docstring): subclasses give q, q̇, q̈ at t
    (:meth:`_state`) on [t_start, t_end] (one lap of a periodic one)."""

    period: float = math.inf

    def __init__(self, p: Any, t_start: float, t_end: float, periodic: bool) -> None:
        self._p = params(p)
        self._t0, self._t1, self._periodic = float(t_start), float(t_end), periodic
        self.period = self._t1 - self._t0 if periodic else math.inf
        self.duration: float = math.inf if periodic else self._t1
        self._frames: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._edges = self._split()
        self.segments: tuple[Segment, ...] = tuple(
            Segment(pose=self._frame(0, i)[0], t0=float(a), t1=float(b),
                    direction=self._direction(0.5 * (a + b)))
            for i, (a, b) in enumerate(zip(self._edges[:-1], self._edges[1:], strict=True)))

    # subclasses ------------------------------------------------------------------------
    def _state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    # frames ----------------------------------------------------------------------------
    def _p_at(self, pose: np.ndarray) -> np.ndarray:
        p = self._p.copy()
        p[_GOAL_IDX] = pose
        return p

    def _direction(self, t: float) -> int:
        q, qd, _ = self._state(t)
        v = _kin()(q, qd, np.zeros(N_Q), self._p)[0]
        return 1 if v[0] >= 0 else -1

    def _segment_ok(self, a: float, b: float) -> bool:
        pose = pose_of(self._state(0.5 * (a + b))[0])
        ts = np.linspace(a, b, CHECK_SAMPLES + 1)
        Q = np.array([self._state(float(t))[0] for t in ts]).T
        if np.max(np.abs(Q[_HEAD_IDX[0]] - pose[2])) > MAX_TURN:
            return False
        if _DOM0.size == 0:
            return True
        dom = _kin().dom.map(ts.size)
        P = np.repeat(self._p_at(pose)[:, None], ts.size, axis=1)
        D = np.abs(np.asarray(dom(Q, P), dtype=float))
        # the same points each in the frame of its own pose: what no frame can improve
        own = np.array([self._p_at(pose_of(Q[:, k])) for k in range(ts.size)]).T
        D_own = np.abs(np.asarray(dom(Q, own), dtype=float))
        if not np.min(D_own / _DOM0[:, None]) >= DOMAIN_MARGIN:
            raise ValueError(f"{_NAME}: reference: the motion itself comes within "
                             f"{DOMAIN_MARGIN:g} of the chained form's boundary near t = "
                             f"{a:.4g} s (a domain value, e.g. a hitch angle near pi/2)")
        return bool(np.min(D / np.maximum(D_own, 1e-300)) >= REF_DOMAIN_MARGIN)

    def _split(self) -> np.ndarray:
        for K in range(1, MAX_SEGMENTS + 1):
            edges = np.linspace(self._t0, self._t1, K + 1)
            if all(self._segment_ok(float(a), float(b))
                   for a, b in zip(edges[:-1], edges[1:], strict=True)):
                return edges
        raise ValueError(f"{_NAME}: reference: no split into {MAX_SEGMENTS} segments keeps "
                         f"the first heading within {MAX_TURN:.4g} rad of its frame and the "
                         f"domain above {REF_DOMAIN_MARGIN:g} of its value in the frame of its own pose")

    def _locate(self, t: float) -> tuple[int, int]:
        """(lap, segment index) of t (t outside a sampled reference: its end segment)."""
        lap = 0
        if self._periodic:
            lap = math.floor((t - self._t0) / self.period)
            t = t - lap * self.period
        i = int(np.searchsorted(self._edges, t, side="right")) - 1
        return lap, min(max(i, 0), len(self._edges) - 2)

    def _frame(self, lap: int, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The pose of segment i of lap ``lap`` (the reference's pose at its middle), p."""
        key = (lap, i)
        got = self._frames.get(key)
        if got is None:
            mid = 0.5 * (self._edges[i] + self._edges[i + 1]) + lap * self.period \
                if self._periodic else 0.5 * (self._edges[i] + self._edges[i + 1])
            pose = pose_of(self._state(float(mid))[0])
            got = self._frames[key] = (pose, self._p_at(pose))
        return got

    # the protocol ----------------------------------------------------------------------
    def at(self, t: float) -> Point:
        """q, v, X, Ẋ, u, u̇ at t, the chained ones in the frame of the segment of t."""
        t = float(t)
        _, p = self._frame(*self._locate(t))
        q, qd, qdd = self._state(t)
        v, _, X, Xd, u, du = _kin()(q, qd, qdd, p)
        return Point(t=t, q=q, v=v, X=X, Xdot=Xd, u=u, du=du)

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(frame pose of the segment of t, X_ref, u_ref, u̇_ref) at t."""
        pose, _ = self._frame(*self._locate(float(t)))
        pt = self.at(t)
        return pose.copy(), pt.X, pt.u, pt.du

    def __repr__(self) -> str:
        span = f"period {self.period:.4g} s" if self._periodic else \
            f"t in [{self._t0:.4g}, {self._t1:.4g}] s"
        return f"{type(self).__name__}({_NAME}: {span}, {len(self.segments)} segment(s))"


# --------------------------------------------------------------------------------------
# the circle: a relative equilibrium


def _rotation_rates(q: np.ndarray, center: np.ndarray) -> np.ndarray:
    """q̇ / ω of a rigid rotation about ``center`` at unit rate: every position pair
    (−(y − c_y), x − c_x), every heading 1, the shape 0."""
    out = np.zeros(N_Q)
    for ix, iy in _POS_IDX:
        out[ix], out[iy] = -(q[iy] - center[1]), q[ix] - center[0]
    out[_HEAD_IDX] = 1.0
    return out


class Circle(Reference):
    """The position point on a circle at constant speed (see :func:`circle`)."""

    def __init__(self, r: Any, v: Any, center: Any = None, q0: Any = None, ccw: bool = True,
                 p: Any = None) -> None:
        _planar("circle")
        self.r = _positive(r, "circle: r")
        try:
            self.v = float(v)
        except (TypeError, ValueError):
            self.v = math.nan
        if not (math.isfinite(self.v) and self.v != 0):
            raise ValueError(f"{_NAME}: circle: v must be a finite nonzero speed, got {v!r}")
        self.omega = (1.0 if ccw else -1.0) * abs(self.v) / self.r
        side = 1.0 if ccw else -1.0  # the centre left of the start for a left turn
        if center is None:
            start = np.zeros(2)
            self.center = np.array([0.0, side * self.r])
        else:
            self.center = np.asarray(center, dtype=float).reshape(-1)
            if self.center.shape != (2,) or not np.all(np.isfinite(self.center)):
                raise ValueError(f"{_NAME}: circle: center must be two finite numbers, "
                                 f"got {center!r}")
            start = self.center - np.array([0.0, side * self.r])
        pv = params(p)
        self._q_c, self._v_c = self._equilibrium(start, q0, pv)
        super().__init__(p, 0.0, 2 * math.pi / abs(self.omega), periodic=True)

    def _equilibrium(self, start: np.ndarray, q0: Any, p: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """q_c, v_c with S(q_c) v_c = ω K(q_c) (K: :func:`_rotation_rates`) by Newton on
        the coordinates other than the first position pair and v (least squares steps)."""
        ix, iy = _POS_IDX[0]
        free = [i for i in range(N_Q) if i not in (ix, iy)]
        q = np.zeros(N_Q) if q0 is None else np.asarray(q0, dtype=float).reshape(-1).copy()
        if q.shape != (N_Q,) or not np.all(np.isfinite(q)):
            raise ValueError(f"{_NAME}: circle: q0 must be {N_Q} finite numbers")
        if q0 is None:  # heading along the motion (+x at the start), or against it
            q[_HEAD_IDX] = 0.0 if self.v > 0 else math.pi
        q[ix], q[iy] = start
        kin = _kin()
        v = np.asarray(functions_v_of_qdot(q, self.omega * _rotation_rates(q, self.center), p))
        res = math.inf
        for _ in range(50):
            sv, dq, dv = (np.asarray(a, dtype=float) for a in kin.sv(q, v, p))
            r = self.omega * _rotation_rates(q, self.center) - sv.reshape(-1)
            res = float(np.max(np.abs(r)))
            if res <= 1e-13 * max(1.0, abs(self.v)):
                return q, v
            K = np.zeros((N_Q, N_Q))  # d(ω K)/dq: the heading rows are constant
            for jx, jy in _POS_IDX:
                K[jx, jy], K[jy, jx] = -self.omega, self.omega
            J = np.hstack([(K - dq)[:, free], -dv])
            step = np.linalg.lstsq(J, -r, rcond=None)[0]
            q[free] += step[:len(free)]
            v = v + step[len(free):]
        raise ValueError(f"{_NAME}: circle: no relative equilibrium on the circle r = "
                         f"{self.r:g} at v = {self.v:g} (Newton residual {res:.3g}; e.g. a "
                         "turn tighter than the model allows)")

    def _state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = self.omega * t
        c, s = math.cos(a), math.sin(a)
        q = self._q_c.copy()
        for ix, iy in _POS_IDX:
            dx, dy = self._q_c[ix] - self.center[0], self._q_c[iy] - self.center[1]
            q[ix], q[iy] = self.center[0] + c * dx - s * dy, self.center[1] + s * dx + c * dy
        q[_HEAD_IDX] = self._q_c[_HEAD_IDX] + a
        qd = self.omega * _rotation_rates(q, self.center)
        qdd = np.zeros(N_Q)
        for ix, iy in _POS_IDX:
            qdd[ix] = -self.omega ** 2 * (q[ix] - self.center[0])
            qdd[iy] = -self.omega ** 2 * (q[iy] - self.center[1])
        return q, qd, qdd


def functions_v_of_qdot(q: np.ndarray, qd: np.ndarray, p: np.ndarray) -> np.ndarray:
    """v = (SᵀS)⁻¹Sᵀ q̇ (the package function ``v_of_qdot``) as a flat array."""
    from ._runtime import functions

    return np.asarray(functions["v_of_qdot"](q, qd, p), dtype=float).reshape(-1)


# --------------------------------------------------------------------------------------
# the figure-eight: Fourier collocation of q̇ = S(q) v


def _fourier_d(N: int, period: float) -> np.ndarray:
    """The spectral differentiation matrix on N (odd) equidistant points of one period."""
    k = np.fft.fftfreq(N, 1.0 / N) * (2 * math.pi / period)
    return np.real(np.fft.ifft(1j * k[:, None] * np.fft.fft(np.eye(N), axis=0), axis=0))


class Figure8(Reference):
    """The position point on a lemniscate of Gerono (see :func:`figure8`)."""

    def __init__(self, a: Any, v: Any, center: Any = None, angle: float = 0.0,
                 p: Any = None) -> None:
        _planar("figure8")
        self.a = _positive(a, "figure8: a")
        self.v = _positive(v, "figure8: v")
        self.center = np.zeros(2) if center is None else np.asarray(center, float).reshape(-1)
        if self.center.shape != (2,) or not np.all(np.isfinite(self.center)):
            raise ValueError(f"{_NAME}: figure8: center must be two finite numbers")
        self.angle = float(angle)
        N = FOURIER_N
        s = 2 * math.pi * np.arange(N) / N
        # mean |dP/ds| over a lap (spectrally exact): the rate s = ω t of mean speed v
        speed = self.a * np.hypot(2 * np.cos(s), 2 * np.cos(2 * s))
        self.omega = self.v / float(np.mean(speed))
        period = 2 * math.pi / self.omega
        Q = self._collocate(s, period, params(p))
        self._k = np.fft.fftfreq(N, 1.0 / N) * self.omega
        self._C = np.fft.fft(Q, axis=1) / N  # q(t) = Re Σ C_k e^{i k ω t}
        super().__init__(p, 0.0, period, periodic=True)

    def _path(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The position point and its tangent angle at the parameters s."""
        c, sn = math.cos(self.angle), math.sin(self.angle)
        x, y = 2 * self.a * np.sin(s), self.a * np.sin(2 * s)
        dx, dy = 2 * self.a * np.cos(s), 2 * self.a * np.cos(2 * s)
        P = np.array([self.center[0] + c * x - sn * y, self.center[1] + sn * x + c * y])
        return P, np.unwrap(np.arctan2(dy, dx)) + self.angle

    def _collocate(self, s: np.ndarray, period: float, p: np.ndarray) -> np.ndarray:
        """Q (n × N) on the lap's points: the first position pair on the path, the rest
        solving D Q = S(Q) V by Gauss-Newton (V the inputs at the points)."""
        N, n, m = s.size, N_Q, N_V
        ix, iy = _POS_IDX[0]
        free = [i for i in range(n) if i not in (ix, iy)]
        D = _fourier_d(N, period)
        P, heading = self._path(s)
        Q = np.zeros((n, N))
        Q[ix], Q[iy] = P
        Q[_HEAD_IDX] = heading  # the guess: every heading along the tangent, the shape 0
        kin = _kin()
        V = np.array([functions_v_of_qdot(Q[:, k], (Q @ D.T)[:, k], p) for k in range(N)]).T
        sv = kin.sv.map(N)
        nf = len(free)
        res = math.inf
        for _ in range(COLLOCATION_MAX_ITER):
            SV, dQ, dV = (np.asarray(a, dtype=float) for a in sv(Q, V, np.tile(p, (N, 1)).T))
            R = Q @ D.T - SV
            res = float(np.max(np.abs(R)))
            if res <= COLLOCATION_TOL:
                return Q
            dQ, dV = dQ.reshape(n, N, n), dV.reshape(n, N, m)  # [row, sample, column]
            J = np.zeros((n * N, (nf + m) * N))
            idx = np.arange(N)
            for i in range(n):
                for c, j in enumerate(free):
                    blk = D.copy() if i == j else np.zeros((N, N))
                    blk[idx, idx] -= dQ[i, :, j]
                    J[i * N:(i + 1) * N, c * N:(c + 1) * N] = blk
                for j in range(m):
                    J[i * N + idx, (nf + j) * N + idx] = -dV[i, :, j]
            if J.shape[0] == J.shape[1]:  # m = 2: as many unknowns as equations
                step = np.linalg.solve(J, -R.reshape(-1))
            else:  # more inputs than needed: the least-norm step
                step = np.linalg.lstsq(J, -R.reshape(-1), rcond=None)[0]
            Q[free] += step[:nf * N].reshape(nf, N)
            V = V + step[nf * N:].reshape(m, N)
        raise ValueError(f"{_NAME}: figure8: no periodic motion keeps the position point on "
                         f"the figure-eight a = {self.a:g} at v = {self.v:g} (|qdot - S(q) v| "
                         f"= {res:.3g} after {COLLOCATION_MAX_ITER} Gauss-Newton steps)")

    def _state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        e = np.exp(1j * self._k * t)
        ik = 1j * self._k
        return (np.real(self._C @ e), np.real(self._C @ (ik * e)),
                np.real(self._C @ (ik * ik * e)))


# --------------------------------------------------------------------------------------
# sampled motions: a piecewise quintic Hermite interpolant


def _knot_rates(t: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q̇, q̈ at every sample (K × n) from the quartic through the 5 nearest samples."""
    K = t.size
    start = np.clip(np.arange(K) - 2, 0, K - 5)
    win = start[:, None] + np.arange(5)  # K × 5 sample indices
    h = np.maximum(t[-1] - t[0], 1e-300) / (K - 1)
    tau = (t[win] - t[:, None]) / h  # scaled: a well-conditioned Vandermonde
    A = tau[:, :, None] ** np.arange(5)  # K × 5 × 5
    c = np.linalg.solve(A, Q[win])  # K × 5 × n: coefficients of τ^0..τ^4
    return c[:, 1] / h, 2 * c[:, 2] / h ** 2


class Samples(Reference):
    """Samples (t, q) of a feasible motion (see :func:`from_samples`)."""

    def __init__(self, t: Any, q: Any, p: Any = None, where: str = "from_samples") -> None:
        _planar(where)
        tt = np.asarray(t, dtype=float).reshape(-1)
        Q = np.asarray(q, dtype=float)
        if Q.ndim != 2 or Q.shape != (tt.size, N_Q):
            raise ValueError(f"{_NAME}: {where}: q must have shape ({tt.size}, {N_Q}) (one "
                             f"row per time, columns {', '.join(_COORDS)}), got {Q.shape}")
        if tt.size < 6:
            raise ValueError(f"{_NAME}: {where}: needs at least 6 samples, got {tt.size}")
        if not (np.all(np.isfinite(tt)) and np.all(np.isfinite(Q))):
            raise ValueError(f"{_NAME}: {where}: t and q must be finite")
        if not np.all(np.diff(tt) > 0):
            k = int(np.argmax(~(np.diff(tt) > 0))) + 1
            raise ValueError(f"{_NAME}: {where}: t must increase (sample {k}: t = {tt[k]:g} "
                             f"after {tt[k - 1]:g})")
        Q = Q.copy()
        Q[:, _ANGLE_IDX] = np.unwrap(Q[:, _ANGLE_IDX], axis=0)  # angles given modulo 2π
        self._t, self._Q = tt, Q
        d1, d2 = _knot_rates(tt, Q)
        h = np.diff(tt)[:, None]
        c0, c1, c2 = Q[:-1], h * d1[:-1], 0.5 * h * h * d2[:-1]
        A = Q[1:] - c0 - c1 - c2
        B = h * d1[1:] - c1 - 2 * c2
        C = h * h * d2[1:] - 2 * c2
        # per interval: q(s) = Σ c_i s^i, s = (t − t_k)/h, matching q, q̇, q̈ at both ends
        self._c = np.stack([c0, c1, c2, 10 * A - 4 * B + C / 2, -15 * A + 7 * B - C,
                            6 * A - 3 * B + C / 2], axis=1)  # intervals × 6 × n
        super().__init__(p, float(tt[0]), float(tt[-1]), periodic=False)

    def _state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tt = self._t
        z = np.zeros(N_Q)
        if t <= tt[0]:
            return self._Q[0].copy(), z, z.copy()
        if t >= tt[-1]:
            return self._Q[-1].copy(), z, z.copy()
        k = min(int(np.searchsorted(tt, t, side="right")) - 1, tt.size - 2)
        h = tt[k + 1] - tt[k]
        s = (t - tt[k]) / h
        c = self._c[k]
        pw = s ** np.arange(6)
        q = pw @ c
        qd = (np.arange(1, 6) * pw[:5]) @ c[1:] / h
        qdd = (np.array([2.0, 6.0, 12.0, 20.0]) * pw[:4]) @ c[2:] / h ** 2
        return q, qd, qdd


# --------------------------------------------------------------------------------------
# the public constructors


def circle(r: float, v: float, center: Sequence[float] | None = None, q0: Any = None,
           ccw: bool = True, p: Any = None) -> Circle:
    """The position point (``[coordinates] position``) on a circle of radius ``r`` at the
    constant speed |v| (v < 0: driving backwards), counter-clockwise unless ``ccw`` is
    False. On a circle every planar model is in a relative equilibrium: the shape and v
    are constant and q(t) is the rigid rotation of q_c about the centre, q_c, v_c solving
    S(q_c) v_c = ω K(q_c) by Newton (K: the rotation's rates; ``q0`` a guess that picks
    the branch, default: every heading along the motion, the shape 0). ``center`` None:
    the circle passes through the origin, where the point starts moving along +x;
    otherwise it starts at the point of the circle below (above, for ``ccw`` False) the
    centre, moving along +x. ``duration`` is inf, ``period`` = 2πr/|v|. ValueError when
    Newton finds no equilibrium (e.g. a turn tighter than the model allows)."""
    return Circle(r, v, center=center, q0=q0, ccw=ccw, p=p)


def figure8(a: float, v: float, center: Sequence[float] | None = None, angle: float = 0.0,
            p: Any = None) -> Figure8:
    """The position point on the lemniscate of Gerono x = 2a sin s, y = a sin 2s (4a long,
    2a wide, crossing at ``center``, its long axis at ``angle``) with s = ω t, ω chosen
    for the mean speed v (the speed varies between about 0.7 and 1.4 v). It starts at the
    crossing point heading π/4 + angle; the lap is the period (``duration`` inf).

    Method: the other coordinates and v solve q̇ = S(q) v along the lap by Fourier
    collocation (FOURIER_N points, Gauss-Newton from every heading along the tangent and
    the shape 0, to COLLOCATION_TOL); q(t) is the trigonometric interpolant. It holds
    where a periodic motion exists and is isolated: models whose position point fixes the
    headings and the shape (unicycle, car) and those with stable passive parts moving
    forward (the trailers); otherwise (e.g. a trailer jack-knifing in a turn too tight)
    ValueError naming the residual."""
    return Figure8(a, v, center=center, angle=angle, p=p)


def from_samples(t: Any, q: Any, p: Any = None) -> Samples:
    """A reference from samples (t_k, q_k) of a feasible motion (rows of q by coordinate,
    angles taken modulo 2π and unwrapped), interpolated by piecewise quintic Hermite
    polynomials: on each interval the quintic matching q, q̇, q̈ at both samples, q̇ and q̈
    at a sample from the quartic through its 5 nearest samples (fourth-order accurate; q
    is C² in t). v = v_of_qdot(q, q̇) (least squares: exact for a feasible motion), u, u̇
    by the chain rule. Before the first sample and after the last the reference holds
    that sample at rest (consistent when the motion starts and ends at rest);
    ``duration`` is the last sample's time."""
    return Samples(t, q, p=p)


def _csv_float(text: str, path: str, line: int, col: int, name: str) -> float:
    try:
        val = float(text)
    except ValueError:
        raise ValueError(f"{path}: line {line}, column {col} ({name}): not a number: "
                         f"{text.strip()!r}") from None
    if not math.isfinite(val):
        raise ValueError(f"{path}: line {line}, column {col} ({name}): not finite: "
                         f"{text.strip()!r}")
    return val


def from_csv(path: str | Path, p: Any = None) -> Samples:
    """:func:`from_samples` of a CSV file: a header line naming the columns ``t`` and every
    coordinate (any order, nothing else), then one sample per line. A bad file is a
    one-line ValueError naming the file, the line and the column."""
    name = str(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = [(k, r) for k, r in enumerate(csv.reader(fh), start=1)
                    if r and any(c.strip() for c in r)]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"{name}: cannot read the reference CSV: {exc}") from None
    if not rows:
        raise ValueError(f"{name}: line 1: empty file (expected a header t, "
                         f"{', '.join(_COORDS)})")
    hl, header = rows[0]
    head = [h.strip() for h in header]
    want = ["t", *_COORDS]
    for c, h in enumerate(head, start=1):
        if h not in want:
            raise ValueError(f"{name}: line {hl}, column {c}: unknown column {h!r} (expected "
                             f"t, {', '.join(_COORDS)})")
        if head.index(h) != c - 1:
            raise ValueError(f"{name}: line {hl}, column {c}: column {h!r} repeated")
    missing = [w for w in want if w not in head]
    if missing:
        raise ValueError(f"{name}: line {hl}: missing column {missing[0]!r}")
    order = [head.index(w) for w in want]
    data = np.zeros((len(rows) - 1, len(want)))
    for r, (line, row) in enumerate(rows[1:]):
        if len(row) != len(head):
            raise ValueError(f"{name}: line {line}: {len(row)} columns, the header has "
                             f"{len(head)}")
        for j, c in enumerate(order):
            data[r, j] = _csv_float(row[c], name, line, c + 1, head[c])
    if data.shape[0] >= 2:
        bad = np.flatnonzero(~(np.diff(data[:, 0]) > 0))
        if bad.size:
            line, _ = rows[int(bad[0]) + 2]
            raise ValueError(f"{name}: line {line}, column {order[0] + 1} (t): t must "
                             "increase")
    if data.shape[0] < 6:
        raise ValueError(f"{name}: line {rows[-1][0]}: needs at least 6 samples, got "
                         f"{data.shape[0]}")
    return Samples(data[:, 0], data[:, 1:], p=p, where=f"from_csv {name}")


__all__ = ["CHECK_SAMPLES", "COLLOCATION_TOL", "FOURIER_N", "MAX_SEGMENTS", "MAX_TURN",
           "REF_DOMAIN_MARGIN", "Circle", "Figure8", "Reference", "Samples", "circle",
           "figure8", "from_csv", "from_samples"]
