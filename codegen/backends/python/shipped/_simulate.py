"""The closed-loop simulation of a generated package: ``simulate`` and its disturbance.

nhcodegen copies this module verbatim into each package as ``_simulate.py``. The loops
are the package's compiled chunked RK4 functions (``sim_chunk*``, in q or in chained
coordinates), driven through the catalogue of ``_runtime.py``; a run with a plan or a
reference is ``_tracking_loop.py``'s. Needs only numpy and casadi.
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from collections.abc import Sequence
from types import FrameType
from typing import Any

import numpy as np

from ._runtime import (  # the package's catalogue, sizes and checks
    _N_W,
    _NAME,
    _SCALARS,
    CONTROLLER_STATES,
    MAX_BYTES,
    N_PHYS,
    N_Q,
    N_V,
    NX,
    NY,
    THETA_TRUE,
    X_BLOCKS,
    X_Z_BLOCKS,
    Y_BLOCKS,
    Bound,
    SimResult,
    SimulationError,
    _outputs,
    _vec,
    blown_up,
    functions,
    goal_params,
    initial_state,
    metadata,
    params,
    q_from_Z,
    run_chunks,
    theta_hat0_vector,
)


def disturbance_signal(N: int, dt: float, seed: int | None = None, disturbance: Any = "paper",
                       t0: float = 0.0) -> np.ndarray:
    """The τ_d3 that ``simulate`` applies: an (N, m) array, row k held over step k.

    ``"paper"`` is uniform in [-a, a] per component, held for metadata["simulation"]["hold"]
    seconds and seeded; None gives zeros; a callable is sampled at t0 + k·dt; an (N, m)
    array is checked and returned.
    """
    sim = metadata["simulation"]
    if disturbance is None:
        return np.zeros((N, _N_W))
    if isinstance(disturbance, str):
        if disturbance != "paper":
            raise ValueError(f"{_NAME}: disturbance must be 'paper', None, an array or a "
                             "callable")
        rng = np.random.default_rng(int(sim["seed"] if seed is None else seed))
        hold, amplitude = sim["hold"], sim["disturbance"]
        n_hold = int(math.ceil(N * dt / hold)) + 1
        samples = rng.uniform(-amplitude, amplitude, size=(n_hold, _N_W))
        idx = np.floor(np.arange(N) * dt / hold + 1e-9).astype(np.intp)
        return np.take(samples, idx, axis=0)
    if callable(disturbance):
        return np.array([_vec(disturbance(t0 + k * dt), _N_W, "disturbance(t)")
                         for k in range(N)])
    arr = np.asarray(disturbance, dtype=float)
    if arr.shape != (N, _N_W):
        raise ValueError(f"{_NAME}: a disturbance array must have shape ({N}, {_N_W})")
    return arr


def _steps(T: float, dt: float, max_bytes: Any) -> int:
    """The number of steps N for (T, dt), checked against the memory budget."""
    if not (dt > 0 and T > 0 and math.isfinite(T) and math.isfinite(dt)):
        raise ValueError(f"{_NAME}: T and dt must be positive and finite")
    if dt > T:
        raise ValueError(f"{_NAME}: dt = {dt:g} is longer than T = {T:g}: no step to simulate")
    try:
        max_bytes = float(max_bytes)
    except (TypeError, ValueError):
        max_bytes = math.nan
    if not max_bytes > 0:
        raise ValueError(f"{_NAME}: max_bytes must be a positive number of bytes")
    K = metadata["chunk"]
    ratio = T / dt
    N = round(ratio) if math.isfinite(ratio) else None
    nbytes = 0
    if N is not None:
        padded = -(-N // K) * K
        # X, Y, t (padded), the padded and the drawn disturbance, the hold indices
        nbytes = 8 * ((padded + 1) * (NX + NY + 1) + padded * _N_W + N * (_N_W + 1))
    if N is None or nbytes > max_bytes:
        need = "more steps than a float holds (T / dt overflows)" if N is None else (
            f"{N} steps, about {nbytes / 2 ** 30:.4g} GiB of trajectory arrays")
        raise ValueError(f"{_NAME}: simulate(T={T:g}, dt={dt:g}) needs {need}, above "
                         f"max_bytes = {max_bytes:.0f} ({max_bytes / 2 ** 30:.4g} GiB): shorten "
                         "T, lengthen dt or raise max_bytes")
    return N


def _safe_step(sampled: bool) -> tuple[float, float] | None:
    """(safe dt, suggested dt) of metadata["step_size"] for RK4 or the sampled controller,
    or None when the generator could not estimate them."""
    st = metadata.get("step_size")
    if not st:
        return None
    kind = "sampled" if sampled else "rk4"
    return st[kind], st[f"suggested_{kind}"]


#: this package's directory (warnings name the first caller outside it)
_DIR = os.path.dirname(os.path.abspath(__file__))


def _outside() -> int:
    """The ``stacklevel`` of a warning raised here that names the first caller outside the
    package (``pkg.simulate`` is a wrapper of this module's ``simulate``)."""
    level = 1
    frame: FrameType | None = sys._getframe(1)
    while (frame is not None
           and os.path.dirname(os.path.abspath(frame.f_code.co_filename)) == _DIR):
        level, frame = level + 1, frame.f_back
    return level


def _warn_step(dt: float, sampled: bool) -> None:
    """One warning line when dt exceeds the safe step of the spec's closed loop."""
    safe = _safe_step(sampled)
    if safe is None or dt <= safe[0]:
        return
    st = metadata["step_size"]
    what = "sampled-controller" if sampled else "RK4"
    if st.get("switching") == "sign":
        # sgn(s) has no linearisation: the boundary layer's step is a hint, not a limit
        warnings.warn(f"{_NAME}: dt = {dt:g} s exceeds the {what} step {safe[0]:g} s of the "
                      "boundary-layer linearisation (a hint for the sign law that runs; "
                      "nhcodegen verify compares the runs at the spec's dt and dt/4): compare "
                      f"with a run at dt/4, or use dt <= {safe[1]:g}", stacklevel=_outside())
        return
    warnings.warn(f"{_NAME}: dt = {dt:g} s exceeds the safe {what} step {safe[0]:g} s "
                  f"(fastest closed-loop rate {st['fastest_rate']:g} "
                  "1/s with the spec's gains; see nhcodegen verify): V may rise or the "
                  f"loop diverge; use dt <= {safe[1]:g}", stacklevel=_outside())


def _divergence(t: float, x: np.ndarray, dt: float, sampled: bool,
                names: Sequence[str]) -> str:
    """The SimulationError text: time, every state by name, dt and the suggested dt."""
    state = ", ".join(f"{nm}={val:.4g}" for nm, val in zip(names, x, strict=True))
    safe = _safe_step(sampled)
    if safe is None:
        advice = f"suggested dt = {dt / 10:.3g} (no safe step estimated)"
    elif dt > safe[0]:
        advice = f"suggested dt = {safe[1]:g} (the safe step is {safe[0]:g} s)"
    else:
        advice = (f"suggested dt = {dt / 10:.3g}: dt is within the safe step {safe[0]:g} s "
                  "of the spec's gains, so check p, theta and the initial state too")
    return (f"{_NAME}: the closed loop diverged at t = {t:.4g} s: state {state}; "
            f"dt = {dt:g} s, {advice}")


def _initial_q(q0: Any, Z0: Any, pv: np.ndarray) -> np.ndarray:
    """q(0): ``q0``, else the q of ``Z0``, else the spec's simulation case."""
    sim = metadata["simulation"]
    if q0 is None:
        if Z0 is None and sim["Z0"] is not None:
            Z0 = sim["Z0"]
        q0 = q_from_Z(Z0, p=pv) if Z0 is not None else sim["q0"]
    return _vec(q0, N_Q, "q0")


def _trajectories(t: np.ndarray, X: np.ndarray, Y: np.ndarray) -> dict[str, np.ndarray]:
    """t and the columns of X and Y by block name (a scalar output such as V 1-D)."""
    out = {"t": t}
    out.update({nm: X[:, sl] for nm, sl in X_BLOCKS.items()})
    out.update({nm: Y[:, sl.start] if nm in _SCALARS else Y[:, sl]
                for nm, sl in Y_BLOCKS.items()})
    return out


def simulate(q0: Any = None, v0: Any = None, T: Any = None, dt: Any = None, theta: Any = None,
             disturbance: Any = "paper", seed: int | None = None, p: Any = None,
             sampled: bool = False, theta_hat0: Any = None, Z0: Any = None,
             max_bytes: Any = None, goal: Any = None, coordinates: str = "q") -> SimResult:
    """Closed loop with fixed-step RK4, in compiled chunks (metadata['chunk'] steps).

    τ_d3 = ``disturbance``: ``"paper"`` (uniform in [-a, a] per component, held, seeded),
    None, an (N, m) array of per-step values, or a callable of t. ``sampled=True`` holds τ
    over each step like a digital controller. Defaults come from the spec's simulation case.
    The run takes N = round(T / dt) steps: dt > T is refused, and a T that is not a
    multiple of dt is rounded to N·dt with a warning naming the T simulated. A run whose
    arrays would exceed ``max_bytes`` (default ``MAX_BYTES``, 2 GiB) is refused before
    anything is allocated. ``goal`` (see :func:`goal_params`) moves the target: q0 is in
    world coordinates, Z0 (and the spec's default start, given as Z0) in the goal's frame.
    ``coordinates="z"`` integrates in chained coordinates (Z, u) where T1 inverts in closed
    form (``X_Z_BLOCKS``; faster, the same trajectory up to rounding), then recovers q, v.
    """
    sim = metadata["simulation"]
    try:
        T = float(sim["T"] if T is None else T)
        dt = float(sim["dt"] if dt is None else dt)
    except (TypeError, ValueError):
        raise ValueError(f"{_NAME}: T and dt must be numbers, got T={T!r}, dt={dt!r}") from None
    seed = int(sim["seed"] if seed is None else seed)
    N = _steps(T, dt, MAX_BYTES if max_bytes is None else max_bytes)
    if abs(N * dt - T) > 1e-9 * T:
        warnings.warn(f"{_NAME}: T = {T:g} is not a multiple of dt = {dt:g}: simulating "
                      f"T = {N * dt:.12g} ({N} steps)", stacklevel=_outside())
    pv = params(p, **(goal_params(goal) if goal is not None else {}))
    _warn_step(dt, sampled)
    q0 = _initial_q(q0, Z0, pv)
    v0 = np.zeros(N_V) if v0 is None else _vec(v0, N_V, "v0")
    th = THETA_TRUE if theta is None else _vec(theta, N_PHYS, "theta")
    th0 = None if theta_hat0 is None else theta_hat0_vector(theta_hat0)
    W = disturbance_signal(N, dt, seed, disturbance)
    x0 = initial_state(q0, v0, theta_hat=th0)
    th = np.array(th, dtype=float)
    if coordinates == "q":
        X, Y = _run_loop("", x0, N, dt, W, th, pv, sampled, metadata["state_names"])
    elif coordinates == "z" and X_Z_BLOCKS:
        X, Y = _run_loop("_z", _to_xz(x0, pv), N, dt, W, th, pv, sampled,
                         [nm for b in metadata["state_layout"]["x_z"] for nm in b["names"]])
    else:
        raise ValueError(f"{_NAME}: coordinates must be 'q'" + (" or 'z'" if X_Z_BLOCKS else
                         " (no closed loop in chained coordinates: T1 has no closed-form "
                         "inverse)") + f", got {coordinates!r}")
    return SimResult(**_trajectories(np.arange(N + 1) * dt, X, Y), disturbance=W, theta=th,
                     p=pv, sampled=bool(sampled), model=_NAME)


def _to_xz(x: np.ndarray, pv: np.ndarray) -> np.ndarray:
    """x = [q, v, states…] → [Z, u, states…] (the loop in chained coordinates)."""
    q, v = x[X_BLOCKS["q"]], x[X_BLOCKS["v"]]
    out = np.empty(x.size)
    out[X_Z_BLOCKS["Z"]] = np.asarray(functions["Z"](q=q, p=pv)["Z"], dtype=float).ravel()
    out[X_Z_BLOCKS["u"]] = np.asarray(functions["u"](q=q, v=v, p=pv)["u"], dtype=float).ravel()
    for s in CONTROLLER_STATES:
        out[X_Z_BLOCKS[s]] = x[X_BLOCKS[s]]
    return out


def _run_loop(suffix: str, x0: np.ndarray, N: int, dt: float, W: np.ndarray, th: np.ndarray,
              pv: np.ndarray, sampled: bool, names: Sequence[str]
              ) -> tuple[np.ndarray, np.ndarray]:
    """The trajectory X = [q, v, states…] (N + 1 rows) and outputs Y of
    ``sim_chunk{suffix}`` from x0; the loop in chained coordinates (suffix ``_z``) runs
    its own state XZ and returns X from its ``xq`` output."""
    K = metadata["chunk"]
    padded = -(-N // K) * K
    Wp = np.zeros((padded, _N_W))
    Wp[:N] = W
    X = np.empty((padded + 1, x0.size))
    Y = np.empty((padded + 1, NY))
    XQ = np.empty((padded + 1, NX)) if suffix else X
    X[0] = x0
    tk = np.arange(padded + 1) * dt
    key = ("sim_chunk_sampled" if sampled else "sim_chunk") + suffix
    run = Bound(functions[key], key, theta=th, p=pv.copy(), h=np.array([dt]))

    # the buffers point straight into the trajectory arrays, chunk by chunk: no copies
    # (CasADi's column-major nx x K is numpy's row-major K x nx, and the rows are contiguous)
    def chunk(c: int) -> dict[str, np.ndarray]:
        sl = slice(c * K, (c + 1) * K)
        out = {"x": X[c * K], "t": tk[sl], "w": Wp[sl], "x_next": X[c * K + 1:(c + 1) * K + 1],
               "y": Y[sl]}
        if suffix:
            out["xq"] = XQ[sl]
        return out

    for c, valid, bad in run_chunks(run, N, chunk):
        if bad:
            i = int(np.argmax(blown_up(X[c * K + 1:c * K + 1 + valid, None])))
            raise SimulationError(_divergence(tk[c * K + i + 1], X[c * K + i + 1], dt, sampled,
                                              names))
    last = _outputs(functions["sim_step" + suffix], x=X[N], t=tk[N], w=np.zeros(_N_W),
                    theta=th, p=pv, h=0.0)
    Y[N] = last["y"].reshape(-1)
    if suffix:
        XQ[N] = last["xq"].reshape(-1)
    return XQ[:N + 1], Y[:N + 1]


__all__ = ["disturbance_signal", "simulate"]
