"""codegen.symbolic.derivative: DAG-memoised derivatives against sympy.diff (exact)."""

import sympy as sp

from codegen.symbolic.derivative import Differentiator
from codegen.symbolic.flint_field import exact_zeros

x, y, a, b = sp.symbols("x y a b", real=True)


def test_equals_sympy_diff_exactly():
    exprs = [x**3 * sp.sin(x * y) + y, sp.tan(a - b) / (1 + x**2), sp.cos(a)**-3 * x,
             sp.exp(x * y) * sp.log(1 + x**2), sp.sqrt(1 + x**2) * sp.sin(a), x**y,
             sp.atan(x / y), sp.Integer(7), y]
    d = Differentiator()
    for e in exprs:
        for v in (x, y, a):
            diff = sp.powsimp(sp.expand(d(e, v) - sp.diff(e, v)))
            assert diff == 0 or exact_zeros([diff]) == [True], (e, v)


def test_shared_subexpressions_are_differentiated_once():
    # a chain of squares: the tree has 2^30 leaves, the DAG 30 nodes
    e = x + sp.sin(a)
    for _ in range(30):
        e = e * e + e
    d = Differentiator()
    de = d(e, x)
    assert de != 0 and len(d._memo) < 200
    e2 = (x + 1) ** 2 * (x + 1) + sp.sin(a) * x
    assert sp.expand(d(e2, x) - sp.diff(e2, x)) == 0
