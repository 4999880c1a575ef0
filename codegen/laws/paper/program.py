"""The paper's law (23)-(33) as a :class:`~codegen.laws.design.LawDesign`, and its plug-in.

The program is the dynamic layer's (:mod:`codegen.laws.dynamic_program`) around u_d (23).
"""

from __future__ import annotations

from typing import Any

from codegen.laws.design import LawDesign
from codegen.laws.dynamic_program import design_from
from codegen.laws.paper.law import PAPER, control_law
from codegen.laws.registry import LawPlugin
from codegen.laws.shared import tau_limits
from codegen.model.derive import Derivation


def design(d: Derivation, options: Any = None) -> LawDesign:
    """The paper's adaptive robust law for the derivation ``d`` (no options of its own:
    its gains are the ``[controller]`` table's)."""
    return design_from(control_law(d), "paper")


#: the registry entry (entry point ``paper`` of ``nhcodegen.laws``)
PLUGIN = LawPlugin(name="paper", design=design, requires=("k_u",),
                   gains=("k_u", "rho_", "c", "Lambda_", "Gamma_", "phi", "sigma",
                          "sliding_scale", "adapt_scale", "heat_"),
                   summary="the paper's adaptive robust sliding-mode law (23)-(33)",
                   kinematic=lambda _options: PAPER)

__all__ = ["PLUGIN", "design", "design_from", "tau_limits"]
