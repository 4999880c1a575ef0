"""The old single module of the symbolic helpers, kept as a re-export so that
``from codegen.symbolic.core import simp, zero_test, ...`` keeps working. The code lives in
:mod:`codegen.symbolic` (see its docstring for the modules)."""

from codegen.symbolic.basic import (
    expand_multiples,
    free_symbols_sorted,
    node_count,
    poly_coeffs,
)
from codegen.symbolic.frac import FACTOR_DEN_TERMS
from codegen.symbolic.normal_form import (
    BOTH_BASES_OPS,
    FACTOR_NUM_TERMS,
    FACTOR_TERMS,
    trig_normal,
)
from codegen.symbolic.rank import (
    FACTOR_NODES,
    MAX_PIECES,
    RankSet,
    maximal_minors,
    nonvanishing,
    rank_deficient_set,
    vanishes_at,
    vanishing_factors,
)
from codegen.symbolic.simplify import (
    BLOWUP,
    SMALL_OPS,
    SYMPY_SEED,
    exact_normal,
    fixed_sympy_random,
    simp,
    simp_matrix,
)
from codegen.symbolic.zero import N_POINTS, ZeroResult, sample_points, zero_test

__all__ = [
    "BLOWUP",
    "BOTH_BASES_OPS",
    "FACTOR_DEN_TERMS",
    "FACTOR_NODES",
    "FACTOR_NUM_TERMS",
    "FACTOR_TERMS",
    "MAX_PIECES",
    "N_POINTS",
    "SMALL_OPS",
    "SYMPY_SEED",
    "RankSet",
    "ZeroResult",
    "exact_normal",
    "expand_multiples",
    "fixed_sympy_random",
    "free_symbols_sorted",
    "maximal_minors",
    "node_count",
    "nonvanishing",
    "poly_coeffs",
    "rank_deficient_set",
    "sample_points",
    "simp",
    "simp_matrix",
    "trig_normal",
    "vanishes_at",
    "vanishing_factors",
    "zero_test",
]
