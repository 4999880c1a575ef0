"""Stage 3: the dynamics in the chained input coordinates u (eq. 12)."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen.model.chained import ChainedForm
from codegen.model.reduction import time_derivative
from codegen.symbolic import simp_matrix


@dataclass(frozen=True)
class Transformed:
    """M2 u̇ + C2 u + G2 + τ_d2 = B2 τ, every matrix a function of q (and v for C2)."""

    chained: ChainedForm
    T2dot: sp.Matrix
    M2: sp.Matrix
    C2: sp.Matrix
    G2: sp.Matrix
    B2: sp.Matrix


def transform_dynamics(ch: ChainedForm) -> Transformed:
    """Eq. (12): M2 = T2ᵀM1T2, C2 = T2ᵀ(C1T2 + M1Ṫ2), G2 = T2ᵀG1, B2 = T2ᵀB1.

    Ṫ2 = Σ ∂T2/∂q_i q̇_i with q̇ = S v, so nothing needs T1⁻¹.
    """
    red = ch.reduced
    T2 = ch.T2
    T2dot = simp_matrix(time_derivative(T2, red.q, red.qdot))
    M2 = simp_matrix(T2.T * red.M1 * T2)
    C2 = simp_matrix(T2.T * (red.C1 * T2 + red.M1 * T2dot))
    G2 = simp_matrix(T2.T * red.G1)
    B2 = simp_matrix(T2.T * red.B1)
    return Transformed(chained=ch, T2dot=T2dot, M2=M2, C2=C2, G2=G2, B2=B2)
