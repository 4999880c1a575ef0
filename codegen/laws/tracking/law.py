"""The tracking kinematic law u_d = (1 − b) u_t + b u_stab in the dynamic layer (24)-(33).

A reference of the chained form (8) is given at run time: X_r ∈ Rⁿ, its chained inputs
w_r ∈ Rᵐ and ẇ_r (``x_ref``, ``u_ref``, ``du_ref``), with Ẋ_r = F(X_r, w_r). With
X = Ψ⁻¹ Z (14) and e = X − X_r:

- u_t1 = w_r1 − k1 e_1 (``track_k1``, 1/s);
- chain j of length L ≥ 2 with errors e_{j,1..L}: the error obeys ė_{j,i} = w_r1 e_{j,i+1}
  + (u1 − w_r1) x_{j,i+1}, ė_{j,L} = u_{j+1} − w_r,j+1. Drop the term in u1 − w_r1 (it
  decays with e_1) and change time, ds = |w_r1| dt, σ = sign w_r1: e_i' = σ e_{i+1},
  e_L' = (u_{j+1} − w_r,j+1)/|w_r1|. The errors ε_i = σ^{L−i} e_i form a chain of
  integrators, ε_i' = ε_{i+1} (σ² = 1), so

      u_t,j+1 = w_r,j+1 − Σ_i k_{j,i} f_i e_{j,i},  f_i = w_r1 (L − i odd), |w_r1| (even),

  gives ε_1^(L) + Σ_i k_{j,i} ε_1^(i−1) = 0, Hurwitz for forward and reverse motion
  alike with k_{j,i} = C(L, i − 1) a^{L−i+1} from (λ + a)^L (``track_a``, per unit of x1
  travel). This is the linear chained-form tracking of Samson (1995) and Jiang & Nijmeijer
  (1997), there written for w_r1 of one sign; f_i makes it hold for both;
- a chain of length one (ẋ = u_{j+1}, no u1 in it) is u_t,j+1 = w_r,j+1 − k1 e directly.

**Handover.** The feedback of the chains vanishes with w_r1, so a reference that comes to
rest is handed to the stabilizer u_stab (the spec's kinematic law: the paper's (23), the
homogeneous one, a plug-in's) by a blend b of the reference alone: with r² = ‖X_r‖² +
‖w_r‖² and x = (ε² − r²)/(¾ ε²),

    b = 1 (r ≤ ε/2),  0 (r ≥ ε),  6x⁵ − 15x⁴ + 10x³ in between (``track_eps`` = ε).

b is C² in (X_r, w_r) (the smoothstep's first two derivatives vanish at x = 0, 1), so u_d
is C¹ in t along a C¹ reference and u̇_d = ∂u_d/∂Z Ż + ∂u_d/∂t + ∂u_d/∂e_w e_u +
∂u_d/∂X_r F(X_r, w_r) + ∂u_d/∂w_r ẇ_r (the dynamic layer's chain rule with the
reference's rates) has no jump: τ does not kick at the handover. Inside ε/2, b = 1 exactly
and u_d is the stabilizer's (to rounding: the sums are ordered differently).
"""

from __future__ import annotations

import math
from typing import Any

import sympy as sp

from codegen.errors import SpecError
from codegen.laws.design import LawDesign
from codegen.laws.dynamic import ControlLaw, Kinematic, KinematicInput, KinematicPart, dynamic_law
from codegen.laws.dynamic_program import design_from
from codegen.laws.tracking.gains import reference_symbols, track_symbols
from codegen.model.chained import chained_field
from codegen.model.derive import Derivation


def chain_gains(L: int, a: sp.Expr) -> tuple[sp.Expr, ...]:
    """k_{j,1..L} of one chain: the coefficients of λ⁰ … λ^{L−1} in (λ + a)^L."""
    return tuple(math.comb(L, i) * a ** (L - i) for i in range(L))


def tracking_feedback(e: sp.Matrix, w: sp.Matrix, chains: tuple[tuple[int, ...], ...],
                      k1: sp.Expr, a: sp.Expr) -> sp.Matrix:
    """u_t (see the module docstring) for the error e = X − X_r and the reference inputs w."""
    u = sp.zeros(len(w), 1)
    u[0] = w[0] - k1 * e[0]
    for j, ch in enumerate(chains):
        L = len(ch)
        if L == 1:  # ẋ = u_{j+1} directly
            u[j + 1] = w[j + 1] - k1 * e[ch[0]]
            continue
        ks = chain_gains(L, a)
        fb = sp.Integer(0)
        for i, idx in enumerate(ch):  # i = 0 … L−1 stands for the paper's i + 1
            f = w[0] if (L - 1 - i) % 2 else sp.Abs(w[0])
            fb += ks[i] * f * e[idx]
        u[j + 1] = w[j + 1] - fb
    return u


def handover(x_ref: sp.Matrix, w: sp.Matrix, eps: sp.Expr) -> sp.Expr:
    """b: 1 when ‖(X_r, w_r)‖ ≤ ε/2, 0 when ≥ ε, the quintic smoothstep (C²) between."""
    r2 = sum((c**2 for c in (*x_ref, *w)), sp.Integer(0))
    x = (eps**2 - r2) / (sp.Rational(3, 4) * eps**2)
    return sp.Piecewise((1, r2 <= eps**2 / 4), (0, r2 >= eps**2),
                        (6 * x**5 - 15 * x**4 + 10 * x**3, True))


def tracking_kinematic(inner: Kinematic) -> Kinematic:
    """The tracking law around the stabilizer ``inner`` (its gains keep their entries of p;
    the ``track_*`` entries are the shared ones of :func:`codegen.laws.shared.with_shared`)."""

    def ud(inp: KinematicInput) -> KinematicPart:
        d, sk = inp.derivation, inp.zform
        n, m = len(d.q), len(d.v)
        inputs = reference_symbols(n, m)
        xr, wr, dwr = (sp.Matrix(syms) for _, syms in inputs)
        k1, a, eps = track_symbols()
        stab = inner.ud(inp)
        u_stab = stab.ud
        if stab.away is not None:  # the stabilizer's own value at its target (0/0 there)
            u_stab = u_stab.applyfunc(lambda e: sp.Piecewise((e, stab.away), (0, True)))
        X = sk.Psi.inv() * sp.Matrix(inp.zs)
        u_t = tracking_feedback(X - xr, wr, sk.z_index, k1, a)
        b = handover(xr, wr, eps)
        u_d = (1 - b) * u_t + b * u_stab
        xr_dot = chained_field(xr, tuple(wr), sk.z_index)
        rates = tuple(zip(xr, xr_dot, strict=True)) + tuple(zip(wr, dwr, strict=True))
        return KinematicPart(ud=u_d, heat=stab.heat, inputs=inputs, rates=rates)

    return Kinematic(name="tracking", ud=ud, leading=inner.leading, trailing=inner.trailing,
                     smooth_at_target=inner.smooth_at_target)


def stabilizer(d: Derivation) -> Kinematic:
    """The spec's own kinematic law (its ``LawPlugin.kinematic`` hook with the spec's
    options), the paper's (23) for a spec whose law is ``tracking`` or has no hook."""
    from codegen.laws.paper.law import PAPER
    from codegen.laws.registry import load_law

    ct = d.spec.controller
    plugin = load_law(ct.law)
    if plugin.name == "tracking" or plugin.kinematic is None:
        return PAPER
    return plugin.kinematic(ct.law_options)


def control_law(d: Derivation, inner: Kinematic | None = None) -> ControlLaw:
    """The pieces of the tracking law around ``inner`` (None: :func:`stabilizer`)."""
    return dynamic_law(d, tracking_kinematic(inner or stabilizer(d)))


def design(d: Derivation, options: Any = None) -> LawDesign:
    """The tracking law for ``d`` around the spec's kinematic law (no options of its own:
    its gains are the shared ``track_*`` entries of p)."""
    des = design_from(control_law(d), "tracking")
    if des.goal is None:
        raise SpecError(d.spec.source, "controller.law", "the tracking law needs a spec "
                        "with planar symmetry ([coordinates] position, headings)")
    return des


__all__ = ["chain_gains", "control_law", "design", "handover", "stabilizer",
           "tracking_feedback", "tracking_kinematic"]
