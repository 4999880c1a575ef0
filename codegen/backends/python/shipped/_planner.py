"""The planner of a generated package: rest-to-rest motions to a goal pose (issue 26).

nhcodegen copies this module verbatim into each package as ``_planner.py``; it needs only
numpy and casadi and the package functions ``X``, ``X_newton``, ``domain`` and
``plan_rates`` (:mod:`codegen.numeric.plan_functions`).

How a segment is planned (the flat outputs of the chained form (8), Rouchon, Fliess,
Lévine & Martin 1993; Tilbury, Murray & Sastry 1995): in the segment's frame (its end
pose, where X = 0), x1 runs from its start value X0_1 to 0 as x1 = X0_1 (1 − s(t/T)),
s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (ṡ = s̈ = 0 at both ends: u and u̇ vanish there); each chain j
of length L ≥ 2 has y_j = x_{j,1} a polynomial of degree 2L − 1 in x1 matching the start's
x_{j,k} = d^{k−1} y_j / dx1^{k−1} and 0 at the end, so u_{j+1} = y_j^{(L)}(x1) ẋ1; a chain
of length one follows X0 (1 − s(t/T)) in time. q(t) is T1⁻¹ by Newton from the previous
sample (:func:`q_from_X`).

When x1 cannot run monotonically (parallel parking: the same x1 at start and goal; a goal
behind the robot) or the goal is outside the domain of the start's frame, the plan runs
through intermediate poses, each segment in the frame of its end pose. The candidates are
a fixed, small list (:func:`_candidates`: 1 to 5 segments); the planner compares the
fewest segments that work and one more, and takes the shortest duration.

Every sampled point keeps |domain value| ≥ DOMAIN_MARGIN times its value at the chained
origin and the coordinate bounds of ``[limits]``; then each segment's duration is the
smallest that keeps the velocity, speed and lateral-acceleration bounds (speeds scale with
1/T, accelerations with 1/T²).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ._runtime import (
    _NAME,
    GOAL,
    N_Q,
    P_NAMES,
    _vec,
    _view,
    functions,
    goal_params,
    metadata,
    params,
)
from ._trajectory import (
    _NEWTON,
    NEWTON_TOL,
    SAMPLES,
    SEARCH_SAMPLES,
    Segment,
    Trajectory,
    _Geometry,
    _geometry,
    _Run,
    q_from_X,
)

#: every planned point keeps |domain value| ≥ DOMAIN_MARGIN · (its value at the origin q*)
DOMAIN_MARGIN = 0.1

_LIMITS: dict[str, Any] = metadata.get("limits") or {}
_PLANAR: dict[str, Any] | None = metadata.get("planar")
_COORDS: list[str] = list(metadata["coordinates"])
_DOM0 = np.array(metadata.get("domain_origin") or [], dtype=float)
_GOAL_IDX = [P_NAMES.index(k) for k in GOAL["p_names"]] if GOAL else []


def _index(name: str) -> int:
    return _COORDS.index(name)


_POS_IDX = [(_index(a), _index(b)) for a, b in _PLANAR["positions"]] if _PLANAR else []
_HEAD_IDX = [_index(h) for h in _PLANAR["headings"]] if _PLANAR else []


# --------------------------------------------------------------------------------------
# poses


def compose(g: np.ndarray | Sequence[float], w: np.ndarray | Sequence[float]) -> np.ndarray:
    """The pose g ∘ w: w given in g's frame, returned in g's parent (world) frame."""
    c, s = math.cos(g[2]), math.sin(g[2])
    return np.array([g[0] + c * w[0] - s * w[1], g[1] + s * w[0] + c * w[1], g[2] + w[2]])


def relative(g: np.ndarray | Sequence[float], h: np.ndarray | Sequence[float]
             ) -> np.ndarray:
    """h in the frame of g (g⁻¹ ∘ h), the heading wrapped to (−π, π]."""
    c, s = math.cos(g[2]), math.sin(g[2])
    dx, dy = h[0] - g[0], h[1] - g[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, _wrap(h[2] - g[2])])


def _wrap(a: float) -> float:
    out = math.remainder(a, 2 * math.pi)
    return math.pi if out == -math.pi else out


def pose_of(q: np.ndarray) -> np.ndarray:
    """The pose (x, y, heading) of the first position pair and heading of q."""
    (ix, iy), ih = _POS_IDX[0], _HEAD_IDX[0]
    return np.array([q[ix], q[iy], q[ih]])


# --------------------------------------------------------------------------------------
# a checked segment


class _Fused:
    """One compiled call per segment of N samples: from the start q and the chained path
    (X, u, u̇ at the samples), q by Newton continuation (``X_newton_path``), at those q the
    residual ‖X(q) − X‖∞ and the summary of the checks (:func:`_summary`)."""

    def __init__(self, N: int) -> None:
        nq, nv, npar = N_Q, len(metadata["velocities"]), len(P_NAMES)
        q0, xs, p = ca.MX.sym("q0", nq), ca.MX.sym("X", nq, N), ca.MX.sym("p", npar)
        us, dus = ca.MX.sym("u", nv, N), ca.MX.sym("du", nv, N)
        Q = _NEWTON.accum(N)(q0, xs, p)
        # q from Newton; the residual per sample and the checks' summary at it
        XQ = functions["X"].map(N)(Q, p)
        res = ca.vertcat(*[ca.mmax(ca.fabs(XQ[:, k] - xs[:, k])) for k in range(N)])
        D = functions["domain"].map(N)(Q, p)
        V, _, QD, QDD = functions["plan_rates"].map(N)(Q, us, dus, p)
        self.f = ca.Function("segment", [q0, xs, us, dus, p], [Q, res, _summary(Q, D, V, QD,
                                                                                QDD)])
        start = ca.MX.sym("q", nq)
        self.start = ca.Function("start", [start, p], [functions["X"](start, p),
                                                       functions["domain"](start, p),
                                                       functions["goal_q"](p)])
        # buffers bound once (casadi is column-major: an n × N matrix is a C-order N × n)
        self._ins = [np.zeros(nq), np.zeros((N, nq)), np.zeros((N, nv)), np.zeros((N, nv)),
                     np.zeros(npar)]
        self._outs = [np.zeros((N, nq)), np.zeros(N), np.zeros(self.f.size1_out(2))]
        f: Any = self.f  # the buffer's size argument is optional (casadi's stubs say not)
        self._buf, self._run = f.buffer()
        for i, a in enumerate(self._ins):
            self._buf.set_arg(i, _view(a))
        for i, a in enumerate(self._outs):
            self._buf.set_res(i, _view(a))

    def __call__(self, q0: np.ndarray, X: np.ndarray, U: np.ndarray, DU: np.ndarray,
                 p: np.ndarray) -> list[np.ndarray]:
        """Q (n × N), the residual ‖X(q) − X‖∞ per sample and the summary (new arrays)."""
        ins = self._ins
        ins[0][:], ins[1][:], ins[2][:], ins[3][:], ins[4][:] = q0, X.T, U.T, DU.T, p
        self._run()
        return [self._outs[0].T.copy(), self._outs[1].copy(), self._outs[2].copy()]


_FUSED: dict[int, _Fused] = {}


def _fused(N: int) -> _Fused:
    if N not in _FUSED:
        _FUSED[N] = _Fused(N)
    return _FUSED[N]


@dataclass(frozen=True)
class _Piece:
    """A segment that keeps the domain and the coordinate bounds: its frame pose and p,
    geometry, start and end q, the sampled τ and q (column 0 the start) and the smallest
    duration the rate limits allow (``binding``: the limit that sets it)."""

    pose: np.ndarray
    p: np.ndarray
    geom: _Geometry
    q_start: np.ndarray
    q_end: np.ndarray
    tau: np.ndarray
    Q: np.ndarray
    T_min: float
    binding: str
    direction: int


#: the durations from the sampled rates, lengthened by this factor: the rates between
#: samples may be a little larger than at them
SAMPLING_MARGIN = 1.02
#: the duration of a segment that no declared limit bounds (e.g. a turn on the spot
#: without a turn-rate bound) [s]
T_UNBOUNDED = 1.0


def _domain_problem(D: np.ndarray) -> str | None:
    """Which domain value comes closer to 0 than the margin (D: values × samples)."""
    if D.size == 0:
        return None
    ratio = np.abs(D) / _DOM0[:, None]
    worst = np.min(ratio, axis=1)
    for i, w in enumerate(worst):
        if not w >= DOMAIN_MARGIN:
            return (f"domain: {metadata['domain'][i]} comes within {DOMAIN_MARGIN:g} of its "
                    "value at the goal (the chained form's boundary)")
    return None


def _checks() -> tuple[list[str], list[str]]:
    """Labels of the summary's entries: the bounds on q (kept on the path) and the rate
    limits (ratios at T = 1 that set the duration)."""
    on_q = [f"limit {k} = {b:g}" for k, b in _LIMITS.get("coordinates", {}).items()]
    on_q += [f"limit {k} = {b:g} (relative to {prev})" for k, prev, b in
             _LIMITS.get("relative", [])]
    rates = [f"limit {k}" for k in _LIMITS.get("velocities", {})]
    rates += ["limit speed", "limit lateral_acceleration"] * len(_POS_IDX)
    return on_q, rates


_ON_Q, _RATES = _checks()


def _summary(Q: Any, D: Any, V: Any, QD: Any, QDD: Any) -> Any:
    """The sampled checks as one column (casadi MX): min |domain value| / its value at q*
    (each), max |q| and |relative angle| of the bounds on q over their bounds, the rate
    ratios at T = 1 (velocity / bound, speed / bound, lateral acceleration / bound; each
    entry of :data:`_RATES`), then Σ v1 (the direction)."""
    out = [ca.mmin(ca.fabs(D[i, :])) / _DOM0[i] for i in range(D.size1())]
    for k, b in _LIMITS.get("coordinates", {}).items():
        out.append(ca.mmax(ca.fabs(Q[_index(k), :])) / b)
    for k, prev, b in _LIMITS.get("relative", []):
        out.append(ca.mmax(ca.fabs(Q[_index(prev), :] - Q[_index(k), :])) / b)
    names = list(metadata["velocities"])
    for k, b in _LIMITS.get("velocities", {}).items():
        out.append(ca.mmax(ca.fabs(V[names.index(k), :])) / b)
    for ix, iy in _POS_IDX:
        vx, vy, ax, ay = QD[ix, :], QD[iy, :], QDD[ix, :], QDD[iy, :]
        sp_ = ca.sqrt(vx * vx + vy * vy)
        out.append(ca.mmax(sp_) / _LIMITS["speed"])
        lat = ca.fabs(vx * ay - vy * ax) / ca.fmax(sp_, 1e-300)
        out.append(ca.mmax(lat) / _LIMITS["lateral_acceleration"])
    out.append(ca.sum2(V[0, :]))
    return ca.vertcat(*out)


def _verdict(summary: np.ndarray) -> tuple[str | None, float, str]:
    """(why the path fails, or None; its shortest duration; the limit that sets it)."""
    nd = _DOM0.size
    for i in range(nd):
        if not summary[i] >= DOMAIN_MARGIN:
            return (f"domain: {metadata['domain'][i]} comes within {DOMAIN_MARGIN:g} of its "
                    "value at the goal (the chained form's boundary)"), 0.0, ""
    for j, label in enumerate(_ON_Q):
        if not summary[nd + j] <= 1.0:
            return label, 0.0, ""
    need = summary[nd + len(_ON_Q):-1]
    # speeds scale with 1/T, accelerations (every second entry of a position pair) 1/T²
    T = [r if not label.endswith("acceleration") else math.sqrt(max(r, 0.0))
         for r, label in zip(need, _RATES, strict=True)]
    if not T or max(T) <= 0:
        return None, T_UNBOUNDED, ""
    k = int(np.argmax(T))
    return None, float(T[k]) * SAMPLING_MARGIN, _RATES[k]


def _piece(q_start: np.ndarray, pose: np.ndarray, p_base: np.ndarray,
           N: int = SAMPLES) -> _Piece | str:
    """The segment from q_start (at rest) to the pose (at rest), checked on N samples, or
    why not."""
    p = p_base.copy()
    p[_GOAL_IDX] = pose
    fz = _fused(N)
    X0, D0, q_end = (np.asarray(a, dtype=float).reshape(-1) for a in fz.start(q_start, p))
    why = _domain_problem(D0.reshape(-1, 1))
    if why:  # the start lies outside this frame's chained domain (checked before Newton)
        return f"start: {why}"
    geom = _geometry(X0)
    if isinstance(geom, str):
        return geom
    tau = np.arange(1, N + 1) / N
    X, _, U, DU = geom.eval(tau)
    Q, res, summary = fz(q_start, X, U, DU, p)
    if not np.max(res) <= 1e-6:  # X_newton_path from the previous sample: not close
        return ("T1 inverse: Newton from the previous sample does not converge on the "
                "segment (it leaves the chained domain)")
    # refine from the previous sample (the search's coarse samples: close is enough)
    for k in np.flatnonzero(~(res <= NEWTON_TOL)) if N >= SAMPLES else ():
        try:
            Q[:, k] = q_from_X(X[:, k], Q[:, k - 1] if k else q_start, p)
        except ValueError as exc:
            return str(exc).split(": ", 1)[1]
    if not np.max(np.abs(Q[:, -1] - q_end)) <= 1e-9:
        return "T1 inverse: the plan does not end at the pose (another branch of T1)"
    Q[:, -1] = q_end
    why, T_min, binding = _verdict(summary)
    if why:
        return why
    return _Piece(pose=pose, p=p, geom=geom, q_start=q_start, q_end=q_end,
                  tau=np.concatenate([[0.0], tau]), Q=np.hstack([q_start[:, None], Q]),
                  T_min=T_min, binding=binding, direction=1 if summary[-1] >= 0 else -1)


# --------------------------------------------------------------------------------------
# candidates


def _candidates(start: np.ndarray) -> list[list[list[np.ndarray]]]:
    """Intermediate poses in the goal frame, by number of segments (1 to 5): a fixed
    list from the start pose (x, y, heading) there, the heading within π of the goal's.
    Two segments: a pose beside the
    midpoint, forward or back (λ = ±1) by r ∈ (0.5, 1, 2) D, its heading half the start's
    (± π/4); three and four: the headings in equal steps (both ways round when the start
    poses beside the straight line, on alternating or equal sides (λ patterns)."""
    xs, ys, hs = (float(v) for v in start)
    D = max(math.hypot(xs, ys), 1.0)
    out: list[list[list[np.ndarray]]] = [[[]]]
    two = []
    for r in (0.5, 1.0, 2.0):
        for d in (0.0, math.pi / 4, -math.pi / 4):
            for lam in (1.0, -1.0):
                b = hs / 2 + d
                two.append([np.array([xs / 2 + lam * r * D * math.cos(b),
                                      ys / 2 + lam * r * D * math.sin(b), b])])
    out.append(two)
    for K, patterns, scales in (
            (3, ((1, -1), (-1, 1), (1, 1), (-1, -1)), (0.5, 1.0, 2.0)),
            (4, ((1, -1, 1), (-1, 1, -1), (1, 1, 1), (-1, -1, -1)), (0.5, 1.0, 2.0)),
            (5, ((1, -1, 1, -1), (-1, 1, -1, 1)), (1.0, 2.0))):
        many = []
        for turn in (-hs,):
            for r in scales:
                for pat in patterns:
                    poses = []
                    for k, lam in enumerate(pat, start=1):
                        f = k / K
                        h = hs + turn * f
                        poses.append(np.array([xs * (1 - f) + lam * r * D * math.cos(h),
                                               ys * (1 - f) + lam * r * D * math.sin(h), h]))
                    many.append(poses)
        out.append(many)
    return out


# --------------------------------------------------------------------------------------
# the plan


def _chain(q0: np.ndarray, goal: np.ndarray, poses: list[np.ndarray], p: np.ndarray,
           N: int = SAMPLES, bound: float = math.inf, memo: dict | None = None
           ) -> list[_Piece] | str | None:
    """The pieces from q0 through the intermediate poses (goal frame) to the goal, why
    not, or None once their durations add up to more than ``bound`` (a shorter plan is
    known). ``memo`` keeps the pieces already checked (candidates share segments)."""
    out: list[_Piece] = []
    total = 0.0
    q = q0
    world = [compose(goal, w) for w in poses] + [goal]
    for k, pose in enumerate(world):
        key = (q.tobytes(), pose.tobytes(), N)
        pc = memo.get(key) if memo is not None else None
        if pc is None:
            pc = _piece(q, pose, p, N)
            if memo is not None:
                memo[key] = pc
        if isinstance(pc, str):
            return f"segment {k + 1} of {len(world)}: {pc}"
        out.append(pc)
        total += pc.T_min
        if total > bound:
            return None
        q = pc.q_end
    return out


def plan(q0: Any, goal: Any, T: Any = None, p: Any = None) -> Trajectory:
    """A rest-to-rest :class:`Trajectory` from q0 (world coordinates, at rest) to the goal
    pose (see ``goal_params``: a dict by coordinate name or (x, y, heading); the heading
    taken modulo 2π, nearest the start's) that stays in the chained form's domain with a
    margin and keeps the spec's ``[limits]``.

    ``T`` (None: the shortest the limits allow) is the total duration; the segments share
    it in proportion to their shortest durations. ``p``: the runtime parameters (the known
    constants; the goal entries are set per segment). ValueError, one line naming the
    limit, when T is too short or no candidate plan keeps the domain and the limits.
    """
    if GOAL is None or not _POS_IDX:
        raise ValueError(f"{_NAME}: plan needs the spec's planar symmetry ([coordinates] "
                         "position and headings); this spec declares none")
    gp = goal_params(goal)
    q_start = _vec(q0, N_Q, "q0")
    g = np.array([gp[k] for k in GOAL["p_names"]])
    h0 = float(pose_of(q_start)[2])
    g[2] = h0 + _wrap(g[2] - h0)  # the goal heading modulo 2π, nearest the start's
    pv = params(p, **dict(zip(GOAL["p_names"], g.tolist(), strict=True)))
    T_total = None if T is None else float(T)
    if T_total is not None and not (math.isfinite(T_total) and T_total > 0):
        raise ValueError(f"{_NAME}: plan: T must be a positive finite number, got {T!r}")
    start = relative(g, pose_of(q_start))
    start[2] = h0 - g[2]  # unwrapped: the intermediate headings run from the start's
    q_goal = np.asarray(functions["goal_q"](pv), dtype=float).reshape(-1)
    if not np.any(q_start != q_goal):  # already there
        return _trajectory(q_start, g, [], pv, T_total)
    reasons: list[str] = []
    ranked: list[tuple[float, int, int]] = []  # (duration on SEARCH_SAMPLES, group, index)
    memo: dict = {}
    groups = _candidates(start)
    last = len(groups)
    for k, group in enumerate(groups):
        if k > last:
            break
        for i, poses in enumerate(group):
            bound = min(ranked)[0] if ranked else math.inf
            got = _chain(q_start, g, poses, pv, SEARCH_SAMPLES, bound, memo)
            if isinstance(got, str):
                reasons.append(got)
            elif got is not None:
                ranked.append((sum(pc.T_min for pc in got), k, i))
                last = min(last, k + 1)  # one more segment may still be shorter
    for _, k, i in sorted(ranked):  # the shortest that passes the full check
        full = _chain(q_start, g, groups[k][i], pv)
        if isinstance(full, list):
            return _trajectory(q_start, g, full, pv, T_total)
        reasons.append(str(full))
    why = next((r for r in reasons if "limit" in r or "domain" in r), reasons[0])
    raise ValueError(f"{_NAME}: no plan to the goal {g.tolist()} within the domain and "
                     f"[limits]: {why}")


def _trajectory(q0: np.ndarray, g: np.ndarray, pieces: list[_Piece], p: np.ndarray,
                T: float | None) -> Trajectory:
    need = sum(pc.T_min for pc in pieces)
    if T is not None and pieces and T < need:
        binding = max(pieces, key=lambda pc: pc.T_min).binding or "T"
        raise ValueError(f"{_NAME}: plan: T = {T:g} s is too short for the {binding} "
                         f"(it needs T >= {need:.6g} s)")
    scale = 1.0 if T is None or not pieces else T / need
    runs = []
    t0 = 0.0
    for pc in pieces:
        t1 = t0 + pc.T_min * scale
        seg = Segment(pose=pc.pose.copy(), t0=t0, t1=t1, direction=pc.direction)
        runs.append(_Run(segment=seg, p=pc.p, geom=pc.geom, tau=pc.tau, Q=pc.Q))
        t0 = t1
    q_goal = np.asarray(functions["goal_q"](p), dtype=float).reshape(-1)
    return Trajectory(q0, q_goal, g, runs, p)


__all__ = ["DOMAIN_MARGIN", "SAMPLING_MARGIN", "T_UNBOUNDED", "Trajectory", "compose", "plan", "pose_of",
           "relative"]
