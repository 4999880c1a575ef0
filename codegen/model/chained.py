"""Stage 2: the kinematics in chained form (8) and the feedback v = T2(q) u.

Two ways in: the Lie-derivative construction (10) from h1, h2 (two inputs), or a given
X = T1(q) with its chains (multi-chain systems). Either way T2 follows from T1: u1 = ẋ1 and
u_{j+1} = ẋ_{j,nj} are linear in v, u = A(q) v, T2 = A⁻¹. The result is always verified
symbolically: Ẋ = (∂T1/∂q) S T2 u must equal the chained vector field (8).

The controller drives Z = Ψ T1(q) to 0 (eq. 14), so the target q* with T1(q*) = 0 must
lie inside the transform's domain and off the sets where S or B1 lose rank (reduction,
eqs. 3 and 7): :func:`target_check` finds q* and refuses it otherwise, naming the set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from codegen.errors import PropertyError, SpecError
from codegen.model.distributions import accessibility
from codegen.model.reduction import Check, Reduced
from codegen.model.search.types import Normalisation
from codegen.symbolic import (
    RankSet,
    exact_normal,
    expand_multiples,
    inverse,
    lie_derivative,
    node_count,
    simp,
    simp_matrix,
    trig_normal,
    trig_symbols,
    vanishes_at,
    zero_test,
)
from codegen.symbolic.factoring import expr_factor_list
from codegen.symbolic.flint_field import ZERO_TEST_TERMS, TooBig, field_for


@dataclass(frozen=True)
class ChainedForm:
    """X = T1(q), v = T2(q) u, with ``chains[j]`` the indices of x_{j,2} … x_{j,nj} in X."""

    reduced: Reduced
    X: sp.Matrix
    T2: sp.Matrix
    T2inv: sp.Matrix
    u: tuple[sp.Symbol, ...]
    chains: tuple[tuple[int, ...], ...]
    domain: tuple[sp.Expr, ...]
    method: str
    h1: sp.Expr | None
    h2: sp.Expr | None
    checks: tuple[Check, ...]
    #: the target q* (T1(q*) = 0, the origin Z = 0 the controller drives to), or None
    target: Target | None = None
    #: how the automatic search rescaled its h1, h2 (``--chained auto``), else None
    normalisation: Normalisation | None = None


@dataclass(frozen=True)
class Target:
    """The configuration q* with T1(q*) = 0 (Z = Ψ T1 = 0: where the controller drives the
    robot), ``exact`` or found numerically, and ``how``."""

    q: dict
    exact: bool
    how: str

    def text(self, q: tuple[sp.Symbol, ...]) -> str:
        """``(x, y, theta) = (d, 0, 0)``"""
        names = ", ".join(str(s) for s in q)
        vals = ", ".join(sp.sstr(self.q[s]) if self.exact else f"{float(self.q[s]):.6g}"
                         for s in q)
        return f"({names}) = ({vals})"


def find_target(X: sp.Matrix, q: tuple[sp.Symbol, ...], angles: tuple[sp.Symbol, ...],
                values: dict) -> Target | None:
    """q* with T1(q*) = 0, the target of the controller (Z = Ψ T1(q) = 0, eq. 14).

    q = 0 when T1(0) = 0 (exact); else by elimination: an equation with a single unknown
    in which it enters linearly is solved for it, and when none is left the first
    remaining angle is set to 0 (the target heading); the result is checked exactly,
    T1(q*) = 0. Failing that, Newton's method from q = 0 with the parameters at
    ``values`` (numeric). None if that does not converge either.
    """
    zero = {s: sp.Integer(0) for s in q}
    if all(exact_normal(x.subs(zero)) == 0 for x in X):
        return Target(zero, True, "exact, T1(0) = 0")
    sol = _eliminate(X, q, angles)
    if sol is not None and all(exact_normal(x.subs(sol)) == 0 for x in X):
        return Target(sol, True, "exact, T1(q*) = 0 solved by elimination")
    Xv = X.subs(values)
    if Xv.free_symbols - set(q):
        return None
    f = sp.lambdify(q, Xv, "numpy")
    jac = sp.lambdify(q, Xv.jacobian(q), "numpy")
    z = np.zeros(len(q))
    for _ in range(100):
        with np.errstate(all="ignore"):
            r = np.array(f(*z), dtype=float).reshape(-1)
            if not np.all(np.isfinite(r)):
                return None
            if np.linalg.norm(r) < 1e-12:
                return Target({s: sp.Float(z[i]) for i, s in enumerate(q)}, False,
                              "numeric, Newton's method from q = 0 at the parameters' values")
            try:
                z = z - np.linalg.solve(np.array(jac(*z), dtype=float), r)
            except np.linalg.LinAlgError:
                return None
    return None


def _eliminate(X: sp.Matrix, q: tuple[sp.Symbol, ...], angles: tuple[sp.Symbol, ...]
               ) -> dict | None:
    """Solve T1(q) = 0 by elimination (see :func:`find_target`), or None.

    Which unknowns an equation depends on, and whether it is linear in one, is decided
    exactly over FLINT (:class:`_Dependence`) where T1 is rational in sin, cos; only the
    solved equation is normalised in sympy (normalising every equation in every round took
    70 s for four trailers)."""
    dep = _Dependence(X, q)
    eqs = list(X)
    unknown = list(q)
    sol: dict = {}
    while unknown:
        eqs = [e for e in (dep.reduce(e.subs(sol)) for e in eqs) if e != 0]
        if any(dep.is_constant(e, unknown) for e in eqs):
            return None  # a contradiction: a non-zero constant must vanish
        hit = None
        for e in eqs:
            present = [u for u in unknown if dep.depends(e, u)]
            if len(present) == 1:
                u = present[0]
                if dep.linear(e, u):
                    c = exact_normal(sp.diff(e, u))
                    hit = (u, exact_normal(-(exact_normal(e) - c * u) / c))
                    break
        if hit is None:
            a = next((u for u in unknown if u in angles), None)
            if a is None:
                return None
            hit = (a, sp.Integer(0))
        sol = {k: v.subs(hit[0], hit[1]) for k, v in sol.items()}
        sol[hit[0]] = hit[1]
        unknown.remove(hit[0])
    return {s: exact_normal(sol[s]) for s in q}


class _Dependence:
    """Exact dependence questions about expressions in q, over FLINT when they are
    rational in sin, cos (and small enough), else on sympy's normal form."""

    def __init__(self, X: sp.Matrix, q: tuple[sp.Symbol, ...]):
        self.F = field_for(list(X) + list(q), ZERO_TEST_TERMS)

    def _el(self, e: sp.Expr):
        try:
            return self.F.el(e)
        except TooBig:
            return None

    def reduce(self, e: sp.Expr) -> sp.Expr:
        """0 if e vanishes identically; e itself when FLINT represents it, else its sympy
        normal form (on which the other questions are then read off)."""
        el = self._el(e)
        if el is None:
            return exact_normal(e)
        return sp.Integer(0) if el.is_zero() else e

    def depends(self, e: sp.Expr, u: sp.Symbol) -> bool:
        el = self._el(e)
        if el is None:
            return e.has(u)
        return u in self.F.symbols and not self.F.diff(el, u).is_zero()

    def is_constant(self, e: sp.Expr, unknown: list) -> bool:
        return not any(self.depends(e, u) for u in unknown)

    def linear(self, e: sp.Expr, u: sp.Symbol) -> bool:
        """e = c u + r with c != 0 free of u (and of nothing else asked here)."""
        el = self._el(e)
        if el is None:
            c = exact_normal(sp.diff(e, u))
            return c != 0 and not c.has(u)
        c = self.F.diff(el, u)
        return not c.is_zero() and self.F.diff(c, u).is_zero()


def target_check(red: Reduced, X: sp.Matrix, domain: list[sp.Expr]
                 ) -> tuple[Check, Target | None]:
    """The target q* (:func:`find_target`) must lie inside every domain: the transform's
    (T1 a change of coordinates, T2 invertible: eqs. 8-11), rank S = m (eq. 3) and
    rank B1 = m (eq. 7; B3 = T2ᵀ B1 then has full rank, B3⁺ of eq. 31 exists).

    The check lists the domains; it fails, naming the set, when q* lies outside one.
    """
    spec = red.spec
    q = red.q
    m = red.S.cols
    values = {s: v for s, v in spec.known}
    values.update({p.symbol: p.true for p in spec.unknown})
    tgt = find_target(X, q, spec.angles, values)
    parts = ["T1, T2 valid " + (("where " + ", ".join(f"{sp.sstr(d)} != 0" for d in domain))
                                if domain else "everywhere")]
    for name, rs in (("S", red.S_rank), ("B1", red.B1_rank)):
        parts.append(f"rank {name} = {m} " + (f"except where {rs.describe()}" if rs.pieces
                                             else "everywhere")
                     + ("; " + name + " undefined where "
                        + ", ".join(f"{sp.sstr(f)} = 0" for f in rs.undefined)
                        if rs.undefined else ""))
    listing = "domain: " + "; ".join(parts)
    if tgt is None:
        return Check("target inside the domain", False, "not established",
                     "no q with T1(q) = 0 found (elimination, then Newton's method from "
                     f"q = 0); {listing}"), None
    at = tgt.q
    bad = []
    out = [d for d in domain if vanishes_at(d, at, values)]
    if out:
        bad.append("outside the transform's domain (" + ", ".join(f"{sp.sstr(d)} = 0"
                                                                   for d in out) + ")")
    for name, rs in (("S", red.S_rank), ("B1", red.B1_rank)):
        hit = rs.hits(at, values)
        if hit is None:
            continue
        if hit in [(f,) for f in rs.undefined]:
            bad.append(f"where {name} is undefined ({sp.sstr(hit[0])} = 0)")
        else:
            bad.append(f"where rank {name} < {m} ("
                       + " and ".join(f"{sp.sstr(f)} = 0" for f in hit) + ")")
    how = ("exact" if tgt.exact else "numeric") + f" at the target q*: {tgt.text(q)}"
    if bad:
        return Check("target inside the domain", False, how,
                     f"the target {tgt.text(q)}, where T1 = 0, lies " + " and ".join(bad)
                     + f"; {listing}"), tgt
    return Check("target inside the domain", True, how, listing), tgt


def full_domain(domain: list[sp.Expr], *sets: RankSet) -> list[sp.Expr]:
    """The transform's domain and the sets where S or B1 lose rank or are undefined:
    every expression that must not vanish for the controller to be defined."""
    extra: list[sp.Expr] = []
    for rs in sets:
        extra += list(rs.domain())
    return domain + [e for e in _unique_factors(extra)
                     if not any(simp(e - g) == 0 or simp(e + g) == 0 for g in domain)]


def chained_field(X: sp.Matrix, u: tuple[sp.Symbol, ...],
                  chains: tuple[tuple[int, ...], ...]) -> sp.Matrix:
    """Right-hand side of (8): ẋ1 = u1, ẋ_{j,i} = u1 x_{j,i+1}, ẋ_{j,nj} = u_{j+1}."""
    F = sp.zeros(X.rows, 1)
    F[0] = u[0]
    for j, ch in enumerate(chains):
        for a, b in zip(ch[:-1], ch[1:], strict=True):
            F[a] = u[0] * X[b]
        F[ch[-1]] = u[j + 1]
    return F


def generator_of(red: Reduced, h1: sp.Expr) -> tuple[int, sp.Expr]:
    """The generator of the construction (10) for h1: the column s_g of S with
    L_{s_g} h1 ≢ 0 (a constant preferred), and that Lie derivative, the scale of
    f1 = s_g / (dh1·s_g) (NOTES item 6)."""
    q, S = red.q, red.S
    a = [simp(lie_derivative(h1, S[:, k], q)) for k in range(S.cols)]
    order = sorted(range(S.cols), key=lambda k: (a[k] == 0, not a[k].is_number, k))
    g = order[0]
    if a[g] == 0:
        raise PropertyError(red.spec.source, "chained form",
                            "dh1 annihilates every input field (L_s h1 = 0): h1 cannot be x1",
                            key="chained.h1")
    return g, a[g]


def construct_from_h(red: Reduced, h1: sp.Expr, h2: sp.Expr) -> tuple[sp.Matrix, str, list]:
    """Construction (10) for two inputs, with the generator rescaled so that dh1·s1 = 1.

    The generator is the input field s_k with L_{s_k} h1 ≢ 0 (NOTES item 6), divided by
    that Lie derivative; x_{1,2} = h2 and x_{1,i+1} = L_{f1} x_{1,i}.
    """
    q, S = red.q, red.S
    n = len(q)
    g, scale = generator_of(red, h1)
    a = {g: scale}
    f1 = S[:, g] / a[g]
    chain = [simp(h2)]
    for _ in range(n - 2):
        chain.append(simp(lie_derivative(chain[-1], f1, q)))
    X = sp.Matrix([simp(h1)] + chain)
    scaled = "" if a[g] == 1 else f", rescaled by 1/({a[g]})"
    method = f"construction (10) from h1, h2; generator s1 = column {g + 1} of S{scaled}"
    domain = [] if a[g].is_number else [a[g]]
    return X, method, domain


@dataclass(frozen=True)
class _Transform:
    """X = T1(q) and where it came from, before T2 is derived (see :func:`chained_form`)."""

    X: sp.Matrix
    chains: tuple[tuple[int, ...], ...]
    method: str
    domain: list[sp.Expr]
    h1: sp.Expr | None = None
    h2: sp.Expr | None = None
    T2_given: sp.Matrix | None = None
    normalisation: Normalisation | None = None


def chained_form(red: Reduced, mode: str = "spec") -> ChainedForm:
    """Chained form of the kinematics, from the spec's data or the automatic search."""
    src = red.spec.source
    q, S = red.q, red.S
    m = S.cols
    if mode not in ("spec", "auto"):
        raise SpecError(src, "chained", f"unknown mode {mode!r} (spec, auto)")
    checks: list[Check] = [controllability_check(red)]
    try:
        tf = _transform(red, mode)
    except PropertyError as exc:  # the table keeps the controllable row (growth vector)
        exc.partial = (*exc.partial, *checks)
        raise
    for j, c in enumerate(tf.chains):
        if len(c) < 1:
            raise SpecError(src, "chained.chains", f"chain {j + 1} is empty")
    u = tuple(sp.Symbol(f"u{i + 1}", real=True) for i in range(m))
    A, T2, detA = _feedback(red, tf, checks)
    domain = list(tf.domain)
    if not detA.is_number:
        domain.append(detA)
    X = tf.X
    jac = X.jacobian(q)
    detJ = jacobian_det(X, q)
    if detJ == 0:
        raise PropertyError(src, "chained form", "T1 is not a change of coordinates: "
                            "det(dT1/dq) = 0", key="chained.T1")
    if not detJ.is_number:
        domain.append(detJ)
    domain = _unique_factors(domain)

    Xdot = jac * S * T2 * sp.Matrix(u)
    res = zero_test(Xdot - chained_field(X, u, tf.chains), domain=domain)
    if not res.ok:
        raise PropertyError(src, "chained form exact",
                            f"dX/dt - F_chained has {res.offending}", key="chained")
    checks.append(Check("chained form exact (X' = chained field)", True, res.how,
                        ("valid where " + ", ".join(f"{sp.sstr(d)} != 0" for d in domain))
                        if domain else "valid everywhere"))
    check, target = target_check(red, X, domain)
    checks.append(check)
    domain = full_domain(domain, red.S_rank, red.B1_rank)
    return ChainedForm(reduced=red, X=X, T2=T2, T2inv=A, u=u, chains=tuple(tf.chains),
                       domain=tuple(domain), method=tf.method, h1=tf.h1, h2=tf.h2,
                       checks=tuple(checks), target=target, normalisation=tf.normalisation)


def jacobian_det(X: sp.Matrix, q: tuple[sp.Symbol, ...]) -> sp.Expr:
    """det(∂T1/∂q) up to a non-zero constant, as a product of its factors (trigonometric
    atoms such as cos(theta1 - theta2) and polynomials), exactly: over FLINT
    (:class:`~codegen.symbolic.flint_field.FlintTrig`) when T1 is rational in sin, cos of
    the angles, else by sympy (Berkowitz, then :func:`simp`). Only where it vanishes
    matters (the domain), and 0 means T1 is not a change of coordinates.

    The FLINT determinant is factored in the angles of q and, failing that, in relative
    angles φ_i = a_i − a_{i+1} (the last angle kept): Z[sin, cos]/(sin² + cos² − 1) does
    not factor uniquely, and five trailers' numerator is one irreducible 231-term
    polynomial in the angles of q but a product of powers of cos φ_i in the relative ones
    (where the sympy route took over 20 minutes).
    """
    F = field_for(list(X) + list(q))
    if any(F.el(x) is None for x in X):
        return simp(X.jacobian(q).det(method="berkowitz"))
    for relative in (False, True):
        out = _factored_det(X, q, relative)
        if out is not None:
            return out
    # a factor mixing angles and other coordinates ((x sin a - y cos a)^2): the sympy
    # route writes it as a power of a smaller factor, which the domain shows
    return simp(X.jacobian(q).det(method="berkowitz"))


def _factored_det(X: sp.Matrix, q: tuple[sp.Symbol, ...], relative: bool) -> sp.Expr | None:
    """det(∂X/∂q) as a product of trigonometric atoms and polynomials free of the angles,
    over FLINT in the angles of q or (``relative``) in relative angles; None if a factor is
    neither. The change to relative angles is unimodular with determinant 1."""
    angles = [s for s in q if s in trig_symbols(list(X))]
    back: dict = {}
    qs = list(q)
    if relative:
        if len(angles) < 2:
            return None
        phi = [sp.Dummy(f"phi{i}", real=True) for i in range(len(angles))]
        sub = {a: sp.Add(*phi[i:]) for i, a in enumerate(angles)}
        back = {p: angles[i] - angles[i + 1] for i, p in enumerate(phi[:-1])}
        back[phi[-1]] = angles[-1]
        X = X.xreplace(sub)
        qs = [phi[angles.index(s)] if s in sub else s for s in q]
    F = field_for(list(X) + qs)
    rows = F.vec(X)
    assert rows is not None  # the caller checked that every entry is rational
    det = F.det([[F.diff(r, qi) for qi in qs] for r in rows])
    if det.is_zero():
        return sp.Integer(0)
    factors = F.trig_factors(det)
    atoms = {a for a, _ in F.atoms()}
    if factors is None or any(b not in atoms and b.has(*F.angles) for b, _ in factors):
        return None
    out = sp.Integer(1)
    for b, e in factors:
        out *= b.xreplace(back) ** e
    return out


def _transform(red: Reduced, mode: str) -> _Transform:
    """T1 from the automatic search (``mode == "auto"`` or no [chained] data), from the
    spec's h1, h2 (construction (10)), or the spec's T1 (and T2) as given."""
    spec = red.spec
    src = spec.source
    q, S = red.q, red.S
    n, m = len(q), S.cols
    ch = spec.chained
    if mode == "auto" or ch.kind == "none":
        if m < 2:
            raise SpecError(src, "chained", f"the automatic search needs two or more inputs "
                            f"(m = {m}); give T1 and chains in the [chained] table")
        if m > 2:  # the extended Goursat construction (issue 27)
            from codegen.model.search.goursat import construct_multichain, find_multichain

            mc = find_multichain(q, S, spec.angles, model=src)
            X, chains, domain = construct_multichain(q, S, mc)
            return _Transform(X, chains, f"automatic search ({mc.method})", domain, mc.h1)
        from codegen.model.search import find_chained_hints

        hints = find_chained_hints(q, S, spec.angles, model=src)
        X, method, domain = construct_from_h(red, hints.h1, hints.h2)
        return _Transform(X, (tuple(range(1, n)),), f"automatic search ({hints.method}); "
                          f"{method}", domain + list(hints.domain), hints.h1, hints.h2,
                          normalisation=hints.normalisation)
    if ch.kind == "h":
        X, method, domain = construct_from_h(red, ch.h1, ch.h2)
        return _Transform(X, (tuple(range(1, n)),), method, domain, ch.h1, ch.h2)
    assert ch.chains is not None
    return _Transform(simp_matrix(ch.T1), ch.chains,
                      "given T1" + (" and T2" if ch.T2 is not None else "; T2 from T1"), [],
                      T2_given=ch.T2)


def _feedback(red: Reduced, tf: _Transform, checks: list[Check]
              ) -> tuple[sp.Matrix, sp.Matrix, sp.Expr]:
    """u = A(q) v (u1 = ẋ1, u_{j+1} = ẋ_{j,nj}) and T2 = A⁻¹, or the spec's T2 checked
    against A (its check appended to ``checks``): (A, T2, det A)."""
    src = red.spec.source
    q, S = red.q, red.S
    m = S.cols
    rows = [tf.X[0]] + [tf.X[c[-1]] for c in tf.chains]
    A = sp.Matrix([[simp(lie_derivative(r, S[:, k], q)) for k in range(m)] for r in rows])
    detA = simp(A.det(method="berkowitz"))  # division-free: bareiss cancels every step
    if detA == 0:
        raise PropertyError(src, "chained form",
                            f"the feedback u = A(q) v is singular: A = {sp.sstr(A)}",
                            key="chained")
    T2 = inverse(A, detA)  # detA is simplified and non-zero
    if tf.T2_given is not None:
        res = zero_test(tf.T2_given * A - sp.eye(m))
        if not res.ok:
            raise PropertyError(src, "chained form",
                                f"the given T2 is not the feedback of T1: T2 A - I has "
                                f"{res.offending}, where A = {sp.sstr(A)} (u = A v)",
                                key="chained.T2")
        T2 = simp_matrix(tf.T2_given)
        checks.append(Check("T2 consistent with T1", True, res.how))
    return A, T2, detA


def controllability_check(red: Reduced) -> Check:
    """The accessibility rank must be n before any h1, h2 or T1 is used (the spec's or
    the search's): a chained system is controllable, so with rank < n no transform exists
    and the spec's hints cannot be right. For two inputs and one chain the Lie flag must
    also grow by one per bracket (2, 3, …, n); the search tests the finer conditions."""
    spec = red.spec
    q, S = red.q, red.S
    n, m = len(q), S.cols
    try:
        acc = accessibility(q, S, spec.angles)
    except ValueError:
        return Check("controllable (accessibility rank = n)", True, "not established: S is "
                     "not rational in the coordinates and sin/cos of the angles",
                     "the chained form is verified exactly instead")
    if not acc.ok:
        raise PropertyError(spec.source, "controllable", acc.text(), key="constraints")
    need = tuple(range(2, n + 1))
    if m == 2 and acc.growth != need:
        raise PropertyError(spec.source, "chained form",
                            f"the growth of the distributions is "
                            f"{', '.join(map(str, acc.growth))} (needs "
                            f"{', '.join(map(str, need))}): no single chain (8) exists, "
                            "whatever h1/h2 or T1 is given", key="chained")
    return Check("controllable (accessibility rank = n)", True, acc.how, acc.text())


def _unique_factors(exprs: list[sp.Expr]) -> list[sp.Expr]:
    """Distinct non-constant factors of the expressions that must not vanish.

    Factoring treats sin a and cos a as independent, so a factor can hide another one
    (-(x sin - y cos)^2 comes out as x^2 cos^2 - x^2 + ...): a factor that another
    factor divides exactly (the exact quotient of :func:`simp` has a constant
    denominator) is replaced by the quotient.
    """
    out: list[sp.Expr] = []
    for e in exprs:
        # a rational function (det = -1/cos(phi)) is singular where its numerator vanishes
        # and undefined where its denominator does: both factors bound the domain
        num, den = sp.fraction(sp.together(expand_multiples(e)))
        factors = []
        for part in (num, den):
            try:
                factors += expr_factor_list(part)[1]
            except sp.PolynomialError:
                factors.append((part, 1))
        for f, _ in factors:
            f = simp(f)
            if f.is_number or f.is_positive:  # a positive parameter (l) never vanishes
                continue
            if not any(simp(f - g) == 0 or simp(f + g) == 0 for g in out):
                out.append(f)
    # a factor that a smaller one divides: keep the quotient (f != 0 iff g, r != 0)
    for _ in range(4):
        changed = False
        for i, f in enumerate(out):
            for g in out:
                if g is f or node_count(g) >= node_count(f):
                    continue
                r = trig_normal(f / g)  # exact cancellation (simp may keep f / g)
                if r is not None and sp.fraction(sp.together(r))[1].is_number:
                    rest = [h for h in out if h is not f]
                    keep = not (r.is_number or r.is_positive or any(
                        simp(r - h) == 0 or simp(r + h) == 0 for h in rest))
                    out = out[:i] + ([r] if keep else []) + out[i + 1:]
                    changed = True
                    break
            if changed:
                break
        if not changed:
            break
    return out
