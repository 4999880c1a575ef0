"""The paper's kinematic gains: k_u of u_d (23) and the heat function h of Remark 3.1.

The other runtime parameters (ρ, c, Λ, Γ, φ, σ, the ablation scales) belong to the
dynamic layer (:func:`codegen.laws.dynamic.dynamic_gains`); they are re-exported here.
"""

from __future__ import annotations

from typing import Any

import sympy as sp

from codegen.laws.dynamic import Add, Gains, gamma_matrix, switch
from codegen.laws.zform import ZForm
from codegen.model.derive import Derivation
from codegen.spec.names import Gain


def k_u_gains(d: Derivation, _zf: ZForm, add: Add) -> dict[str, Any]:
    """k_u1 … k_um of (23), registered right after the known constants (none when the
    spec gives no k_u: a law other than the paper's may leave it out)."""
    ct = d.spec.controller
    if not ct.k_u:
        return {"k_u": ()}
    return {"k_u": tuple(add(Gain(f"k_u{i + 1}", positive=True), ct.k_u[i])
                         for i in range(len(d.v)))}


def heat_gains(d: Derivation, _zf: ZForm, add: Add) -> dict[str, Any]:
    """a, b, β of the heat function (Remark 3.1), after the dynamic layer's gains."""
    h = d.spec.controller.heat
    heat = []
    for nm, vals_ in (("heat_a", h.a), ("heat_b", h.b), ("heat_beta", h.beta)):
        for i, val in enumerate(vals_):
            heat.append(add(Gain(f"{nm}{i + 1}", real=True), val))
    return {"heat": tuple(heat)}


def heat_function(kind: str, Z2: list[sp.Symbol], t: sp.Symbol, g: Gains) -> sp.Expr:
    """h(Z2, t) of Remark 3.1."""
    if kind == "norm2_sin":
        return sum((z**2 for z in Z2), sp.Integer(0)) * sp.sin(t)
    k = len(Z2)
    a = g.heat[:k]
    if kind == "sin_sum":
        beta = g.heat[k:2 * k]
        return sum((a[j] * sp.sin(beta[j] * t) * Z2[j] for j in range(k)), sp.Integer(0))
    b, beta = g.heat[k:2 * k], g.heat[2 * k:3 * k]
    return sum((a[j] * sp.tanh(b[j] * Z2[j] / 2) * sp.sin(beta[j] * t) for j in range(k)),
               sp.Integer(0))


__all__ = ["Gains", "gamma_matrix", "heat_function", "heat_gains", "k_u_gains", "switch"]
