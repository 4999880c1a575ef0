"""Stage 1: reduce the constrained dynamics with S(q) (eqs. 3-7)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from .errors import PropertyError
from .spec import ModelSpec
from .symbolic import sample_points, simp, simp_matrix, zero_test


@dataclass(frozen=True)
class Check:
    """One verified property: name, outcome, how it was established, and a detail."""

    name: str
    ok: bool
    how: str
    detail: str = ""


@dataclass(frozen=True)
class Reduced:
    """The reduced system (6)-(7): q̇ = S v, M1 v̇ + C1 v + G1 + τ_d1 = B1 τ."""

    spec: ModelSpec
    q: tuple[sp.Symbol, ...]
    v: tuple[sp.Symbol, ...]
    S: sp.Matrix
    M: sp.Matrix
    C: sp.Matrix
    G: sp.Matrix
    B: sp.Matrix
    qdot: sp.Matrix
    M1: sp.Matrix
    C1: sp.Matrix
    G1: sp.Matrix
    B1: sp.Matrix
    checks: tuple[Check, ...]


def christoffel_C(M: sp.Matrix, q: tuple[sp.Symbol, ...], qdot: tuple[sp.Symbol, ...]) -> sp.Matrix:
    """C(q, q̇) from the Christoffel symbols of M, so that Ṁ − 2C is skew (Property 2.2)."""
    n = len(q)
    C = sp.zeros(n, n)
    for k in range(n):
        for j in range(n):
            C[k, j] = sum(
                sp.Rational(1, 2) * (sp.diff(M[k, j], q[i]) + sp.diff(M[k, i], q[j])
                                     - sp.diff(M[i, j], q[k])) * qdot[i]
                for i in range(n))
    return simp_matrix(C)


def _sin_cos(e: sp.Expr) -> sp.Expr:
    """Rewrite tan, cot, sec, csc as quotients of sin and cos (their denominators show)."""
    return (sp.sympify(e).replace(sp.tan, lambda a: sp.sin(a) / sp.cos(a))
            .replace(sp.cot, lambda a: sp.cos(a) / sp.sin(a))
            .replace(sp.sec, lambda a: 1 / sp.cos(a))
            .replace(sp.csc, lambda a: 1 / sp.sin(a)))


def null_space_basis(J: sp.Matrix) -> sp.Matrix:
    """A basis S of the null space of J with denominators cleared (eq. 3).

    tan/cot/sec/csc are rewritten in sin and cos first, so that their denominators are
    cleared too (the knife edge would otherwise get s1 = (1, tan(phi), 0)).
    """
    cols = []
    for vec in J.nullspace(simplify=True):
        vec = simp_matrix(vec).applyfunc(lambda e: sp.together(_sin_cos(e)))
        den = sp.lcm([sp.fraction(e)[1] for e in vec])
        cols.append(simp_matrix((vec * den).applyfunc(sp.cancel)))
    return sp.Matrix.hstack(*cols)


def time_derivative(A: sp.Matrix, q: tuple[sp.Symbol, ...], qdot: sp.Matrix) -> sp.Matrix:
    """Ȧ = Σ ∂A/∂q_i q̇_i for a matrix A(q)."""
    out = sp.zeros(*A.shape)
    for i, qi in enumerate(q):
        if qdot[i] != 0:
            # entry-wise: Matrix.diff goes through the array-derivative machinery (seconds
            # for the two-trailer T2)
            out += A.applyfunc(lambda e, qi=qi: sp.diff(e, qi)) * qdot[i]
    return out


def generic_rank(A: sp.Matrix, points: list[dict]) -> int:
    """Rank of A(q) at generic points: the largest numeric rank over the sample."""
    f = sp.lambdify(sorted(A.free_symbols, key=lambda s: s.name), A, "numpy")
    syms = sorted(A.free_symbols, key=lambda s: s.name)
    best = 0
    for pt in points:
        val = np.array(f(*[pt[s] for s in syms]), dtype=float) if syms else np.array(
            A.evalf(), dtype=float)
        best = max(best, int(np.linalg.matrix_rank(val, tol=1e-9)))
    return best


def reduce_dynamics(spec: ModelSpec) -> Reduced:
    """Eq. (7): M1 = SᵀMS, C1 = Sᵀ(MṠ + CS), G1 = SᵀG, B1 = SᵀB, with q̇ = S v (eq. 4)."""
    src = spec.source
    q = spec.q
    checks: list[Check] = []
    sym = zero_test(spec.M - spec.M.T)
    if not sym.ok:
        raise PropertyError(src, "M symmetric", f"M - M^T has {sym.offending}",
                            key="dynamics.M")
    checks.append(Check("M symmetric", True, sym.how))
    _check_pd(spec, spec.M, "M positive definite", "dynamics.M", checks)

    if spec.S is not None:
        S = spec.S
    else:
        assert spec.J is not None
        S = null_space_basis(spec.J)
    m = S.cols
    v = tuple(sp.Symbol(f"v{i + 1}", real=True) for i in range(m))
    pts = sample_points(sorted(S.free_symbols, key=lambda s: s.name) or [q[0]], seed=3)
    if generic_rank(S, pts) < m:
        raise PropertyError(src, "rank S = m", f"S = {S.tolist()} has rank < {m}",
                            key="constraints.S")
    checks.append(Check("rank S = m", True, "numeric at random points", f"m = {m}"))
    if spec.J is not None:
        js = zero_test(spec.J * S)
        if not js.ok:
            raise PropertyError(src, "J S = 0", f"J S has {js.offending}", key="constraints.S")
        checks.append(Check("J S = 0", True, js.how))

    qdot_v = S * sp.Matrix(v)
    if spec.C is not None:
        C = spec.C.subs(dict(zip(spec.qdot, qdot_v, strict=True)))
        C_src = "given"
    else:
        C = christoffel_C(spec.M, q, spec.qdot).subs(dict(zip(spec.qdot, qdot_v, strict=True)))
        C_src = "Christoffel symbols of M"
    Sdot = time_derivative(S, q, qdot_v)
    M1 = simp_matrix(S.T * spec.M * S)
    C1 = simp_matrix(S.T * (spec.M * Sdot + C * S))
    G1 = simp_matrix(S.T * spec.G)
    B1 = simp_matrix(S.T * spec.B)
    checks.append(Check("C", True, C_src))

    syms = sorted(B1.free_symbols | set(q), key=lambda s: s.name)
    rk = generic_rank(B1, sample_points(syms, seed=5))
    if rk < m:
        raise PropertyError(
            src, "rank B1 = m",
            f"B1 = S^T B = {sp.sstr(B1)} has rank {rk} < m = {m}: the inputs cannot act on "
            "every velocity (is B misprinted? see docs/errata.md item 1)", key="dynamics.B")
    checks.append(Check("rank B1 = m", True, "numeric at random points", f"rank {rk}"))
    return Reduced(spec=spec, q=q, v=v, S=S, M=spec.M, C=C, G=spec.G, B=spec.B,
                   qdot=qdot_v, M1=M1, C1=C1, G1=G1, B1=B1, checks=tuple(checks))


def _check_pd(spec: ModelSpec, M: sp.Matrix, name: str, key: str, checks: list[Check]) -> None:
    """Positive definiteness at random configurations, true and estimated parameters."""
    subs_sets = []
    known = {s: val for s, val in spec.known}
    for attr in ("true", "estimate"):
        d = dict(known)
        d.update({p.symbol: getattr(p, attr) for p in spec.unknown})
        subs_sets.append(d)
    for d in subs_sets:
        Mq = M.subs(d)
        syms = sorted(Mq.free_symbols, key=lambda s: s.name)
        f = sp.lambdify(syms, Mq, "numpy")
        for pt in sample_points(syms or [spec.q[0]], seed=7):
            val = np.array(f(*[pt[s] for s in syms]), dtype=float)
            eig = np.linalg.eigvalsh((val + val.T) / 2)
            if eig.min() <= 0:
                raise PropertyError(
                    spec.source, name,
                    f"{sp.sstr(simp_matrix(M))} has eigenvalue {eig.min():.3g} at "
                    + ", ".join(f"{s}={pt[s]:.3g}" for s in syms), key=key)
    checks.append(Check(name, True, "numeric at random points (true and estimated θ)"))


__all__ = ["Check", "Reduced", "reduce_dynamics", "christoffel_C", "null_space_basis",
           "time_derivative", "simp"]
