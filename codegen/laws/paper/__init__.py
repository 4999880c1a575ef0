"""The paper's adaptive robust sliding-mode law (23)-(33) with Ψ (14) and its gains.

- :mod:`~codegen.laws.paper.zform`: Z = Ψ X (14) and Ż (20);
- :mod:`~codegen.laws.paper.gains`: the runtime parameters, h of Remark 3.1, the switch;
- :mod:`~codegen.laws.paper.law`: u_d, e_u, u_r, s, B3⁺, θ̂̇, V2 as sympy pieces;
- :mod:`~codegen.laws.paper.program`: those pieces as a :class:`LawDesign`.
"""

from codegen.laws.paper.gains import Gains
from codegen.laws.paper.law import ControlLaw, control_law
from codegen.laws.paper.program import design, design_from
from codegen.laws.paper.zform import ZForm, psi_matrix, z_form

__all__ = ["ControlLaw", "Gains", "ZForm", "control_law", "design", "design_from",
           "psi_matrix", "z_form"]
