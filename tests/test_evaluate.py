"""codegen.symbolic.evaluate: CasADi evaluation against an independent evaluation (lambdify)."""

import numpy as np
import sympy as sp

from codegen.symbolic.evaluate import values_at


def test_values_at_agrees_with_lambdify():
    a, x, y = sp.symbols("a x y", real=True)
    exprs = [x * sp.sin(a) ** 2 / (1 + y ** 2), sp.cos(a - 2 * x) * y - 3, sp.Integer(2),
             sp.sqrt(1 + x ** 2) * sp.tan(a)]
    pts = [{a: 0.3 * k, x: 1.1 - 0.2 * k, y: -0.7 + 0.1 * k} for k in range(5)]
    got = values_at(exprs, [a, x, y], pts)
    f = sp.lambdify([a, x, y], exprs, "math")
    want = np.array([[float(v) for v in f(p[a], p[x], p[y])] for p in pts])
    assert got.shape == (5, 4)
    assert np.allclose(got, want, rtol=1e-14, atol=1e-14)
