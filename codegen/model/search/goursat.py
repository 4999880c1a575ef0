"""The automatic chained form for m ≥ 3 inputs (issue 27): the extended Goursat construction.

The target is the chained form (8) with one generator and m - 1 chains,

    ẋ1 = u1,  ẋ_{j,i} = u1 x_{j,i+1} (2 ≤ i < n_j),  ẋ_{j,n_j} = u_{j+1},

whose chain j has length ℓ_j = n_j - 1 (the states x_{j,2} … x_{j,n_j}; a chain of length
one is a single state with ẋ_{j,2} = u_{j+1}). This is the convention of the spec's
``chains``: ``chains[j]`` lists the indices into T1 of x_{j,2} … x_{j,n_j}, so
ℓ_j = len(chains[j]); the search lists the chains longest first.

Conditions (feedback invariants, so a failure shows that no static-feedback
transformation to (8) exists; Bushnell, Tilbury & Sastry 1995; Pasillas-Lépine &
Respondek 2001; Vassiliou 2004 for chains of unequal length):

* the derived flag D⁽⁰⁾ = span S, D⁽ⁱ⁺¹⁾ = D⁽ⁱ⁾ + [D⁽ⁱ⁾, D⁽ⁱ⁾] of constant rank reaches
  rank n; in chained coordinates D⁽ⁱ⁾ = span{f1, ∂x_{j,l} : l ≥ n_j - i}, so the rank
  increments δ_i = rank D⁽ⁱ⁾ - rank D⁽ⁱ⁻¹⁾ (δ_0 = m - 1) count the chains longer than i
  and must not increase; the number of chains of length ℓ is δ_{ℓ-1} - δ_ℓ;
* the Cauchy characteristic C(D⁽ⁱ⁾) = {X ∈ D⁽ⁱ⁾ : [X, D⁽ⁱ⁾] ⊂ D⁽ⁱ⁾} of each D⁽ⁱ⁾ ≠ TM
  has rank Σ_j (ℓ_j if ℓ_j ≤ i + 1 else i);
* D⁽ᵏ⁻²⁾ (k the longest chain) contains an involutive corank-one subdistribution L
  ⊃ C(D⁽ᵏ⁻²⁾); L = D⁽ᵏ⁻²⁾ ∩ ker dh1, so h1 is a first integral of C(D⁽ᵏ⁻²⁾).

Construction: h1 from the first integrals of C(D⁽ᵏ⁻²⁾) (geometric candidates first: the
single ansatz functions, coordinates before headings, then minimal-support combinations of
an exact null space); the generator f1 = s_g / (dh1·s_g) (NOTES item 6) and
L0 = D⁽⁰⁾ ∩ ker dh1; Δ⁽ⁱ⁾ = L0 + ad_{f1} L0 + … + ad_{f1}^i L0; the top x_{j,2} of a chain of
length ℓ is a first integral of Δ⁽ℓ⁻²⁾ independent of h1 and of the longer chains'
coordinates that are first integrals there; the chain by x_{j,i+1} = L_{f1} x_{j,i}. The
inputs follow by inverting the decoupling matrix (:func:`codegen.model.chained._feedback`)
and the transform is verified exactly by :func:`codegen.model.chained.chained_form`.

Ranks and null spaces are exact (rational points, seeded: deterministic); no randomised
algebra (no factor/simplify/cancel on big terms).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NoReturn

import numpy as np
import sympy as sp
from sympy import QQ
from sympy.polys.matrices import DomainMatrix

from codegen.errors import PropertyError
from codegen.model.distributions import HINT, accessibility
from codegen.model.sampling import SEED
from codegen.model.search.numeric import ansatz
from codegen.symbolic.basic import trig_symbols
from codegen.symbolic.tan_half import TanHalfField

__all__ = ["MultiChain", "chain_lengths", "construct_multichain", "find_multichain"]

#: rational sample points at which every rank is checked (constant rank)
NPTS = 3
#: seconds the search may take (each step is timed and reported)
TIME_LIMIT = 60.0
#: h1 candidates tried at most
MAX_H1 = 12


@dataclass(frozen=True)
class MultiChain:
    """The result: x1 = h1, chain tops x_{j,2} = ``tops[j]`` (lengths ``lengths``, longest
    first), generator f1 = s_g / scale (g = ``generator``), the derived flag's ranks, the
    Cauchy characteristics' ranks, L, and the timed steps."""

    h1: sp.Expr
    tops: tuple[sp.Expr, ...]
    lengths: tuple[int, ...]
    generator: int
    scale: sp.Expr
    flag: tuple[int, ...]
    cauchy: tuple[int, ...]
    L: str
    steps: tuple[tuple[str, float], ...]

    def text(self) -> str:
        """Multi-line report (``show --geometry``)."""
        lines = [f"derived flag D(i+1) = D(i) + [D(i), D(i)]: ranks "
                 f"{', '.join(map(str, self.flag))} (exact at {NPTS} rational points)",
                 "chain lengths (states x_j2 … x_jnj per chain, the spec's `chains`): "
                 + ", ".join(map(str, self.lengths)),
                 "Cauchy characteristics C(D(i)), D(i) != TM: ranks "
                 + (", ".join(map(str, self.cauchy)) or "none"),
                 f"L = {self.L}",
                 f"first integrals: h1 = x1 = {sp.sstr(self.h1)}; chain tops "
                 + ", ".join(f"x_{j + 1},2 = {sp.sstr(t)}" for j, t in enumerate(self.tops)),
                 f"generator f1 = column {self.generator + 1} of S"
                 + ("" if self.scale == 1 else f" / ({sp.sstr(self.scale)})"),
                 "steps: " + "; ".join(f"{s} {t:.2f} s" for s, t in self.steps)]
        return "\n".join(lines)

    @property
    def method(self) -> str:
        return ("extended Goursat construction (m >= 3): derived flag ranks "
                f"{self.flag}, chain lengths {self.lengths}, L = {self.L}; h1 = "
                f"{sp.sstr(self.h1)}, chain tops "
                + ", ".join(sp.sstr(t) for t in self.tops) + "; steps "
                + ", ".join(f"{s} {t:.2f} s" for s, t in self.steps))


def chain_lengths(flag: Sequence[int], m: int) -> tuple[int, ...] | None:
    """The chain lengths (longest first) from the derived flag's ranks, or None when the
    rank increments increase (no chained form (8) with one generator)."""
    deltas = [m - 1] + [b - a for a, b in zip(flag[:-1], flag[1:], strict=False)]
    deltas.append(0)
    if any(b > a for a, b in zip(deltas[:-1], deltas[1:], strict=True)):
        return None
    out: list[int] = []
    for ell in range(len(deltas) - 1, 0, -1):
        out += [ell] * (deltas[ell - 1] - deltas[ell])
    return tuple(out)


def expected_cauchy(lengths: Sequence[int], i: int) -> int:
    """rank C(D(i)) of the chained form (8) with these chain lengths (D(i) != TM)."""
    return sum(ell if ell <= i + 1 else i for ell in lengths)


class _Search:
    """One search: the exact field, the seeded rational points, the clock."""

    def __init__(self, q, S: sp.Matrix, angles, model: str, time_limit: float):
        self.q = tuple(q)
        self.n, self.m = S.shape
        self.S = S
        self.model = model
        params = sorted(S.free_symbols - set(self.q), key=str)
        ang = {a for a in self.q if a in set(angles)} | (trig_symbols(S) & set(self.q))
        self.angles = tuple(a for a in self.q if a in ang)
        self.alg = TanHalfField(self.q, self.angles, params)
        self.rng = np.random.default_rng(SEED + 27)
        maybe = [self.alg.vec(S[:, k]) for k in range(self.m)]
        cols = [c for c in maybe if c is not None]
        if len(cols) < self.m:
            self.fail("S contains functions other than rational functions of the coordinates "
                      "and of sin/cos/tan of the angles; the automatic search cannot handle it")
        self.s = cols
        self.pts = [self._point() for _ in range(NPTS)]
        self.t0 = time.perf_counter()
        self.last = self.t0
        self.limit = time_limit
        self.steps: list[tuple[str, float]] = []

    def fail(self, detail: str) -> NoReturn:
        raise PropertyError(self.model, "chained form", f"{detail}; {HINT}")

    def refuse(self, detail: str) -> NoReturn:
        """A failed static-feedback condition: no T1 exists, so no hint to give one."""
        raise PropertyError(self.model, "chained form", detail)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def step(self, name: str, found: bool = False) -> None:
        """Record a step with its time; past the limit fail, unless a result is found."""
        now = time.perf_counter()
        self.steps.append((name, now - self.last))
        self.last = now
        if now - self.t0 > self.limit and not found:
            self.fail(f"the extended Goursat search exceeded its time limit of "
                      f"{self.limit:g} s (after: {name})")

    def _point(self) -> list[tuple]:
        """A rational point where no input field has a pole (exact, seeded)."""
        for _ in range(50):
            pt = self.alg.rational_point(self.rng)
            try:
                for c in getattr(self, "s", []):
                    for x in c:
                        self.alg.subs(x, pt)
                return pt
            except ZeroDivisionError:
                continue
        self.fail("no sample point without a pole of S")

    # exact linear algebra at the sample points -------------------------------------------
    def at(self, vecs: Sequence[Sequence], pt) -> list[list]:
        return [[self.alg.subs(c, pt) for c in v] for v in vecs]

    def rank_at(self, vecs: Sequence[Sequence], pt) -> int:
        if not vecs:
            return 0
        rows = self.at(vecs, pt)
        return DomainMatrix(rows, (len(rows), len(rows[0])), self.alg.D).rank()

    def ranks(self, vecs: Sequence[Sequence]) -> list[int]:
        return [self.rank_at(vecs, pt) for pt in self.pts]

    def nullspace(self, rows: list[list], ncols: int) -> list[list]:
        if not rows:
            return [[self.alg.one if i == j else self.alg.zero for i in range(ncols)]
                    for j in range(ncols)]
        M = DomainMatrix(rows, (len(rows), ncols), self.alg.D)
        ns = M.nullspace().to_Matrix()
        return [[self.alg.D.from_sympy(ns[i, j]) for j in range(ns.cols)]
                for i in range(ns.rows)]


def _dot(a: Sequence, b: Sequence):
    out = 0
    for x, y in zip(a, b, strict=True):
        if x and y:
            out = out + x * y
    return out


# -- conditions ---------------------------------------------------------------------------

def _derived_flag(sr: _Search) -> tuple[list[list], list[int]]:
    """Bases of D(0) ⊂ D(1) ⊂ … (exact brackets) with their ranks, constant at the sample
    points; fails when the flag stalls below n (with the accessibility rank)."""
    basis: list = []
    for c in sr.s:
        if sr.rank_at([*basis, c], sr.pts[0]) > len(basis):
            basis.append(c)
    if len(basis) < sr.m:
        sr.fail(f"the input fields are linearly dependent (rank of S is {len(basis)} < "
                f"{sr.m})")
    levels = [list(basis)]
    old: int = 0  # basis[:old] spans D(i-1): [D(i-1), D(i-1)] ⊂ D(i) needs no bracket
    while len(basis) < sr.n:
        new = list(basis)
        for a, b in itertools.combinations(range(len(basis)), 2):
            if b < old:
                continue
            br = sr.alg.bracket(basis[a], basis[b])
            if all(x == 0 for x in br):
                continue
            if sr.rank_at([*new, br], sr.pts[0]) > len(new):
                new.append(br)
                if len(new) == sr.n:
                    break
        if len(new) == len(basis):
            break
        old, basis = len(basis), new
        levels.append(list(basis))
    ranks = [len(b) for b in levels]
    for i, lv in enumerate(levels):
        rk = sr.ranks(lv)
        if any(r != ranks[i] for r in rk):
            sr.fail(f"singular point: rank D({i}) is {ranks[i]} at one sample point and "
                    f"{min(rk)} at another (the derived flag must have constant rank)")
    if ranks[-1] < sr.n:
        acc = accessibility(sr.q, sr.S, sr.angles)
        text = f"the derived flag stalls at ranks {', '.join(map(str, ranks))}"
        if not acc.ok:
            raise PropertyError(sr.model, "chained form", acc.text(text))
        sr.refuse(f"static-feedback conditions fail: {text} (< n = {sr.n}) although the "
                "Lie brackets reach rank n; a dynamic extension may help")
    return levels, ranks


def _cauchy_at(sr: _Search, E: list[list], brackets: dict, pt) -> list[list]:
    """A basis of C(D) at one point: X = Σ z_a E_a with ν([X, E_c]) = 0 for every
    annihilator ν of D and every c (derivatives of z stay in D)."""
    r = len(E)
    Ep = sr.at(E, pt)
    nus = sr.nullspace(Ep, sr.n)
    rows = []
    for nu in nus:
        for c in range(r):
            row = []
            for a in range(r):
                if a == c:
                    row.append(sr.alg.zero)
                    continue
                br = brackets[(a, c)] if a < c else [-x for x in brackets[(c, a)]]
                row.append(_dot(nu, [sr.alg.subs(x, pt) for x in br]))
            rows.append(row)
    ker = sr.nullspace(rows, r)
    return [[_dot(z, [Ep[a][i] for a in range(r)]) for i in range(sr.n)] for z in ker]


def _cauchy(sr: _Search, levels: list[list], lengths: tuple[int, ...]
            ) -> tuple[list[int], dict]:
    """The ranks of C(D(i)) for D(i) != TM, checked against the chained form's; returns
    them and the brackets of D(k-2) (for its characteristic at the sample points)."""
    out = []
    keep: dict = {}
    k = max(lengths)
    for i, E in enumerate(levels[:-1]):
        brackets = {(a, c): sr.alg.bracket(E[a], E[c])
                    for a, c in itertools.combinations(range(len(E)), 2)}
        rks = {len(_cauchy_at(sr, E, brackets, pt)) for pt in sr.pts}
        if len(rks) > 1:
            sr.fail(f"singular point: the Cauchy characteristic of D({i}) has ranks "
                    f"{sorted(rks)} at the sample points (it must have constant rank)")
        rk = rks.pop()
        want = expected_cauchy(lengths, i)
        if rk != want:
            sr.refuse(f"static-feedback conditions fail: the Cauchy characteristic of D({i}) "
                    f"has rank {rk}, the chained form (8) with chain lengths "
                    f"{', '.join(map(str, lengths))} (from the derived flag) needs {want}; "
                    "a dynamic extension may help (as for multi-steering trailers)")
        out.append(rk)
        if i == k - 2:
            keep = brackets
    return out, keep


# -- first integrals over the ansatz ------------------------------------------------------

class _Basis:
    """The ansatz functions (round 0: coordinates, cos/sin of angles, products), their field
    elements and gradients."""

    def __init__(self, sr: _Search):
        self.sr = sr
        self.funcs = ansatz(sr.q, sr.angles, 0)
        self.el = [sr.alg.el(b) for b in self.funcs]
        self.grads = [sr.alg.grad(e) for e in self.el]
        self.gp: dict[int, list] = {}

    def grads_at(self, p: int) -> list[list]:
        if p not in self.gp:
            self.gp[p] = [[self.sr.alg.subs(c, self.sr.pts[p]) for c in g] for g in self.grads]
        return self.gp[p]

    def integrals(self, fields_at) -> list[tuple[sp.Expr, object]]:
        """First integrals (exact) of the fields ``fields_at(p)`` (vectors at sample point
        p) over the basis: the single functions first (coordinates before trigonometric
        ones), then the vectors of the reduced echelon form of the null space."""
        sr = self.sr
        nb = len(self.funcs)
        rows: list[list] = []
        for p in range(NPTS):
            G = self.grads_at(p)
            rows += [[_dot(g, X) for g in G] for X in fields_at(p)]
        if len(rows) < nb + 3:   # more points: rows from further seeded rational points
            extra = _more_rows(self, fields_at, nb + 3 - len(rows))
            rows += extra
        ns = sr.nullspace(rows, nb) if rows else None
        out = []
        if ns is None:
            return [(self.funcs[b], self.el[b]) for b in range(nb)]
        singles = [b for b in range(nb) if all(r[b] == 0 for r in rows)]
        out += [(self.funcs[b], self.el[b]) for b in singles]
        if ns:
            R = DomainMatrix(ns, (len(ns), nb), sr.alg.D).rref()[0].to_Matrix()
            for i in range(R.rows):
                cs = [(b, R[i, b]) for b in range(nb) if R[i, b] != 0]
                if len(cs) < 2:
                    continue
                expr = sp.Add(*[sp.factor_terms(c) * self.funcs[b] for b, c in cs])
                el = sum((sr.alg.D.from_sympy(c) * self.el[b] for b, c in cs), sr.alg.zero)
                out.append((expr, el))
        return out


def _more_rows(bs: _Basis, fields_at, needed: int) -> list[list]:
    """Rows at further seeded rational points until ``needed`` are found."""
    sr = bs.sr
    rows: list[list] = []
    tries = 0
    while len(rows) < needed and tries < 40:
        tries += 1
        pt = sr._point()
        sr.pts.append(pt)
        p = len(sr.pts) - 1
        try:
            X = fields_at(p)
            G = bs.grads_at(p)
        except ZeroDivisionError:
            sr.pts.pop()
            bs.gp.pop(p, None)
            continue
        rows += [[_dot(g, x) for g in G] for x in X]
    return rows


# -- construction -------------------------------------------------------------------------

def _generator(sr: _Search, h1e) -> tuple[int, object, list, list] | None:
    """g, a = dh1·s_g (a constant preferred), f1 = s_g / a and L0 = D(0) ∩ ker dh1."""
    alg = sr.alg
    a = [alg.lie(h1e, c) for c in sr.s]
    order = sorted(range(sr.m), key=lambda k: (a[k] == 0, not alg.is_const(a[k]), k))
    g = order[0]
    if a[g] == 0:
        return None
    f1 = [c / a[g] for c in sr.s[g]]
    L0 = [[a[g] * x - a[k] * y for x, y in zip(sr.s[k], sr.s[g], strict=True)]
          for k in range(sr.m) if k != g]
    return g, a[g], f1, L0


def _regular(sr: _Search, bs: _Basis, dens: Sequence) -> None:
    """Replace each of the first NPTS sample points at which one of ``dens`` (dh1·s_g, the
    pivot of L) vanishes: such a point lies outside this h1's domain, and the fields scaled
    by it degenerate there (a false rank drop, e.g. tan(θ0/2) = 1 for h1 = x)."""
    for i in range(NPTS):
        for _ in range(50):
            try:
                if all(sr.alg.subs(d, sr.pts[i]) != 0 for d in dens):
                    break
            except ZeroDivisionError:
                pass
            sr.pts[i] = sr._point()
            bs.gp.pop(i, None)


def _involutive(sr: _Search, L: list[list]) -> bool:
    """[L, L] ⊂ L, checked exactly at the first NPTS sample points (regular for h1)."""
    r = [sr.rank_at(L, pt) for pt in sr.pts[:NPTS]]
    if len(set(r)) != 1:
        return False
    for a, b in itertools.combinations(range(len(L)), 2):
        br = sr.alg.bracket(L[a], L[b])
        if all(x == 0 for x in br):
            continue
        if [sr.rank_at([*L, br], pt) for pt in sr.pts[:NPTS]] != r:
            return False
    return True


def _try_h1(sr: _Search, bs: _Basis, h1e, E: list[list], lengths: tuple[int, ...]
            ) -> tuple | None:
    """The chains for one h1, or None when one condition fails for it."""
    alg = sr.alg
    gen = _generator(sr, h1e)
    if gen is None:
        return None
    g, a, f1, L0 = gen
    _regular(sr, bs, [a])
    if len(E) < sr.n:   # L = D(k-2) ∩ ker dh1 must be corank one and involutive
        piv = next((e for e in E if alg.lie(h1e, e) != 0), None)
        if piv is None:
            return None
        dp = alg.lie(h1e, piv)
        _regular(sr, bs, [a, dp])
        L = [[dp * x - alg.lie(h1e, e) * y for x, y in zip(e, piv, strict=True)]
             for e in E if e is not piv]
        if not _involutive(sr, L):
            return None
    k = max(lengths)
    V = [L0]
    for _ in range(k - 2):
        V.append([alg.bracket(f1, v) for v in V[-1]])
    chains: list[list] = []     # field elements x_{j,2} … x_{j,nj}, longest chains first
    tops: list[sp.Expr] = []
    for ell in sorted(set(lengths), reverse=True):
        need = lengths.count(ell)
        delta = [v for lev in V[: ell - 1] for v in lev]
        if delta:
            cands = bs.integrals(lambda p, d=delta: sr.at(d, sr.pts[p]))
        else:
            cands = list(zip(bs.funcs, bs.el, strict=True))
        # the functions already chosen that are first integrals of Δ(ℓ-2)
        base = [h1e] + [c[i] for c in chains for i in range(len(c) - ell + 1)]
        got = 0
        for expr, el in cands:
            if got == need:
                break
            trial = [*base, el]
            if sr.rank_at([alg.grad(x) for x in trial], sr.pts[0]) < len(trial):
                continue
            shift = alg.subs(el, [(alg.gen[s], QQ(0))
                                  for s in (*sr.q, *alg.t.values())])
            chain = [el - shift]        # x_{j,2}(0) = 0: the target stays q = 0
            for _ in range(ell - 1):
                chain.append(alg.lie(chain[-1], f1))
            chains.append(chain)
            tops.append(expr - alg.to_sympy(shift) if shift != 0 else expr)
            base = trial
            got += 1
        if got < need:
            return None
    # the decoupling matrix (rows dh1, d x_{j,nj}) and the Jacobian of X: full rank
    lasts = [c[-1] for c in chains]
    dec = [[alg.lie(x, s) for x in [h1e, *lasts]] for s in sr.s]
    if sr.rank_at(dec, sr.pts[0]) < sr.m:
        return None
    allx = [h1e] + [x for c in chains for x in c]
    if sr.rank_at([alg.grad(x) for x in allx], sr.pts[0]) < sr.n:
        return None
    return g, a, tops, len(E) < sr.n


def find_multichain(q: Sequence[sp.Symbol], S: sp.Matrix, angles: Sequence[sp.Symbol], *,
                    model: str = "model", time_limit: float = TIME_LIMIT) -> MultiChain:
    """h1 and the chain tops of the chained form (8) for q̇ = S(q) v with m ≥ 3 inputs
    (see the module's docstring). Raises :class:`PropertyError` (property "chained
    form") naming the failed condition."""
    sr = _Search(q, sp.Matrix(S), angles, model, time_limit)
    levels, ranks = _derived_flag(sr)
    sr.step("derived flag")
    lengths = chain_lengths(ranks, sr.m)
    if lengths is None:
        sr.refuse(f"static-feedback conditions fail: the derived flag's ranks "
                f"{', '.join(map(str, ranks))} have increasing increments, which no "
                "chained form (8) with one generator has; a dynamic extension may help "
                "(as for multi-steering trailers)")
    cauchy, brackets = _cauchy(sr, levels, lengths)
    sr.step("Cauchy characteristics")
    k = max(lengths)
    bs = _Basis(sr)
    E = levels[k - 2] if k >= 2 else levels[0]
    if k >= 2 and len(E) < sr.n:
        h1s = bs.integrals(lambda p: _cauchy_at(sr, E, brackets, sr.pts[p]))
    else:
        h1s = [(bs.funcs[b], bs.el[b]) for b in range(len(bs.funcs))]
    sr.step("first integrals of C(D(k-2))")
    best = None
    for expr, h1e in h1s[:MAX_H1]:
        if best is not None and not (expr.is_Symbol and sr.elapsed() < sr.limit / 4):
            break   # a constant scale dh1·s_g is preferred: only cheap coordinates after one
        res = _try_h1(sr, bs, h1e, E, lengths)
        sr.step(f"h1 = {sp.sstr(expr)}", found=res is not None or best is not None)
        if res is None:
            continue
        if best is None or sr.alg.is_const(res[1]):
            best = (expr, res)
        if sr.alg.is_const(res[1]):
            break
    if best is None:
        sr.fail(f"no involutive corank-one subdistribution L = D({max(k - 2, 0)}) ∩ ker dh1 "
                f"with a completing chain found for h1 among {min(len(h1s), MAX_H1)} first "
                f"integrals of C(D({max(k - 2, 0)})) in the ansatz (coordinates, cos/sin of "
                "the angles and their products); this does not show that none exists")
    expr, (g, a, tops, with_l) = best
    Ltext = (f"D({k - 2}) ∩ ker dh1 (rank {len(E) - 1}, involutive)" if with_l else
             "none needed (D(k-2) = TM)")
    shift = expr.subs({s: 0 for s in sr.q})
    return MultiChain(h1=expr - shift, tops=tuple(tops), lengths=lengths, generator=g,
                      scale=sp.factor_terms(alg_expr(sr, a)), flag=tuple(ranks),
                      cauchy=tuple(cauchy), L=Ltext, steps=tuple(sr.steps))


def construct_multichain(q: Sequence[sp.Symbol], S: sp.Matrix, mc: MultiChain
                         ) -> tuple[sp.Matrix, tuple[tuple[int, ...], ...], list[sp.Expr]]:
    """X = T1(q) of the chained form (8) from the search's h1 and chain tops:
    x_{j,i+1} = L_{f1} x_{j,i} with f1 = s_g / (dh1·s_g); the chains' indices into X (the
    spec's ``chains``) and the domain (dh1·s_g != 0)."""
    from codegen.symbolic import lie_derivative, simp

    q = tuple(q)
    scale = simp(lie_derivative(mc.h1, S[:, mc.generator], q))
    f1 = S[:, mc.generator] / scale
    X = [simp(mc.h1)]
    chains = []
    for top, ell in zip(mc.tops, mc.lengths, strict=True):
        chain = [simp(top)]
        for _ in range(ell - 1):
            chain.append(simp(lie_derivative(chain[-1], f1, q)))
        chains.append(tuple(range(len(X), len(X) + ell)))
        X += chain
    return sp.Matrix(X), tuple(chains), ([] if scale.is_number else [scale])


def alg_expr(sr: _Search, a) -> sp.Expr:
    """The scale dh1·s_g as a readable sympy expression (t = tan(θ/2) back to θ)."""
    fac = sr.alg.factors(a) if not sr.alg.is_const(a) else None
    if fac is not None:
        return sp.Mul(fac[0], *[b ** x for b, x in fac[1]])
    return sr.alg.to_sympy(a)
