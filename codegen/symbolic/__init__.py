"""Symbolic utilities shared by the stages: simplification, zero tests, sampling, exact
rank sets, Lie derivatives, and the exact tan-half-angle algebra.

Modules: :mod:`~codegen.symbolic.basic` (elementary rewrites and measures),
:mod:`~codegen.symbolic.simplify` (simp, exact_normal, the fixed sympy seed),
:mod:`~codegen.symbolic.zero` (zero tests, sample points), :mod:`~codegen.symbolic.rank`
(exact rank-deficiency sets), :mod:`~codegen.symbolic.lie` (Lie derivatives and brackets), :mod:`~codegen.symbolic.linalg`
(inverses by adjugate and determinant),
:mod:`~codegen.symbolic.tan_half` (the two exact engines in t = tan(a/2): the normal form of
:mod:`~codegen.symbolic.normal_form` / :mod:`~codegen.symbolic.frac`, and the field of the
chained-form search).
"""

from codegen.symbolic.basic import (
    TRIG,
    expand_multiples,
    free_symbols_sorted,
    node_count,
    poly_coeffs,
    sin_cos,
    trig_symbols,
)
from codegen.symbolic.lie import ad, lie_bracket, lie_derivative
from codegen.symbolic.linalg import inverse, right_inverse
from codegen.symbolic.rank import (
    RankSet,
    maximal_minors,
    nonvanishing,
    rank_deficient_set,
    vanishes_at,
    vanishing_factors,
)
from codegen.symbolic.simplify import (
    SYMPY_SEED,
    exact_normal,
    fixed_sympy_random,
    simp,
    simp_matrix,
)
from codegen.symbolic.tan_half import TanHalfField, trig_normal
from codegen.symbolic.zero import N_POINTS, ZeroResult, sample_points, zero_test

__all__ = [
    "N_POINTS",
    "SYMPY_SEED",
    "TRIG",
    "RankSet",
    "TanHalfField",
    "ZeroResult",
    "ad",
    "exact_normal",
    "expand_multiples",
    "fixed_sympy_random",
    "free_symbols_sorted",
    "inverse",
    "lie_bracket",
    "lie_derivative",
    "maximal_minors",
    "node_count",
    "nonvanishing",
    "poly_coeffs",
    "rank_deficient_set",
    "right_inverse",
    "sample_points",
    "simp",
    "simp_matrix",
    "sin_cos",
    "trig_normal",
    "trig_symbols",
    "vanishes_at",
    "vanishing_factors",
    "zero_test",
]
