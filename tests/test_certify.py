"""codegen.symbolic.certify: certified zero tests by exact evaluation modulo random primes,
its degree bound, and zero_test's use of it for entries too big for the exact normal form."""

import sympy as sp

import codegen.symbolic.flint_field as flint_field
from codegen.symbolic.certify import certified_zeros, degree_bound
from codegen.symbolic.zero import zero_test

a, b, x, y = sp.symbols("a b x y", real=True)
s, c = sp.sin, sp.cos


def test_identities_pass_and_non_identities_fail():
    exprs = [s(a - b) - (s(a) * c(b) - c(a) * s(b)),
             c(2 * a) - (1 - 2 * s(a) ** 2),
             sp.tan(a) * x - x * s(a) / c(a),
             s(a + sp.pi / 2) - c(a),
             a * s(a) - a * s(a + 2 * sp.pi),
             (x + y) ** 3 / (x + y) - (x + y) ** 2,
             # not identities: a sign, a power, a polynomial with one root, the angle itself
             s(a - b) - (s(a) * c(b) + c(a) * s(b)),
             s(a) ** 2 - s(a),
             x - 5,
             a * s(a) - s(a)]
    zeros, bound = certified_zeros(exprs)
    assert zeros == [True] * 6 + [False] * 4
    assert 0 < bound < 1e-40


def test_not_rational_in_sin_cos_gets_no_certificate():
    zeros, _ = certified_zeros([sp.sqrt(x), s(a / 2) + x, sp.exp(a), s(x * a)])
    assert zeros == [None, None, None, None]


def test_degree_bound_small_cases():
    assert degree_bound(x * y + 1) == 2
    assert degree_bound(1 / x + 1 / y) == 1     # (x + y) / (x y)
    assert degree_bound(s(a)) == 2              # 2t / (1 + t^2)
    assert degree_bound(c(2 * a - b)) == 6
    assert degree_bound(x / s(a) ** 2) == 5     # x (1 + t^2)^2 / (4 t^2)


def test_same_seed_same_answer_other_seed_same_verdict():
    e = [(s(a) + c(b) + x) ** 4 - (s(a) + c(b) + x) ** 2 * (s(a) + c(b) + x) ** 2, x * y - 1]
    assert certified_zeros(e, seed=3) == certified_zeros(e, seed=3)
    assert certified_zeros(e, seed=4)[0] == [True, False]


def test_zero_test_certifies_what_the_exact_form_gives_up_on(monkeypatch):
    big = (s(a + b) + x + y) ** 8
    same = (s(a) * c(b) + c(a) * s(b) + x + y) ** 8
    monkeypatch.setattr(flint_field, "ZERO_TEST_TERMS", 50)
    ok = zero_test(sp.Matrix([big - same, x - x * s(a) ** 2 - x * c(a) ** 2]))
    assert ok.ok and "certified" in ok.how and "Schwartz-Zippel" in ok.how
    bad = zero_test(sp.Matrix([big - same - s(a) ** 9]))
    assert not bad.ok and "modulo a prime" in bad.how and "[0, 0]" in bad.offending
    monkeypatch.setattr(flint_field, "ZERO_TEST_TERMS", 10**6)
    assert "certified" not in zero_test(sp.Matrix([big - same])).how


def test_deep_dags_are_certified_without_expanding_their_trees():
    # 2^20 leaves as a tree, 40-odd distinct nodes: walks over the tree (sympy's atoms,
    # free_symbols, lambdify) or its expansion would not finish
    e1, e2 = x, x * (s(a) ** 2 + c(a) ** 2)
    for _ in range(20):
        e1, e2 = e1 * e1 + e1, e2 * e2 + e2
    res = zero_test(sp.Matrix([e1 - e2]))
    assert res.ok and "certified" in res.how
    assert not zero_test(sp.Matrix([e1 - e2 + s(a) ** 3 / 10**30])).ok
    from codegen.symbolic import simp
    from codegen.symbolic.basic import short

    assert simp(e1) is e1 and short(e1).startswith("<an expression of")
