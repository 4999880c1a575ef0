"""Elementary rewrites and measures of sympy expressions, shared by every symbolic module.

One home for each: :func:`sin_cos` (tan, cot, sec, csc in sin and cos), :func:`expand_multiples`
(sin(k a), cos(k a) in sin a, cos a), :func:`trig_symbols` (the symbols inside trigonometric
arguments), :func:`dag_nodes` (the distinct subexpressions, for walks linear in the DAG),
:func:`node_count`, :func:`free_symbols_sorted` and :func:`poly_coeffs`.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence

import sympy as sp

#: the trigonometric functions the pipeline understands
TRIG = (sp.sin, sp.cos, sp.tan, sp.cot, sp.sec, sp.csc)


def sin_cos(e: sp.Basic) -> sp.Expr:
    """Rewrite tan, cot, sec, csc as quotients of sin and cos (their denominators show)."""
    return (sp.sympify(e).replace(sp.tan, lambda a: sp.sin(a) / sp.cos(a))
            .replace(sp.cot, lambda a: sp.cos(a) / sp.sin(a))
            .replace(sp.sec, lambda a: 1 / sp.cos(a))
            .replace(sp.csc, lambda a: 1 / sp.sin(a)))


def expand_multiples(e: sp.Expr) -> sp.Expr:
    """sin(k a), cos(k a) for an integer k > 1 written in sin a, cos a (simp prints
    2 sin a cos a as sin(2 a), which would hide the factors sin a and cos a)."""
    def multiple(x) -> bool:
        if not isinstance(x, sp.sin | sp.cos):
            return False
        c, _ = x.args[0].as_coeff_Mul()
        return c.is_Integer and abs(c) > 1
    return e.replace(multiple, lambda x: sp.expand_trig(x))


def dag_nodes(exprs: Iterable[sp.Basic], into_trig: bool = True) -> list[sp.Basic]:
    """The distinct subexpressions of ``exprs``, each before the expressions that contain
    it (a matrix counts as its entries). Linear in the size of the expression DAG, where
    ``atoms``, ``free_symbols`` and ``preorder_traversal`` walk the tree: an entry of C2
    of four trailers shares its subexpressions so much that sympy's walks visited 43
    million nodes (three minutes) for a few thousand distinct ones. Without
    ``into_trig`` the arguments of sin, cos, ... are not visited."""
    seen: set = set()
    out: list = []
    stack: list = [(sp.sympify(e), False) for e in exprs]
    stack.reverse()
    while stack:
        x, done = stack.pop()
        if done:
            out.append(x)
            continue
        if x in seen:
            continue
        seen.add(x)
        stack.append((x, True))
        if into_trig or not isinstance(x, TRIG):
            stack.extend((a, False) for a in reversed(x.args))
    return out


def dag_symbols(exprs: Iterable[sp.Basic]) -> set[sp.Symbol]:
    """The free symbols of ``exprs`` (:func:`dag_nodes`: linear in the DAG's size)."""
    return {x for x in dag_nodes(exprs) if x.is_Symbol}


def trig_symbols(exprs: Iterable[sp.Basic]) -> set[sp.Symbol]:
    """The symbols that appear in the argument of a trigonometric function (of any of
    ``exprs``; a matrix counts as its entries)."""
    out: set[sp.Symbol] = set()
    for x in dag_nodes(exprs):
        if isinstance(x, TRIG):
            out |= x.args[0].free_symbols
    return out


def trig_atoms(angles: Sequence[sp.Symbol]) -> list[sp.Expr]:
    """cos, sin of each angle and of the sums and differences of two: the factors a domain
    is written in (cos(theta1 - theta2) != 0)."""
    out: list[sp.Expr] = []
    for a in angles:
        out += [sp.cos(a), sp.sin(a)]
    for a, b in itertools.combinations(angles, 2):
        out += [sp.cos(a - b), sp.sin(a - b), sp.cos(a + b), sp.sin(a + b)]
    return out


def node_count(e: sp.Expr, limit: int | None = None) -> int:
    """Number of nodes of e (counting stops past ``limit``): a cheap count_ops."""
    n = 0
    for _ in sp.preorder_traversal(e):
        n += 1
        if limit is not None and n > limit:
            break
    return n


def short(e: sp.Basic, limit: int = 400) -> str:
    """e as text, or a description of it when it has more than ``limit`` nodes (printing
    a big DAG writes out its tree: megabytes in an error message)."""
    if node_count(e, limit) <= limit:
        return sp.sstr(e)
    syms = ", ".join(s.name for s in free_symbols_sorted(e)[:12])
    return f"<an expression of {len(dag_nodes([e]))} distinct subexpressions in {syms}>"


def free_symbols_sorted(*exprs: sp.Basic) -> list[sp.Symbol]:
    """The free symbols of the expressions, sorted by name."""
    return sorted(dag_symbols(exprs), key=lambda s: s.name)


class _NotPolynomial(Exception):
    pass


def poly_coeffs(e: sp.Expr, gens: Sequence[sp.Symbol]) -> dict | None:
    """e as a polynomial in ``gens``: {exponent tuple: coefficient}, or None.

    The coefficients are left as they are (products and sums of the subexpressions free
    of ``gens``, not expanded), so this is linear in the size of e where ``sp.Poly`` of
    ``sp.expand(e)`` expands every coefficient. None when a generator occurs other than
    polynomially (in a denominator, inside a function).
    """
    gens = tuple(gens)
    gs = set(gens)
    n = len(gens)
    zero = (0,) * n
    unit = {g: tuple(1 if j == i else 0 for j in range(n)) for i, g in enumerate(gens)}
    cache: dict = {}
    has: dict = {}  # does x contain a generator (filled over the DAG, children first)
    for x in dag_nodes([e]):
        has[x] = x in gs or any(has[a] for a in x.args)

    def rec(x) -> dict:
        if not has[x]:
            return {zero: x}
        if x in cache:
            return cache[x]
        if x in unit:
            out = {unit[x]: sp.Integer(1)}
        elif x.is_Add:
            acc: dict = {}
            for a in x.args:
                for k, c in rec(a).items():
                    acc.setdefault(k, []).append(c)
            out = {k: sp.Add(*cs) for k, cs in acc.items()}
        elif x.is_Mul or (x.is_Pow and x.exp.is_Integer and x.exp > 0):
            factors = x.args if x.is_Mul else [x.base] * int(x.exp)
            out = {zero: sp.Integer(1)}
            for a in factors:
                r = rec(a)
                acc = {}
                for k1, c1 in out.items():
                    for k2, c2 in r.items():
                        k = tuple(u + w for u, w in zip(k1, k2, strict=True))
                        acc.setdefault(k, []).append(c1 * c2)
                out = {k: sp.Add(*cs) for k, cs in acc.items()}
        else:
            raise _NotPolynomial
        cache[x] = out
        return out

    try:
        res = rec(sp.sympify(e))
    except _NotPolynomial:
        return None
    return {k: c for k, c in res.items() if c != 0}

