"""Small symbolic utilities shared by the stages: simplification, zero tests, sampling.

Every identity the pipeline relies on is established by :func:`zero_test`, which first
tries exact simplification and only then falls back to evaluation at random points, and
says which of the two it used (the verification report records it).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np
import sympy as sp

N_POINTS = 24


#: Small inputs in a single angle (count_ops up to this) keep the original strategy
#: (trigsimp, then :func:`_simp_small`), whose output is the most readable (and is what
#: the paper's unicycle reproduces); everything else uses :func:`trig_normal`: trigsimp
#: costs seconds per entry once two angles mix (car, trailers), minutes for big ones.
SMALL_OPS = 100
#: Denominators (numerators) up to this many terms are also tried in factored form;
#: bigger ones only have their monomial factor taken out (factoring them cost seconds for
#: two trailers; in a good angle basis the denominators are monomials in cosines).
FACTOR_TERMS = 12
FACTOR_NUM_TERMS = 12
#: simp keeps its input when the normal form is this many times bigger (sums of terms
#: with many unrelated denominators; in the pipeline the ratio stays below 6).
BLOWUP = 10
_TRIG = (sp.sin, sp.cos, sp.tan, sp.cot, sp.sec, sp.csc)


#: seed of sympy's random generator during a derivation (see :func:`fixed_sympy_random`)
SYMPY_SEED = 0


@contextlib.contextmanager
def fixed_sympy_random(seed: int = SYMPY_SEED) -> Iterator[None]:
    """Within the block sympy's own random generator starts from ``seed``.

    sympy's multivariate ``factor`` (Wang's algorithm, reached from ``trigsimp`` and
    ``factor_list``) draws evaluation points from ``sympy.core.random.rng``, seeded at
    random when sympy is imported: the same spec then took under a second in one run and
    stalled for minutes in another. With a fixed seed its choices, and so its time, are
    the same in every run. The caller's generator state is restored afterwards.
    """
    from sympy.core import random as sympy_random

    state = sympy_random.rng.getstate()
    sympy_random.rng.seed(seed)
    try:
        yield
    finally:
        sympy_random.rng.setstate(state)


def simp(e: sp.Expr) -> sp.Expr:
    """Simplify one scalar: cheap rewrites first, ``sp.simplify`` only for small terms.

    Rational functions of sines and cosines go through the exact normal form of
    :func:`trig_normal`: an expression that vanishes identically simplifies to 0.
    """
    e = sp.sympify(e)
    if e.is_number or e.is_Symbol:
        return e
    if not e.has(*_TRIG):
        return _simp_small(sp.cancel(e))
    normal = trig_normal(e)
    if normal is not None and normal == 0:
        return sp.Integer(0)
    if normal is None or (len(_angles(e)) <= 1 and sp.count_ops(e) <= SMALL_OPS):
        return _simp_small(sp.trigsimp(sp.cancel(sp.expand(e))))
    ne = _size(e)
    if ne < min(_size(normal, BOTH_BASES_OPS), BOTH_BASES_OPS):
        return e  # already smaller than its normal form (sin(2*x + 3*y))
    if _size(normal, BLOWUP * ne) > BLOWUP * ne:
        return e  # a single fraction of many unrelated denominators: keep e's structure
    return normal


def _simp_small(out: sp.Expr) -> sp.Expr:
    # sp.simplify is not used: its running time depends on the hash seed (one CI run
    # spent minutes on a unicycle regressor column that another ran in under a second)
    factored = sp.factor_terms(out)
    return factored if sp.count_ops(factored) < sp.count_ops(out) else out


def _angles(e: sp.Expr) -> set:
    """The symbols inside the arguments of the trigonometric functions in e."""
    return {s for a in e.atoms(*_TRIG) for s in a.args[0].free_symbols}


def _sin_cos(e: sp.Expr) -> sp.Expr:
    return (e.replace(sp.tan, lambda a: sp.sin(a) / sp.cos(a))
            .replace(sp.cot, lambda a: sp.cos(a) / sp.sin(a))
            .replace(sp.sec, lambda a: 1 / sp.cos(a))
            .replace(sp.csc, lambda a: 1 / sp.sin(a)))


# --- exact normal form of rational functions of sin and cos ------------------------------
#
# With t = tan(a/2), sin a = 2t/(1+t^2) and cos a = (1-t^2)/(1+t^2): a rational function
# of sines and cosines becomes a rational function of the t's and the other symbols, an
# element of a field of fractions where cancellation is complete and the numerator is 0
# exactly when the expression vanishes identically (the ring of sin/cos polynomials modulo
# sin^2 + cos^2 = 1 is not factorial, so cancelling there misses factors: tan(theta1)
# came out with degree-8 numerator and denominator for the trailer). The cancelled
# fraction is mapped back to polynomials in sin a, cos a (t^j / (1+t^2)^k is
# sin(a/2)^j cos(a/2)^(2k-j), a polynomial in sin a and cos a when j and 2k - j are both
# even or both odd), and the smallest of a few equivalent presentations is returned.
# Sparse polynomial arithmetic only: fast where ``trigsimp`` is not.


class _Unsupported(Exception):
    """Trig functions nested inside something else (sqrt(sin(x)), sin(sin(x)), ...)."""


def _scan(e: sp.Expr, angles: set, gens: set) -> None:
    stack, seen = [e], set()
    while stack:
        x = stack.pop()
        if x in seen:
            continue
        seen.add(x)
        if x.is_Rational or x.is_Float:
            continue
        if isinstance(x, sp.sin | sp.cos):
            if x.args[0].has(*_TRIG):
                raise _Unsupported
            angles.add(x.args[0])
        elif x.is_Add or x.is_Mul:
            stack.extend(x.args)
        elif x.is_Pow and x.exp.is_Integer:
            stack.append(x.base)
        elif x.has(*_TRIG):
            raise _Unsupported
        else:  # a symbol, or sqrt(x), exp(x), pi, ...: an independent generator (sound)
            gens.add(x)


#: Numerators up to this many terms are factored when they become denominators (1/e);
#: bigger ones are kept whole (cancellation against them is then by exact division only).
FACTOR_DEN_TERMS = 60


class _Frac:
    """num / (dc * prod(f**e for f, e in den.items())) * prod((1 + t_i^2)**w[i]) over ZZ.

    The powers of 1 + t_i^2 (the denominators of sin and cos) are kept apart as integer
    exponents ``w``, so that products never need a trial division for them. ``den``
    holds the other denominator factors, primitive with positive leading coefficient,
    irreducible except for big ones (FACTOR_DEN_TERMS); ``dc`` is a positive integer.
    Sums take the LCM of the factored denominators and cancel by exact trial division,
    never by a polynomial gcd (sympy's field arithmetic spends its time in heuristic gcds
    in ten variables); products are not cancelled (sums and the final result are), and
    the final result is in lowest terms whenever the factors are irreducible.
    """

    __slots__ = ("num", "den", "dc", "w")

    def __init__(self, num, den, dc, w):
        self.num = num
        self.den = den
        self.dc = dc
        self.w = w

    def cancel(self, circles) -> _Frac:
        num, den, dc, w = self.num, dict(self.den), self.dc, list(self.w)
        if not num:
            return _Frac(num, {}, 1, tuple(0 for _ in w))
        for f, e in list(den.items()):
            while e and _may_divide(num, f):
                q = _exquo(num, f)
                if q is None:
                    break
                num, e = q, e - 1
            if e:
                den[f] = e
            else:
                del den[f]
        for i, c in enumerate(circles):
            while num.degree(i) >= 2 and _may_divide(num, c):
                q = _exquo(num, c)
                if q is None:
                    break
                num, w[i] = q, w[i] + 1
        if dc != 1:
            g = math.gcd(dc, *num.coeffs())
            if g != 1:
                num, dc = num.quo_ground(g), dc // g
        return _Frac(num, den, dc, tuple(w))

    def mul(self, other: _Frac) -> _Frac:
        den = dict(self.den)
        for f, e in other.den.items():
            den[f] = den.get(f, 0) + e
        return _Frac(self.num * other.num, den, self.dc * other.dc,
                     tuple(a + b for a, b in zip(self.w, other.w, strict=True)))

    def pow(self, n: int) -> _Frac:
        if n >= 0:
            return _Frac(self.num**n, {f: e * n for f, e in self.den.items()}, self.dc**n,
                         tuple(a * n for a in self.w))
        if not self.num:
            raise ZeroDivisionError("1/0 in a spec expression")
        lc, facs = _factors(self.num)     # num = lc * prod facs
        num = self.num.ring(self.dc * (1 if lc > 0 else -1))
        for f, e in self.den.items():
            num = num * f**e
        return _Frac(num**-n, {f: e * -n for f, e in facs.items()}, abs(lc) ** -n,
                     tuple(a * n for a in self.w))


_UNIVARIATE: dict = {}


def _may_divide(p, f) -> bool:
    """False when f certainly does not divide p. For f univariate (t^2 + 1, 1 - t, ...)
    p mod f is computed exactly in one pass over the terms, much cheaper than a long
    division that fails; other f are left to :func:`_exquo`."""
    info = _UNIVARIATE.get(f)
    if info is None:
        degs = f.degrees()
        var = [i for i, dg in enumerate(degs) if dg > 0]
        info = False
        if len(var) == 1:
            v = var[0]
            d = degs[v]
            fc = [0] * (d + 1)
            for mon, c in f.items():
                fc[mon[v]] = c
            if fc[d] in (1, -1):
                if fc[d] == -1:
                    fc = [-a for a in fc]
                pw = [tuple((i, 1) for i in range(d) if i == e) for e in range(d)]
                info = (v, d, fc, pw)
        if len(_UNIVARIATE) > 10000:
            _UNIVARIATE.clear()
        _UNIVARIATE[f] = info
    if info is False:
        return True
    v, d, fc, pw = info      # pw[e] = v^e mod f as ((i, coeff), ...)
    rem: dict = {}
    for mon, c in p.items():
        e = mon[v]
        while len(pw) <= e:
            last = dict(pw[-1])
            top = last.get(d - 1, 0)
            nxt = {i + 1: a for i, a in last.items() if i + 1 < d}
            if top:
                for i in range(d):
                    val = nxt.get(i, 0) - top * fc[i]
                    if val:
                        nxt[i] = val
                    else:
                        nxt.pop(i, None)
            pw.append(tuple(sorted(nxt.items())))
        if e < d:
            key = mon
            rem[key] = rem.get(key, 0) + c
            continue
        head, tail = mon[:v], mon[v + 1:]
        for i, a in pw[e]:
            key = head + (i,) + tail
            rem[key] = rem.get(key, 0) + c * a
    return not any(rem.values())


def _exquo_ground(p, c: int):
    if all(a % c == 0 for a in p.values()):
        return p.quo_ground(c)
    return None


def _exquo(p, f):
    """p / f when f divides p exactly (over ZZ, f primitive), else None.

    Long division in one variable v of f, the other variables in the coefficients (exact
    divisions by the leading coefficient recurse on fewer variables). For f univariate
    (t^2 + 1, 1 - t, ...: almost every denominator factor) it is linear in the size of p;
    sympy's multivariate ``div`` rescans every term at each step (seconds for the
    trailer).
    """
    R = p.ring
    if not p:
        return p
    if f.is_ground:
        return _exquo_ground(p, f.LC)
    v = next(i for i, dg in enumerate(f.degrees()) if dg > 0)
    d = f.degree(v)

    def split(poly):
        rows: dict = {}
        for mon, c in poly.items():
            rows.setdefault(mon[v], {})[mon[:v] + (0,) + mon[v + 1:]] = c
        return {e: R.from_dict(r) for e, r in rows.items()}

    frows = split(f)
    lead = frows[d]
    rows = split(p)
    if max(rows) < d:
        return None
    quo: dict = {}
    for e in range(max(rows), d - 1, -1):
        row = rows.pop(e, None)
        if not row:
            continue
        qc = _exquo_ground(row, lead.LC) if lead.is_ground else _exquo(row, lead)
        if qc is None:
            return None
        quo[e - d] = qc
        for i, fi in frows.items():
            if i != d:
                rows[e - d + i] = rows.get(e - d + i, R(0)) - qc * fi
    if any(rows.values()):
        return None
    out: dict = {}
    for e, qc in quo.items():
        for m, c in qc.items():
            out[m[:v] + (e,) + m[v + 1:]] = c
    return R.from_dict(out)


def _primitive(p) -> tuple:
    """p = c * q with q primitive, positive leading coefficient."""
    c, q = p.primitive()
    if q.LC < 0:
        c, q = -c, -q
    return c, q


def _factors(p) -> tuple:
    """p = lc * prod f**e with f primitive, positive leading coefficient (irreducible when
    p is small enough to factor)."""
    if p.is_ground:
        return p.LC, {}
    if len(p) <= FACTOR_DEN_TERMS:
        c, fl = p.factor_list()
        out: dict = {}
        for f, e in fl:
            fc, f = _primitive(f)
            c = c * fc**e
            out[f] = out.get(f, 0) + e
        return c, out
    c, q = _primitive(p)
    return c, {q: 1}


def _add(terms: list[_Frac], circles) -> _Frac:
    den: dict = {}
    dc = 1
    w = list(terms[0].w)
    for t in terms:
        dc = dc * t.dc // math.gcd(dc, t.dc)
        for f, e in t.den.items():
            if e > den.get(f, 0):
                den[f] = e
        w = [min(a, b) for a, b in zip(w, t.w, strict=True)]
    num = None
    for t in terms:
        part = t.num
        if t.dc != dc:
            part = part.mul_ground(dc // t.dc)
        for f, e in den.items():
            k = e - t.den.get(f, 0)
            if k:
                part = part * f**k
        for i, c in enumerate(circles):
            k = t.w[i] - w[i]
            if k:
                part = part * c**k
        num = part if num is None else num + part
    return _Frac(num, den, dc, tuple(w)).cancel(circles)


def _to_poly(e, ctx, cache) -> dict:
    """e as {exponents of the outer symbols: _Frac in the inner ring} (see _normal_in)."""
    if e in cache:
        return cache[e]
    R, gmap, tmap, omap, zero, circles = ctx
    w0 = tuple(0 for _ in circles)
    if e.is_Rational:
        out = {zero: _Frac(R(e.p), {}, e.q, w0)}
    elif e.is_Float:
        r = sp.Rational(e)
        out = {zero: _Frac(R(r.p), {}, r.q, w0)}
    elif e in omap:
        out = {omap[e]: _Frac(R(1), {}, 1, w0)}
    elif e in gmap:
        out = {zero: _Frac(gmap[e], {}, 1, w0)}
    elif isinstance(e, sp.sin | sp.cos):
        i, t = tmap[e.args[0]]
        num = 2 * t if isinstance(e, sp.sin) else 1 - t**2
        out = {zero: _Frac(num, {}, 1, tuple(-1 if j == i else 0 for j in range(len(w0))))}
    elif e.is_Add:
        groups: dict = {}
        for a in e.args:
            for k, f in _to_poly(a, ctx, cache).items():
                groups.setdefault(k, []).append(f)
        out = _collect(groups, circles)
    elif e.is_Mul:
        out = {zero: _Frac(R(1), {}, 1, w0)}
        for a in e.args:
            out = _pmul(out, _to_poly(a, ctx, cache), circles)
    elif e.is_Pow:
        n = int(e.exp)
        base = _to_poly(e.base, ctx, cache)
        if n < 0:
            if set(base) != {zero}:
                raise _Unsupported  # an outer symbol in a denominator
            # the numerator of b becomes the (factored) denominator: cancel b first
            out = {zero: base[zero].cancel(circles).pow(n)}
        else:
            out = {zero: _Frac(R(1), {}, 1, w0)}
            for _ in range(n):
                out = _pmul(out, base, circles)
    else:  # pragma: no cover - _scan admits nothing else
        raise _Unsupported
    cache[e] = out
    return out


def _collect(groups: dict, circles) -> dict:
    out = {}
    for k, fs in groups.items():
        f = _add(fs, circles) if len(fs) > 1 else fs[0]
        if f.num:
            out[k] = f
    return out


def _pmul(a: dict, b: dict, circles) -> dict:
    groups: dict = {}
    for ka, fa in a.items():
        for kb, fb in b.items():
            k = tuple(x + y for x, y in zip(ka, kb, strict=True))
            groups.setdefault(k, []).append(fa.mul(fb))
    return _collect(groups, circles)


@cache
def _half(j: int, k: int) -> tuple:
    """2^k t^j / (1+t^2)^k in (sin a, cos a): ((e_sin, e_cos, int coeff), ...), j <= 2k.

    t^j/(1+t^2)^k = sin(a/2)^j cos(a/2)^(2k-j), with 2 sin(a/2)^2 = 1 - c,
    2 cos(a/2)^2 = 1 + c and 2 sin(a/2) cos(a/2) = s; the k factors of 2 make it integral.
    """
    es, p = j % 2, j // 2            # s^es (1-c)^p (1+c)^r
    r = k - p - es
    coeffs = [1]                     # polynomial in c, low degree first
    for sign in [-1] * p + [1] * r:
        new = [0] * (len(coeffs) + 1)
        for i, a in enumerate(coeffs):
            new[i] += a
            new[i + 1] += sign * a
        coeffs = new
    return tuple((es, ec, a) for ec, a in enumerate(coeffs) if a)


def _back(poly, na: int, ks: list[int]) -> dict:
    """2^sum(k) poly(t, gens) / prod (1+t_i^2)^k_i as {exponents in s1,c1,..,gens: int}.

    One angle at a time (the map is a tensor product of one-variable maps): terms are
    grouped by their other exponents and each group's polynomial in t_i is mapped to
    sin/cos; expanding the product of the one-variable images term by term instead is
    quadratic in the number of terms (40 s for a T2dot entry of two trailers).
    """
    cur = {mon: c for mon, c in poly.items()}   # key: per angle an int j, or a pair
    for i in range(na):
        new: dict = {}
        k = ks[i]
        for mon, c in cur.items():
            j = mon[i]
            for es, ec, a in _half(j, k):
                key = mon[:i] + ((es, ec),) + mon[i + 1:]
                new[key] = new.get(key, 0) + c * a
        cur = {m: c for m, c in new.items() if c}
    out: dict = {}
    for mon, c in cur.items():
        flat = tuple(x for pair in mon[:na] for x in pair) + tuple(mon[na:])
        out[flat] = c
    return out


def _reduce_dict(d: dict, na: int, which: list[str]) -> dict:
    """Reduce modulo s_i^2 + c_i^2 = 1: which[i] = 'c' rewrites c_i^2 = 1 - s_i^2, 's' the
    other way round; the result has degree < 2 in the eliminated variable."""
    for i in range(na):
        src, dst = (2 * i + 1, 2 * i) if which[i] == "c" else (2 * i, 2 * i + 1)
        new: dict = {}
        for k, v in d.items():
            e = k[src]
            if e < 2:
                new[k] = new.get(k, 0) + v
                continue
            h = e // 2
            for j in range(h + 1):  # (1 - y^2)^h
                kk = list(k)
                kk[src] = e - 2 * h
                kk[dst] = k[dst] + 2 * j
                kk = tuple(kk)
                new[kk] = new.get(kk, 0) + v * math.comb(h, j) * (-1) ** j
        d = {k: v for k, v in new.items() if v}
    return d


def _best_reduction(d: dict, na: int) -> dict:
    which = ["c"] * na
    cur = _reduce_dict(d, na, which)
    for i in range(na):
        alt_w = list(which)
        alt_w[i] = "s"
        alt = _reduce_dict(d, na, alt_w)
        if len(alt) < len(cur):
            which, cur = alt_w, alt
    return cur


def _present(num: dict, den: dict, R) -> list[sp.Expr]:
    """Equivalent presentations of num/den: expanded, and factored when small."""
    cn, pn = _primitive(R.from_dict(num))
    cd, pd = _primitive(R.from_dict(den))
    coeff = sp.Rational(int(cn), int(cd))
    out = [coeff * pn.as_expr() / pd.as_expr()]

    def fac(p, limit):
        if len(p) <= limit:
            c, fs = p.factor_list()
            return sp.Integer(int(c)), sp.Mul(*[f.as_expr() ** m for f, m in fs])
        # cheap: only the monomial factor
        mon = tuple(min(ks) for ks in zip(*p.keys(), strict=True))
        rest = p.ring.from_dict({tuple(a - b for a, b in zip(k, mon, strict=True)): c
                                 for k, c in p.items()})
        g = p.ring.from_dict({mon: 1})
        return sp.Integer(1), g.as_expr() * rest.as_expr()

    c1, n1 = fac(pn, FACTOR_NUM_TERMS)
    c2, d1 = fac(pd, FACTOR_TERMS)
    out.append(coeff * c1 / c2 * n1 / d1)
    return out


def _outer_candidates(e: sp.Expr, gens: set) -> set:
    """Symbols of e that occur only polynomially (never in a denominator, a trig
    argument or another function): velocities, parameters, positions."""
    bad: set = set()
    stack, seen = [e], set()
    while stack:
        x = stack.pop()
        if x in seen or x.is_Atom:
            continue
        seen.add(x)
        if x.is_Add or x.is_Mul:
            stack.extend(x.args)
        elif x.is_Pow and x.exp.is_Integer and x.exp > 0:
            stack.append(x.base)
        else:  # 1/base, sin(a), sqrt(...), ...
            bad |= x.free_symbols
    return {g for g in gens if g.is_Symbol and g not in bad}


def _normal_in(e: sp.Expr) -> sp.Expr | None:
    """Normal form with the angles as they appear in e (after expand_trig).

    Symbols that enter polynomially (v, xi, the unknown parameters, ...) are kept
    outside the rational-function arithmetic: e is computed as a polynomial in them
    whose coefficients are reduced fractions in the t's and the remaining symbols. Each
    coefficient then has its own, much smaller, denominator (one common denominator for
    a whole C2 entry made the numerators huge), and e is 0 exactly when every
    coefficient is.
    """
    e = sp.expand_trig(_sin_cos(e))
    angles: set = set()
    gens: set = set()
    try:
        _scan(e, angles, gens)
    except _Unsupported:
        return None
    outer = sorted(_outer_candidates(e, gens), key=sp.default_sort_key)
    try:
        return _normal_split(e, angles, gens, outer)
    except _Unsupported:
        return _normal_split(e, angles, gens, [])


def _normal_split(e, angles, gens, outer) -> sp.Expr:
    from sympy import ZZ
    from sympy.polys.rings import ring

    angles_l = sorted(angles, key=sp.default_sort_key)
    inner_l = sorted(set(gens) - set(outer), key=sp.default_sort_key)
    na = len(angles_l)
    ts = [sp.Dummy(f"t{i}") for i in range(na)]
    Rt, *G = ring(ts + inner_l, ZZ)
    gmap = dict(zip(inner_l, G[na:], strict=True))
    tmap = {a: (i, G[i]) for i, a in enumerate(angles_l)}
    circles = [G[i] ** 2 + 1 for i in range(na)]
    no = len(outer)
    omap = {o: tuple(1 if j == i else 0 for j in range(no)) for i, o in enumerate(outer)}
    zero = (0,) * no
    poly = _to_poly(e, (Rt, gmap, tmap, omap, zero, circles), {})
    poly = {k: f.cancel(circles) for k, f in poly.items()}
    poly = {k: f for k, f in poly.items() if f.num}
    if not poly:
        return sp.Integer(0)
    sc = []
    for i in range(na):
        sc += [sp.Dummy(f"s{i}"), sp.Dummy(f"c{i}")]
    R, *_ = ring(sc + inner_l, ZZ)
    rep = {}
    for i, a in enumerate(angles_l):
        rep[sc[2 * i]] = sp.sin(a)
        rep[sc[2 * i + 1]] = sp.cos(a)
    terms = []
    for k, fr in sorted(poly.items(), reverse=True):
        mono = sp.Mul(*[o**x for o, x in zip(outer, k, strict=True)])
        fnum = fr.num
        fden = Rt(fr.dc)
        for f, m in fr.den.items():
            fden = fden * f**m
        for i, c in enumerate(circles):
            if fr.w[i] > 0:
                fnum = fnum * c ** fr.w[i]
            elif fr.w[i] < 0:
                fden = fden * c ** -fr.w[i]
        if na == 0:
            coeff = fnum.as_expr() / fden.as_expr()
        else:
            ks = [max((fnum.degree(i) + 1) // 2, (fden.degree(i) + 1) // 2) for i in range(na)]
            num = _best_reduction(_back(fnum, na, ks), na)
            den = _best_reduction(_back(fden, na, ks), na)
            coeff = min((p.xreplace(rep) for p in _present(num, den, R)), key=_size)
        terms.append(mono * coeff)
    return sp.Add(*terms)


#: Above this size (nodes) only one set of angles is tried in :func:`trig_normal`.
BOTH_BASES_OPS = 80


def trig_normal(e: sp.Expr) -> sp.Expr | None:
    """Exact normal form of a rational function of sines and cosines, or None.

    tan, cot, sec, csc are rewritten in sin and cos, sums and multiples of angles are
    expanded, and the expression is cancelled completely as a rational function of
    t_a = tan(a/2) (see the comment above); 0 exactly when e vanishes identically. The
    result is presented in sin a, cos a for a basis of the angles: the angle symbols
    themselves; relative angles (theta0 - theta1, theta1 - theta2 and the last angle:
    the natural angles of trailer systems); or a basis made of e's own arguments (sums
    first, most frequent first). Small expressions are tried in each and the smallest
    form is kept; big ones use the basis that contains most of e's arguments. None when
    trig functions are nested inside other functions.
    """
    e = sp.sympify(e)
    count: dict = {}
    for x in sp.preorder_traversal(_sin_cos(e)):
        if isinstance(x, sp.sin | sp.cos):
            count[x.args[0]] = count.get(x.args[0], 0) + 1
    syms = sorted({s for a in count for s in a.free_symbols}, key=sp.default_sort_key)
    if len(syms) < 2:
        return _normal_in(e)
    cands = [list(syms)]
    rel = [syms[i] - syms[i + 1] for i in range(len(syms) - 1)] + [syms[-1]]
    cands.append(rel)
    arg = _argument_basis(count, syms)
    if arg is not None and set(arg) not in ({*syms}, {*rel}):
        cands.append(arg)
    if _size(e, BOTH_BASES_OPS) > BOTH_BASES_OPS:
        def missing(forms):   # occurrences of arguments that are not basis elements
            fs = set(forms)
            return sum(c for a, c in count.items() if a not in fs and -a not in fs)
        cands = [min(cands, key=missing)]  # min keeps the first of equals: symbols first
    best = None
    for forms in cands:
        if forms == list(syms):
            out = _normal_in(e)
        else:
            dummies, sub = _basis_dummies(forms, syms)
            if sub is None:
                continue
            out = _normal_in(e.xreplace(sub))
            if out is not None:
                out = out.xreplace(dict(zip(dummies, forms, strict=True)))
        if out is None:
            continue
        if out == 0:
            return out
        if best is None or _size(out) < _size(best):
            best = out
    return best


def _argument_basis(count: dict, syms: list):
    """A basis of the angles made of the trig arguments (sums first, most frequent
    first, completed by the most frequent single angles), or None if not unimodular."""
    rows, forms = [], []

    def add(a, row):
        if len(rows) < len(syms) and sp.Matrix(rows + [row]).rank() == len(rows) + 1:
            rows.append(row)
            forms.append(a)

    for a in sorted(count, key=lambda a: (len(a.free_symbols) == 1, -count[a],
                                          sp.default_sort_key(a))):
        try:
            P = sp.Poly(a, *syms)
        except sp.PolynomialError:
            continue
        if P.total_degree() != 1 or P.coeff_monomial(1) != 0 or not all(
                c.is_Integer for c in P.coeffs()):
            continue
        add(a, [int(P.coeff_monomial(s)) for s in syms])
    for s in syms:
        add(s, [1 if t == s else 0 for t in syms])
    if len(rows) < len(syms) or abs(sp.Matrix(rows).det()) != 1:
        return None  # not unimodular: the symbols are not integer combinations
    return forms


_BASES: dict = {}


def _basis_dummies(forms, syms):
    """Dummies for a basis and {angle symbol: integer combination of them} (cached)."""
    key = (tuple(forms), tuple(syms))
    if key not in _BASES:
        dummies = [sp.Dummy(f"b{i}") for i in range(len(forms))]
        sol = sp.solve([f - d for f, d in zip(forms, dummies, strict=True)], syms,
                       dict=True)
        _BASES[key] = (dummies, sol[0] if len(sol) == 1 else None)
    return _BASES[key]


def node_count(e: sp.Expr, limit: int | None = None) -> int:
    """Number of nodes of e (counting stops past ``limit``)."""
    return _size(e, limit)


def _size(e: sp.Expr, limit: int | None = None) -> int:
    """Number of nodes of e (counting stops past ``limit``): a cheap count_ops."""
    n = 0
    for _ in sp.preorder_traversal(e):
        n += 1
        if limit is not None and n > limit:
            break
    return n


class _NotPolynomial(Exception):
    pass


def poly_coeffs(e: sp.Expr, gens: Sequence[sp.Symbol]) -> dict | None:
    """e as a polynomial in ``gens``: {exponent tuple: coefficient}, or None.

    The coefficients are left as they are (products and sums of the subexpressions free
    of ``gens``, not expanded), so this is linear in the size of e where ``sp.Poly`` of
    ``sp.expand(e)`` expands every coefficient. None when a generator occurs other than
    polynomially (in a denominator, inside a function).
    """
    gens = tuple(gens)
    gs = set(gens)
    n = len(gens)
    zero = (0,) * n
    unit = {g: tuple(1 if j == i else 0 for j in range(n)) for i, g in enumerate(gens)}
    cache: dict = {}

    def rec(x) -> dict:
        if not (x.free_symbols & gs):
            return {zero: x}
        if x in cache:
            return cache[x]
        if x in unit:
            out = {unit[x]: sp.Integer(1)}
        elif x.is_Add:
            acc: dict = {}
            for a in x.args:
                for k, c in rec(a).items():
                    acc.setdefault(k, []).append(c)
            out = {k: sp.Add(*cs) for k, cs in acc.items()}
        elif x.is_Mul or (x.is_Pow and x.exp.is_Integer and x.exp > 0):
            factors = x.args if x.is_Mul else [x.base] * int(x.exp)
            out = {zero: sp.Integer(1)}
            for a in factors:
                r = rec(a)
                acc = {}
                for k1, c1 in out.items():
                    for k2, c2 in r.items():
                        k = tuple(u + w for u, w in zip(k1, k2, strict=True))
                        acc.setdefault(k, []).append(c1 * c2)
                out = {k: sp.Add(*cs) for k, cs in acc.items()}
        else:
            raise _NotPolynomial
        cache[x] = out
        return out

    try:
        res = rec(sp.sympify(e))
    except _NotPolynomial:
        return None
    return {k: c for k, c in res.items() if c != 0}


def simp_matrix(A: sp.Matrix) -> sp.Matrix:
    """Entry-wise :func:`simp`."""
    return A.applyfunc(simp)


@dataclass(frozen=True)
class ZeroResult:
    """Outcome of a zero test: ``ok``, ``how`` it was established, offending entry if any."""

    ok: bool
    how: str
    offending: str = ""


def _sampler(symbols: Sequence[sp.Symbol], rng: np.random.Generator,
             domain: Sequence[sp.Expr] = ()) -> Iterable[dict]:
    dom_fs = [sp.lambdify(list(symbols), d, "numpy") for d in domain]
    tries = 0
    while tries < 200 * N_POINTS:
        tries += 1
        vals = {}
        for s in symbols:
            if s.is_positive:
                vals[s] = float(rng.uniform(0.5, 2.0))
            else:
                vals[s] = float(rng.uniform(-1.2, 1.2))
        args = [vals[s] for s in symbols]
        if all(abs(complex(f(*args))) > 1e-3 for f in dom_fs):
            yield vals


def sample_points(symbols: Sequence[sp.Symbol], n: int = N_POINTS, seed: int = 0,
                  domain: Sequence[sp.Expr] = ()) -> list[dict]:
    """``n`` random points (dicts symbol -> float) where no domain expression vanishes."""
    rng = np.random.default_rng(seed)
    out = []
    for vals in _sampler(symbols, rng, domain):
        out.append(vals)
        if len(out) == n:
            break
    return out


def free_symbols_sorted(*exprs: sp.Basic) -> list[sp.Symbol]:
    syms: set[sp.Symbol] = set()
    for e in exprs:
        syms |= sp.sympify(e).free_symbols
    return sorted(syms, key=lambda s: s.name)


def zero_test(A: sp.Matrix | sp.Expr, *, domain: Sequence[sp.Expr] = (), seed: int = 1,
              simplify: bool = True) -> ZeroResult:
    """Is every entry of ``A`` identically zero?

    Exact simplification first; entries it cannot reduce are evaluated at
    :data:`N_POINTS` random points inside the domain (relative tolerance 1e-9).
    """
    M = sp.Matrix([A]) if not isinstance(A, sp.MatrixBase) else A
    left = []
    for idx in range(len(M)):
        e = M[idx]
        if e == 0:
            continue
        if simplify:
            e2 = simp(e)
            if e2 == 0:
                continue
            e = e2
        left.append((idx, e))
    if not left:
        return ZeroResult(True, "symbolic (simplification)")
    syms = free_symbols_sorted(*(e for _, e in left), *domain)
    pts = sample_points(syms, seed=seed, domain=domain)
    for idx, e in left:
        f = sp.lambdify(syms, e, "numpy")
        scale_f = sp.lambdify(syms, sum(abs(a) for a in sp.Add.make_args(sp.expand(e))),
                              "numpy")
        for pt in pts:
            args = [pt[s] for s in syms]
            val = complex(f(*args))
            scale = max(1.0, abs(complex(scale_f(*args))))
            if not np.isfinite(val) or abs(val) > 1e-9 * scale:
                i, j = divmod(idx, M.cols)
                return ZeroResult(False, "numeric", f"entry [{i}, {j}] = {e}")
    return ZeroResult(True, f"numeric at {len(pts)} random points")


# --- exact rank-deficiency sets ----------------------------------------------------------
#
# Where does A(q) (n x m, n >= m, or its transpose) have rank < m? Exactly where every
# maximal (m x m) minor vanishes. Each minor is simplified, its numerator split into
# factors, and the common zero set is assembled as a union of intersections (a set of
# factors that vanish together), dropping intersections that are provably empty (a factor
# that never vanishes, such as a positive parameter, or factors whose sum of squares
# simplifies to something positive: sin a and cos a never vanish together). Nothing is
# evaluated at random points; the description is exact. Denominators of the entries are
# reported apart: A is undefined where they vanish.

#: Numerators up to this many nodes are factored (small: minors of S, B1); bigger ones are
#: only split into the factors their product form shows.
FACTOR_NODES = 400
#: More partial intersections than this: the set is described by the minors themselves.
MAX_PIECES = 64


def exact_normal(e: sp.Expr) -> sp.Expr:
    """e in the exact normal form of :func:`trig_normal` (0 iff e vanishes identically),
    else :func:`simp`'s form (trig functions nested in others). Unlike :func:`simp` it
    never calls ``trigsimp``, whose ``factor`` calls are randomised (Wang's algorithm)."""
    e = sp.sympify(e)
    if e.is_number or e.is_Symbol:
        return e
    out = trig_normal(e)
    return out if out is not None else simp(e)


def nonvanishing(f: sp.Expr) -> bool:
    """True when f provably never vanishes (a non-zero number, a positive parameter, a
    sum of squares plus a positive constant, ...): sound, not complete."""
    f = sp.sympify(f)
    if f.is_number:
        return f != 0 and f.is_finite is not False
    return bool(f.is_positive or f.is_negative or f.is_nonzero)


def _sign_normal(f: sp.Expr) -> sp.Expr:
    return -f if f.could_extract_minus_sign() else f


def vanishing_factors(e: sp.Expr) -> tuple[tuple[sp.Expr, ...], tuple[sp.Expr, ...]]:
    """The distinct factors of e's numerator and of its denominator that can vanish.

    ``e`` is written in sin and cos (tan, cot, sec, csc replaced) as one fraction and
    split into the factors of its product form; small parts are split further (sin and
    cos of each argument as independent generators: every factor found is a true factor)
    by :func:`_split`, without randomised algorithms. Factors that never vanish (:func:`nonvanishing`) are
    dropped; signs are normalised so that equal factors compare equal.
    """
    num, den = sp.fraction(sp.together(expand_multiples(_sin_cos(sp.sympify(e)))))
    return _factor_set(num), _factor_set(den)


def expand_multiples(e: sp.Expr) -> sp.Expr:
    """sin(k a), cos(k a) for an integer k > 1 written in sin a, cos a (simp prints
    2 sin a cos a as sin(2 a), which would hide the factors sin a and cos a)."""
    def multiple(x) -> bool:
        if not isinstance(x, sp.sin | sp.cos):
            return False
        c, _ = x.args[0].as_coeff_Mul()
        return c.is_Integer and abs(c) > 1
    return e.replace(multiple, lambda x: sp.expand_trig(x))


def _factor_set(p: sp.Expr) -> tuple[sp.Expr, ...]:
    if p.is_number:
        return ()
    parts = list(sp.Mul.make_args(sp.factor_terms(p)))
    if _size(p, FACTOR_NODES) <= FACTOR_NODES:
        split = []
        for part in parts:
            split += _split(part.as_base_exp()[0] if part.is_Pow else part)
        parts = split
    out: list[sp.Expr] = []
    for f in parts:
        f = f.as_base_exp()[0] if f.is_Pow and f.exp.is_Integer else f
        if nonvanishing(f):
            continue
        f = _sign_normal(f)
        if f not in out:
            out.append(f)
    return tuple(out)


def _split(p: sp.Expr) -> list[sp.Expr]:
    """Factors of a small polynomial p, deterministically: irreducible factors when p has
    one generator (univariate factoring), else its square-free decomposition (gcds only;
    sympy's multivariate factoring is randomised: Wang's algorithm)."""
    if p.is_number:
        return []
    try:
        P = sp.Poly(p)
    except sp.PolynomialError:
        return [p]
    try:
        facs = P.factor_list()[1] if len(P.gens) == 1 else P.sqf_list()[1]
    except (sp.PolynomialError, NotImplementedError):
        return [p]
    return [f.as_expr() for f, _ in facs] or [p]


def _empty(piece: frozenset) -> bool:
    """Provably no point where every factor of ``piece`` vanishes."""
    if any(nonvanishing(f) for f in piece):
        return True
    if len(piece) < 2:
        return False
    ssq = exact_normal(sum((f**2 for f in piece), sp.Integer(0)))
    return nonvanishing(ssq)


def _order(piece) -> tuple[sp.Expr, ...]:
    return tuple(sorted(piece, key=sp.default_sort_key))


@dataclass(frozen=True)
class RankSet:
    """Where a matrix A(q) has rank below ``full``: exact, from its maximal minors.

    ``pieces`` is a union of intersections: A loses rank exactly where, for some piece,
    every expression of the piece vanishes (``()``: nowhere). ``undefined`` are the
    factors of the entries' denominators: A is not defined where one of them vanishes.
    ``minors`` is how many maximal minors were not identically zero.
    """

    full: int
    pieces: tuple[tuple[sp.Expr, ...], ...]
    undefined: tuple[sp.Expr, ...] = ()
    minors: int = 0

    @property
    def empty(self) -> bool:
        return not self.pieces

    def describe(self) -> str:
        """``"sin(theta) = 0"``, ``"x = 0 and y = 0, or cos(phi) = 0"``, or ``"nowhere"``."""
        if not self.pieces:
            return "nowhere"
        return ", or ".join(" and ".join(f"{sp.sstr(f)} = 0" for f in p)
                            for p in self.pieces)

    def domain(self) -> tuple[sp.Expr, ...]:
        """Expressions that are non-zero exactly off the set (and where A is defined): a
        piece's single factor, or the sum of the squares of its factors."""
        out = list(self.undefined)
        for p in self.pieces:
            out.append(p[0] if len(p) == 1 else sp.Add(*(f**2 for f in p)))
        return tuple(out)

    def hits(self, point: dict, values: dict | None = None, tol: float = 1e-9
             ) -> tuple[sp.Expr, ...] | None:
        """The piece (or the undefined factor, as a 1-tuple) containing ``point``, or None.

        Exact where the expressions simplify to 0 at the point; otherwise evaluated with
        ``values`` (parameters) substituted, |value| < tol counting as zero.
        """
        for f in self.undefined:
            if vanishes_at(f, point, values, tol):
                return (f,)
        for p in self.pieces:
            if all(vanishes_at(f, point, values, tol) for f in p):
                return p
        return None


def vanishes_at(f: sp.Expr, point: dict, values: dict | None = None,
                tol: float = 1e-9) -> bool:
    """Does f vanish at ``point`` (symbol -> value)? Exactly (simplified to 0), or, with
    ``values`` substituted for the parameters, numerically (|f| < tol)."""
    at = sp.sympify(f).subs(point)
    if exact_normal(at) == 0:
        return True
    if values:
        try:
            val = complex(at.subs(values).evalf())
        except (TypeError, ValueError):
            return False
        return abs(val) < tol
    return False


def maximal_minors(A: sp.Matrix) -> list[sp.Expr]:
    """The simplified maximal minors of A: k x k for k = min(rows, cols), row subsets of
    a tall matrix, column subsets of a wide one (division-free determinants)."""
    from itertools import combinations

    tall = A.rows >= A.cols
    k = A.cols if tall else A.rows
    out = []
    for idx in combinations(range(A.rows if tall else A.cols), k):
        sub = A.extract(list(idx), list(range(k))) if tall else A.extract(
            list(range(k)), list(idx))
        out.append(exact_normal(sub.det(method="berkowitz") if k > 1 else sub[0, 0]))
    return out


def rank_deficient_set(A: sp.Matrix) -> RankSet:
    """The exact set where A (n x m, either orientation) has rank < min(n, m).

    The common zero set of all maximal minors (for a wide A: the set where A Aᵀ is
    singular, det(A Aᵀ) being the sum of the squares of the minors, Cauchy-Binet). A
    minor that simplifies to 0 vanishes everywhere and constrains nothing; if every minor
    does, the generic rank is below full and the set is everything (``pieces == ((0,),)``).
    """
    full = min(A.rows, A.cols)
    undefined: list[sp.Expr] = []
    for e in A:
        for f in vanishing_factors(e)[1]:
            if f not in undefined:
                undefined.append(f)
    minors = [mi for mi in maximal_minors(A) if mi != 0]
    if not minors:
        return RankSet(full, ((sp.Integer(0),),), tuple(undefined), 0)
    pieces: list[frozenset] = [frozenset()]
    coarse = False
    for mi in minors:
        fs = vanishing_factors(mi)[0]
        if not fs:
            return RankSet(full, (), tuple(undefined), len(minors))
        new: list[frozenset] = []
        for p in pieces:
            if p & set(fs):
                new.append(p)
            else:
                new.extend(p | {f} for f in fs)
        new = [p for p in dict.fromkeys(new) if not _empty(p)]
        # a piece containing another one describes a subset of it: keep the larger set
        new = [p for p in new if not any(o < p for o in new)]
        pieces = new
        if not pieces:
            return RankSet(full, (), tuple(undefined), len(minors))
        if len(pieces) > MAX_PIECES:
            coarse = True
            break
    if coarse:  # exact still: every minor vanishes
        return RankSet(full, (tuple(_sign_normal(mi) for mi in minors),), tuple(undefined),
                       len(minors))
    out = sorted((_order(p) for p in pieces), key=lambda p: (len(p), sp.default_sort_key(p)))
    return RankSet(full, tuple(out), tuple(undefined), len(minors))
