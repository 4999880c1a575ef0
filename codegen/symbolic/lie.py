"""Lie derivatives and brackets of vector fields given as sympy matrices.

The one implementation of L_f h, [f, g] and ad_f^k g on sympy expressions (the chained-form
construction (10), T2, the report of the constructive method). The automatic search works
in the exact field of :class:`codegen.symbolic.tan_half.TanHalfField` instead, whose
:meth:`~codegen.symbolic.tan_half.TanHalfField.lie` and
:meth:`~codegen.symbolic.tan_half.TanHalfField.bracket` are the same operations on field
elements (one common denominator, one cancellation: far faster there than sympy's
``diff`` and ``cancel``).
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp

from codegen.symbolic.derivative import Differentiator


def lie_derivative(h: sp.Expr, f: sp.Matrix, q: Sequence[sp.Symbol]) -> sp.Expr:
    """Lie derivative L_f h = dh·f = Σ_i (∂h/∂q_i) f_i (used in (10) and in T2)."""
    h = sp.sympify(h)
    d = Differentiator()  # sympy.diff walks shared subexpressions again (four trailers)
    return sp.Add(*[d(h, qi) * f[i] for i, qi in enumerate(q) if f[i] != 0])


def lie_bracket(f: sp.Matrix, g: sp.Matrix, q: Sequence[sp.Symbol]) -> sp.Matrix:
    """Lie bracket [f, g] = (∂g/∂q) f − (∂f/∂q) g = ad_f g (the brackets of Δ0, Δ1, Δ2)."""
    f = sp.Matrix(f)
    g = sp.Matrix(g)
    qs = list(q)
    return g.jacobian(qs) * f - f.jacobian(qs) * g


def ad(f: sp.Matrix, g: sp.Matrix, q: Sequence[sp.Symbol], k: int) -> sp.Matrix:
    """Iterated bracket ad_f^k g = [f, [f, … [f, g]]] (k ≥ 0; ad_f^0 g = g)."""
    if k < 0:
        raise ValueError(f"ad_f^k g needs k >= 0, got {k}")
    out = sp.Matrix(g)
    for _ in range(k):
        out = lie_bracket(f, out, q)
    return out
