"""The plant of a generated package for your own integrator: the same file in every package.

nhcodegen copies this module verbatim into each package as ``_plant.py``. ``Plant.rhs``
evaluates the reduced dynamics (6)-(7), q̇ = S(q) v and M1 v̇ = B1 τ − C1 v − G1 − d, through
the buffer interface of the compiled ``plant`` function with every argument bound once,
like ``Controller.step``: a call from ``scipy.integrate.solve_ivp`` or a co-simulation
costs about as much as the arithmetic, not casadi's argument conversion. ``Plant.rk4`` is
one call of the compiled ``plant_rk4`` (one classical RK4 step, four ``plant``
evaluations in C), bound the same way. θ is taken by name or as a vector and checked
against the physical region (``_named.theta_vector``). Needs only numpy and casadi.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._named import PHYSICAL_NAMES, theta_vector
from ._runtime import (
    _NAME,
    N_Q,
    N_TAU,
    N_V,
    P_NAMES,
    Bound,
    _vec,
    _view,
    functions,
    params,
)

_ARRAY = np.ndarray
_TEXT = (str, bytes, bytearray, np.str_, np.bytes_)


class Plant:
    """q̇ = S v and M1 v̇ = B1 τ − C1 v − G1 − d (eqs. 6-7) at the physical parameters θ.

    Parameters
    ----------
    p : dict or array_like, optional
        The runtime parameters (only the known constants matter here), checked like
        ``params()``.
    theta : dict or array_like, optional
        The physical parameters: None the spec's true values, a dict by name
        (``PHYSICAL_NAMES``; a name left out keeps its true value) or a vector; each
        finite and positive (a negative mass is a ValueError naming it).

    Notes
    -----
    ``rhs(q, v, tau, d=None)`` returns (q̇, v̇) as new arrays; ``d`` is the disturbance
    τ_d1 in the velocity coordinates (None: 0); ``rk4(q, v, tau, h, d=None)`` is one RK4
    step of ``h`` with τ and d held. ``p`` and ``theta`` may be assigned (``theta`` by
    name too); ``p_named`` and ``theta_named`` are the same values by name.
    """

    __slots__ = ("_p", "_theta", "_q", "_v", "_tau", "_d", "_qdot", "_vdot", "_qm", "_vm",
                 "_taum", "_dm", "_run", "_bound", "_d_set", "_h", "_qn", "_vn", "_step", "_bound_rk4")

    def __init__(self, p: Any = None, theta: Any = None) -> None:
        self._p = params(p)
        self._theta = theta_vector(theta)
        self._q, self._v = np.zeros(N_Q), np.zeros(N_V)
        self._tau, self._d = np.zeros(N_TAU), np.zeros(N_V)
        self._qdot, self._vdot = np.zeros(N_Q), np.zeros(N_V)
        self._bound = Bound(functions["plant"], "plant", q=self._q, v=self._v, tau=self._tau,
                            d=self._d, theta=self._theta, p=self._p, qdot=self._qdot,
                            vdot=self._vdot)
        self._run = self._bound.run
        # one RK4 step in one compiled call, on the same input arrays
        self._h, self._qn, self._vn = np.zeros(1), np.zeros(N_Q), np.zeros(N_V)
        self._bound_rk4 = Bound(functions["plant_rk4"], "plant_rk4", q=self._q, v=self._v,
                                tau=self._tau, d=self._d, theta=self._theta, p=self._p,
                                h=self._h, q_next=self._qn, v_next=self._vn)
        self._step = self._bound_rk4.run  # the Bound keeps the buffer and its arrays alive
        self._qm, self._vm, self._taum, self._dm = (
            _view(a) for a in (self._q, self._v, self._tau, self._d))
        self._d_set = False

    def __repr__(self) -> str:
        theta = ", ".join(f"{k}={v:g}" for k, v in self.theta_named.items())
        return f"Plant({_NAME}, theta={{{theta}}})"

    @property
    def p(self) -> np.ndarray:
        return self._p.copy()

    @p.setter
    def p(self, value: Any) -> None:
        self._p[:] = params(value)

    @property
    def p_named(self) -> dict[str, float]:
        """The runtime parameters by name (``P_NAMES``)."""
        return dict(zip(P_NAMES, self._p.tolist(), strict=True))

    @property
    def theta(self) -> np.ndarray:
        return self._theta.copy()

    @theta.setter
    def theta(self, value: Any) -> None:
        self._theta[:] = theta_vector(value)

    @property
    def theta_named(self) -> dict[str, float]:
        """The physical parameters θ by name (``PHYSICAL_NAMES``)."""
        return dict(zip(PHYSICAL_NAMES, self._theta.tolist(), strict=True))

    def rhs(self, q: Any, v: Any, tau: Any, d: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """The reduced dynamics (6)-(7) at one point.

        Parameters
        ----------
        q, v : array_like
            The configuration (``N_Q``) and the velocities (``N_V``).
        tau : array_like
            The actuator torques (``N_TAU``).
        d : array_like, optional
            The disturbance τ_d1 in the velocity coordinates (None: 0).

        Returns
        -------
        tuple of numpy.ndarray
            (q̇, v̇), new arrays.
        """
        self._load(q, v, tau, d)
        self._run()
        return self._qdot.copy(), self._vdot.copy()

    def _load(self, q: Any, v: Any, tau: Any, d: Any) -> None:
        """Copy the inputs into the bound arrays, checked (the fast path for float64)."""
        try:
            if type(q) is _ARRAY and type(v) is _ARRAY and type(tau) is _ARRAY:
                self._qm[:] = q  # float64 vectors of the right size: the buffer protocol
                self._vm[:] = v
                self._taum[:] = tau
            else:
                self._convert(q, v, tau)
            if d is not None:
                self._dm[:] = d if type(d) is _ARRAY else _vec(d, N_V, "d")
                self._d_set = True
            elif self._d_set:
                self._d[:] = 0.0
                self._d_set = False
        except (TypeError, ValueError):
            self._convert(q, v, tau)
            if d is not None:
                self._d[:] = _vec(d, N_V, "d")
                self._d_set = True

    def rk4(self, q: Any, v: Any, tau: Any, h: float, d: Any = None
            ) -> tuple[np.ndarray, np.ndarray]:
        """One classical RK4 step of ``h``, τ and d held over the step (what
        ``simulate(sampled=True)`` does per step), in one compiled call (``plant_rk4``).

        Parameters
        ----------
        q, v, tau, d : array_like
            As for :meth:`rhs`.
        h : float
            The step in seconds, finite.

        Returns
        -------
        tuple of numpy.ndarray
            (q, v) at the end of the step, new arrays.
        """
        if type(h) is not float:
            try:
                h = float(h)
            except (TypeError, ValueError):
                raise ValueError(f"{_NAME}: rk4 needs a step h in seconds, got {h!r}") from None
        if not -1e300 < h < 1e300:  # NaN fails too
            raise ValueError(f"{_NAME}: rk4 needs a finite step h, got {h!r}")
        self._load(q, v, tau, d)
        self._h[0] = h
        self._step()
        return self._qn.copy(), self._vn.copy()

    def _convert(self, q: Any, v: Any, tau: Any) -> None:
        try:
            if any(isinstance(a, _TEXT) for a in (q, v, tau)) or (len(q), len(v), len(tau)) != (
                    N_Q, N_V, N_TAU):
                raise ValueError
            self._q[:] = q
            self._v[:] = v
            self._tau[:] = tau
        except (TypeError, ValueError):
            raise ValueError(f"{_NAME}: rhs needs q with {N_Q}, v with {N_V} and tau with "
                             f"{N_TAU} numbers, got q={q!r}, v={v!r}, tau={tau!r}") from None


__all__ = ["Plant"]
