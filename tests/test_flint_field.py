"""The FLINT engine of codegen.symbolic.flint_field: exact identities, derivatives,
determinants, trigonometric factors, and the uses that rest on it (zero tests, simp's
size prediction, the Jacobian determinant of the chained form)."""

import sympy as sp

import codegen.symbolic.simplify as simplify
from codegen.model.chained import jacobian_det
from codegen.model.reduction import reduce_dynamics
from codegen.spec.reader import load_model
from codegen.symbolic.flint_field import FlintTrig, exact_zeros, field_for
from codegen.symbolic.zero import zero_test

a, b, c, x, y = sp.symbols("a b c x y", real=True)


def test_identities_vanish_and_others_do_not():
    s, co = sp.sin, sp.cos
    exprs = [
        s(a - b) - (s(a) * co(b) - co(a) * s(b)),
        co(2 * a) - (1 - 2 * s(a) ** 2),
        sp.tan(a) * co(a) - s(a),
        sp.sec(a) ** 2 - 1 - sp.tan(a) ** 2,
        s(a + sp.pi / 2) - co(a),
        co(a - sp.pi) + co(a),
        x / (x * co(a)) - 1 / co(a),
        # not identities
        s(a) ** 2 - co(a),
        s(a + b) - s(a) - s(b),
        co(a) - 1 + a**2 / 2,
    ]
    assert exact_zeros(exprs) == [True] * 7 + [False] * 3


def test_not_rational_in_sin_cos_gives_none():
    assert exact_zeros([sp.sqrt(x), sp.sin(a / 2), sp.exp(a), sp.sin(a + 1), sp.sin(x * a)]) \
        == [None] * 5


def test_derivative_matches_sympy():
    F = FlintTrig([x, a, b], [a, b])
    e = x * sp.sin(a - b) ** 3 / sp.cos(b) + a * sp.cos(a)
    for v in (x, a, b):
        d = F.diff(F.el(e), v) - F.el(sp.diff(e, v))
        assert d.is_zero(), v


def test_lie_bracket_of_the_unicycle():
    th = sp.Symbol("theta", real=True)
    q = (x, y, th)
    F = FlintTrig(list(q), [th])
    f = F.vec(sp.Matrix([sp.cos(th), sp.sin(th), 0]))
    g = F.vec(sp.Matrix([0, 0, 1]))
    br = F.bracket(f, g, q)  # [f, g] = (sin th, -cos th, 0)
    expect = F.vec(sp.Matrix([sp.sin(th), -sp.cos(th), 0]))
    assert all((u - v).is_zero() for u, v in zip(br, expect, strict=True))


def test_determinant_equals_sympys():
    A = sp.Matrix([[sp.cos(a), x, 1], [sp.sin(a) / sp.cos(b), y, sp.cos(a - b)],
                   [x * y, sp.sin(b), 2]])
    F = field_for(list(A))
    det = F.det([[F.el(A[i, j]) for j in range(3)] for i in range(3)])
    assert (det - F.el(A.det(method="berkowitz"))).is_zero()
    singular = A.copy()
    singular[2, :] = 2 * A[0, :] - A[1, :]
    assert F.det([[F.el(singular[i, j]) for j in range(3)] for i in range(3)]).is_zero()


def test_trig_factors_sees_products_hidden_by_the_relation():
    # (cos a cos b + sin a sin b)^2 cos(b - c) expands to one polynomial of Z[s, c] that
    # is irreducible there; modulo sin^2 + cos^2 - 1 it is cos(a - b)^2 cos(b - c)
    F = FlintTrig([a, b, c, x], [a, b, c])
    e = sp.expand((sp.cos(a) * sp.cos(b) + sp.sin(a) * sp.sin(b)) ** 2
                  * (sp.cos(b) * sp.cos(c) + sp.sin(b) * sp.sin(c))) / (x**2 * sp.cos(c) ** 3)
    got = dict(F.trig_factors(F.el(e)))
    assert got == {sp.cos(a - b): 2, sp.cos(b - c): 1, sp.cos(c): -3, x: -2}


def test_trailer_jacobian_determinant_is_a_product_of_cosines():
    spec = load_model("trailers:3")
    red = reduce_dynamics(spec)
    from codegen.model.chained import construct_from_h

    X, _, _ = construct_from_h(red, spec.chained.h1, spec.chained.h2)
    det = jacobian_det(X, red.q)
    th = sp.symbols("theta0:4", real=True)
    bases = {bb for bb, _ in (f.as_base_exp() for f in sp.Mul.make_args(det))}
    assert bases == {sp.cos(th[3]), sp.cos(th[0] - th[1]), sp.cos(th[1] - th[2]),
                     sp.cos(th[2] - th[3]), *sp.symbols("d1:4", positive=True)}
    # det(dT1/dq) / det is a non-zero constant: checked exactly
    F = field_for(list(X) + list(red.q))
    full = F.det([[F.diff(F.el(xi), qi) for qi in red.q] for xi in X])
    ratio = full / F.el(det)
    assert not ratio.is_zero()
    assert all(F.diff(ratio, qi).is_zero() for qi in red.q)


def test_relative_angles_give_the_same_factored_determinant():
    """The relative-angle route of jacobian_det (five trailers need it: in absolute angles
    the numerator is one irreducible 231-term polynomial) maps its atoms back exactly."""
    from codegen.model.chained import _factored_det, construct_from_h

    spec = load_model("trailers:3")
    red = reduce_dynamics(spec)
    X, _, _ = construct_from_h(red, spec.chained.h1, spec.chained.h2)
    rel = _factored_det(X, red.q, True)
    assert rel is not None and rel == _factored_det(X, red.q, False)


def test_zero_test_says_how():
    assert zero_test(sp.Matrix([sp.sin(a) ** 2 + sp.cos(a) ** 2 - 1])).how.startswith(
        "symbolic, exact (normal form modulo sin^2 + cos^2 - 1, FLINT)")
    r = zero_test(sp.Matrix([sp.sin(a) - sp.cos(a)]))
    assert not r.ok and "entry [0, 0]" in r.offending
    r = sp.sqrt(x + 1)
    assert zero_test(sp.Matrix([r * (r + 1) - (x + 1) - r])).how == "symbolic (simplification)"


def test_simp_does_not_build_a_normal_form_it_would_discard(monkeypatch):
    calls = []
    real = simplify.trig_normal
    monkeypatch.setattr(simplify, "trig_normal", lambda e: calls.append(e) or real(e))
    big = (sp.sin(a) + sp.cos(b) + x + y + sp.cos(a - b)) ** 14  # 13 nodes, ~10^4 terms
    assert simplify.simp(big) is big
    assert calls == []
    assert simplify.simp(sp.sin(a) ** 2 + sp.cos(a) ** 2) == 1
