"""Differential geometry of the kinematics q̇ = S(q) v and the search for h1, h2 (Section 2).

The paper's constructive method for two inputs (eq. (9)-(11), after Proposition 2.1) needs
two functions h1, h2 with

    dh1·Δ1 = 0,  dh1·s1 ≠ 0          (the generator is rescaled to f1 = s1 / (dh1·s1))
    dh2·Δ2 = 0,  dh2·ad_{f1}^{n-2} f2 ≠ 0,

where Δ1 = span{f2, ad_{f1} f2, …, ad_{f1}^{n-2} f2} and Δ2 = span{f2, …, ad_{f1}^{n-3} f2}.
The chain (10), in the ordering of form (8) (NOTES item 5), is x1 = h1, x_{1,2} = h2,
x_{1,i+1} = L_{f1} x_{1,i}; it is chained iff L_{f2} x_{1,i} = 0 for i < n and
L_{f2} x_{1,n} ≠ 0.

:func:`find_chained_hints` finds h1, h2 automatically over an ansatz of elementary
functions. Because dh1·s1 is in general a function a(q) (NOTES item 6), Δ1 and Δ2 depend on
h1 itself, so the conditions are not linear in h1. The search therefore uses the
distributions that do not depend on any choice (the Lie flag E0 ⊂ E1 ⊂ … of span{s1, s2} and
the Cauchy characteristic C of E_{n-3}, which is span{f2, …, ad^{n-4} f2} for every valid
h1): h1 and h2 are first integrals of C (linear conditions), and (h1, h2) is a valid pair
iff (dh1 ∧ dh2) vanishes on E_{n-3} (bilinear). The bilinear condition is solved by trying
minimal-support first integrals as h1 (and, if needed, one-parameter combinations found as
generalized eigenvalues of a matrix pencil), then solving dh2·Δ2 = 0 linearly for h2.
Numbers only locate candidates; every returned pair is rebuilt exactly and verified
symbolically, by exact arithmetic in the rational function field obtained with
t = tan(θ/2) for every angle θ (cos θ = (1 - t²)/(1 + t²), sin θ = 2t/(1 + t²)), in which
an expression is identically zero iff its canonical form is 0.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import sympy as sp
from sympy import QQ
from sympy.polys.fields import FracElement
from sympy.polys.matrices import DomainMatrix

from codegen.errors import PropertyError

__all__ = [
    "Accessibility",
    "ChainedHints",
    "GeometryReport",
    "Normalisation",
    "accessibility",
    "ad",
    "analyze",
    "find_chained_hints",
    "lie_bracket",
    "lie_derivative",
    "rank_generic",
]

HINT = "give h1/h2 or T1/T2 in the spec's [chained] table"
_RANK_TOL = 1e-9
_SEED = 20010901


# ----------------------------------------------------------------------------------------
# Lie derivatives and brackets (plain sympy)
# ----------------------------------------------------------------------------------------


def lie_derivative(h: sp.Expr, f: sp.Matrix, q) -> sp.Expr:
    """Lie derivative L_f h = dh·f = Σ_i (∂h/∂q_i) f_i (used in (10) and in T2)."""
    h = sp.sympify(h)
    return sp.Add(*[sp.diff(h, qi) * f[i] for i, qi in enumerate(q) if f[i] != 0])


def lie_bracket(f: sp.Matrix, g: sp.Matrix, q) -> sp.Matrix:
    """Lie bracket [f, g] = (∂g/∂q) f − (∂f/∂q) g = ad_f g (the brackets of Δ0, Δ1, Δ2)."""
    f = sp.Matrix(f)
    g = sp.Matrix(g)
    qs = list(q)
    return g.jacobian(qs) * f - f.jacobian(qs) * g


def ad(f: sp.Matrix, g: sp.Matrix, q, k: int) -> sp.Matrix:
    """Iterated bracket ad_f^k g = [f, [f, … [f, g]]] (k ≥ 0; ad_f^0 g = g)."""
    if k < 0:
        raise ValueError(f"ad_f^k g needs k >= 0, got {k}")
    out = sp.Matrix(g)
    for _ in range(k):
        out = lie_bracket(f, out, q)
    return out


# ----------------------------------------------------------------------------------------
# Exact algebra: rational functions of the coordinates with t = tan(θ/2) for the angles
# ----------------------------------------------------------------------------------------


def _trig_args(exprs: Iterable[sp.Basic]) -> set[sp.Symbol]:
    """Symbols that appear in the argument of a trigonometric function."""
    out: set[sp.Symbol] = set()
    for e in exprs:
        for at in sp.sympify(e).atoms(sp.sin, sp.cos, sp.tan, sp.cot, sp.sec, sp.csc):
            out |= at.args[0].free_symbols
    return out


class _Alg:
    """The field QQ(coordinates, t_θ, parameters), with θ itself kept as a generator.

    An expression built from rational functions and sin/cos/tan of (sums of multiples of)
    the angles maps to a canonical element; θ and tan(θ/2) are algebraically independent,
    so an identity holds iff it holds in the field. d/dθ = ∂/∂θ + (1 + t²)/2 ∂/∂t.
    """

    def __init__(self, q: Sequence[sp.Symbol], angles: Sequence[sp.Symbol],
                 params: Sequence[sp.Symbol]):
        self.q = tuple(q)
        self.n = len(self.q)
        self.angles = tuple(a for a in self.q if a in set(angles))
        self.params = tuple(params)
        self.t = {a: sp.Dummy(f"t_{a.name}") for a in self.angles}
        self.syms = (*self.q, *self.t.values(), *self.params)
        self.D = QQ.frac_field(*self.syms)
        self.gen = dict(zip(self.syms, self.D.field.gens, strict=True))
        self.one = self.D.one
        self.zero = self.D.zero
        self._cs = {}
        for a, t in self.t.items():
            self._cs[sp.cos(a)] = (1 - t**2) / (1 + t**2)
            self._cs[sp.sin(a)] = 2 * t / (1 + t**2)
        self._cache: dict[sp.Basic, object] = {}
        ring = self.D.field.ring
        self.rgen = dict(zip(self.syms, ring.gens, strict=True))
        self._units = [self.rgen[t] ** 2 + 1 for t in self.t.values()]

    # conversion ------------------------------------------------------------------------
    def el(self, e: sp.Basic):
        """Field element of a sympy expression, or None if it is not rational in t."""
        e = sp.sympify(e)
        if e in self._cache:
            return self._cache[e]
        x = e
        for fn, rep in ((sp.tan, lambda z: sp.sin(z) / sp.cos(z)),
                        (sp.cot, lambda z: sp.cos(z) / sp.sin(z)),
                        (sp.sec, lambda z: 1 / sp.cos(z)),
                        (sp.csc, lambda z: 1 / sp.sin(z))):
            if x.has(fn):
                x = x.replace(fn, rep)
        mp = {at: sp.expand_trig(at).xreplace(self._cs) for at in x.atoms(sp.sin, sp.cos)}
        x = x.xreplace(mp)
        try:
            out = self.D.from_sympy(x)
        except Exception:  # CoercionFailed / PolynomialError: not rational in t
            out = None
        self._cache[e] = out
        return out

    def vec(self, v: sp.Matrix) -> list | None:
        out = [self.el(c) for c in v]
        return None if any(c is None for c in out) else out

    # calculus --------------------------------------------------------------------------
    def diff(self, F, qi: sp.Symbol):
        d = F.diff(self.gen[qi])
        if qi in self.t:
            tg = self.gen[self.t[qi]]
            d = d + F.diff(tg) * (tg**2 + 1) / 2
        return d

    def grad(self, F) -> list:
        return [self.diff(F, qi) for qi in self.q]

    def _pdiff(self, P, qi: sp.Symbol):
        """∂P/∂q_i of a polynomial numerator/denominator (d/dθ = ∂θ + (1 + t²)/2 ∂t)."""
        d = P.diff(self.rgen[qi])
        if qi in self.t:
            tg = self.rgen[self.t[qi]]
            d = d + P.diff(tg) * (tg**2 + 1) * QQ(1, 2)
        return d

    def lie(self, F, f: Sequence) -> object:
        """L_f F over one common denominator, with a single cancellation at the end."""
        terms = [(qi, fi) for qi, fi in zip(self.q, f, strict=True) if fi]
        if not terms or F.numer == 0:
            return self.zero
        N, Dn = F.numer, F.denom
        B = terms[0][1].denom
        for _, fi in terms[1:]:
            B = B.lcm(fi.denom)
        P = N.ring.zero
        for qi, fi in terms:
            dN = self._pdiff(N, qi)
            dD = self._pdiff(Dn, qi)
            num = dN * Dn - N * dD if dD else dN * Dn
            if num:
                P = P + fi.numer * B.exquo(fi.denom) * num
        if not P:
            return self.zero
        return F.new(P, B * Dn * Dn)

    def bracket(self, f: Sequence, g: Sequence) -> list:
        """[f, g]_i = L_f g_i − L_g f_i."""
        return [self.lie(gi, f) - self.lie(fi, g) for fi, gi in zip(f, g, strict=True)]

    def is_const(self, F) -> bool:
        """No coordinate appears (parameters may)."""
        if not hasattr(self, "_coord_idx"):
            self._coord_idx = [i for i, sy in enumerate(self.syms) if sy not in self.params]
        for poly in (F.numer, F.denom):
            for mon in poly.monoms():
                if any(mon[i] for i in self._coord_idx):
                    return False
        return True

    # evaluation ------------------------------------------------------------------------
    def subs(self, F, point: Sequence[tuple]):
        """F at a rational point (raises ZeroDivisionError on a pole)."""
        return F.subs(list(point)) if point else F

    def rational_point(self, rng: np.random.Generator) -> list[tuple]:
        """Random rational point: coordinates, t = tan(θ/2) and θ itself independent."""
        pts = []
        for s in self.q:
            num = int(rng.integers(1, 40)) * (1 if rng.random() < 0.5 else -1)
            pts.append((self.gen[s], QQ(num, int(rng.integers(3, 17)))))
        for t in self.t.values():
            num = int(rng.integers(1, 30)) * (1 if rng.random() < 0.5 else -1)
            pts.append((self.gen[t], QQ(num, int(rng.integers(7, 41)))))
        return pts

    def to_sympy(self, F) -> sp.Expr:
        """Back to sympy, t → tan(θ/2) (used only when no nicer form is found)."""
        e = F.as_expr()
        return e.xreplace({t: sp.tan(a / 2) for a, t in self.t.items()})

    # trigonometric factors ---------------------------------------------------------------
    def atoms(self) -> list[tuple[sp.Expr, list]]:
        """cos/sin of each angle and of sums/differences of two angles, with the
        irreducible polynomial factors of their numerators in t."""
        if hasattr(self, "_atoms"):
            return self._atoms
        cand: list[sp.Expr] = []
        for a in self.angles:
            cand += [sp.cos(a), sp.sin(a)]
        for a, b in itertools.combinations(self.angles, 2):
            cand += [sp.cos(a - b), sp.sin(a - b), sp.cos(a + b), sp.sin(a + b)]
        out = []
        for c in cand:
            F = self.el(c)
            facs = [(p, m) for p, m in F.numer.factor_list()[1]
                    if any(p.diff(self.rgen[t]) != 0 for t in self.t.values())]
            if facs:
                out.append((c, facs))
        self._atoms = out
        return out

    def factors(self, F) -> tuple[sp.Expr, list[tuple[sp.Expr, int]]] | None:
        """F = c · Π b^e with b trigonometric atoms or polynomials free of angles, as
        (c, [(b, e)]); None if some factor is neither."""
        if F == 0:
            return None
        tgens = [self.rgen[t] for t in self.t.values()]
        powers: dict[sp.Expr, int] = {}
        for poly, sign in ((F.numer, 1), (F.denom, -1)):
            p = poly
            for u in self._units:
                while True:
                    qq, r = p.div([u])
                    if r != 0:
                        break
                    p = qq[0]
            for atom, facs in self.atoms():
                while True:
                    trial = p
                    ok = True
                    for fac, mult in facs:
                        for _ in range(mult):
                            qq, r = trial.div([fac])
                            if r != 0:
                                ok = False
                                break
                            trial = qq[0]
                        if not ok:
                            break
                    if not ok:
                        break
                    p = trial
                    powers[atom] = powers.get(atom, 0) + sign
            if any(p.diff(g) != 0 for g in tgens):
                return None
            for b, e in _powers(sp.factor(p.as_expr())):
                powers[b] = powers.get(b, 0) + sign * e
        expr = sp.Mul(*[b**e for b, e in powers.items()])
        G = self.el(expr)
        if G is None or G == 0:
            return None
        # F / G must be a constant c: F.numer * G.denom == c * F.denom * G.numer
        lhs = F.numer * G.denom
        rhs = F.denom * G.numer
        c = lhs.LC / rhs.LC
        if lhs != rhs * c:
            return None
        return sp.Rational(c.numerator, c.denominator), _tan_powers(powers)

    def pretty(self, F, fallback: sp.Expr | None = None) -> sp.Expr:
        """A readable trigonometric form of F (product of trig factors when possible)."""
        if F == 0:
            return sp.Integer(0)
        if self.is_const(F):
            return sp.factor(F.as_expr())
        fac = self.factors(F)
        if fac is not None:
            c, pw = fac
            out = c
            for b, e in pw:
                out = out * b**e
            return out
        if fallback is not None:
            return _display_simplify(fallback)
        return _display_simplify(self.to_sympy(F))


def _tan_powers(powers: dict[sp.Expr, int]) -> list[tuple[sp.Expr, int]]:
    """sin(u)^k / cos(u)^k → tan(u)^k in a factor list."""
    out = dict(powers)
    for b in list(out):
        if isinstance(b, sp.sin) and sp.cos(b.args[0]) in out:
            c = sp.cos(b.args[0])
            k = min(out[b], -out[c]) if out[b] > 0 and out[c] < 0 else 0
            if k:
                out[b] -= k
                out[c] += k
                out[sp.tan(b.args[0])] = out.get(sp.tan(b.args[0]), 0) + k
    return [(b, e) for b, e in out.items() if e != 0]


def _powers(expr: sp.Expr) -> list[tuple[sp.Expr, int]]:
    out = []
    for f in sp.Mul.make_args(expr):
        b, e = f.as_base_exp()
        if b.is_number:
            continue
        out.append((b, int(e) if e.is_Integer else e))
    return out


def _display_simplify(e: sp.Expr) -> sp.Expr:
    """Cheap simplification for display; sp.simplify only for small expressions."""
    e = sp.sympify(e)
    if e.is_number or e.is_Symbol:
        return e
    out = sp.cancel(e) if not e.has(sp.sin, sp.cos, sp.tan) else e
    if sp.count_ops(out) <= 60:
        alt = sp.simplify(out)
        if sp.count_ops(alt) <= sp.count_ops(out):
            out = alt
    return out


# ----------------------------------------------------------------------------------------
# Numerics: seeded random points, parameters replaced by random positive numbers
# ----------------------------------------------------------------------------------------


class _Num:
    """Float evaluation of field elements (or sympy expressions) at seeded points."""

    def __init__(self, alg: _Alg, seed: int = _SEED):
        self.alg = alg
        self.rng = np.random.default_rng(seed)
        self.pvals = {p: float(self.rng.uniform(0.8, 1.7)) for p in alg.params}
        self._idx = {s: i for i, s in enumerate(alg.q)}

    def points(self, k: int) -> np.ndarray:
        n = self.alg.n
        pts = self.rng.uniform(-1.3, 1.3, size=(k, n))
        for i, s in enumerate(self.alg.q):
            if s in self.alg.t:
                pts[:, i] = self.rng.uniform(-1.1, 1.1, size=k)
        return pts

    def args(self, qv: np.ndarray) -> list[float]:
        a = self.alg
        out = [float(v) for v in qv]
        out += [math.tan(float(qv[self._idx[s]]) / 2) for s in a.t]
        out += [self.pvals[p] for p in a.params]
        return out

    def compile(self, elements: Sequence) -> Callable[[np.ndarray], np.ndarray]:
        """Vectorised evaluation of a list of field elements at one point."""
        exprs = [e.as_expr() if isinstance(e, FracElement) else sp.sympify(e) for e in elements]
        if not exprs:
            return lambda qv: np.zeros(0)
        fn = sp.lambdify(self.alg.syms, exprs, "numpy")

        def call(qv: np.ndarray) -> np.ndarray:
            with np.errstate(all="ignore"):
                try:
                    val = np.array(fn(*self.args(qv)), dtype=float)
                except (ZeroDivisionError, TypeError, ValueError, OverflowError):
                    val = np.full(len(exprs), np.nan)
            return val

        return call


def _num_rank(A: np.ndarray, tol: float = _RANK_TOL) -> int:
    if A.size == 0:
        return 0
    s = np.linalg.svd(A, compute_uv=False)
    if s[0] == 0:
        return 0
    return int(np.sum(s > tol * s[0] * max(A.shape)))


def _svd(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Singular values (padded with zeros) and the full right factor V^T (ncols × ncols).

    Rows are padded with zeros instead of asking for ``full_matrices`` (much slower).
    """
    rows, ncols = A.shape
    if rows < ncols:
        A = np.vstack([A, np.zeros((ncols - rows, ncols))])
    _, s, vt = np.linalg.svd(A, full_matrices=False)
    return s, vt


def _null(A: np.ndarray, ncols: int, tol: float = 1e-9) -> np.ndarray:
    """Orthonormal basis (columns) of the null space of A (rows × ncols)."""
    if A.shape[0] == 0:
        return np.eye(ncols)
    s, vt = _svd(A)
    top = s[0] if s[0] > 0 else 1.0
    return vt[s <= tol * top].T


def _normalize_rows(M: np.ndarray) -> np.ndarray:
    if M.size == 0:
        return M
    nrm = np.linalg.norm(M, axis=1)
    keep = nrm > 1e-300
    return M[keep] / nrm[keep, None]


# ----------------------------------------------------------------------------------------
# Ranks
# ----------------------------------------------------------------------------------------


def rank_generic(vectors: list[sp.Matrix], q, *, points: int = 6, seed: int = 0,
                 angles: Sequence[sp.Symbol] | None = None) -> int:
    """Generic rank of span{vectors}: the largest numeric rank at seeded random points.

    Free symbols other than q (parameters) get random positive values. If no sample
    point gives finite values, the rank is computed exactly (``Matrix.rank`` with
    simplification) when the matrix is small.
    """
    if not vectors:
        return 0
    q = tuple(q)
    M = sp.Matrix.hstack(*[sp.Matrix(v) for v in vectors])
    params = sorted(M.free_symbols - set(q), key=str)
    ang = set(angles) if angles is not None else _trig_args(M)
    alg = _Alg(q, [a for a in q if a in ang], params)
    num = _Num(alg, seed=seed + _SEED)
    fn = num.compile(list(M))
    best = -1
    for qv in num.points(points):
        A = fn(qv).reshape(M.shape)
        if np.all(np.isfinite(A)):
            best = max(best, _num_rank(A))
    if best >= 0:
        return best
    if M.rows * M.cols <= 64:
        return int(M.rank(simplify=True))
    raise ValueError("rank_generic: no sample point gives finite values")


class _Span:
    """Numeric generic-rank tests of sets of (field-element) vectors at fixed points."""

    def __init__(self, num: _Num, n: int, npts: int = 6):
        self.num = num
        self.n = n
        self.pts = num.points(npts)
        self._vals: dict[int, np.ndarray] = {}
        self._keep: list = []

    def values(self, vecs: Sequence[Sequence]) -> np.ndarray:
        """Array (npts, n, len(vecs))."""
        out = np.empty((len(self.pts), self.n, len(vecs)))
        todo = [(j, v) for j, v in enumerate(vecs) if id(v) not in self._vals]
        if todo:
            fn = self.num.compile([c for _, v in todo for c in v])
            vals = np.array([fn(p) for p in self.pts]).reshape(len(self.pts), len(todo), self.n)
            for k, (_, v) in enumerate(todo):
                self._vals[id(v)] = vals[:, k, :]
                self._keep.append(v)  # keep v alive so that its id is not reused
        for j, v in enumerate(vecs):
            out[:, :, j] = self._vals[id(v)]
        return out

    def rank(self, vecs: Sequence[Sequence]) -> int:
        if not vecs:
            return 0
        V = self.values(vecs)
        ranks = [_num_rank(V[i]) for i in range(len(self.pts)) if np.all(np.isfinite(V[i]))]
        return max(ranks) if ranks else 0

    def contains(self, vecs: Sequence[Sequence], w: Sequence) -> bool:
        """Is w in span(vecs) at (almost) every sample point?"""
        V = self.values([*vecs, w])
        good = bad = 0
        for i in range(len(self.pts)):
            if not np.all(np.isfinite(V[i])):
                continue
            if _num_rank(V[i]) == _num_rank(V[i][:, :-1]):
                good += 1
            else:
                bad += 1
        return bad == 0 and good > 0


@dataclass(frozen=True)
class Accessibility:
    """The accessibility distribution of q̇ = S(q) v: span of the columns of S and of all
    their iterated Lie brackets (the Lie flag E0 ⊂ E1 ⊂ …, E_{k+1} = E_k + [E0, E_k]).

    A chained system is controllable, so rank n is necessary for any chained transform:
    with ``rank`` < n the state stays on a lower-dimensional submanifold and no h1, h2
    or T1 can exist. ``still`` are the coordinates that no field moves (their row of S
    and of every bracket is zero)."""

    n: int
    rank: int
    growth: tuple[int, ...]
    still: tuple[sp.Symbol, ...]
    how: str
    m: int = 2

    @property
    def ok(self) -> bool:
        return self.rank == self.n

    def text(self, growth: str = "") -> str:
        """One line: the rank, the growth and the coordinates that never move; ``growth``
        replaces the default description of the Lie flag's growth."""
        if not growth:
            g = list(self.growth)
            if not self.ok:  # stalled: the flag stays at the rank from here on
                g += [g[-1]] * max(0, self.n - 1 - len(g))
            growth = f"the growth of the distributions is {', '.join(map(str, g))}"
            if self.m == 2:
                growth += f" (needs {', '.join(str(k) for k in range(2, self.n + 1))})"
        head = (f"the accessibility distribution (the input fields and all their Lie "
                f"brackets) has rank {self.rank}" + (" = n" if self.ok else
                                                     f" < n = {self.n}") + f" ({growth})")
        if self.ok:
            return head
        still = ""
        if self.still:
            names = ", ".join(str(s) for s in self.still)
            still = (f"; {names} never move{'s' if len(self.still) == 1 else ''} (a zero row "
                     "in S and in every bracket)")
        return (f"not controllable: {head}{still}; the state stays on a submanifold of "
                "dimension " + str(self.rank) + ", so no transform to chained form exists "
                "(chained systems are controllable), and it is of no use to " + HINT)


def accessibility(q, S: sp.Matrix, angles: Sequence[sp.Symbol] = ()) -> Accessibility:
    """Rank of the accessibility distribution of q̇ = S(q) v (any number of inputs).

    Brackets exact (rational functions with t = tan(θ/2)); the rank is the generic rank,
    numeric at seeded sample points (:class:`_Span`); ``still`` is exact."""
    q = tuple(q)
    S = sp.Matrix(S)
    n, m = S.shape
    params = sorted(S.free_symbols - set(q), key=str)
    ang = {a for a in q if a in set(angles)} | (_trig_args(S) & set(q))
    alg = _Alg(q, [a for a in q if a in ang], params)
    cols = [alg.vec(S[:, k]) for k in range(m)]
    how = ("Lie brackets exact (rational functions, t = tan(angle/2)); rank generic, "
           "numeric at 6 seeded sample points")
    if any(c is None for c in cols):
        raise ValueError("accessibility: S is not rational in the coordinates and sin/cos "
                         "of the angles")
    span = _Span(_Num(alg), n)
    vecs: list = []
    for c in cols:
        if span.rank([*vecs, c]) > len(vecs):
            vecs.append(c)
    growth = [len(vecs)]
    newest = list(range(len(vecs)))
    while len(vecs) < n and newest:
        added = []
        for j in newest:
            for c in cols:
                b = alg.bracket(c, vecs[j])
                if all(x == 0 for x in b):
                    continue
                if span.rank([*vecs, b]) > len(vecs):
                    vecs.append(b)
                    added.append(len(vecs) - 1)
                    if len(vecs) == n:
                        break
            if len(vecs) == n:
                break
        newest = added
        if added:
            growth.append(len(vecs))
    rank = len(vecs)
    still = () if rank == n else tuple(s for i, s in enumerate(q)
                                       if all(v[i] == 0 for v in vecs))
    return Accessibility(n=n, rank=rank, growth=tuple(growth), still=still, how=how, m=m)


# ----------------------------------------------------------------------------------------
# The report of Proposition 2.1 / the constructive method
# ----------------------------------------------------------------------------------------


def _ad_name(k: int) -> str:
    return "s2" if k == 0 else ("ad_s1 s2" if k == 1 else f"ad_s1^{k} s2")


def _abbrev(e: sp.Basic) -> str:
    """A whole expression replaced by its size: ``<sum of 12 terms>``."""
    e = sp.sympify(e)
    if isinstance(e, sp.Add):
        return f"<sum of {len(e.args)} terms>"
    return f"<expression of {sp.count_ops(e, visual=False) + 1} operations>"


def _short(e: sp.Basic, limit: int = 160) -> str:
    """One-line text of an expression or vector: entries longer than the budget are
    abbreviated whole (:func:`_abbrev`, largest first), never cut mid-expression."""
    if isinstance(e, sp.MatrixBase):
        items = list(e)
        texts = [sp.sstr(c) for c in items]
        for i in sorted(range(len(items)), key=lambda k: (-len(texts[k]), k)):
            if len(", ".join(texts)) + 2 <= limit:
                break
            texts[i] = _abbrev(items[i])
        return "[" + ", ".join(texts) + "]"
    s = sp.sstr(e)
    return s if len(s) <= limit else _abbrev(e)


@dataclass(frozen=True)
class GeometryReport:
    """Distributions of the constructive method (9)-(11) for one choice of generator.

    ``brackets`` are ad_{s1}^k s2 (k = 0 … n-2), ``growth`` the ranks of span{s1, s2},
    span{s1, s2, ad_{s1} s2}, … (chainable systems need 2, 3, …, n); Δ0, Δ1, Δ2 as in the
    paper (rank n, n-1, n-2 needed), with the involutivity of Δ1, Δ2 and [s1, Δ1] ⊂ Δ1.
    These are the conditions for the unscaled generator: when dh1·s1 is not constant the
    construction uses s1/(dh1·s1), whose Δ1, Δ2 differ (see :class:`ChainedHints`).
    """

    generator: int
    brackets: tuple[tuple[str, sp.Matrix], ...]
    growth: tuple[int, ...]
    rank_delta0: int
    rank_delta1: int
    rank_delta2: int
    delta1_involutive: bool
    delta2_involutive: bool
    s1_preserves_delta1: bool
    failures: tuple[str, ...]

    @property
    def n(self) -> int:
        return self.brackets[0][1].rows if self.brackets else 0

    @property
    def ok(self) -> bool:
        return not self.failures

    def text(self) -> str:
        """Multi-line report (``cli show --geometry``)."""
        n = self.n
        g = self.generator
        yn = {True: "yes", False: "NO"}
        lines = [f"generator s1 = column {g + 1} of S, s2 = column {2 - g} "
                 f"(constructive method (9)-(11), n = {n})"]
        for name, v in self.brackets:
            lines.append(f"  {name} = {sp.sstr(list(v))}")
        need = ", ".join(str(k) for k in range(2, n + 1))
        lines.append(f"growth of span{{s1, s2, ad_s1 s2, ...}}: "
                     f"{', '.join(map(str, self.growth))} (chainable needs {need})")
        lines.append(f"rank Δ0 = {self.rank_delta0} (needs {n}), rank Δ1 = {self.rank_delta1}"
                     f" (needs {n - 1}), rank Δ2 = {self.rank_delta2} (needs {n - 2})")
        lines.append(f"Δ1 involutive: {yn[self.delta1_involutive]}; Δ2 involutive: "
                     f"{yn[self.delta2_involutive]}; [s1, Δ1] ⊂ Δ1: "
                     f"{yn[self.s1_preserves_delta1]}")
        if self.failures:
            lines.append("failed conditions (for s1 itself; the search may still succeed with the "
                         "rescaled generator s1/(dh1·s1), docs/errata.md item 6):")
            lines += [f"  - {f}" for f in self.failures]
        else:
            lines.append("all conditions of the constructive method hold")
        return "\n".join(lines)


def analyze(q, S: sp.Matrix, *, generator: int = 0) -> GeometryReport:
    """Brackets, ranks and involutivity of Δ0, Δ1, Δ2 (Section 2, before eq. (10)).

    ``generator`` is the column of S used as s1 (0 or 1); the other column is s2.
    Ranks are generic ranks (numeric at seeded random points).
    """
    q = tuple(q)
    S = sp.Matrix(S)
    n, m = S.shape
    if m != 2:
        raise ValueError(f"analyze: the constructive method is for two inputs, S has {m} columns")
    if generator not in (0, 1):
        raise ValueError(f"analyze: generator must be 0 or 1, got {generator}")
    params = sorted(S.free_symbols - set(q), key=str)
    alg = _Alg(q, [a for a in q if a in _trig_args(S)], params)
    s1 = S[:, generator]
    s2 = S[:, 1 - generator]
    span = _Span(_Num(alg), n)

    def nice(e: sp.Expr) -> sp.Expr:
        # a product of trigonometric factors when the exact form factors so, else simplify
        if e == 0 or sp.sympify(e).is_number:
            return sp.sympify(e)
        F = alg.el(e)
        if F is not None:
            if F == 0:
                return sp.Integer(0)
            fac = alg.factors(F)
            if fac is not None:
                return sp.Mul(fac[0], *[b**x for b, x in fac[1]])
        return _display_simplify(e)

    # ad_{s1}^k s2, k = 0 … n-1 (the last one only for [s1, Δ1] ⊂ Δ1), each simplified
    vecs = [s2.applyfunc(nice)]
    for k in range(1, n):
        b = lie_bracket(s1, vecs[-1], q)
        vecs.append(b.applyfunc(nice) if k < n - 1 else b)
    brackets = tuple((_ad_name(k), vecs[k]) for k in range(n - 1))

    growth = tuple(span.rank([s1, *vecs[: k + 1]]) for k in range(n - 1))
    d1 = vecs[: n - 1]
    d2 = vecs[: n - 2]
    r0 = span.rank([s1, *d1])
    r1 = span.rank(d1)
    r2 = span.rank(d2)
    failures: list[str] = []
    need = tuple(range(2, n + 1))
    if growth != need:
        failures.append(f"the growth of the distributions is {', '.join(map(str, growth))} "
                        f"(needs {', '.join(map(str, need))})")
    if r1 != n - 1:
        failures.append(f"Δ1 has rank {r1} (needs n - 1 = {n - 1})")
    if r2 != n - 2:
        failures.append(f"Δ2 has rank {r2} (needs n - 2 = {n - 2})")

    def show(v: sp.Matrix) -> str:
        return _short(v.applyfunc(nice).T)

    inv1 = inv2 = True
    for i, j in itertools.combinations(range(len(d1)), 2):
        b = lie_bracket(d1[i], d1[j], q)
        if all(c == 0 for c in b):
            continue
        if inv1 and not span.contains(d1, b):
            inv1 = False
            failures.append(f"Δ1 is not involutive: [{_ad_name(i)}, {_ad_name(j)}] = {show(b)}"
                            " is not in Δ1")
        if inv2 and j < len(d2) and not span.contains(d2, b):
            inv2 = False
            failures.append(f"Δ2 is not involutive: [{_ad_name(i)}, {_ad_name(j)}] = {show(b)}"
                            " is not in Δ2")
    pres = span.contains(d1, vecs[n - 1])
    if not pres:
        failures.append(f"[s1, Δ1] ⊄ Δ1: [s1, {_ad_name(n - 2)}] = {_ad_name(n - 1)} = "
                        f"{show(vecs[n - 1])} is not in Δ1")
    return GeometryReport(generator=generator, brackets=brackets, growth=growth,
                          rank_delta0=r0, rank_delta1=r1, rank_delta2=r2,
                          delta1_involutive=inv1, delta2_involutive=inv2,
                          s1_preserves_delta1=pres, failures=tuple(failures))


# ----------------------------------------------------------------------------------------
# The automatic search for h1, h2
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Normalisation:
    """How the search's h1, h2 were rescaled to natural units (see
    :meth:`_Search.normalise`): h1 = c1 · raw_h1, h2 = c2 · raw_h2, c1 and c2 constants
    (in the parameters).

    The chain (10) scales with them: x1 = c1 · raw x1 and x_{1,k} = c2 / c1^(k-2) · raw
    x_{1,k} (f1 = s1 / (dh1·s1) is divided by c1), so Z = Ψ X, and the effect of the same
    gains on it, changes by these factors."""

    raw_h1: sp.Expr
    raw_h2: sp.Expr
    c1: sp.Expr
    c2: sp.Expr

    def factors(self, n: int) -> tuple[sp.Expr, ...]:
        """The factor of each chained coordinate x1, x_{1,2}, …, x_{1,n}."""
        return (self.c1, *[self.c2 / self.c1 ** (k - 2) for k in range(2, n + 1)])

    @property
    def trivial(self) -> bool:
        return self.c1 == 1 and self.c2 == 1

    def text(self, n: int, values: dict | None = None) -> str:
        """One line: the rescaling and its effect on X (and Z)."""
        if self.trivial:
            return ("normalisation: none needed (h1, h2 as found have coefficient 1 on their "
                    "leading term and no constant factor)")

        def val(c: sp.Expr) -> str:
            s = sp.sstr(c)
            if values and not c.is_number:
                v = c.subs(values)
                if v.is_number:
                    s += f" = {float(v):.4g}"
            return s

        names = ["x1"] + [f"x_1{k}" for k in range(2, n + 1)]
        return ("normalisation (natural units: coefficient 1 on the leading term, no "
                f"constant factor): h1 = ({val(self.c1)})*({sp.sstr(self.raw_h1)}), h2 = "
                f"({val(self.c2)})*({sp.sstr(self.raw_h2)}); so, compared with the "
                "unnormalised search result, the chained coordinates (and Z = Psi X, on "
                "which the gains act) are scaled: "
                + ", ".join(f"{nm} × {val(f)}"
                            for nm, f in zip(names, self.factors(n), strict=True)))



@dataclass(frozen=True)
class ChainedHints:
    """h1, h2 of the constructive method (10), checked to give the chained form (8).

    With f1 = s_g / scale (s_g = column ``generator`` of S, scale = L_{s_g} h1, so that
    dh1·f1 = 1, NOTES item 6) and f2 the field of span{s1, s2} annihilated by dh1, the chain
    x1 = h1, x_{1,2} = h2, x_{1,i+1} = L_{f1} x_{1,i} satisfies L_{f2} x_{1,i} = 0 (i < n)
    and L_{f2} x_{1,n} ≠ 0 wherever no expression of ``domain`` vanishes.
    """

    h1: sp.Expr
    h2: sp.Expr
    generator: int
    scale: sp.Expr
    domain: tuple[sp.Expr, ...]
    report: GeometryReport
    method: str
    #: how h1, h2 were rescaled to natural units (None: not rescaled, e.g. n = 2)
    normalisation: Normalisation | None = None


@dataclass
class _Cand:
    """A numerically located pair (h1, h2) over the ansatz basis."""

    h1v: np.ndarray
    T2: tuple[int, ...]
    h2v: np.ndarray
    parts: tuple[int, ...]          # indices of the first-integral circuits combined in h1
    lam: float | None = None        # h1 = u + lam * w for a pencil candidate
    proxy: tuple = ()


@dataclass
class _Found:
    h1: sp.Expr
    h2: sp.Expr
    h1e: object
    h2e: object
    generator: int
    scale: object
    f1: list
    f2: list
    chain: list                     # x_{1,2} … x_{1,n-1}
    last: object                    # L_{f2} x_{1,n}
    key: tuple
    how: str
    normalisation: Normalisation | None = None


def _ansatz(q: Sequence[sp.Symbol], angles: Sequence[sp.Symbol], rnd: int) -> list[sp.Expr]:
    """Basis of round ``rnd`` (0: coordinates, cos/sin of angles, coordinate × cos/sin;
    1: adds tan, coordinate × tan, products of two coordinates, products of the trig
    functions of two angles). The constant is left out (h and h + c are equivalent)."""
    ang = [a for a in q if a in set(angles)]
    lin = [s for s in q if s not in set(angles)]
    out: list[sp.Expr] = []
    if rnd == 0:
        out += list(q)
        for a in ang:
            out += [sp.cos(a), sp.sin(a)]
        for x in lin:
            for a in ang:
                out += [x * sp.cos(a), x * sp.sin(a)]
    else:
        for a in ang:
            out.append(sp.tan(a))
        for x in lin:
            for a in ang:
                out.append(x * sp.tan(a))
        for x, y in itertools.combinations_with_replacement(lin, 2):
            out.append(x * y)
        for a, b in itertools.combinations(ang, 2):
            out += [sp.cos(a) * sp.cos(b), sp.cos(a) * sp.sin(b), sp.sin(a) * sp.cos(b),
                    sp.sin(a) * sp.sin(b)]
        if not ang:
            for x, y, z in itertools.combinations_with_replacement(lin, 3):
                out.append(x * y * z)
    return out


def _circuits(M: np.ndarray, cols: Sequence[int], max_size: int,
              tol: float = 1e-8, limit: int = 400) -> list[tuple[tuple[int, ...], np.ndarray]]:
    """Minimal supports T ⊂ cols with M[:, T] rank deficient, and their kernel vectors
    (length M.shape[1], normalised to largest entry 1), smallest supports first."""
    r = M.shape[1]
    if M.shape[0] == 0:
        out = []
        for k in cols:
            v = np.zeros(r)
            v[k] = 1.0
            out.append(((k,), v))
        return out
    norms = np.linalg.norm(M, axis=0)
    big = float(norms.max()) if norms.size else 0.0
    big = big if big > 0 else 1.0
    out: list[tuple[tuple[int, ...], np.ndarray]] = []
    nonzero = []
    for k in cols:
        if norms[k] <= 1e-9 * big:
            v = np.zeros(r)
            v[k] = 1.0
            out.append(((k,), v))
        else:
            nonzero.append(k)
    safe = np.where(norms > 0, norms, 1.0)
    Mn = M / safe
    found_sets = [frozenset(T) for T, _ in out]
    for size in range(2, max_size + 1):
        for T in itertools.combinations(nonzero, size):
            if any(F <= frozenset(T) for F in found_sets):
                continue
            _, s, vt = np.linalg.svd(Mn[:, T], full_matrices=False)
            if s[-1] < tol * max(s[0], 1e-300):
                y = vt[-1] / safe[list(T)]
                v = np.zeros(r)
                v[list(T)] = y / y[np.argmax(np.abs(y))]
                out.append((T, v))
                found_sets.append(frozenset(T))
                if len(out) >= limit:
                    return out
    return out


def _dot(a: Sequence, b: Sequence):
    out = 0
    for x, y in zip(a, b, strict=True):
        if x and y:
            out = out + x * y
    return out


def _combo(vectors: Sequence[Sequence], rng: np.random.Generator) -> list:
    """A random combination with small integer coefficients of vectors (exact)."""
    cs = [QQ(int(rng.integers(-5, 6))) for _ in vectors]
    if not any(cs):
        cs[0] = QQ(1)
    return [sum((c * v[i] for c, v in zip(cs, vectors, strict=True)), 0 * vectors[0][i])
            for i in range(len(vectors[0]))]


class _Search:
    """State of one search: the system, its Lie flag, numeric samples, exact helpers."""

    def __init__(self, q, S: sp.Matrix, angles, model: str):
        self.q = tuple(q)
        self.S = S
        self.model = model
        self.n = len(self.q)
        params = sorted(S.free_symbols - set(self.q), key=str)
        ang = {a for a in self.q if a in set(angles)} | (_trig_args(S) & set(self.q))
        self.angles = tuple(a for a in self.q if a in ang)
        self.alg = _Alg(self.q, self.angles, params)
        self.num = _Num(self.alg)
        self.rng = np.random.default_rng(_SEED + 7)
        cols = [self.alg.vec(S[:, k]) for k in range(2)]
        if cols[0] is None or cols[1] is None:
            self.fail("S contains functions other than rational functions of the coordinates "
                      "and of sin/cos/tan of the angles; the automatic search cannot handle it")
        self.s = cols

    def fail(self, detail: str):
        raise PropertyError(self.model, "chained form", f"{detail}; {HINT}")

    # -- invariant distributions ------------------------------------------------------
    def lie_flag(self) -> None:
        """E0 = span{s1, s2}, E_{k+1} = E_k + [E0, E_k] (independent of the generator)."""
        alg, n = self.alg, self.n
        span = _Span(self.num, n, npts=5)
        vecs = [self.s[0], self.s[1]]
        names = ["s1", "s2"]
        r = span.rank(vecs)
        if r < 2:
            self.fail("the input fields s1, s2 are linearly dependent (rank of S is "
                      f"{r} < 2)")
        growth = [r]
        newest = [1]
        for _ in range(1, n - 1):
            added = []
            for j in newest:
                for i in (0, 1):
                    if i == j:
                        continue
                    b = alg.bracket(vecs[i], vecs[j])
                    if all(c == 0 for c in b):
                        continue
                    if span.rank([*vecs, b]) > r:
                        vecs.append(b)
                        names.append(f"[{names[i]}, {names[j]}]")
                        r += 1
                        added.append(len(vecs) - 1)
                        if r == n:
                            break
                if r == n:
                    break
            growth.append(r)
            newest = added
            if not added:
                break
        while len(growth) < n - 1:
            growth.append(growth[-1])
        self.growth = tuple(growth)
        need = tuple(range(2, n + 1))
        if r < n:
            acc = accessibility(self.q, self.S, self.angles)
            if not acc.ok:
                raise PropertyError(self.model, "chained form", acc.text(
                    f"the growth of the distributions is {', '.join(map(str, self.growth))}"
                    f" (needs {', '.join(map(str, need))})"))
        if self.growth != need:
            self.fail(f"the growth of the distributions is {', '.join(map(str, self.growth))}"
                      f" (needs {', '.join(map(str, need))}): the Lie flag of span{{s1, s2}} "
                      "must gain one dimension per bracket")
        self.E = vecs[: n - 1]          # basis of E_{n-3}
        self.E_names = names[: n - 1]

    def setup_numeric(self, basis: list[sp.Expr]) -> None:
        """Gradients of the basis, the Cauchy characteristic C of E_{n-3}, the conditions
        dh·C = 0 (rows of A) and the data of the bilinear condition (dh1∧dh2)|E = 0."""
        alg, n = self.alg, self.n
        self.__dict__.pop("_origin", None)
        self.basis = basis
        self.bel = [alg.el(b) for b in basis]
        self.grads = [alg.grad(b) for b in self.bel]
        r = len(basis)
        gfun = self.num.compile([c for g in self.grads for c in g])
        efun = self.num.compile([c for v in self.E for c in v])
        pairs = list(itertools.combinations(range(n - 1), 2)) if n >= 4 else []
        if pairs and not hasattr(self, "Bkl"):
            self.Bkl = [alg.bracket(self.E[k], self.E[l]) for k, l in pairs]
        bfun = self.num.compile([c for v in getattr(self, "Bkl", []) for c in v])
        npts = r + 24
        pts = self.num.points(npts + 10)
        Arows, G1, G2, Gs, used = [], [], [], [], []
        cdims = []
        for qv in pts:
            Gp = gfun(qv).reshape(r, n)
            Ep = efun(qv).reshape(n - 1, n).T
            if not (np.all(np.isfinite(Gp)) and np.all(np.isfinite(Ep))):
                continue
            if n >= 4:
                Bp = bfun(qv).reshape(len(pairs), n).T
                if not np.all(np.isfinite(Bp)):
                    continue
                _, vt_e = _svd(Ep.T)
                nu = vt_e[-1]
                M = np.zeros((n - 1, n - 1))
                for idx, (k, l) in enumerate(pairs):
                    M[k, l] = nu @ Bp[:, idx]
                    M[l, k] = -M[k, l]
                sm, vm = _svd(M)
                top = sm[0] if sm[0] > 0 else 1.0
                cdim = int(np.sum(sm <= 1e-8 * top))
                cdims.append(cdim)
                if cdim != n - 3:
                    continue
                Cp, _ = np.linalg.qr(Ep @ vm[n - 1 - cdim:].T)
                Arows.append(Gp @ Cp)
            y1, y2 = self.rng.standard_normal(n - 1), self.rng.standard_normal(n - 1)
            G1.append(Gp @ (Ep @ y1))
            G2.append(Gp @ (Ep @ y2))
            Gs.append(Gp)
            used.append(qv)
            if len(used) >= npts:
                break
        if n >= 4:
            good = sum(1 for c in cdims if c == n - 3)
            if good < max(3, len(cdims) // 2):
                common = max(set(cdims), key=cdims.count) if cdims else 0
                self.fail(f"Δ2 cannot be involutive for any choice of h1: the Cauchy "
                          f"characteristic of E_{n - 3} = span{{{', '.join(self.E_names)}}} "
                          f"has rank {common} (needs n - 3 = {n - 3}), so the system is not "
                          "a Goursat structure")
        self.A = _normalize_rows(np.vstack([a.T for a in Arows])) if Arows else np.zeros((0, r))
        self.G1 = np.array(G1)
        self.G2 = np.array(G2)
        self.Gs = Gs
        self.pts_used = used
        self.V = _null(self.A, r)
        self.Vcirc = _circuits(self.A, range(r), 3 if r <= 40 else 2)
        self.Vcirc.sort(key=lambda tv: (len(tv[0]), tv[0]))

    # -- numeric partner search -----------------------------------------------------
    def W_rows(self, c: np.ndarray) -> np.ndarray:
        """Rows of z ↦ (dh∧dz)(Y1, Y2) at the sample points, for h = Σ c_k b_k."""
        a1 = self.G1 @ c
        a2 = self.G2 @ c
        return a1[:, None] * self.G2 - a2[:, None] * self.G1

    def independent(self, c: np.ndarray, z: np.ndarray) -> bool:
        for Gp in self.Gs[:6]:
            dh, dz = c @ Gp, z @ Gp
            nh, nz = np.linalg.norm(dh), np.linalg.norm(dz)
            if nh == 0 or nz == 0:
                continue
            if np.linalg.svd(np.vstack([dh / nh, dz / nz]), compute_uv=False)[-1] > 1e-6:
                return True
        return False

    def partners(self, c: np.ndarray) -> list[tuple[tuple[int, ...], np.ndarray]]:
        r = len(self.basis)
        M = np.vstack([self.A, _normalize_rows(self.W_rows(c))])
        K = _null(M, r, tol=1e-8)
        if K.shape[1] < 2:
            return []
        U = [k for k in range(r) if np.max(np.abs(K[k])) > 1e-7]
        circ = _circuits(M, U, 4, limit=60)
        out = [(T, z) for T, z in circ if self.independent(c, z)]
        out.sort(key=lambda tz: (len(tz[0]), [k >= self.n for k in tz[0]], tz[0]))
        return out

    def proxy_key(self, c: np.ndarray, T2: tuple[int, ...]) -> tuple:
        """Cheap ranking before exact work: nonzero scale at q = 0, size, coordinates."""
        if not hasattr(self, "_origin"):
            zero = np.zeros(self.n)
            g0 = self.num.compile([c_ for g in self.grads for c_ in g])(zero)
            s0 = self.num.compile(self.s[0] + self.s[1])(zero)
            self._origin = (g0.reshape(-1, self.n), s0.reshape(2, self.n))
        g0, s0 = self._origin
        dh0 = c @ g0
        at0 = [abs(float(dh0 @ s0[k])) for k in range(2)]
        origin_bad = not any(np.isfinite(v) and v > 1e-9 for v in at0)
        T1 = [k for k in range(len(c)) if abs(c[k]) > 1e-9]
        return (origin_bad, len(T1) + len(T2), not (len(T1) == 1 and T1[0] < self.n))

    def nonzero_at_origin(self, F) -> bool:
        """F(q = 0) is finite and non-zero (exact; parameters stay symbolic)."""
        pt = [(self.alg.gen[s], QQ(0)) for s in (*self.q, *self.alg.t.values())]
        try:
            return self.alg.subs(F, pt) != 0
        except ZeroDivisionError:
            return False

    def singles(self) -> list[_Cand]:
        out = []
        for i, (_, u) in enumerate(self.Vcirc):
            ps = self.partners(u)
            if ps:
                T2, z = ps[0]
                out.append(_Cand(u, T2, z, (i,), None, self.proxy_key(u, T2)))
        out.sort(key=lambda cd: cd.proxy)
        return out

    def pencils(self, max_pairs: int = 2000) -> list[_Cand]:
        """h1 = u + λ w for two first-integral circuits u, w, with λ a generalized
        eigenvalue of the pencil z ↦ (W_u + λ W_w) z (partner z ⊥ u inside V)."""
        out = []
        V = self.V
        d = V.shape[1]
        if d < 3:
            return out
        WV = {}
        for i, (_, u) in enumerate(self.Vcirc):
            WV[i] = self.W_rows(u) @ V
        rng = np.random.default_rng(_SEED + 11)
        count = 0
        seen: set = set()
        for i, j in itertools.combinations(range(len(self.Vcirc)), 2):
            count += 1
            if count > max_pairs:
                break
            u = self.Vcirc[i][1]
            w = self.Vcirc[j][1]
            uv = V.T @ u
            Q = _null(uv[None, :], d)
            B0 = WV[i] @ Q
            B1 = WV[j] @ Q
            scale = max(np.linalg.norm(B0), np.linalg.norm(B1), 1e-300)
            B0, B1 = B0 / scale, B1 / scale
            sig = 0.7373
            sv = np.linalg.svd(B0 + sig * B1, compute_uv=False)
            if sv[-1] < 1e-7 * sv[0]:
                continue  # degenerate pencil (u, w functions of one another)
            Gm = rng.standard_normal((B0.shape[1], B0.shape[0]))
            P0, P1 = Gm @ B0, Gm @ B1
            try:
                Kmat = np.linalg.solve(P0 + sig * P1, P1)
            except np.linalg.LinAlgError:
                continue
            for kappa in np.linalg.eigvals(Kmat):
                if abs(kappa) < 1e-10:
                    continue
                lam_c = sig - 1.0 / kappa
                lam = float(lam_c.real)
                if abs(lam_c.imag) > 1e-6 * (1 + abs(lam)) or abs(lam) < 1e-6 or abs(lam) > 1e6:
                    continue  # complex, or λ ≈ 0 (that is u alone, a single), or λ ≈ ∞
                key = (i, j, round(lam, 6))
                if key in seen:
                    continue
                seen.add(key)
                sv = np.linalg.svd(B0 + lam * B1, compute_uv=False)
                if sv[-1] > 1e-7 * sv[0]:
                    continue
                h = u + lam * w
                ps = self.partners(h)
                if ps:
                    T2, z = ps[0]
                    out.append(_Cand(h, T2, z, (i, j), lam, self.proxy_key(h, T2)))
        out.sort(key=lambda cd: cd.proxy)
        return out

    # -- exact reconstruction -----------------------------------------------------------
    def exact_nullspace(self, rows: list[list]) -> list[list]:
        """Null space over QQ(parameters) of a matrix of field elements."""
        if not rows:
            return []
        M = DomainMatrix(rows, (len(rows), len(rows[0])), self.alg.D)
        ns = M.nullspace().to_Matrix()
        return [[self.alg.D.from_sympy(ns[i, j]) for j in range(ns.cols)]
                for i in range(ns.rows)]

    def exact_point(self) -> list[tuple]:
        return self.alg.rational_point(self.rng)

    def rows_at_points(self, make: Callable[[list[tuple]], list[list]], needed: int) -> list:
        """Rows of an exact linear system from random rational points (poles skipped)."""
        rows: list[list] = []
        tries = 0
        while len(rows) < needed and tries < 6 * needed + 6:
            tries += 1
            try:
                rows += make(self.exact_point())
            except ZeroDivisionError:
                continue
        return rows

    def exact_C(self, pt: list[tuple]) -> list[list]:
        """Exact basis of the Cauchy characteristic C of E_{n-3} at a rational point."""
        alg, n = self.alg, self.n
        Ep = [[alg.subs(c, pt) for c in v] for v in self.E]      # n-1 vectors
        nu = self.exact_nullspace([list(col) for col in Ep])      # vectors ⟂ E (rows: E^T)
        if len(nu) != 1:
            return []
        nu = nu[0]
        pairs = list(itertools.combinations(range(n - 1), 2))
        M = [[alg.zero] * (n - 1) for _ in range(n - 1)]
        for (k, l), B in zip(pairs, self.Bkl, strict=True):
            val = sum((nu[i] * alg.subs(B[i], pt) for i in range(n)), alg.zero)
            M[k][l] = val
            M[l][k] = -val
        ker = self.exact_nullspace(M)
        return [[sum((z[k] * Ep[k][i] for k in range(n - 1)), alg.zero) for i in range(n)]
                for z in ker]

    def exact_circuit(self, T: tuple[int, ...], vnum: np.ndarray) -> tuple[sp.Expr, object] | None:
        """Exact coefficients of the first integral of C supported on T."""
        alg = self.alg
        if len(T) == 1:
            return self.basis[T[0]], self.bel[T[0]], {T[0]: self.alg.one}
        if self.n < 4:
            return None

        def make(pt):
            Cs = self.exact_C(pt)
            if len(Cs) != self.n - 3:
                return []
            gp = [[alg.subs(c, pt) for c in self.grads[k]] for k in T]
            return [[sum((g[i] * X[i] for i in range(self.n)), alg.zero) for g in gp]
                    for X in Cs]

        rows = self.rows_at_points(make, len(T) + 3)
        ns = self.exact_nullspace(rows)
        if len(ns) != 1:
            return None
        return self._combine(T, ns[0], vnum)

    def _combine(self, T, coeffs, vnum=None) -> tuple[sp.Expr, object, dict] | None:
        """Σ coeffs_k b_k (k ∈ T), normalised to coefficient 1 on the first (simplest)
        basis element; returns (expression, field element, {k: coefficient})."""
        alg = self.alg
        nz = [(k, c) for k, c in zip(T, coeffs, strict=True) if c != 0]
        if not nz:
            return None
        piv = nz[0][1]
        cs = {k: c / piv for k, c in nz}
        expr = sp.Add(*[sp.factor(c.as_expr()) * self.basis[k] for k, c in cs.items()])
        el = sum((c * self.bel[k] for k, c in cs.items()), alg.zero)
        return expr, el, cs

    def normalise(self, cs: dict) -> tuple[sp.Expr, object, sp.Expr]:
        """h = Σ c_k b_k rescaled by a constant (in the parameters) to its natural units.

        The coefficients (rational functions of the parameters) are made polynomials
        without a common factor (denominators and the content cleared), then the leading
        term, the first basis element (coordinates first) whose coefficient is a number,
        gets coefficient 1. So φ - (x cos θ + y sin θ)/R becomes x cos θ + y sin θ - R φ
        (a length, as the coordinates are), not the same function scaled by 1/R, which
        would scale Z and with it the effect of every gain. Deterministic: polynomial
        gcd/lcm only. Returns (expression, field element, factor applied)."""
        alg = self.alg
        ks = sorted(k for k, c in cs.items() if c != 0)
        den = cs[ks[0]].denom
        for k in ks[1:]:
            den = den.lcm(cs[k].denom)
        nums = [cs[k].numer * den.exquo(cs[k].denom) for k in ks]
        g = nums[0]
        for p in nums[1:]:
            g = g.gcd(p)
        nums = [p.exquo(g) for p in nums]
        lead = next((i for i, p in enumerate(nums) if p.is_ground), 0)
        lc = nums[lead].LC
        new = {k: alg.one.new(p, g.ring.one) / lc for k, p in zip(ks, nums, strict=True)}
        factor = new[ks[0]] / cs[ks[0]]
        # factor_terms, not factor: no multivariate factoring (Wang's randomised algorithm)
        expr = sp.Add(*[sp.factor_terms(c.as_expr()) * self.basis[k] for k, c in new.items()])
        el = sum((c * self.bel[k] for k, c in new.items()), alg.zero)
        return expr, el, sp.factor_terms(factor.as_expr())

    def exact_lambda(self, U, Wf, T2: tuple[int, ...], lam_num: float) -> object | None:
        """λ with (dU + λ dW) ∧ dz = 0 on E_{n-3} for some z supported on T2 (exact)."""
        alg, n = self.alg, self.n
        lam = sp.Dummy("lam")
        k = len(T2)

        def make(pt):
            Ep = [[alg.subs(c, pt) for c in v] for v in self.E]
            y1 = [QQ(int(self.rng.integers(-5, 6))) for _ in range(n - 1)]
            y2 = [QQ(int(self.rng.integers(-5, 6))) for _ in range(n - 1)]
            Y1 = [sum((y1[j] * Ep[j][i] for j in range(n - 1)), alg.zero) for i in range(n)]
            Y2 = [sum((y2[j] * Ep[j][i] for j in range(n - 1)), alg.zero) for i in range(n)]

            def dot(g, Y, pt=pt):
                return sum((alg.subs(g[i], pt) * Y[i] for i in range(n)), alg.zero)

            dU1, dU2 = dot(alg.grad(U), Y1), dot(alg.grad(U), Y2)
            dW1, dW2 = dot(alg.grad(Wf), Y1), dot(alg.grad(Wf), Y2)
            row = []
            for kk in T2:
                b1, b2 = dot(self.grads[kk], Y1), dot(self.grads[kk], Y2)
                a0 = dU1 * b2 - dU2 * b1
                a1 = dW1 * b2 - dW2 * b1
                row.append(a0.as_expr() + lam * a1.as_expr())
            return [row]

        rows = self.rows_at_points(make, k + 3)
        if len(rows) < k:
            return None
        g = None
        used = 0
        for idx in itertools.combinations(range(len(rows)), k):
            det = sp.Matrix([rows[i] for i in idx]).det(method="berkowitz")
            num = sp.expand(sp.numer(sp.together(det)))
            if num == 0:
                continue
            g = num if g is None else sp.gcd(g, num)
            used += 1
            if used >= 4:
                break
        if g is None or not g.has(lam):
            return None
        roots = sp.solve(g, lam)
        best, err = None, math.inf
        for r in roots:
            try:
                val = complex(r.subs({p: self.num.pvals[p] for p in alg.params}))
            except TypeError:
                continue
            e = abs(val - lam_num)
            if e < err:
                best, err = r, e
        if best is None or err > 1e-5 * (1 + abs(lam_num)):
            return None
        return sp.factor(best)

    def fields(self, h1e, g: int):
        """scale = L_{s_g} h1, f1 = s_g / scale, f2 = the field of E0 annihilated by dh1."""
        alg = self.alg
        sg, so = self.s[g], self.s[1 - g]
        a = alg.lie(h1e, sg)
        if a == 0:
            return None
        b = alg.lie(h1e, so)
        f1 = [c / a for c in sg]
        f2 = list(so) if b == 0 else [b * x - a * y for x, y in zip(sg, so, strict=True)]
        return a, f1, f2

    def exact_h2(self, h1e, T2: tuple[int, ...], vnum: np.ndarray):
        """h2 supported on T2 with dh2·C = 0 and (dh1 ∧ dh2)|E_{n-3} = 0 (exact).

        For h1 with dh1·C = 0 these are the conditions dh2·Δ2 = 0 of the paper: Δ2 is C
        plus the line of E_{n-3} annihilated by dh1 (the chain is verified afterwards).
        """
        alg, n = self.alg, self.n
        gh = alg.grad(h1e)

        def make(pt):
            Ep = [[alg.subs(c, pt) for c in v] for v in self.E]
            gp = [[alg.subs(c, pt) for c in self.grads[k]] for k in T2]
            rows = []
            if n >= 4:
                Cs = self.exact_C(pt)
                if len(Cs) != n - 3:
                    return []
                rows += [[_dot(gg, X) for gg in gp] for X in Cs]
            hp = [alg.subs(c, pt) for c in gh]
            for _ in range(2):
                Y1 = _combo(Ep, self.rng)
                Y2 = _combo(Ep, self.rng)
                a1, a2 = _dot(hp, Y1), _dot(hp, Y2)
                rows.append([a1 * _dot(gg, Y2) - a2 * _dot(gg, Y1) for gg in gp])
            return rows

        rows = self.rows_at_points(make, len(T2) + 3)
        ns = self.exact_nullspace(rows)
        if len(ns) != 1:
            return None
        return self._combine(T2, ns[0], vnum)

    def build(self, cand: _Cand, cache: dict) -> list[_Found]:
        """Exact h1, h2 from a numeric candidate; the chain and its checks per generator."""
        alg, n = self.alg, self.n
        parts = []
        for i in cand.parts:
            if i not in cache:
                cache[i] = self.exact_circuit(*self.Vcirc[i])
            if cache[i] is None:
                return []
            parts.append(cache[i])
        if cand.lam is None:
            h1, h1e, cs1 = parts[0]
            how = "h1 = a first integral of C with minimal support"
        else:
            (_, Ue, cu), (_, We, cw) = parts
            lam = self.exact_lambda(Ue, We, cand.T2, cand.lam)
            lam_e = None if lam is None else alg.el(lam)
            if lam_e is None:
                return []
            T1 = sorted(set(cu) | set(cw))
            comb = self._combine(T1, [cu.get(k, alg.zero) + lam_e * cw.get(k, alg.zero)
                                      for k in T1])
            if comb is None:
                return []
            h1, h1e, cs1 = comb
            how = ("h1 = u + λ w, u, w first integrals of C, λ a generalized eigenvalue of "
                   "the pencil of (dh1 ∧ dh2)|E = 0")
        raw_h1 = h1
        h1, h1e, c1 = self.normalise(cs1)
        out = []
        h2 = h2e = raw_h2 = None
        c2 = sp.Integer(1)
        for g in (0, 1):
            fl = self.fields(h1e, g)
            if fl is None:
                continue
            a, f1, f2 = fl
            if h2 is None:
                res = self.exact_h2(h1e, cand.T2, cand.h2v)
                if res is None:
                    return []
                raw_h2 = res[0]
                h2, h2e, c2 = self.normalise(res[2])
            # x_{1,2} = h2, x_{1,i+1} = L_{f1} x_{1,i}; L_{f2} x_{1,i} = 0 for i < n is checked
            # exactly. Since L_{f2} x_{1,n-1} = 0, L_{f2} x_{1,n} = L_{f2} L_{f1} x_{1,n-1}
            # = L_{[f2,f1]} x_{1,n-1}, which avoids building the largest element x_{1,n}.
            # Where it is non-zero (and f1, f2 are finite) the Jacobian of (h1, x_{1,2..n})
            # is invertible: a relation Σ c_i dx_i = 0 applied to f2, ad f2, …, f1 forces
            # every c_i = 0 (the chain relations make that system triangular).
            chain = [h2e]
            ok = alg.lie(h1e, f2) == 0 and alg.lie(h2e, f2) == 0
            while ok and len(chain) < n - 2:
                chain.append(alg.lie(chain[-1], f1))
                ok = alg.lie(chain[-1], f2) == 0
            if not ok:
                continue
            last = alg.lie(chain[-1], alg.bracket(f2, f1))
            if last == 0:
                continue
            origin_ok = self.nonzero_at_origin(a) and self.nonzero_at_origin(last)
            nterms = len(sp.Add.make_args(h1)) + len(sp.Add.make_args(h2))
            key = (not origin_ok, not alg.is_const(a), nterms, not h1.is_Symbol,
                   not h2.is_Symbol, g)
            out.append(_Found(h1, h2, h1e, h2e, g, a, f1, f2, chain, last, key, how,
                              Normalisation(raw_h1, raw_h2, c1, c2)))
        return out

    def domain(self, fd: _Found) -> tuple[list[sp.Expr], sp.Expr]:
        """Distinct factors of the scale and of L_{f2} x_{1,n} (must not vanish)."""
        alg = self.alg
        facs: list[sp.Expr] = []
        for F in (fd.scale, fd.last):
            if alg.is_const(F):
                continue
            fac = alg.factors(F)
            if fac is None:
                items = [alg.pretty(F)]
            else:
                items = [b for b, _ in fac[1]]
            for b in items:
                if b.is_number or (b.free_symbols and all(s.is_positive for s in b.free_symbols)
                                   and not (b.free_symbols & set(self.q))):
                    continue
                eb = alg.el(b)
                if not any(b == c or (eb is not None and (eb == alg.el(c) or eb == -alg.el(c)))
                           for c in facs):
                    facs.append(b)
        return facs, alg.pretty(fd.scale, fallback=lie_derivative(fd.h1, self.S[:, fd.generator],
                                                                   self.q))

    def run(self) -> ChainedHints:
        n = self.n
        if n < 2:
            self.fail("the state has dimension < 2")
        if n == 2:
            return self.run_n2()
        self.lie_flag()
        tried: list[str] = []
        for rnd in range(2):
            basis = _ansatz(self.q, self.angles, 0)
            if rnd:
                basis = basis + _ansatz(self.q, self.angles, 1)
            self.setup_numeric(basis)
            tried = [sp.sstr(b) for b in basis]
            found: list[_Found] = []
            cache: dict = {}

            def good_enough(found=found) -> bool:
                return any(not f.key[0] for f in found)

            singles = self.singles()
            later = [c for c in singles if c.proxy[0]]
            for cand in [c for c in singles if not c.proxy[0]][:8]:
                found += self.build(cand, cache)
                if any(not f.key[0] and not f.key[1] for f in found):
                    break
            if not good_enough() and len(self.Vcirc) >= 2:
                pencils = self.pencils()
                later += [c for c in pencils if c.proxy[0]]
                for cand in [c for c in pencils if not c.proxy[0]][:8]:
                    found += self.build(cand, cache)
                    if good_enough():
                        break
            if not found:
                for cand in sorted(later, key=lambda c: c.proxy)[:6]:
                    found += self.build(cand, cache)
            if found:
                found.sort(key=lambda f: f.key)
                return self.result(found[0], basis, rnd)
        self.fail("no h1, h2 found in the ansatz basis {" + ", ".join(tried) + "} "
                  "(first integrals h of the Cauchy characteristic with a partner h2 such "
                  "that dh1 ∧ dh2 vanishes on E_{n-3})")

    def result(self, fd: _Found, basis, rnd: int) -> ChainedHints:
        dom, scale = self.domain(fd)
        report = analyze(self.q, self.S, generator=fd.generator)
        labels = ", ".join(sp.sstr(b) for b in basis)
        where = "valid at q = 0" if not fd.key[0] else "NOT valid at q = 0"
        method = (f"ansatz over {{{labels}}} (round {rnd + 1}); {fd.how}; h2 by a linear solve "
                  f"of dh2·C = 0, (dh1∧dh2)|E = 0 (that is dh2·Δ2 = 0) with f1 = "
                  + ("s1" if scale == 1 else f"s1/({sp.sstr(scale)})")
                  + f", s1 = column {fd.generator + 1} of S; h1, h2 "
                  "normalised to natural units; chain "
                  "L_f2 x_1i = 0 (i < n), L_f2 x_1n != 0 verified symbolically (exact "
                  f"rational arithmetic in t = tan(angle/2)); {where}")
        return ChainedHints(h1=fd.h1, h2=fd.h2, generator=fd.generator, scale=scale,
                            domain=tuple(dom), report=report, method=method,
                            normalisation=fd.normalisation)

    def run_n2(self) -> ChainedHints:
        """n = 2: ẋ1 = u1, ẋ2 = u2 needs two independent functions only."""
        alg = self.alg
        for h1, h2 in itertools.permutations(self.q, 2):
            for g in (0, 1):
                e1, e2 = alg.el(h1), alg.el(h2)
                fl = self.fields(e1, g)
                if fl is None:
                    continue
                a, f1, f2 = fl
                if alg.lie(e2, f2) == 0:
                    continue
                fd = _Found(h1, h2, e1, e2, g, a, f1, f2, [e2], alg.lie(e2, f2), (),
                            "coordinates")
                dom, scale = self.domain(fd)
                return ChainedHints(h1=h1, h2=h2, generator=g, scale=scale, domain=tuple(dom),
                                    report=analyze(self.q, self.S, generator=g),
                                    method="n = 2: two coordinates with L_f2 h2 != 0; "
                                           "verified symbolically")
        self.fail("no pair of coordinates gives ẋ1 = u1, ẋ2 = u2")


def find_chained_hints(q, S: sp.Matrix, angles, *, model: str = "model") -> ChainedHints:
    """Find h1, h2 for the constructive method (10) of a two-input system q̇ = S(q) v.

    Both columns of S are tried as generator; the generator is rescaled by
    scale = L_{s_g} h1 (NOTES item 6). Raises :class:`PropertyError` (property
    "chained form") naming the failed condition when the system is not chainable or no
    transform is found in the ansatz.
    """
    S = sp.Matrix(S)
    if S.cols != 2:
        raise PropertyError(model, "chained form",
                            f"the constructive method (9)-(11) is for two inputs, S has {S.cols}"
                            f" columns; {HINT}")
    if S.rows != len(tuple(q)):
        raise PropertyError(model, "chained form",
                            f"S has {S.rows} rows for {len(tuple(q))} coordinates; {HINT}")
    return _Search(q, S, angles, model).run()

