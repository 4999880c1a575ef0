"""The validated spec as frozen records: what the later stages read (eqs. 1-2, 22-33).

:func:`codegen.spec.reader.parse_spec` builds these from a TOML tree; every symbolic entry
is already a sympy object, every number a finite float. The records hold no logic beyond
the sizes n, r, m derived from them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

__all__ = [
    "ADAPTATION",
    "DEFAULT_LATERAL_ACCELERATION",
    "DEFAULT_SPEED",
    "HEAT_KINDS",
    "KINEMATIC",
    "SWITCHING",
    "ChainedSpec",
    "ControllerSpec",
    "HeatSpec",
    "HomogeneousSpec",
    "Limits",
    "ModelSpec",
    "Planar",
    "SimulationSpec",
    "UnknownParam",
]

#: heat functions h(Z2, t) of Remark 3.1
HEAT_KINDS = ("norm2_sin", "sin_sum", "tanh_sum")
#: switching functions of the sliding law (sign as in the paper, sat/tanh boundary layers)
SWITCHING = ("sign", "sat", "tanh")
#: adaptation laws for θ̂ (the paper's plain gradient law, σ-modification, projection)
ADAPTATION = ("plain", "sigma", "projection")
#: the older ``[controller] kinematic`` values (deprecated: ``law = "homogeneous"``)
KINEMATIC = ("paper", "homogeneous")


@dataclass(frozen=True)
class UnknownParam:
    """An unknown inertia parameter (an entry of θ before lumping, eq. 22)."""

    symbol: sp.Symbol
    true: float
    estimate: float
    lower: float | None = None
    upper: float | None = None


@dataclass(frozen=True)
class Planar:
    """The planar symmetry a spec declares (``[coordinates] position``, ``headings``).

    A rigid motion of the plane (rotation by α, translation) maps every ``positions`` pair
    like a point and adds α to every heading; the other coordinates (steering, joint
    angles) stay. The goal frame of a controller is such a motion.
    """

    positions: tuple[tuple[sp.Symbol, sp.Symbol], ...]
    headings: tuple[sp.Symbol, ...]


@dataclass(frozen=True)
class ChainedSpec:
    """Optional chained-form data: ``h1, h2`` for the construction (10), or ``T1`` (+ T2)."""

    h1: sp.Expr | None = None
    h2: sp.Expr | None = None
    T1: sp.Matrix | None = None
    T2: sp.Matrix | None = None
    chains: tuple[tuple[int, ...], ...] | None = None

    @property
    def kind(self) -> str:
        """``"T1"`` (a given transform), ``"h"`` (construction (10)) or ``"none"`` (search)."""
        if self.T1 is not None:
            return "T1"
        if self.h1 is not None:
            return "h"
        return "none"


@dataclass(frozen=True)
class HeatSpec:
    """Heat function h(Z2, t) of Remark 3.1."""

    kind: str = "norm2_sin"
    a: tuple[float, ...] = ()
    b: tuple[float, ...] = ()
    beta: tuple[float, ...] = ()


@dataclass(frozen=True)
class HomogeneousSpec:
    """Gains of the homogeneous kinematic law (:mod:`codegen.laws.homogeneous`); None takes
    the measured default for the chain lengths (``default_gains`` there). TOML keys: k, a,
    omega, eps, delta, lambda, U."""

    k: float | None = None
    a: float | None = None
    omega: float | None = None
    eps: float | None = None
    delta: float | None = None
    lam: float | None = None
    U: float | None = None


@dataclass(frozen=True)
class ControllerSpec:
    """Gains of the adaptive sliding-mode law (23)-(33) and the options beyond the paper."""

    k_u: tuple[float, ...]
    rho: tuple[tuple[float, ...], ...]
    c: float
    tau_max: float
    Lambda: tuple[tuple[float, ...], ...]
    Gamma: tuple[tuple[float, ...], ...]
    Gamma_scalar: bool = False
    heat: HeatSpec = field(default_factory=HeatSpec)
    switching: str = "sign"
    phi: float = 0.05
    adaptation: str = "plain"
    sigma: float = 0.0
    #: |τ_i| ≤ tau_limit[i] (saturation with anti-windup); empty: no limit
    tau_limit: tuple[float, ...] = ()
    #: "homogeneous" for the homogeneous law, else "paper" (the older second axis
    #: ``kinematic``; kept for the metadata): the law is ``law``
    kinematic: str = "paper"
    homogeneous: HomogeneousSpec = field(default_factory=HomogeneousSpec)
    #: the control law: a name registered in ``nhcodegen.laws`` (codegen.laws.registry)
    law: str = "paper"
    #: what the law's own reader made of its table ``[controller.NAME]`` (None: nothing)
    law_options: object = None


#: μ g with μ = 0.5 (rubber on a dry floor, conservatively) and g = 9.81 m/s²
DEFAULT_LATERAL_ACCELERATION = 0.5 * 9.81
#: the default speed bound of the position points [m/s]
DEFAULT_SPEED = 1.0


@dataclass(frozen=True)
class Limits:
    """``[limits]`` (:mod:`codegen.spec.limits`): bounds of a planned motion, all positive
    and finite.

    ``coordinates``: (name, bound) of |q_i| (non-heading coordinates); ``relative``: (name,
    previous heading, bound) of |previous − name|; ``velocities``: (name, bound) of |v_i|;
    ``speed`` and ``lateral_acceleration`` of the position points.
    """

    coordinates: tuple[tuple[str, float], ...] = ()
    relative: tuple[tuple[str, str, float], ...] = ()
    velocities: tuple[tuple[str, float], ...] = ()
    speed: float = DEFAULT_SPEED
    lateral_acceleration: float = DEFAULT_LATERAL_ACCELERATION

    def as_metadata(self) -> dict:
        """The ``limits`` entry of metadata.json."""
        return {"coordinates": {k: b for k, b in self.coordinates},
                "relative": [[k, prev, b] for k, prev, b in self.relative],
                "velocities": {k: b for k, b in self.velocities},
                "speed": self.speed, "lateral_acceleration": self.lateral_acceleration}


@dataclass(frozen=True)
class SimulationSpec:
    """The default simulation case (NOTES item 8 for the unicycle)."""

    q0: tuple[float, ...] | None
    Z0: tuple[float, ...] | None
    v0: tuple[float, ...] | None
    T: float = 30.0
    dt: float = 1e-3
    disturbance: float = 0.1
    hold: float = 0.01
    seed: int = 0


@dataclass(frozen=True)
class ModelSpec:
    """A validated model spec: everything symbolic is a sympy object."""

    name: str
    source: str
    sha256: str
    summary: str
    q: tuple[sp.Symbol, ...]
    angles: tuple[sp.Symbol, ...]
    qdot: tuple[sp.Symbol, ...]
    inputs: tuple[str, ...]
    unknown: tuple[UnknownParam, ...]
    known: tuple[tuple[sp.Symbol, float], ...]
    M: sp.Matrix
    C: sp.Matrix | None
    G: sp.Matrix
    B: sp.Matrix
    J: sp.Matrix | None
    S: sp.Matrix | None
    chained: ChainedSpec
    controller: ControllerSpec
    simulation: SimulationSpec
    planar: Planar | None = None
    #: units of q and of τ, one per name (``[coordinates] units``, ``[inputs] units``; SI
    #: defaults filled in by the reader, see :mod:`codegen.spec.units`); empty: the defaults
    coordinate_units: tuple[str, ...] = ()
    input_units: tuple[str, ...] = ()
    #: ``[limits]``: the bounds a planned motion keeps (defaults without the table)
    limits: Limits = field(default_factory=Limits)

    @property
    def n(self) -> int:
        """Number of generalised coordinates q (eq. 1)."""
        return len(self.q)

    @property
    def r(self) -> int:
        """Number of actuator inputs τ (columns of B)."""
        return len(self.inputs)

    @property
    def m(self) -> int:
        """Number of velocity inputs v: columns of S (eq. 4), or n minus the rows of J."""
        if self.S is not None:
            return self.S.cols
        assert self.J is not None
        return self.n - self.J.rows

    @property
    def units(self) -> dict[str, list[str]]:
        """Units of the coordinates and of the inputs (the SI defaults where none given)."""
        from codegen.spec.units import default_units

        q_def, in_def = default_units([s.name for s in self.q],
                                      [s.name for s in self.angles], self.r)
        return {"coordinates": list(self.coordinate_units or q_def),
                "inputs": list(self.input_units or in_def)}

    @property
    def theta_physical(self) -> tuple[sp.Symbol, ...]:
        """The unknown parameters before lumping (the entries of θ, eq. 22)."""
        return tuple(p.symbol for p in self.unknown)
