"""Differential geometry of the kinematics q̇ = S(q) v and the search for h1, h2 (Section 2).

The constructive method for two inputs (eq. (9)-(11), after Proposition 2.1) needs h1, h2
with dh1·Δ1 = 0, dh1·s1 ≠ 0 and dh2·Δ2 = 0, dh2·ad_{f1}^{n-2} f2 ≠ 0. The chain (10), in the
ordering of form (8) (NOTES item 5), is x1 = h1, x_{1,2} = h2, x_{1,i+1} = L_{f1} x_{1,i}; it
is chained iff L_{f2} x_{1,i} = 0 for i < n and L_{f2} x_{1,n} ≠ 0.

This module is the public face of that work, which lives in:

* :mod:`codegen.symbolic.lie`: Lie derivatives and brackets (``lie_derivative``,
  ``lie_bracket``, ``ad``);
* :mod:`codegen.symbolic.tan_half`: exact arithmetic in the rational function field with
  t = tan(θ/2) for every angle θ, in which an expression is identically zero iff its
  canonical form is 0 (every bracket and every returned pair is verified there);
* :mod:`codegen.model.sampling`: numerics at seeded random points (generic ranks);
* :mod:`codegen.model.distributions`: the accessibility rank (``accessibility``), the report
  of the constructive method (``analyze``), ``rank_generic``;
* :mod:`codegen.model.search` (with :mod:`~codegen.model.search.types`,
  :mod:`~codegen.model.search.numeric`, :mod:`~codegen.model.search.exact`): the automatic
  search ``find_chained_hints`` over an ansatz of elementary functions.
"""

from __future__ import annotations

from codegen.model.distributions import (
    HINT,
    Accessibility,
    GeometryReport,
    _short,
    accessibility,
    analyze,
    rank_generic,
)
from codegen.model.search import find_chained_hints
from codegen.model.search.types import ChainedHints, Normalisation
from codegen.symbolic.lie import ad, lie_bracket, lie_derivative

__all__ = [
    "HINT",
    "Accessibility",
    "ChainedHints",
    "GeometryReport",
    "Normalisation",
    "_short",
    "accessibility",
    "ad",
    "analyze",
    "find_chained_hints",
    "lie_bracket",
    "lie_derivative",
    "rank_generic",
]
