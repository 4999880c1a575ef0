"""Deterministic multivariate factoring over ZZ (FLINT, through python-flint).

sympy's ``factor_list`` on multivariate polynomials runs Wang's algorithm
(``dmp_zz_wang``), which draws random evaluation points: the same spec took under a second
in one run and minutes in another. FLINT's ``fmpz_mpoly_factor`` seeds its own generator
the same way on every call, so equal inputs give equal factors in equal time, and it is
much faster. Factors are returned in a canonical order and sign (primitive, positive
leading coefficient in the ring's lexicographic order), so the result does not depend on
the library either.

Examples
--------
>>> from sympy import ZZ
>>> from sympy.polys.rings import ring
>>> R, x, y = ring("x, y", ZZ)
>>> factor_list(2 * x**2 - 2 * y**2)
(2, [(x - y, 1), (x + y, 1)])
"""

from __future__ import annotations

from typing import Any

import sympy as sp
from flint import fmpz_mpoly_ctx
from sympy.polys.rings import PolyElement


def _ctx(nvars: int) -> Any:
    """The FLINT ring with ``nvars`` generators in lexicographic order (sympy's default)."""
    names = tuple(f"v{i}" for i in range(nvars))
    return fmpz_mpoly_ctx.get(names, "lex")


def factor_list(p: PolyElement) -> tuple[Any, list[tuple[PolyElement, int]]]:
    """p = c * Π f_i^e_i over ZZ with every f_i irreducible, primitive and with a positive
    leading coefficient; the factors sorted by their terms (a canonical order)."""
    R = p.ring
    if p.is_ground:
        return p.LC, []
    common, q = p.clear_denoms()  # over QQ: integer coefficients first
    ctx = _ctx(R.ngens)
    fp = ctx.from_dict({tuple(int(e) for e in k): int(v) for k, v in q.items()})
    c, facs = fp.factor()
    out: list[tuple[PolyElement, int]] = []
    sign = 1
    for f, e in facs:
        g = R.from_dict({tuple(k): R.domain(int(v)) for k, v in f.to_dict().items()})
        if g.LC < 0:
            g = -g
            sign *= (-1) ** int(e)
        out.append((g, int(e)))
    out.sort(key=lambda fe: (sorted(fe[0].items()), fe[1]))
    content = R.domain(int(c) * sign)
    return (content if common == 1 else content / R.domain(common)), out


def expr_factor_list(e: sp.Expr) -> tuple[sp.Expr, list[tuple[sp.Expr, int]]]:
    """The irreducible factors over QQ of a polynomial expression (its generators as in
    :func:`factor_expr`): ``(coefficient, [(factor, multiplicity), ...])``, like sympy's
    ``factor_list`` but deterministic. Raises ``sp.PolynomialError`` for a non-polynomial."""
    e = sp.sympify(e)
    if e.is_number:
        return e, []
    p = sp.Poly(e, domain="QQ")
    denom, q = p.clear_denoms(convert=True)
    R = sp.polys.rings.ring(q.gens, sp.ZZ)[0]
    c, facs = factor_list(R.from_dict({k: int(v) for k, v in q.as_dict().items()}))
    return sp.Integer(int(c)) / denom, [(f.as_expr(), m) for f, m in facs]


def factor_expr(e: sp.Expr) -> sp.Expr:
    """``e`` with numerator and denominator factored over ZZ by :func:`factor_list`
    (its polynomial generators: symbols and function applications such as sin θ, as
    sympy's ``factor`` would take them); ``e`` unchanged when it is not a rational
    function of its generators with rational coefficients."""
    e = sp.sympify(e)
    if e.is_number or e.is_Symbol:
        return e
    num, den = sp.together(e).as_numer_denom()
    try:
        (pn, pd), _ = sp.parallel_poly_from_expr((num, den), domain="QQ")
    except (sp.PolificationFailed, sp.GeneratorsNeeded, sp.CoercionFailed):
        return e
    if pn.is_zero:
        return sp.Integer(0)
    return _factored(pn) / _factored(pd)


def _factored(p: sp.Poly) -> sp.Expr:
    denom, q = p.clear_denoms(convert=True)
    if q.is_ground:
        return q.as_expr() / denom
    R = sp.polys.rings.ring(q.gens, sp.ZZ)[0]
    elem = R.from_dict({k: int(v) for k, v in q.as_dict().items()})
    c, facs = factor_list(elem)
    return sp.Integer(int(c)) / denom * sp.Mul(*[f.as_expr() ** m for f, m in facs])


__all__ = ["expr_factor_list", "factor_expr", "factor_list"]
