"""Fast numeric evaluation of sympy expressions at many points, for numeric checks.

``sympy.lambdify`` prints an expression to Python source first: for the regressor columns
of three trailers that printing took most of the stage (tens of thousands of nodes per
column). Here the expressions go through the memoised CasADi translation of
:mod:`codegen.symbolic.to_casadi` (shared subexpressions are one node) and are evaluated by
CasADi's virtual machine, all points in one call.

Examples
--------
>>> import numpy as np
>>> import sympy as sp
>>> x, y = sp.symbols("x y")
>>> f = numeric_function([x * sp.sin(y), x + y], [x, y])
>>> f(np.array([[2.0, 0.0], [1.0, np.pi / 2]])).round(4).tolist()
[[0.0, 2.0], [1.0, 2.5708]]
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np
import sympy as sp

from codegen.symbolic.to_casadi import Translator

__all__ = ["numeric_function", "values_at"]


def numeric_function(exprs: Sequence[sp.Basic], symbols: Sequence[sp.Symbol]
                     ) -> Callable[[np.ndarray], np.ndarray]:
    """f(P) with P of shape (N, len(symbols)) giving the N × len(exprs) values (floats;
    NaN where an expression is undefined). Every free symbol of ``exprs`` must be in
    ``symbols``."""
    x = ca.SX.sym("x", len(symbols))
    tr = Translator({s: x[i] for i, s in enumerate(symbols)})
    out = ca.vertcat(*[tr(e) for e in exprs]) if exprs else ca.SX.zeros(0, 1)
    fn = ca.Function("f", [x], [out])

    def call(P: np.ndarray) -> np.ndarray:
        P = np.atleast_2d(np.asarray(P, dtype=float))
        if not len(exprs):
            return np.zeros((P.shape[0], 0))
        return np.array(fn.map(P.shape[0])(P.T)).T

    return call


def values_at(exprs: Sequence[sp.Basic], symbols: Sequence[sp.Symbol],
              points: Sequence[dict]) -> np.ndarray:
    """The values of ``exprs`` at each of ``points`` (dicts symbol -> float): an array of
    shape (len(points), len(exprs))."""
    P = np.array([[float(p[s]) for s in symbols] for p in points]).reshape(len(points),
                                                                         len(symbols))
    return numeric_function(exprs, symbols)(P)
