"""Stage 1: reduce the constrained dynamics with S(q) (eqs. 3-7)."""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import numpy as np
import sympy as sp

from codegen.errors import PropertyError
from codegen.spec.reader import ModelSpec
from codegen.symbolic import (
    RankSet,
    exact_normal,
    expand_multiples,
    nonvanishing,
    rank_deficient_set,
    sample_points,
    simp,
    simp_matrix,
    sin_cos,
    trig_symbols,
    zero_test,
)
from codegen.symbolic.derivative import Differentiator


@dataclass(frozen=True)
class Check:
    """One verified property: name, outcome, how it was established, and a detail; a
    ``warning`` is something the user should act on that does not fail the check."""

    name: str
    ok: bool
    how: str
    detail: str = ""
    warning: str = ""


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
    #: where rank S < m and where rank B1 < m, exactly (``RankSet``: maximal minors)
    S_rank: RankSet = field(default_factory=lambda: RankSet(0, ()))
    B1_rank: RankSet = field(default_factory=lambda: RankSet(0, ()))
    #: what the columns of S mean when S was computed from J (:func:`choose_basis`)
    S_meaning: tuple[str, ...] = ()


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


def rref_basis(J: sp.Matrix) -> sp.Matrix:
    """sympy's null-space basis of J (pivots of the row echelon form), denominators
    cleared: the basis before :func:`choose_basis`, kept for a J with dependent rows.

    tan/cot/sec/csc are rewritten in sin and cos first, so that their denominators are
    cleared too (the knife edge would otherwise get s1 = (1, tan(phi), 0)).
    """
    cols = []
    for vec in J.nullspace(simplify=True):
        vec = simp_matrix(vec).applyfunc(lambda e: sp.together(sin_cos(e)))
        den = sp.lcm([sp.fraction(e)[1] for e in vec])
        cols.append(simp_matrix((vec * den).applyfunc(sp.cancel)))
    return sp.Matrix.hstack(*cols)


@dataclass(frozen=True)
class Basis:
    """A null-space basis S of J (eq. 3), what its columns mean, and where it loses rank.

    ``meaning[k]`` says what v_{k+1} is: ``"speed of a point"`` (the angles fixed),
    ``"rate of theta"`` (theta turns, the other angles fixed, the points moving as little
    as possible), or ``"pivot on x, y"`` (the textbook construction).
    """

    S: sp.Matrix
    meaning: tuple[str, ...]
    rank_set: RankSet
    candidates: int


#: at most this many candidate bases get their exact rank set computed
MAX_BASES = 30


def choose_basis(J: sp.Matrix, q: tuple[sp.Symbol, ...] | None = None,
                 angles: tuple[sp.Symbol, ...] = ()) -> Basis:
    """A basis S(q) of the null space of J(q) (J S = 0, eq. 3), of full rank wherever
    possible.

    The textbook basis (pivot columns of J, denominators cleared) can lose rank where
    the pivot vanishes although J does not: for J = [sin, -cos, d] (the centre of mass
    ahead of the axle) it is [[cos, -d], [sin, 0], [0, sin]], of rank 1 at theta = 0.
    Candidate columns, in this order of preference:

    1. speed of a point: null vectors of J with every angle rate 0 (a basis of the null
       space of J restricted to the non-angle coordinates, itself chosen by this function);
    2. rate of an angle a: entry a equal to 1, the other angles 0, the other coordinates
       the least-norm solution of J w = 0 (for J = [sin, -cos, d]: (-d sin, d cos, 1), the
       turn about the axle point); for a coordinate that J does not involve, e_a;
    3. the pivot columns of every choice of k pivot coordinates of J (k x n).

    Each column is cleared of denominators and divided by the gcd of its entries, then
    scaled to a unit angle entry (a rate of that angle) or else to a unit-length motion of
    the non-angle coordinates (a speed of a point), when that factor never vanishes.

    Combinations of m = n - k candidates are taken in order of preference (those of
    generic rank m at three fixed sample points); the first whose exact rank set
    (:func:`rank_deficient_set`: the common zeros of its maximal minors) is empty and
    whose entries are defined everywhere wins, else the best of the first
    :data:`MAX_BASES` (no rank loss, then defined everywhere, then fewest pieces of the
    set). Its columns are ordered speeds of points first (v1 the forward speed, as in
    the paper), then in order of preference. Deterministic: a fixed order, seeded sample
    points, exact normal forms; no random choice and no ``simplify``. Angles are the
    declared ``angles`` plus every coordinate inside a trig argument of J.
    """
    n, k = J.cols, J.rows
    q = tuple(q) if q is not None else tuple(sp.Dummy(f"q{i + 1}") for i in range(n))
    Js = J.applyfunc(exact_normal)
    in_trig = trig_symbols(Js)
    ang = [i for i, s in enumerate(q) if s in angles or s in in_trig]
    pivots = []
    for P in combinations(range(n), k):
        det = exact_normal(Js.extract(list(range(k)), list(P)).det(method="berkowitz"))
        if det != 0:
            pivots.append((P, det))
    if pivots and n - k >= 1:
        cands = _candidates(Js, q, ang, pivots)
        best = _best_combination(cands, n, n - k)
        if best is not None:
            return Basis(best[1], best[2], best[3], len(cands))
    # dependent rows, nothing free, or no combination of full rank (which cannot happen for
    # J of full row rank: the pivot columns qualify): sympy's echelon form
    S = rref_basis(J)
    return Basis(S, tuple("pivot" for _ in range(S.cols)), rank_deficient_set(S), 1)


class _Candidates:
    """The candidate columns of :func:`choose_basis` in order of preference, each
    normalised (:func:`_normalise`) and kept once (up to sign), with what it means."""

    def __init__(self, q: tuple[sp.Symbol, ...], pos: list[int]):
        self.q = q
        self.pos = pos
        self.items: list[tuple[tuple[sp.Expr, ...], str]] = []

    def add(self, vec: list[sp.Expr], meaning: str, lead: int | None) -> None:
        out = _normalise(vec, lead, self.pos)
        if out is None:
            return
        w, kind = out
        if kind == "point":
            meaning = "speed of a point"
        elif kind == "rate" and lead is not None:
            meaning = f"rate of {self.q[lead]}"
        neg = tuple(-e for e in w)
        if all(w != c and neg != c for c, _ in self.items):
            self.items.append((w, meaning))


def _candidates(Js: sp.Matrix, q: tuple[sp.Symbol, ...], ang: list[int],
                pivots: list[tuple[tuple[int, ...], sp.Expr]]
                ) -> list[tuple[tuple[sp.Expr, ...], str]]:
    """Speeds of points, rates of angles (then of the coordinates J does not involve),
    pivot columns: see :func:`choose_basis`."""
    k, n = Js.shape
    pos = [i for i in range(n) if i not in ang]
    cands = _Candidates(q, pos)
    # 1. speed of a point
    Jp = Js.extract(list(range(k)), pos)
    p_full = any(set(P) <= set(pos) for P, _ in pivots)  # Jp has full row rank k
    if ang and len(pos) > k and p_full:  # (no angles: the pivot columns below are it)
        sub = choose_basis(Jp, tuple(q[i] for i in pos), ())
        for c in range(sub.S.cols):
            vec = [sp.Integer(0)] * n
            for r, i in enumerate(pos):
                vec[i] = sub.S[r, c]
            cands.add(vec, "speed of a point", None)
    # 2. rate of an angle (the angles J involves), then of the coordinates it does not
    free = [i for i in range(n) if all(Js[r, i] == 0 for r in range(k))]
    for a in ang:
        if a in free:
            continue
        w_pos = _least_norm(Jp, -Js[:, a]) if p_full else None
        if w_pos is None:
            continue
        vec = [sp.Integer(0)] * n
        vec[a] = sp.Integer(1)
        for r, i in enumerate(pos):
            vec[i] = w_pos[r]
        cands.add(vec, f"rate of {q[a]} (scaled)", a)
    for i in free:
        vec = [sp.Integer(0)] * n
        vec[i] = sp.Integer(1)
        cands.add(vec, f"rate of {q[i]}", i)
    # 3. pivot columns
    for P, det in pivots:
        adj = Js.extract(list(range(k)), list(P)).adjugate()
        for f in range(n):
            if f in P:
                continue
            vec = [sp.Integer(0)] * n
            vec[f] = det
            wP = -adj * Js[:, f]
            for r, i in enumerate(P):
                vec[i] = wP[r]
            cands.add(vec, "pivot on " + ", ".join(str(q[i]) for i in P), f)
    return cands.items


def _best_combination(cands: list[tuple[tuple[sp.Expr, ...], str]], n: int, m: int
                      ) -> tuple[tuple, sp.Matrix, tuple[str, ...], RankSet] | None:
    """The best m candidates (see :func:`choose_basis`): (key, S, meanings, rank set)."""
    syms = sorted({s for c, _ in cands for e in c for s in e.free_symbols},
                  key=lambda s: s.name)
    pts = sample_points(syms or [sp.Symbol("_")], n=3, seed=11)
    fcols = [sp.lambdify(syms, list(c), "numpy") for c, _ in cands]
    vals = [[np.array([complex(v) for v in np.broadcast_arrays(*f(*[pt[s] for s in syms]))],
                      dtype=complex) for pt in pts] for f in fcols]
    best = None
    tried = 0
    for combo in combinations(range(len(cands)), m):
        if not all(np.linalg.matrix_rank(np.column_stack([vals[c][j] for c in combo]),
                                         tol=1e-9) == m for j in range(len(pts))):
            continue
        # the speeds of points first (v1 = forward speed, as in the paper), then the rest
        combo = tuple(sorted(combo, key=lambda c: (cands[c][1] != "speed of a point", c)))
        S = sp.Matrix([[cands[c][0][i] for c in combo] for i in range(n)])
        rs = rank_deficient_set(S)
        tried += 1
        key = (not rs.empty, bool(rs.undefined), len(rs.pieces))
        if best is None or key < best[0]:
            best = (key, S, tuple(cands[c][1] for c in combo), rs)
        if key == (False, False, 0) or tried >= MAX_BASES:
            break
    return best


def _least_norm(Jp: sp.Matrix, b: sp.Matrix) -> sp.Matrix | None:
    """The least-norm solution w of Jp w = b (Jp of full row rank), or None."""
    k, p = Jp.shape
    if p == 0 or p < k:
        return None
    if p == k:
        det = exact_normal(Jp.det(method="berkowitz"))
        return None if det == 0 else (Jp.adjugate() * b) / det
    G = (Jp * Jp.T).applyfunc(exact_normal)
    det = exact_normal(G.det(method="berkowitz"))
    if det == 0:
        return None
    return Jp.T * (G.adjugate() * b) / det


def _normalise(vec: list[sp.Expr], lead: int | None, point: list[int]
               ) -> tuple[tuple[sp.Expr, ...], str] | None:
    """A candidate column in its plainest form (see :func:`choose_basis`) and what it
    means now (``"rate"``, ``"point"`` or ``""``), or None if it is 0.

    Denominators are cleared (they vanish where the column is undefined) and the gcd of
    the entries taken out (it vanishes where the column does); then the column is divided
    by its ``lead`` entry (a rate of that angle), or else by the length of its ``point``
    part (a speed of a point), when that factor provably never vanishes. The lead entry,
    else the first non-zero entry, gets a positive sign.
    """
    es = [sp.together(expand_multiples(sin_cos(sp.sympify(e)))) for e in vec]
    if all(e == 0 for e in es):
        return None
    nums, dens = zip(*(sp.fraction(e) for e in es), strict=True)
    D = sp.lcm_list(list(dens))
    w = [sp.cancel(nu * D / de) for nu, de in zip(nums, dens, strict=True)]
    g = sp.gcd_list([e for e in w if e != 0])
    if g != 0 and g != 1:
        w = [sp.cancel(e / g) for e in w]
    scale, kind = None, ""
    if lead is not None and w[lead] != 0 and nonvanishing(w[lead]):
        scale, kind = w[lead], "rate"
    elif point and any(w[i] != 0 for i in point):
        r = sp.sqrt(exact_normal(sp.Add(*(w[i] ** 2 for i in point))))
        if not any(isinstance(x, sp.Abs) or (x.is_Pow and not x.exp.is_Integer)
                   for x in sp.preorder_traversal(r)) and nonvanishing(r):
            scale, kind = r, "point"
    if scale is not None and scale != 1:
        w = [e / scale for e in w]
    w = [exact_normal(e) for e in w]
    ref = w[lead] if lead is not None and w[lead] != 0 else next(e for e in w if e != 0)
    if ref.could_extract_minus_sign():
        w = [-e for e in w]
    return tuple(w), kind


def time_derivative(A: sp.Matrix, q: tuple[sp.Symbol, ...], qdot: sp.Matrix) -> sp.Matrix:
    """Ȧ = Σ ∂A/∂q_i q̇_i for a matrix A(q)."""
    out = sp.zeros(*A.shape)
    d = Differentiator()  # one memo: the entries share subexpressions
    for i, qi in enumerate(q):
        if qdot[i] != 0:
            # entry-wise: Matrix.diff goes through the array-derivative machinery (seconds
            # for the two-trailer T2); sympy.diff walks the tree (Mdot3 of four trailers)
            out += A.applyfunc(lambda e, qi=qi: d(e, qi)) * qdot[i]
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


def _rank_B1_reason(S: sp.Matrix, B: sp.Matrix, q: tuple, m: int) -> str:
    """Why rank B1 < m, for the message: fewer inputs than velocities (structurally
    underactuated: no B helps), or a column of B with a part outside the range of S, the
    constraint forces' directions, which S^T B drops (the paper's printed unicycle B,
    NOTES item 1: forces across the heading), or neither (the inputs are dependent)."""
    r = B.cols
    if r < m:
        return (f"structurally underactuated: B has {r} columns (inputs) for m = {m} "
                f"velocities, so rank B1 <= {r} < m for any B; the law (31) needs "
                "B3 B3^T invertible, r >= m (NOTES item 3): add inputs or choose a model "
                "with fewer velocities")
    syms = sorted(S.free_symbols | B.free_symbols | set(q), key=lambda s: s.name)
    pts = sample_points(syms, seed=5)
    if any(generic_rank(S.row_join(B[:, k]), pts) > m for k in range(r)):
        return ("a column of B has a part outside the range of S, which the constraints "
                "absorb (is B misprinted? the paper's printed unicycle B pushes across the "
                "heading: see docs/errata.md item 1)")
    return "the inputs cannot act on every velocity (the columns of B1 are dependent)"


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

    basis = None
    if spec.S is not None:
        S = spec.S
    else:
        assert spec.J is not None
        basis = choose_basis(spec.J, q, spec.angles)
        S = basis.S
    m = S.cols
    v = tuple(sp.Symbol(f"v{i + 1}", real=True) for i in range(m))
    pts = sample_points(sorted(S.free_symbols, key=lambda s: s.name) or [q[0]], seed=3)
    if generic_rank(S, pts) < m:
        raise PropertyError(src, "rank S = m", f"S = {S.tolist()} has rank < {m}",
                            key="constraints.S")
    S_rank = basis.rank_set if basis is not None else rank_deficient_set(S)
    checks.append(Check("rank S = m", True, "exact (maximal minors of S)",
                        _rank_detail(S_rank, "S", m, spec, basis)))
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
            f"B1 = S^T B = {sp.sstr(B1)} has rank {rk} < m = {m}: "
            + _rank_B1_reason(S, spec.B, q, m), key="dynamics.B")
    B1_rank = rank_deficient_set(B1)
    how = ("exact (det B1)" if B1.rows == B1.cols else
           "exact (maximal minors of B1: det(B1 B1^T) is the sum of their squares)")
    checks.append(Check("rank B1 = m", True, how, _rank_detail(B1_rank, "B1", m)))
    return Reduced(spec=spec, q=q, v=v, S=S, M=spec.M, C=C, G=spec.G, B=spec.B,
                   qdot=qdot_v, M1=M1, C1=C1, G1=G1, B1=B1, checks=tuple(checks),
                   S_rank=S_rank, B1_rank=B1_rank,
                   S_meaning=basis.meaning if basis is not None else ())


def _rank_detail(rs: RankSet, name: str, m: int, spec: ModelSpec | None = None,
                 basis: Basis | None = None) -> str:
    """``rank 2 everywhere`` / ``rank 2 except where sin(theta) = 0``, plus where the
    matrix is undefined and, for S, where it came from."""
    out = f"rank {m} " + ("everywhere" if rs.empty else f"except where {rs.describe()}")
    if rs.undefined:
        out += f"; {name} undefined where " + ", ".join(f"{sp.sstr(f)} = 0"
                                                       for f in rs.undefined)
    if basis is not None:
        out += "; S from J: " + ", ".join(f"v{i + 1} {mm}"
                                          for i, mm in enumerate(basis.meaning))
    elif spec is not None and spec.J is not None and rs.pieces:
        alt = choose_basis(spec.J, spec.q, spec.angles)
        if alt.rank_set.empty and not alt.rank_set.undefined:
            out += (f"; the basis {sp.sstr(alt.S.tolist())} of J's null space has rank {m} "
                    "everywhere (leave S out of the spec to use it)")
    return out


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


__all__ = ["Basis", "Check", "Reduced", "reduce_dynamics", "christoffel_C", "choose_basis",
           "rref_basis", "time_derivative", "simp"]
