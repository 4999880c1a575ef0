"""Certified zero tests: exact evaluation at random points modulo random primes.

An identity too big to normalise (an entry of Ṁ3 − 2C3 for three trailers expands to
hundreds of thousands of terms) is established by evaluating it exactly at random points:
every angle a through the tan-half parametrisation sin a = 2t/(1 + t²),
cos a = (1 − t²)/(1 + t²) with t random, every other symbol random, all arithmetic in the
integers modulo a random prime P of 62 bits. The expression is then a rational function
N/D of the t's and symbols with integer coefficients; if N is not zero, a random point
makes it vanish with probability at most deg N / P (Schwartz–Zippel), and k independent
points all do with probability at most (deg N / P)^k. :func:`degree_bound` bounds deg N
from the expression tree, and the report states the resulting bound.

Points where some intermediate denominator vanishes are drawn again. The points, the
primes and so the work are fixed by the seed: the same expressions take the same time.

Examples
--------
>>> import sympy as sp
>>> a, b, x = sp.symbols("a b x", real=True)
>>> zeros, bound = certified_zeros([sp.sin(a - b) - sp.sin(a)*sp.cos(b) + sp.cos(a)*sp.sin(b),
...                                 x*sp.tan(a) - x*sp.sin(a)/sp.cos(a), sp.cos(a)**2 - 1])
>>> zeros, bound < 1e-40
([True, True, False], True)
>>> certified_zeros([sp.sqrt(x)])[0]
[None]
"""

from __future__ import annotations

import random
from collections.abc import Sequence

import sympy as sp

from codegen.symbolic.basic import TRIG, dag_nodes, dag_symbols, trig_symbols

__all__ = ["CERT_POINTS", "PRIME_BITS", "certified_zeros", "degree_bound", "describe"]

#: random points per expression
CERT_POINTS = 3
#: bits of the random primes
PRIME_BITS = 62
_TRIES = 20  # points drawn at most per accepted point (a denominator vanished)


class _Unsupported(Exception):
    pass


class _Undefined(Exception):
    pass


def describe(points: int, bound: float) -> str:
    """The "how established" text of a certified zero test."""
    return (f"certified: exact evaluation modulo random {PRIME_BITS}-bit primes at {points} "
            f"random points (tan-half parametrisation of the angles); a non-zero entry "
            f"would pass with probability < {bound:.0e} (Schwartz-Zippel)")


def _angle_terms(arg: sp.Expr, angles: set) -> list[tuple[sp.Basic, int]]:
    """arg as [(angle or pi, integer multiple; pi in half-integer multiples as 2k)]."""
    out = []
    for term, k in arg.as_coefficients_dict().items():
        if term is sp.pi and (2 * k).is_Integer:
            out.append((sp.pi, int(2 * k)))
        elif term in angles and k.is_Integer:
            out.append((term, int(k)))
        else:
            raise _Unsupported
    return out


def degree_bound(e: sp.Basic, angles: set | None = None) -> int:
    """An upper bound on the total degree of the numerator of e as a rational function of
    its symbols and of t_a = tan(a/2) for the angles (each angle also a symbol of its own
    where it occurs outside sin, cos). Raises ValueError if e is not such a function."""
    angles = set(trig_symbols([e])) if angles is None else angles
    deg: dict = {}
    try:
        for x in dag_nodes([e], into_trig=False):
            deg[x] = _deg(x, deg, angles)
    except _Unsupported:
        raise ValueError(f"not rational in the symbols and sines, cosines: {e}") from None
    return deg[e][0]


def _deg(x: sp.Basic, deg: dict, angles: set) -> tuple[int, int]:
    if x.is_Rational:
        return (0, 0)
    if x.is_Symbol:
        return (1, 0)
    if isinstance(x, TRIG):
        k = sum(abs(m) for a, m in _angle_terms(x.args[0], angles) if a is not sp.pi)
        return (2 * k, 2 * k)
    if x.is_Add:
        n, d = deg[x.args[0]]
        for a in x.args[1:]:
            na, da = deg[a]
            n, d = max(n + da, na + d), d + da
        return (n, d)
    if x.is_Mul:
        return (sum(deg[a][0] for a in x.args), sum(deg[a][1] for a in x.args))
    if x.is_Pow and x.exp.is_Integer:
        n, d = deg[x.base]
        k = int(x.exp)
        return (k * n, k * d) if k >= 0 else (-k * d, -k * n)
    raise _Unsupported


class _ModPoint:
    """Values modulo P of the symbols and of cos, sin of the angles at one random point."""

    def __init__(self, P: int, symbols: Sequence[sp.Symbol], angles: Sequence[sp.Symbol],
                 rng: random.Random):
        self.P = P
        self.val = {s: rng.randrange(P) for s in symbols}
        self.cis: dict = {}
        for a in angles:
            t = rng.randrange(P)
            w = pow(1 + t * t, -1, P)  # 1 + t² is never 0: P = 3 (mod 4) has no sqrt(-1)
            self.cis[a] = ((1 - t * t) * w % P, 2 * t * w % P)

    def inv(self, x: int) -> int:
        if x % self.P == 0:
            raise _Undefined
        return pow(x, -1, self.P)

    def trig(self, x: sp.Basic) -> int:
        P = self.P
        c, s = 1, 0
        for a, k in _angle_terms(x.args[0], set(self.cis)):
            if a is sp.pi:
                ck, sk = ((1, 0), (0, 1), (P - 1, 0), (0, P - 1))[k % 4]
            else:
                ca, sa = self.cis[a]
                if k < 0:
                    sa, k = P - sa, -k
                ck, sk = 1, 0
                for _ in range(k):
                    ck, sk = (ck * ca - sk * sa) % P, (sk * ca + ck * sa) % P
            c, s = (c * ck - s * sk) % P, (s * ck + c * sk) % P
        return {sp.cos: lambda: c, sp.sin: lambda: s, sp.tan: lambda: s * self.inv(c),
                sp.cot: lambda: c * self.inv(s), sp.sec: lambda: self.inv(c),
                sp.csc: lambda: self.inv(s)}[x.func]() % P

    def value(self, x: sp.Basic, memo: dict) -> int:
        P = self.P
        if x.is_Integer:
            return int(x) % P
        if x.is_Rational:
            return int(x.p) * self.inv(int(x.q)) % P
        if x.is_Symbol:
            return self.val[x]
        if isinstance(x, TRIG):
            return self.trig(x)
        if x.is_Add:
            return sum(memo[a] for a in x.args) % P
        if x.is_Mul:
            out = 1
            for a in x.args:
                out = out * memo[a] % P
            return out
        if x.is_Pow and x.exp.is_Integer:
            k = int(x.exp)
            b = memo[x.base]
            return pow(b, k, P) if k >= 0 else pow(self.inv(b), -k, P)
        raise _Unsupported


def _prime(rng: random.Random) -> int:
    """A random prime P = 3 (mod 4) of PRIME_BITS bits (sympy's isprime is deterministic
    below 2^64)."""
    while True:
        n = rng.randrange(2 ** (PRIME_BITS - 1), 2 ** PRIME_BITS) | 3
        if sp.isprime(n):
            return n


def certified_zeros(exprs: Sequence[sp.Basic], seed: int = 0, points: int = CERT_POINTS
                    ) -> tuple[list[bool | None], float]:
    """For each expression True (zero at every random point), False (non-zero at one: it
    is certainly not identically zero) or None (not rational in the symbols and sines,
    cosines: no certificate); and the bound on the probability that a non-zero expression
    reported True was unlucky at every point, the largest over the expressions."""
    exprs = [sp.sympify(e) for e in exprs]
    angles = trig_symbols(exprs)
    aset = set(angles)
    symbols = sorted(dag_symbols(exprs), key=lambda s: s.name)
    rng = random.Random(seed)
    out: list[bool | None] = []
    bound = 0.0
    for e in exprs:
        try:
            D = degree_bound(e, aset)
        except ValueError:
            out.append(None)
            continue
        order = dag_nodes([e], into_trig=False)
        zero = True
        for _ in range(points):
            if not _zero_at_random_point(e, order, symbols, angles, rng):
                zero = False
                break
        out.append(zero)
        if zero:
            bound = max(bound, (D / 2.0 ** (PRIME_BITS - 1)) ** points)
    return out, bound


def _zero_at_random_point(e, order, symbols, angles, rng: random.Random) -> bool:
    for _ in range(_TRIES):
        pt = _ModPoint(_prime(rng), symbols, angles, rng)
        memo: dict = {}
        try:
            for x in order:
                memo[x] = pt.value(x, memo)
        except _Undefined:
            continue
        return memo[e] == 0
    raise ValueError(f"a denominator vanished at {_TRIES} random points: {e}")
