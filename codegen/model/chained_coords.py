"""Objects of the derivation in chained coordinates Z, u instead of q, v.

Used to print M3, C3, B3, Φ as the paper does (eqs. 57-58), and by the controller, which
evaluates them more cheaply in Z than in q when T1 inverts in closed form.
"""

from __future__ import annotations

import sympy as sp

from codegen.model.derive import Derivation
from codegen.symbolic import exact_normal, simp, simp_matrix
from codegen.symbolic.factoring import factor_expr


def _is_zero(e: sp.Expr) -> bool:
    return exact_normal(e) == 0


def invert_T1(d: Derivation, Z: sp.Matrix, zs: tuple[sp.Symbol, ...]) -> dict | None:
    """q from zs = Z(q) in closed form, or None, for chained coordinates Z(q) (T1, or Ψ T1
    of a law): eliminate unknowns that enter an equation alone, then solve what is left
    as a linear system (enough for the bundled models)."""
    eqs = [sp.expand(zs[i] - Z[i]) for i in range(len(zs))]
    unknown = list(d.q)
    sol: dict = {}
    while unknown:
        eqs = [e for e in (sp.expand(e.subs(sol)) for e in eqs) if e != 0]
        hit = None
        for e in eqs:
            present = [qk for qk in unknown if e.has(qk)]
            if len(present) == 1:
                c = sp.diff(e, present[0])
                if not c.has(present[0]) and c != 0:
                    hit = (present[0], simp(-(e - c * present[0]) / c))
                    break
        if hit is not None:
            sol = {k: v.subs(hit[0], hit[1]) for k, v in sol.items()}
            sol[hit[0]] = hit[1]
            unknown.remove(hit[0])
            continue
        try:
            A, b = sp.linear_eq_to_matrix(eqs, unknown)
        except (sp.PolynomialError, ValueError, NotImplementedError):
            return None
        if A.has(*unknown) or A.rank(iszerofunc=_is_zero) < len(unknown):
            return None
        x = simp_matrix(A.pinv() * b if A.rows != A.cols else A.LUsolve(b))
        for k, qk in enumerate(unknown):
            sol[qk] = x[k]
        sol = {k: simp(v.subs(sol)) for k, v in sol.items()}
        unknown = []
    return sol


def in_chained_coordinates(d: Derivation, A: sp.Matrix, sub: dict) -> sp.Matrix:
    """A(q, v) as a function of Z and u, given q = T1⁻¹(Z) from :func:`invert_T1`."""
    v_of_u = d.T2 * sp.Matrix(d.u)
    sub_v = {vi: v_of_u[i] for i, vi in enumerate(d.v)}
    return A.subs(sub_v).subs(sub).applyfunc(lambda e: factor_expr(simp(sp.expand_trig(e))))
