"""Partial derivatives that visit every distinct subexpression once.

``sympy.diff`` recurses over the expression tree: where the stages' matrices share
subexpressions (C2 of four trailers is a product of T2, M1 and Ṫ2 entries used many times)
it differentiates the same subtree again at every occurrence. :class:`Differentiator`
keeps one derivative per distinct subexpression and per variable, so the work is linear in
the size of the DAG, and builds the results with sympy's own constructors (the same sum and
product rules as ``sympy.diff``, whose result it equals as a function).

Examples
--------
>>> import sympy as sp
>>> x, y = sp.symbols("x y", real=True)
>>> d = Differentiator()
>>> d(x**3 * sp.sin(x*y) + y, x)
x**3*y*cos(x*y) + 3*x**2*sin(x*y)
>>> d(sp.tan(x) / y, x) == sp.diff(sp.tan(x) / y, x)
True
"""

from __future__ import annotations

import sympy as sp

from codegen.symbolic.basic import dag_nodes

__all__ = ["Differentiator"]

_OUTER = {
    sp.sin: lambda u: sp.cos(u),
    sp.cos: lambda u: -sp.sin(u),
    sp.tan: lambda u: 1 + sp.tan(u) ** 2,
    sp.exp: lambda u: sp.exp(u),
    sp.log: lambda u: 1 / u,
}


class Differentiator:
    """∂e/∂x with a memo shared by every call (one per stage: the matrices of a stage share
    their subexpressions)."""

    def __init__(self) -> None:
        self._memo: dict[tuple[sp.Basic, sp.Symbol], sp.Expr] = {}
        self._syms: dict[sp.Basic, frozenset] = {}

    def __call__(self, e: sp.Basic, x: sp.Symbol) -> sp.Expr:
        e = sp.sympify(e)
        for node in dag_nodes([e]):  # children first: their symbols and derivatives exist
            if node not in self._syms:
                self._syms[node] = (frozenset([node]) if node.is_Symbol else
                                    frozenset().union(*[self._syms[a] for a in node.args]))
            if (node, x) not in self._memo:
                self._memo[(node, x)] = self._rule(node, x)
        return self._memo[(e, x)]

    def _d(self, a: sp.Basic, x: sp.Symbol) -> sp.Expr:
        return self._memo[(a, x)]

    def _rule(self, e: sp.Basic, x: sp.Symbol) -> sp.Expr:
        if x not in self._syms[e]:
            return sp.Integer(0)
        if e.is_Symbol:
            return sp.Integer(1)
        if e.is_Add:
            return sp.Add(*[self._d(a, x) for a in e.args])
        if e.is_Mul:
            args = list(e.args)
            terms = []
            for i, a in enumerate(args):
                da = self._d(a, x)
                if da != 0:
                    terms.append(sp.Mul(*args[:i], da, *args[i + 1:]))
            return sp.Add(*terms)
        if e.is_Pow and x not in self._syms[e.exp]:
            b, k = e.args
            return k * b ** (k - 1) * self._d(b, x)
        outer = _OUTER.get(e.func)
        if outer is not None and len(e.args) == 1:
            return outer(e.args[0]) * self._d(e.args[0], x)
        return sp.diff(e, x)  # anything else: sympy's own rule
