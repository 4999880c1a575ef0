"""Trajectories of a generated package: T1⁻¹ by Newton, the flat-output geometry of a
segment and :class:`Trajectory` (issue 26). The same file in every package.

nhcodegen copies this module verbatim into each package as ``_trajectory.py``; the planner
(``_planner.py``) builds the trajectories. Needs only numpy and casadi.

T1⁻¹ (:func:`q_from_X`): Newton's method on X(q) = X* in the goal frame held in p, from a
start q (the previous point of a plan), accepted at ‖X(q) − X*‖∞ ≤ NEWTON_TOL = 1e-12,
refused (a ValueError naming the point) after NEWTON_MAX_ITER = 30 steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._runtime import _NAME, N_Q, N_V, P_NAMES, _vec, functions, metadata, params

#: samples per segment on which the planner checks the domain and the limits (and
#: SEARCH_SAMPLES while it compares candidates)
SAMPLES = 64
SEARCH_SAMPLES = 16
#: T1⁻¹: Newton stops at ‖X(q) − X*‖∞ ≤ NEWTON_TOL, refuses after NEWTON_MAX_ITER steps
NEWTON_TOL = 1e-12
NEWTON_MAX_ITER = 30
#: the smallest |x1| change a segment may have (relative to max(1, ‖X0‖∞))
_MIN_STROKE = 1e-3

_CHAINS: list[list[int]] = [list(c) for c in metadata["chains"]]


# --------------------------------------------------------------------------------------
# T1⁻¹ by Newton


class _Newton:
    """One Newton step of X(q) = x (the package function ``X_newton``), and the compiled
    continuation along a path of N samples (one ``mapaccum`` per N, built once)."""

    def __init__(self) -> None:
        self.f = functions["X_newton"]
        self._acc: dict[int, Any] = {}

    def accum(self, N: int) -> Any:
        """The compiled continuation (q0, X (n × N), p) → q (n × N): the Newton steps of
        ``X_newton_path`` per sample, each from the previous sample's q (not yet
        checked)."""
        acc = self._acc.get(N)
        if acc is None:
            acc = self._acc[N] = functions["X_newton_path"].mapaccum("path", N)
        return acc

    def path(self, q0: np.ndarray, xs: np.ndarray, p: np.ndarray) -> np.ndarray:
        """q at every column of ``xs`` (see :meth:`accum`)."""
        return np.asarray(self.accum(xs.shape[1])(q0, xs, p), dtype=float)


_NEWTON = _Newton()


def q_from_X(x: Any, q_start: Any, p: Any = None, tol: float = NEWTON_TOL,
             max_iter: int = NEWTON_MAX_ITER) -> np.ndarray:
    """q with X(q) = x (T1⁻¹ in the goal frame held in ``p``) by Newton's method from
    ``q_start`` (e.g. the previous point of a plan): returns the first iterate with
    ‖X(q) − x‖∞ ≤ ``tol``; ValueError naming the point after ``max_iter`` steps."""
    pv = p if isinstance(p, np.ndarray) and p.shape == (len(P_NAMES),) else params(p)
    xv = _vec(x, N_Q, "X")
    q = _vec(q_start, N_Q, "q_start").copy()
    f = _NEWTON.f
    r = math.inf
    for _ in range(max_iter + 1):
        nxt, res = f(q, xv, pv)
        r = float(res)
        if r <= tol:
            return q
        q = np.asarray(nxt, dtype=float).reshape(-1)
        if not np.all(np.isfinite(q)):
            break
    raise ValueError(f"{_NAME}: T1 inverse: Newton from q_start did not reach "
                     f"|X(q) - X*| <= {tol:g} for X* = {np.array2string(xv, precision=6)} "
                     f"in {max_iter} steps (residual {r:.3g})")


# --------------------------------------------------------------------------------------
# one segment in its frame


def smoothstep(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, s', s'' of s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on [0, 1] (clipped outside)."""
    t = np.clip(tau, 0.0, 1.0)
    return (t ** 3 * (10 - 15 * t + 6 * t * t), 30 * t * t * (1 - t) ** 2,
            60 * t * (1 - t) * (1 - 2 * t))


def _hermite(y0: np.ndarray, x0: float) -> np.ndarray:
    """Coefficients (highest first) of the polynomial y of degree 2L − 1 with
    y^{(k)}(x0) = y0[k] and y^{(k)}(0) = 0, k < L (y = x^L r(x), r of degree L − 1)."""
    L = len(y0)
    A = np.zeros((L, L))
    for k in range(L):  # d^k/dx^k of x^(L+i) at x0
        for i in range(L):
            e = L + i
            A[k, i] = math.perm(e, k) * x0 ** (e - k)
    c = np.linalg.solve(A, y0)  # r's coefficients, lowest first
    full = np.zeros(2 * L)
    full[L:] = c  # coefficients of x^0..x^(2L-1), lowest first
    return full[::-1]


@dataclass(frozen=True)
class _Geometry:
    """A segment's chained coordinates as functions of τ = t/T (T = 1), in its frame."""

    X0: np.ndarray
    #: per chain: y_j(x1) and its derivatives, highest coefficient first (None: in time)
    polys: tuple[tuple[np.ndarray, ...] | None, ...]

    def eval(self, tau: np.ndarray, T: float = 1.0
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """X, Ẋ, u, u̇ (n × k, n × k, m × k, m × k) at the τ of ``tau`` for duration T."""
        s, ds, dds = smoothstep(tau)
        ds, dds = ds / T, dds / T ** 2
        k = tau.size
        X, Xd = np.zeros((N_Q, k)), np.zeros((N_Q, k))
        u, du = np.zeros((N_V, k)), np.zeros((N_V, k))
        a = self.X0[0]
        x1, x1d, x1dd = a * (1 - s), -a * ds, -a * dds
        X[0], Xd[0], u[0], du[0] = x1, x1d, x1d, x1dd
        for j, (chain, poly) in enumerate(zip(_CHAINS, self.polys, strict=True)):
            if poly is None:  # length one (or x1 at rest): in time
                for i in chain:
                    c = self.X0[i]
                    X[i], Xd[i] = c * (1 - s), -c * ds
                u[j + 1], du[j + 1] = Xd[chain[-1]], -self.X0[chain[-1]] * dds
                continue
            L = len(chain)
            val = [np.polyval(dk, x1) for dk in poly]
            for kk, i in enumerate(chain):
                X[i], Xd[i] = val[kk], val[kk + 1] * x1d
            u[j + 1] = val[L] * x1d
            du[j + 1] = val[L + 1] * x1d ** 2 + val[L] * x1dd
        return X, Xd, u, du


def _geometry(X0: np.ndarray) -> _Geometry | str:
    """The segment's flat-output polynomials from X0 to 0, or why there is none."""
    a = float(X0[0])
    scale = max(1.0, float(np.max(np.abs(X0))))
    moving = abs(a) >= _MIN_STROKE * scale
    polys: list[tuple[np.ndarray, ...] | None] = []
    for chain in _CHAINS:
        if len(chain) == 1:
            polys.append(None)
        elif moving:  # y_j and its x1-derivatives up to order L + 1
            der = [_hermite(X0[chain], a)]
            for _ in range(len(chain) + 1):
                c = der[-1]  # d/dx1 of the polynomial, highest coefficient first
                der.append(c[:-1] * np.arange(c.size - 1, 0, -1) if c.size > 1 else c * 0)
            polys.append(tuple(der))
        elif np.max(np.abs(X0[chain])) <= NEWTON_TOL:
            polys.append(None)  # nothing to do on this chain: held at 0
        else:
            return "x1 cannot run monotonically (the same x1 at start and end)"
    return _Geometry(X0=X0.copy(), polys=tuple(polys))


# --------------------------------------------------------------------------------------
# the trajectory


@dataclass(frozen=True)
class Segment:
    """One rest-to-rest piece of a plan: the pose of its frame (its end pose, x, y,
    heading in world coordinates), its times t0 < t1 and its direction (+1 forward, −1
    back: the sign of the first velocity v1 on it)."""

    pose: np.ndarray
    t0: float
    t1: float
    direction: int


@dataclass(frozen=True)
class Point:
    """A trajectory at time t: q, v, and in the chained coordinates of its segment's frame
    X, Ẋ, u (= T2⁻¹ v) and u̇."""

    t: float
    q: np.ndarray
    v: np.ndarray
    X: np.ndarray
    Xdot: np.ndarray
    u: np.ndarray
    du: np.ndarray


@dataclass(frozen=True)
class _Run:
    """What evaluates one segment: its frame's p, geometry, duration and the sampled q
    (column k at τ = tau[k]; the Newton start of a point between samples)."""

    segment: Segment
    p: np.ndarray
    geom: _Geometry
    tau: np.ndarray
    Q: np.ndarray


class Trajectory:
    """A planned motion from ``q0`` (at rest) to ``q_goal`` (at rest).

    ``duration``, ``segments`` (:class:`Segment`), ``at(t)`` (a :class:`Point`; before 0
    the start, after the end the goal, at rest) and ``reference(t)`` → (goal, X, u, u̇):
    the protocol of a controller that follows it, ``goal`` the pose (x, y, heading) of the
    segment's frame and X, u, u̇ in its chained coordinates; after the end (the final goal,
    X = 0, u = 0, u̇ = 0).
    """

    def __init__(self, q0: np.ndarray, q_goal: np.ndarray, goal: np.ndarray,
                 runs: list[_Run], p_goal: np.ndarray) -> None:
        self.q0, self.q_goal, self.goal = q0.copy(), q_goal.copy(), goal.copy()
        self._runs = runs
        self._p_goal = p_goal
        self.segments: tuple[Segment, ...] = tuple(r.segment for r in runs)
        self.duration: float = runs[-1].segment.t1 if runs else 0.0

    def __repr__(self) -> str:
        return (f"Trajectory({_NAME}: {len(self.segments)} segment(s), duration "
                f"{self.duration:.3f} s)")

    def _rest(self, t: float, q: np.ndarray, p: np.ndarray) -> Point:
        X = np.asarray(functions["X"](q, p), dtype=float).reshape(-1)
        z = np.zeros(N_Q)
        return Point(t=t, q=q.copy(), v=np.zeros(N_V), X=X, Xdot=z, u=np.zeros(N_V),
                     du=np.zeros(N_V))

    def _run_at(self, t: float) -> _Run | None:
        for r in self._runs:
            if t < r.segment.t1:
                return r
        return None

    def at(self, t: float) -> Point:
        """q, v, X, Ẋ, u, u̇ at time t (q from T1⁻¹ by Newton from the sample before t)."""
        t = float(t)
        if not self._runs or t <= 0.0:
            return self._rest(t, self.q0, self._runs[0].p if self._runs else self._p_goal)
        r = self._run_at(t)
        if r is None:
            return self._rest(t, self.q_goal, self._p_goal)
        seg = r.segment
        T = seg.t1 - seg.t0
        tau = (t - seg.t0) / T
        X, Xd, u, du = (a[:, 0] for a in r.geom.eval(np.array([tau]), T))
        k = min(int(tau * SAMPLES), SAMPLES)
        if tau == r.tau[k]:
            q = r.Q[:, k].copy()
        else:
            q = q_from_X(X, r.Q[:, k], r.p)
        v = np.asarray(functions["v_of_u"](q, u, r.p), dtype=float).reshape(-1)
        return Point(t=t, q=q, v=v, X=X, Xdot=Xd, u=u, du=du)

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(goal pose of the segment's frame, X_ref, u_ref, u̇_ref) at t."""
        t = float(t)
        r = self._run_at(t) if self._runs and t > 0.0 else (
            self._runs[0] if self._runs and t <= 0.0 else None)
        if r is None:
            return self.goal.copy(), np.zeros(N_Q), np.zeros(N_V), np.zeros(N_V)
        pt = self.at(t)
        return r.segment.pose.copy(), pt.X, pt.u, pt.du


__all__ = ["NEWTON_MAX_ITER", "NEWTON_TOL", "SAMPLES", "Point", "Segment", "Trajectory",
           "q_from_X", "smoothstep"]
