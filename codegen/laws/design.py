"""What a control law hands to the numeric stage: :class:`LawDesign`.

A law is built from a finished model derivation (which holds no gains) and describes the
controller as a straight-line program: each :class:`Let` binds new symbols to sympy
expressions in the measured q, v, the time t, the runtime parameters p, the controller
states and the symbols of earlier lets. The numeric stage translates the lets in order, so
a subexpression named once is one node in the compiled graph, and it needs to know nothing
about the law beyond this record.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import sympy as sp

from codegen.model.derive import Derivation
from codegen.model.reduction import Check
from codegen.rules import Rule

if TYPE_CHECKING:
    from codegen.laws.goal import GoalFrame


@dataclass(frozen=True)
class Parameter:
    """One entry of the runtime parameter vector p (known constants first, then gains)."""

    name: str
    symbol: sp.Symbol
    default: float


@dataclass(frozen=True)
class ControllerState:
    """A state of the controller, advanced by ``dot`` (symbols bound by the program).

    ``lower``/``upper`` (None: unbounded): every step that advances the state clamps it
    into [lower, upper] entry by entry (±inf: no bound on that side), as the projection of
    θ̂ (33) needs at a finite step (see :func:`codegen.numeric.closed_loop.clamped`)."""

    name: str
    symbols: tuple[sp.Symbol, ...]
    initial: tuple[float, ...]
    names: tuple[str, ...]
    lower: tuple[float, ...] | None = None
    upper: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Let:
    """``symbols := value`` (a column), one line of the controller's program."""

    symbols: tuple[sp.Symbol, ...]
    value: sp.Matrix


@dataclass(frozen=True)
class ChainedLoop:
    """The closed loop in chained coordinates x = [Z, u, controller states…], for a law
    whose program needs q and v only to compute Z and u (T1 inverted in closed form).

    - ``program``: the law's program after the lets that bind Z and u from q, v;
    - ``monitor``: its monitor with M3 in (Z, u);
    - ``Zdot`` (20), and the plant (21) ``M3``, ``C3``, ``G3``, ``B3`` in (Z, u);
    - ``q_of_Z``: q (of the law's frame) in Z; v = ``T2`` u with T2 in q.
    """

    program: tuple[Let, ...]
    monitor: tuple[Let, ...]
    Zdot: sp.Matrix
    M3: sp.Matrix
    C3: sp.Matrix
    G3: sp.Matrix
    B3: sp.Matrix
    q_of_Z: sp.Matrix
    T2: sp.Matrix


@dataclass(frozen=True)
class LawDesign:
    """A control law for one derivation.

    - ``program``: the controller from measured (t, q, v), the states and p; it binds
      ``Z`` and ``u`` (the chained coordinates and inputs, for monitoring), ``tau`` and
      the derivative of every state;
    - ``monitor``: lets that may also use the physical parameters θ, binding ``V``;
    - ``outputs``: names → the symbols that hold them, at least ``Z``, ``u``, ``tau``,
      ``V`` and ``<state>_dot`` for each state;
    - ``smooth``: the law with its discontinuous switch replaced by a boundary layer
      (for linearisation), or None when the law is smooth already.
    """

    kind: str
    derivation: Derivation
    t: sp.Symbol
    parameters: tuple[Parameter, ...]
    states: tuple[ControllerState, ...]
    program: tuple[Let, ...]
    monitor: tuple[Let, ...]
    outputs: dict[str, tuple[sp.Symbol, ...]]
    checks: tuple[Check, ...]
    switching: str
    #: outputs of the ``controller`` function besides τ and the state derivatives
    reported: tuple[str, ...] = ()
    #: the rule book's table on p (:class:`codegen.rules.Rule` rows, set by
    #: :func:`codegen.laws.registry.design_law`): what Python, C and the FMU check
    rules: tuple[Rule, ...] = ()
    smoothing: Callable[[LawDesign], LawDesign] | None = None
    #: the law's own pieces, for display and tests (the paper law: a ``ControlLaw``)
    detail: object = None
    #: the goal frame (:mod:`codegen.laws.goal`): the program sees q in the frame of the
    #: goal pose in p; None for a spec without planar symmetry (the program sees q)
    goal: GoalFrame | None = None
    #: the entries of p that bound |τ_i| (``[controller] tau_limit``): τ is clipped and the
    #: controller states are frozen while it is (empty: no limit)
    tau_limit: tuple[sp.Symbol, ...] = ()
    #: False for a law that is not differentiable at the target (the homogeneous u_d):
    #: the step size is then estimated near the target instead of at it
    smooth_at_target: bool = True
    #: the closed loop in chained coordinates (None: only the loop in q, v)
    chained: ChainedLoop | None = None
    #: runtime inputs of the program besides t, q, v, the states and p (name → symbols,
    #: e.g. the tracking law's ``x_ref``, ``u_ref``, ``du_ref``), bound by the controller
    inputs: tuple[tuple[str, tuple[sp.Symbol, ...]], ...] = ()

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def defaults(self) -> tuple[float, ...]:
        return tuple(p.default for p in self.parameters)

    def parameter(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)

    def bound(self, output: str) -> sp.Matrix:
        """The expression the program binds to the symbols of ``outputs[output]``."""
        syms = self.outputs[output]
        for let in (*self.program, *self.monitor):
            if let.symbols == syms:
                return let.value
        raise KeyError(f"the program binds no let to the output {output!r}")

    def smooth(self) -> LawDesign:
        """The law for linearisation: itself when smooth, else its boundary-layer version."""
        return self if self.smoothing is None else self.smoothing(self)


__all__ = ["ChainedLoop", "ControllerState", "LawDesign", "Let", "Parameter"]
