"""Closed loops that follow a reference: ``simulate(goal=..., plan=True)`` and
``simulate(reference=...)`` (issue 26). The same file in every package.

nhcodegen copies this module verbatim into each package as ``_tracking_loop.py``; the
package exports its :func:`simulate`, which hands a run with ``plan=True`` or a
``reference`` to :func:`simulate_tracking` and every other run, unchanged, to the runtime's
compiled loop (``_simulate.simulate``). Needs only numpy and casadi.

The loop is the robot's sampled loop, in Python with preallocated buffers: at t_k = k·dt
the compiled tracking step ``step_ref`` (:class:`Controller` with the reference) gives τ
at the sampled (q_k, v_k) and advances the controller states by Euler; the compiled plant
step ``plant_rk4`` (:class:`Plant`) integrates (6)-(7) over dt with τ and the disturbance
held. The disturbance is the one ``simulate`` applies: τ_d3 = ``disturbance_signal`` row
k, entering the plant as τ_d1 = T2⁻ᵀ τ_d3 with T2 at q_k in the frame of the step's goal
(the package function ``u`` = T2⁻¹ v, column by column), held over the step. So a run is
exactly ``Controller(reference=ref)`` and ``Plant.rk4`` stepped by hand.

Besides the usual outputs (Z, u, V in the frame of the step's goal) a result holds
``q_ref`` (the reference's q at every sample, from its ``at(t)``), ``q_error`` = q − q_ref,
``position_error`` (the distance of the ``[coordinates] position`` point from its
reference), ``plan`` (the reference object: the :class:`Trajectory` of a planned run;
``planned`` says which) and
``p_steps``, the p of each sample (its goal entries: the frame the reference set); ``p`` is
the last one.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._controller import Controller
from ._plant import Plant
from ._runtime import (
    _NAME,
    BLOW_UP,
    CONTROLLER_STATES,
    MAX_BYTES,
    N_Q,
    N_TAU,
    N_V,
    THETA_TRUE,
    X_BLOCKS,
    Bound,
    SimResult,
    SimulationError,
    _vec,
    functions,
    goal_params,
    metadata,
    params,
)
from ._simulate import _divergence, _initial_q, _steps, _warn_step, disturbance_signal
from ._simulate import simulate as _simulate_compiled

#: a planned run lasts the plan's duration and then HOLD_AFTER_PLAN s at the goal
HOLD_AFTER_PLAN = 10.0
#: the default T of a reference without a finite ``duration`` (a periodic one)
PERIODIC_T = 60.0

_PLANAR: dict[str, Any] = metadata.get("planar") or {}
_COORDS: list[str] = list(metadata["coordinates"])
#: the coordinates of the ``[coordinates] position`` point (the first planar position)
_POS = ([_COORDS.index(c) for c in _PLANAR["positions"][0]]
        if _PLANAR.get("positions") else [])


def _default_T(ref: Any, planned: bool) -> float:
    """T of a run without one: a plan's duration + HOLD_AFTER_PLAN, a reference's finite
    ``duration``, else PERIODIC_T."""
    raw: Any = getattr(ref, "duration", None)
    try:
        dur = float(raw)
    except (TypeError, ValueError):
        dur = math.inf
    if planned:
        return dur + HOLD_AFTER_PLAN
    return dur if math.isfinite(dur) and dur > 0 else PERIODIC_T


def _reference_q(ref: Any, t: float) -> np.ndarray:
    """q of the reference at t (its ``at(t).q``)."""
    try:
        return _vec(ref.at(t).q, N_Q, "reference.at(t).q")
    except AttributeError:
        raise ValueError(f"{_NAME}: a reference to simulate needs at(t) giving q (like "
                         f"Trajectory.at), got {type(ref).__name__}") from None


class _Disturbance:
    """τ_d1 = T2⁻ᵀ τ_d3 at (q, p): T2⁻¹ column by column from the compiled ``u``."""

    def __init__(self, p: np.ndarray) -> None:
        self.q = np.zeros(N_Q)  # set before each call
        self.e = np.zeros(N_V)
        self.col = np.zeros(N_V)
        self.d = np.zeros(N_V)
        self.bound = Bound(functions["u"], "u", q=self.q, v=self.e, p=p, u=self.col)

    def __call__(self, w: np.ndarray) -> np.ndarray:
        """τ_d1 for τ_d3 = w at the bound (q, p)."""
        for j in range(N_V):
            self.e[:] = 0.0
            self.e[j] = 1.0
            self.bound.run()  # column j of T2⁻¹
            self.d[j] = self.col @ w
        return self.d


def simulate(q0: Any = None, v0: Any = None, T: Any = None, dt: Any = None, theta: Any = None,
             disturbance: Any = "paper", seed: int | None = None, p: Any = None,
             sampled: bool = False, theta_hat0: Any = None, Z0: Any = None,
             max_bytes: Any = None, goal: Any = None, coordinates: str = "q",
             plan: bool = False, reference: Any = None) -> SimResult:
    """The closed loop: the runtime's compiled RK4 loop, or one that follows a plan or a
    reference.

    Without ``plan`` and ``reference`` this is ``_simulate.simulate`` itself (see there:
    every argument, the defaults of the spec's simulation case; a goal run is the goal
    law's run, as before). ``plan=True`` (with ``goal``) plans from q0 to the goal with
    ``plan`` and follows the plan, T default its duration + HOLD_AFTER_PLAN s;
    ``reference`` (an object with ``reference(t)`` and ``at(t)``) is followed from its
    start, T default its finite ``duration`` (else PERIODIC_T s). Both run the sampled
    loop of :func:`simulate_tracking` and add ``q_ref``, ``q_error``, ``position_error``,
    ``plan`` and ``p_steps`` to the result.
    """
    if plan or reference is not None:
        return simulate_tracking(q0, v0, T, dt, theta, disturbance, seed, p, theta_hat0, Z0,
                                 max_bytes, goal, bool(plan), reference, coordinates)
    return _simulate_compiled(q0, v0, T, dt, theta, disturbance, seed, p, sampled, theta_hat0,
                              Z0, max_bytes, goal, coordinates)


def simulate_tracking(q0: Any = None, v0: Any = None, T: Any = None, dt: Any = None,
                      theta: Any = None, disturbance: Any = "paper", seed: int | None = None,
                      p: Any = None, theta_hat0: Any = None, Z0: Any = None,
                      max_bytes: Any = None, goal: Any = None, plan: bool = False,
                      reference: Any = None, coordinates: str = "q") -> SimResult:
    """The closed loop that follows a plan to ``goal`` (``plan=True``) or ``reference``.

    A planned run plans from q0 (at rest; default the spec's start, as ``simulate``) to the
    goal with the package's ``plan`` and lasts, by default, the plan's duration +
    HOLD_AFTER_PLAN s. A reference run starts on the reference (q0 default its
    ``at(0).q``) and lasts its finite ``duration`` (else PERIODIC_T s). The other
    arguments are ``simulate``'s; the loop is always the sampled one (τ held over dt).
    """
    if plan and reference is not None:
        raise ValueError(f"{_NAME}: give plan=True (with a goal) or a reference, not both")
    if plan and goal is None:
        raise ValueError(f"{_NAME}: plan=True needs a goal pose to plan to")
    if coordinates != "q":
        raise ValueError(f"{_NAME}: a run with a plan or a reference runs in q (the sampled "
                         f"loop of Controller and Plant), got coordinates={coordinates!r}")
    sim = metadata["simulation"]
    base = params(p)  # the known constants; the goal entries follow the reference
    if plan:
        from ._planner import plan as make_plan

        start = _initial_q(q0, Z0, params(base, **goal_params(goal)))
        reference = make_plan(start, goal, p=base)
    else:
        start = _reference_q(reference, 0.0) if q0 is None and Z0 is None else \
            _initial_q(q0, Z0, base)
    try:
        T = float(_default_T(reference, plan) if T is None else T)
        dt = float(sim["dt"] if dt is None else dt)
    except (TypeError, ValueError):
        raise ValueError(f"{_NAME}: T and dt must be numbers, got T={T!r}, dt={dt!r}") from None
    seed = int(sim["seed"] if seed is None else seed)
    N = _steps(T, dt, MAX_BYTES if max_bytes is None else max_bytes)
    _warn_step(dt, True)
    v_start = np.zeros(N_V) if v0 is None else _vec(v0, N_V, "v0")
    W = disturbance_signal(N, dt, seed, disturbance)
    ctl = Controller(p=base, theta_hat0=theta_hat0, reference=reference)
    plant = Plant(p=base, theta=THETA_TRUE if theta is None else theta)
    out = _run(ctl, plant, reference, start, v_start, N, dt, W)
    out.update(disturbance=W, theta=plant.theta, sampled=True, plan=reference,
               planned=bool(plan))
    return SimResult(out, model=_NAME)


def _run(ctl: Controller, plant: Plant, ref: Any, q0: np.ndarray, v0: np.ndarray, N: int,
         dt: float, W: np.ndarray) -> dict[str, Any]:
    """N sampled steps from (q0, v0): the trajectory by block name, τ, the goal frame's
    p of each sample and the reference's q."""
    X = np.empty((N + 1, sum(sl.stop - sl.start for sl in X_BLOCKS.values())))
    tau = np.empty((N + 1, N_TAU))
    P = np.empty((N + 1, ctl._p.size))
    q_ref = np.empty((N + 1, N_Q))
    t = np.arange(N + 1) * dt
    q, v = q0.copy(), v0.copy()
    dist = _Disturbance(ctl._p)  # reads the controller's p buffer: the step's goal frame
    names = metadata["state_names"]
    for k in range(N + 1):
        X[k, X_BLOCKS["q"]] = q
        X[k, X_BLOCKS["v"]] = v
        for s in CONTROLLER_STATES:
            X[k, X_BLOCKS[s]] = ctl._states[s][ctl._cur]
        if not (np.all(np.abs(X[k]) <= BLOW_UP)):  # NaN fails too
            raise SimulationError(_divergence(t[k], X[k], dt, True, names))
        q_ref[k] = _reference_q(ref, t[k])
        try:
            tau[k] = ctl.step(t[k], q, v, dt)  # the last one only gives τ at t_N
        except ValueError as exc:
            raise SimulationError(f"{_divergence(t[k], X[k], dt, True, names)} ({exc})") \
                from None
        P[k] = ctl._p  # the goal frame of this step (set from the reference)
        if k == N:
            break
        dist.q[:] = q
        q, v = plant.rk4(q, v, tau[k], dt, dist(W[k]))
    return _outputs(t, X, tau, P, q_ref, plant.theta)


def _outputs(t: np.ndarray, X: np.ndarray, tau: np.ndarray, P: np.ndarray,
             q_ref: np.ndarray, theta: np.ndarray) -> dict[str, Any]:
    """The result's arrays: the blocks of X, Z, u, τ and V (40) in the frame of each
    sample's goal, the reference and the tracking errors."""
    cols = X.shape[0]
    q, v = X[:, X_BLOCKS["q"]], X[:, X_BLOCKS["v"]]
    states = {s: X[:, X_BLOCKS[s]].T for s in CONTROLLER_STATES}
    Z = functions["Z"].map(cols)(q=q.T, p=P.T)["Z"]
    u = functions["u"].map(cols)(q=q.T, v=v.T, p=P.T)["u"]
    V = functions["V"].map(cols)(t=t[None, :], q=q.T, v=v.T, theta=theta, p=P.T,
                                 **states)["V"]
    out: dict[str, Any] = {"t": t}
    out.update({nm: X[:, sl] for nm, sl in X_BLOCKS.items()})
    err = q - q_ref
    out.update(Z=np.asarray(Z, dtype=float).T, u=np.asarray(u, dtype=float).T, tau=tau,
               V=np.asarray(V, dtype=float).reshape(-1), p=P[-1].copy(), p_steps=P,
               q_ref=q_ref,
               q_error=err,
               position_error=np.linalg.norm(err[:, _POS], axis=1) if _POS else
               np.zeros(cols))
    return out


__all__ = ["HOLD_AFTER_PLAN", "PERIODIC_T", "simulate", "simulate_tracking"]
