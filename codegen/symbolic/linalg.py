"""Exact inverses without pivoting: adjugate over determinant.

sympy's ``Matrix.inv()`` row-reduces and zero-tests every pivot candidate, which takes
minutes on the trailers' trigonometric entries; the adjugate needs no decisions, and the
determinant (Berkowitz, division-free) is simplified once.

Examples
--------
>>> import sympy as sp
>>> a, b = sp.symbols("a b", positive=True)
>>> inverse(sp.Matrix([[a, 0], [b, 1]]))
Matrix([
[ 1/a, 0],
[-b/a, 1]])
"""

from __future__ import annotations

import sympy as sp

from codegen.symbolic.simplify import simp, simp_matrix


def inverse(A: sp.Matrix, det: sp.Expr | None = None) -> sp.Matrix:
    """A⁻¹ = adj(A) / det(A), entry-wise simplified; ``det`` when already known (simplified
    and non-zero)."""
    det = simp(A.det(method="berkowitz")) if det is None else det
    return simp_matrix(A.adjugate() / det)


def right_inverse(B: sp.Matrix) -> sp.Matrix:
    """B⁺ = Bᵀ(BBᵀ)⁻¹ for a full-row-rank B (B⁻¹ when B is square): B B⁺ = I."""
    if B.rows == B.cols:
        return inverse(B)
    return simp_matrix(B.T * inverse(B * B.T))


__all__ = ["inverse", "right_inverse"]
