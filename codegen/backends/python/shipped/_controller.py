"""The controller loop of a generated package: the same file in every package.

nhcodegen copies this module verbatim into each package as ``_controller.py``; it runs the
package's fused compiled ``step`` (see ``_runtime.py``) through CasADi's buffer interface.
Besides τ, each step leaves the monitored values of the same evaluation (Z, u_d, s, V2,
the saturation flag) in bound buffers, read through ``Controller.last``. Needs only numpy
and casadi.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ._runtime import (
    _NAME,
    CATALOGUE,
    CONTROLLER_STATES,
    GOAL,
    INITIAL,
    N_Q,
    N_TAU,
    N_V,
    P_NAMES,
    STEP_BAD_DT,
    STEP_BAD_INPUT,
    THETA_HAT0,
    THETA_TRUE,
    Bound,
    _vec,
    _view,
    functions,
    goal_params,
    metadata,
    params,
    port,
    theta_hat0_vector,
)

_ARRAY = np.ndarray
_TEXT_TYPES = (str, bytes, bytearray)
_TEXT = frozenset((*_TEXT_TYPES, np.str_, np.bytes_))  # exact types: a cheap test per step
_STEP_IN = [p["name"] for p in CATALOGUE["step"]["inputs"]]
_STEP_OUT = [p["name"] for p in CATALOGUE["step"]["outputs"]]
#: the step with a reference (a spec with planar symmetry): the step's ports, then the
#: reference's ``x_ref``, ``u_ref``, ``du_ref`` (empty: the package has no ``step_ref``)
_REF_IN = ([p["name"] for p in CATALOGUE["step_ref"]["inputs"]][len(_STEP_IN):]
           if "step_ref" in CATALOGUE else [])
#: the step's monitored outputs, read through ``Controller.last``: its ports after
#: ``status``, as the generator's catalogue declares them (codegen.numeric.catalogue)
MONITORED = tuple(_STEP_OUT[_STEP_OUT.index("status") + 1:])


def _kept(names: Sequence[str]) -> str:
    """"theta_hat and e_w were kept": the end of the refusal of a step."""
    if not names:
        return "the controller state was kept"
    if len(names) == 1:
        return f"{names[0]} was kept"
    return f"{', '.join(names[:-1])} and {names[-1]} were kept"


def _port_size(name: str, outputs: bool) -> int:
    entry = port("step", name, outputs)
    return int(entry["rows"]) * int(entry["cols"])


def _state_buffers() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Two buffers per controller state, sized by the step's catalogue."""
    out = {}
    for s in CONTROLLER_STATES:
        size = _port_size(s, False)
        out[s] = (np.zeros(size), np.zeros(size))
    return out


class Controller:
    """The adaptive robust law (31), (33) as a sampled controller loop.

    ``step(t, q, v, dt)`` evaluates τ at the measured (q, v), then advances the controller
    states (θ̂ and e_w) by one explicit Euler step of length dt. It runs the fused compiled
    function ``step`` through the CasADi buffer interface with every argument bound once
    (by the names of its catalogue entry); the controller states live in two buffer sets
    that swap roles each step, so nothing is copied or allocated per call besides the
    returned τ. A step whose τ or next state is not finite (or whose input is not) raises
    ValueError and leaves the states as they were.

    ``p`` and ``theta_hat0`` may be assigned: ``p`` is checked like ``params()`` (a dict
    starts from the defaults, the goal stays unless the dict names its entries) and copied
    into the bound buffer, so it holds from the next step on; ``theta_hat0`` is checked
    and used by the next ``reset()``. ``goal`` (a dict by coordinate name, or (x, y,
    heading); only for a spec with planar symmetry) moves the target pose; it may be
    assigned between steps. ``last`` holds the monitored values of the last step.

    ``reference`` (a spec with planar symmetry): an object with ``reference(t) -> (goal,
    x_ref, u_ref, du_ref)``, the frame pose (x, y, heading) that the chained reference
    X_r (n), its inputs w_r (m) and ẇ_r (m) are expressed in. With one, each step sets the
    goal entries of p to that pose (when it changed) and runs the tracking step
    ``step_ref``; without (None, the default), the step is exactly the spec's law. It may
    be assigned between steps.
    """

    __slots__ = ("_p", "_theta_hat0", "_t", "_q", "_v", "_dt", "_tau", "_status", "_states",
                 "_evals", "_qm", "_vm", "_tm", "_dtm", "_stm", "_cur", "_run", "_run_next",
                 "_mon", "last", "_reference", "_ref", "_evals_ref", "_goal_ref")

    def __init__(self, p: Any = None, theta_hat0: Any = None, goal: Any = None,
                 reference: Any = None) -> None:
        self._p = params(p, **(goal_params(goal) if goal is not None else {}))
        self.theta_hat0 = theta_hat0
        self._t = np.zeros(1)
        self._q = np.zeros(N_Q)
        self._v = np.zeros(N_V)
        self._dt = np.zeros(1)
        self._tau = np.zeros(N_TAU)
        self._status = np.zeros(1)
        self._states = _state_buffers()
        # per buffer set, like the states: a refused step leaves the last good values
        self._mon = [{k: np.zeros(_port_size(k, True)) for k in MONITORED if k in _STEP_OUT}
                     for _ in (0, 1)]
        self._evals: list[Bound] = []
        plain = {"t": self._t, "q": self._q, "v": self._v, "p": self._p, "dt": self._dt,
                 "tau": self._tau, "status": self._status}
        for k in (0, 1):  # set k reads the states from buffer k, writes them to 1 - k
            arrays = {**plain, **self._mon[k], **{s: pair[k] for s, pair in self._states.items()},
                      **{f"{s}_next": pair[1 - k] for s, pair in self._states.items()}}
            missing = [nm for nm in _STEP_IN + _STEP_OUT if nm not in arrays]
            if missing:
                raise ImportError(f"{_NAME}: the compiled step has ports {missing} that the "
                                  "runtime does not know; regenerate the package")
            self._evals.append(Bound(functions["step"], "step", **arrays))
        self._ref = {nm: np.zeros(int(port("step_ref", nm)["rows"])) for nm in _REF_IN}
        self._evals_ref = [Bound(functions["step_ref"], "step_ref", **ev.arrays, **self._ref)
                           for ev in self._evals] if _REF_IN else []
        self._goal_ref: tuple[float, ...] | None = None
        self.reference = reference
        # q, v, t, dt, status through memoryviews: cheaper per call than numpy assignment
        self._qm, self._vm, self._tm, self._dtm, self._stm = (
            _view(a) for a in (self._q, self._v, self._t, self._dt, self._status))
        self.last = Last(self)
        self.reset()

    @property
    def p(self) -> np.ndarray:
        """The runtime parameters (a copy); assign to change them (checked, in place)."""
        return self._p.copy()

    @p.setter
    def p(self, value: Any) -> None:
        new = params(value)
        if GOAL is not None and not (isinstance(value, dict) and set(value) & set(GOAL["p_names"])
                                     ) and (value is None or isinstance(value, dict)):
            for nm in GOAL["p_names"]:  # a dict that does not name the goal keeps it
                new[P_NAMES.index(nm)] = self._p[P_NAMES.index(nm)]
        self._p[:] = new  # the compiled step reads this very buffer

    @property
    def p_named(self) -> dict[str, float]:
        """The runtime parameters by name (``P_NAMES``); ``p`` is the same as an array."""
        return dict(zip(P_NAMES, self._p.tolist(), strict=True))

    def __repr__(self) -> str:
        est = ", ".join(f"{k}={v:.6g}" for k, v in zip(
            metadata["theta_names"], self.theta_hat.tolist(), strict=False))
        goal = self.goal
        where = "" if goal is None else \
            ", goal={" + ", ".join(f"{k}={v:g}" for k, v in goal.items()) + "}"
        return f"Controller({_NAME}, theta_hat={{{est}}}{where})"

    @property
    def goal(self) -> dict[str, float] | None:
        """The goal pose by coordinate name (None for a spec without planar symmetry)."""
        if GOAL is None:
            return None
        return {k: float(self._p[P_NAMES.index(nm)])
                for k, nm in zip(GOAL["keys"], GOAL["p_names"], strict=True)}

    @goal.setter
    def goal(self, value: Any) -> None:
        for nm, val in goal_params(value).items():
            self._p[P_NAMES.index(nm)] = val

    @property
    def reference(self) -> Any:
        """The reference the steps track (None: the spec's law alone)."""
        return self._reference

    @reference.setter
    def reference(self, value: Any) -> None:
        if value is not None:
            if not _REF_IN:
                raise ValueError(f"{_NAME}: references need the spec's planar symmetry "
                                 "([coordinates] position and headings) and a law on the "
                                 "dynamic layer; this package has no step_ref")
            if not callable(getattr(value, "reference", None)):
                raise ValueError(f"{_NAME}: a reference needs a method reference(t) -> "
                                 f"(goal, x_ref, u_ref, du_ref), got {type(value).__name__}")
        self._reference = value
        self._goal_ref = None

    def _set_reference(self, t: Any) -> None:
        """The reference at t into the step_ref buffers; its frame pose into p's goal."""
        try:
            goal, *parts = self._reference.reference(t)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{_NAME}: reference(t) must give (goal, x_ref, u_ref, "
                             f"du_ref): {exc}") from None
        if len(parts) != len(_REF_IN):
            raise ValueError(f"{_NAME}: reference(t) must give (goal, x_ref, u_ref, du_ref), "
                             f"got {len(parts) + 1} values")
        key = tuple(float(g) for g in np.asarray(goal, dtype=float).reshape(-1))
        if key != self._goal_ref:  # p's goal entries only when the frame moved
            self.goal = goal
            self._goal_ref = key
        for nm, val in zip(_REF_IN, parts, strict=True):
            arr = np.asarray(val, dtype=float).reshape(-1)
            if arr.shape != self._ref[nm].shape:
                raise ValueError(f"{_NAME}: reference {nm} must have {self._ref[nm].size} "
                                 f"entries, got {arr.size}")
            self._ref[nm][:] = arr  # not finite: the step's status STEP_BAD_INPUT

    @property
    def theta_hat0(self) -> np.ndarray:
        """θ̂(0) of ``reset()`` (a copy); assign to change it (checked)."""
        return self._theta_hat0.copy()

    @theta_hat0.setter
    def theta_hat0(self, value: Any) -> None:
        self._theta_hat0 = (THETA_HAT0.copy() if value is None
                            else theta_hat0_vector(value))

    def reset(self) -> None:
        """Back to θ̂(0) and the other states' start values (e_w(0) = 0)."""
        self._cur = 0
        self._run, self._run_next = self._evals[0].run, self._evals[1].run
        for s, pair in self._states.items():
            pair[0][:] = self._theta_hat0 if s == "theta_hat" else INITIAL[s]
        for mon in self._mon:
            for a in mon.values():
                a[:] = 0.0

    def state(self, name: str | None = None) -> Any:
        """The current value of the controller state ``name`` (a copy); without a name,
        every state by name (what ``set_state`` takes back: a snapshot to save)."""
        if name is None:
            return {s: pair[self._cur].copy() for s, pair in self._states.items()}
        return self._states[name][self._cur].copy()

    def set_state(self, states: Any) -> None:
        """Restore controller states from a dict by name (``state()``'s snapshot; states not
        named keep their values), checked for size and finiteness."""
        if not isinstance(states, dict):
            raise ValueError(f"{_NAME}: set_state needs a dict of states by name "
                             f"({', '.join(self._states)}), got {type(states).__name__}")
        unknown = [k for k in states if k not in self._states]
        if unknown:
            raise ValueError(f"{_NAME}: no controller state {unknown[0]!r}; states: "
                             f"{', '.join(self._states)}")
        vals = {k: _vec(v, self._states[k][0].size, k) for k, v in states.items()}
        for k, v in vals.items():
            self._states[k][self._cur][:] = v

    @property
    def theta_hat(self) -> np.ndarray:
        return self.state("theta_hat")

    @property
    def e_w(self) -> np.ndarray:
        return self.state("e_w")

    def step(self, t: float, q: Any, v: Any, dt: float) -> np.ndarray:
        """τ for the measured state; advances θ̂ and e_w by dt (> 0)."""
        try:
            if type(q) is _ARRAY and type(v) is _ARRAY:
                self._qm[:] = q  # float64 vectors of the right size: the buffer protocol
                self._vm[:] = v
            elif type(q) in _TEXT or type(v) in _TEXT or len(q) != N_Q or len(v) != N_V:
                raise ValueError  # a string would be read digit by digit
            else:
                self._q[:] = q
                self._v[:] = v
            self._tm[0] = t
            self._dtm[0] = dt
        except (TypeError, ValueError):  # another dtype or shape, or a refusal
            self._convert(t, q, v, dt)
        if self._reference is None:
            self._run()
        else:  # the tracking step, on the same buffers (its set of this _cur)
            self._set_reference(t)
            self._evals_ref[self._cur].run()
        if self._stm[0]:  # not STEP_OK: the swap below does not happen, the state is kept
            raise ValueError(self._refusal(t, dt))
        self._cur = 1 - self._cur
        self._run, self._run_next = self._run_next, self._run
        return self._tau.copy()

    def _convert(self, t: Any, q: Any, v: Any, dt: Any) -> None:
        try:
            if (isinstance(q, _TEXT_TYPES) or isinstance(v, _TEXT_TYPES) or len(q) != N_Q
                    or len(v) != N_V):
                raise ValueError
            self._q[:] = q
            self._v[:] = v
            self._tm[0] = t
            self._dtm[0] = dt
        except (TypeError, ValueError):
            raise ValueError(f"{_NAME}: step needs numbers t and dt, q with {N_Q} and v with "
                             f"{N_V} numbers, got t={t!r}, q={q!r}, v={v!r}, dt={dt!r}") from None

    def _refusal(self, t: Any, dt: Any) -> str:
        status = self._stm[0]
        where = f"t={t}, q={self._q.tolist()}, v={self._v.tolist()}, dt={dt}"
        if status == STEP_BAD_INPUT:
            if self._reference is not None:
                where += f", reference {({k: a.tolist() for k, a in self._ref.items()})}"
            return f"{_NAME}: step got a non-finite input: {where}"
        if status == STEP_BAD_DT:
            return f"{_NAME}: step needs dt > 0, got dt={dt!r}"
        return (f"{_NAME}: step gave a non-finite tau or next state at {where} "
                f"(tau = {self._tau.tolist()}); {_kept(CONTROLLER_STATES)}")




class Last:
    """The monitored values of a controller's last accepted step (copies, made when read;
    zeros before the first step and after ``reset()``).

    ``Z``, ``u_d``, ``s``, ``V2`` and ``saturated`` are outputs of the step itself; ``V``
    (eq. 40, which needs the physical θ: the spec's true values unless ``theta`` is given)
    is evaluated when asked for, from the inputs of the last call.
    """

    __slots__ = ("_ctl",)

    def __init__(self, ctl: Controller) -> None:
        self._ctl = ctl

    def _mon(self) -> dict[str, np.ndarray]:
        c = self._ctl
        return c._mon[1 - c._cur]  # the set of the last accepted step (see Controller)

    def _get(self, key: str) -> np.ndarray:
        return self._mon()[key].copy()

    @property
    def Z(self) -> np.ndarray:
        return self._get("Z")

    @property
    def u_d(self) -> np.ndarray:
        return self._get("u_d")

    @property
    def s(self) -> np.ndarray:
        return self._get("s")

    @property
    def V2(self) -> float:
        return float(self._mon()["V2"][0])

    @property
    def saturated(self) -> bool:
        return bool(self._mon()["saturated"][0])

    def V(self, theta: Any = None) -> float:
        """V (40) at the last step's (t, q, v) and controller state before it."""
        c = self._ctl
        before = {s: pair[1 - c._cur] for s, pair in c._states.items()}
        th = THETA_TRUE if theta is None else _vec(theta, THETA_TRUE.size, "theta")
        out = functions["V"](t=c._t[0], q=c._q, v=c._v, theta=th, p=c._p, **before)
        return float(np.asarray(out["V"]).reshape(-1)[0])

    def as_dict(self) -> dict[str, Any]:
        """Every monitored value of the step by name (without V)."""
        return {"Z": self.Z, "u_d": self.u_d, "s": self.s, "V2": self.V2,
                "saturated": self.saturated}

    def __repr__(self) -> str:
        return f"Last({self.as_dict()!r})"


__all__ = ["Controller", "Last"]
