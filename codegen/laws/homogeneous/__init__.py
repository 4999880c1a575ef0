"""The homogeneous law: the ρ-exponential kinematic law of :mod:`~codegen.laws.homogeneous.ud`
in the dynamic layer (:mod:`codegen.laws.dynamic`), ``[controller] law = "homogeneous"``.

Its gains come from ``[controller.homogeneous]`` (k, a, omega, eps, delta, lambda, U; an
absent key takes the measured default for the chain lengths) as the entries ``hom_<key>``
of p, after the dynamic layer's. The paper's k_u and heat gains keep their entries of p
(unused by this u_d), so p has the layout it had as ``kinematic = "homogeneous"``.
"""

from __future__ import annotations

from typing import Any

import sympy as sp

from codegen.laws.design import LawDesign
from codegen.laws.dynamic import ControlLaw, Kinematic, KinematicInput, KinematicPart, dynamic_law
from codegen.laws.dynamic_program import design_from
from codegen.laws.homogeneous.ud import (
    KEYS,
    RHO_POWER_MIN,
    HomogeneousGains,
    away_from_target,
    default_gains,
    homogeneous_gains,
    homogeneous_ud,
    rho_power,
    weights,
)
from codegen.laws.paper.gains import heat_gains, k_u_gains
from codegen.laws.registry import LawPlugin
from codegen.laws.zform import ZForm
from codegen.model.derive import Derivation
from codegen.spec.controller import read_homogeneous
from codegen.spec.schema import HomogeneousSpec


def homogeneous_kinematic(options: HomogeneousSpec | None = None) -> Kinematic:
    """The kinematic law with the gains ``options`` (None: every default)."""
    given = options if options is not None else HomogeneousSpec()

    def trailing(d: Derivation, zf: ZForm, add: Any) -> dict[str, Any]:
        out = heat_gains(d, zf, add)  # the paper's entries stay in p (see the docstring)
        out["homogeneous"] = homogeneous_gains(given, tuple(len(c) for c in zf.z_index), add)
        return out

    def ud(inp: KinematicInput) -> KinematicPart:
        sk, g = inp.zform, inp.gains.homogeneous
        X = sk.Psi.inv() * sp.Matrix(inp.zs)  # u_d(X, t) with X = Ψ⁻¹ Z
        return KinematicPart(ud=homogeneous_ud(X, sk.z_index, inp.t, g),
                             away=away_from_target(X, sk.z_index, g))

    return Kinematic(name="homogeneous", ud=ud, leading=k_u_gains, trailing=trailing,
                     smooth_at_target=False)


def control_law(d: Derivation, options: HomogeneousSpec | None = None) -> ControlLaw:
    """The pieces of the law for ``d`` (``options`` None: the spec's
    ``[controller.homogeneous]``)."""
    ct = d.spec.controller
    if options is None and isinstance(ct.law_options, HomogeneousSpec):
        options = ct.law_options  # the spec's [controller.homogeneous]
    return dynamic_law(d, homogeneous_kinematic(options))


def design(d: Derivation, options: HomogeneousSpec | None = None) -> LawDesign:
    """The homogeneous law for the derivation ``d``."""
    return design_from(control_law(d, options), "homogeneous")


#: the registry entry (entry point ``homogeneous`` of ``nhcodegen.laws``)
PLUGIN = LawPlugin(name="homogeneous", design=design, read_spec=read_homogeneous,
                   gains=tuple(f"hom_{k}" for k in KEYS),
                   summary="a rho-exponential homogeneous u_d in the dynamic layer",
                   kinematic=homogeneous_kinematic)

__all__ = ["KEYS", "PLUGIN", "RHO_POWER_MIN", "HomogeneousGains", "away_from_target",
           "control_law", "default_gains", "design", "homogeneous_gains",
           "homogeneous_kinematic", "homogeneous_ud", "read_homogeneous", "rho_power",
           "weights"]
