"""The data of the chained-form search (:mod:`codegen.model.search`): its results
(:class:`ChainedHints`, :class:`Normalisation`) and the frozen records that one phase hands
to the next: :class:`Problem` (the system) → :class:`Flag` (its Lie flag) → :class:`Samples`
(one ansatz round, numerically) → :class:`Cand` (a located pair) → :class:`Found` (an exact,
verified pair)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NoReturn

import numpy as np
import sympy as sp

from codegen.errors import PropertyError
from codegen.model.distributions import HINT, GeometryReport
from codegen.model.sampling import SEED, Sampler
from codegen.symbolic.basic import trig_symbols
from codegen.symbolic.tan_half import TanHalfField


@dataclass(frozen=True)
class Normalisation:
    """How the search's h1, h2 were rescaled to natural units (see
    :meth:`codegen.model.search.exact.Exact.normalise`): h1 = c1 · raw_h1, h2 = c2 · raw_h2, c1 and c2 constants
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


def fail(model: str, detail: str) -> NoReturn:
    """The search's error: the failed condition, and what the spec can do instead."""
    raise PropertyError(model, "chained form", f"{detail}; {HINT}")


@dataclass(frozen=True, eq=False)
class Problem:
    """One search's system q̇ = S(q) v: the exact field of its coordinates, angles and
    parameters, the columns s1, s2 of S in it, the seeded sampler of the numerics and the
    seeded generator of the exact phases (random rational points and combinations; the
    phases draw from it in a fixed order, so the search is deterministic)."""

    q: tuple[sp.Symbol, ...]
    S: sp.Matrix
    model: str
    angles: tuple[sp.Symbol, ...]
    alg: TanHalfField
    num: Sampler
    rng: np.random.Generator
    s: tuple[list, list]

    @classmethod
    def create(cls, q: Sequence[sp.Symbol], S: sp.Matrix, angles: Sequence[sp.Symbol],
               model: str) -> Problem:
        q = tuple(q)
        params = sorted(S.free_symbols - set(q), key=str)
        ang = {a for a in q if a in set(angles)} | (trig_symbols(S) & set(q))
        angles = tuple(a for a in q if a in ang)
        alg = TanHalfField(q, angles, params)
        num = Sampler(alg)
        rng = np.random.default_rng(SEED + 7)
        cols = [alg.vec(S[:, k]) for k in range(2)]
        if cols[0] is None or cols[1] is None:
            fail(model, "S contains functions other than rational functions of the "
                 "coordinates and of sin/cos/tan of the angles; the automatic search cannot "
                 "handle it")
        return cls(q, S, model, angles, alg, num, rng, (cols[0], cols[1]))

    @property
    def n(self) -> int:
        return len(self.q)

    def fail(self, detail: str) -> NoReturn:
        fail(self.model, detail)


@dataclass(frozen=True, eq=False)
class Flag:
    """The Lie flag E0 ⊂ E1 ⊂ … of span{s1, s2} (independent of the generator): its
    ``growth``, a basis ``E`` of E_{n-3} (n - 1 field vectors, ``names`` as brackets of s1,
    s2) and the brackets ``Bkl`` = [E_k, E_l], k < l, that define its Cauchy
    characteristic (n ≥ 4; empty otherwise)."""

    growth: tuple[int, ...]
    E: tuple[list, ...]
    names: tuple[str, ...]
    Bkl: tuple[list, ...]


@dataclass(frozen=True, eq=False)
class Samples:
    """One ansatz round, numerically: the ``basis`` with its field elements ``bel`` and
    gradients ``grads``; the rows ``A`` of dh·C = 0 at the sample points, their null space
    ``V`` and minimal-support circuits ``Vcirc`` (first integrals of C); the data ``G1``,
    ``G2`` (dh·Y1, dh·Y2 for random Y in E_{n-3}) and ``Gs`` (gradients at each point) of
    the bilinear condition (dh1∧dh2)|E = 0; the gradients and s1, s2 at q = 0
    (``origin``)."""

    basis: tuple[sp.Expr, ...]
    bel: tuple
    grads: tuple[list, ...]
    A: np.ndarray
    G1: np.ndarray
    G2: np.ndarray
    Gs: tuple[np.ndarray, ...]
    V: np.ndarray
    Vcirc: tuple[tuple[tuple[int, ...], np.ndarray], ...]
    origin: tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Cand:
    """A numerically located pair (h1, h2) over the ansatz basis: h2 supported on ``T2``,
    h1 a first-integral circuit (``parts`` = its index) or ``u + lam w`` (``parts`` = the
    indices of u, w); ``proxy`` ranks candidates before any exact work."""

    T2: tuple[int, ...]
    parts: tuple[int, ...]
    lam: float | None = None
    proxy: tuple = ()


@dataclass(frozen=True, eq=False)
class Found:
    """An exact pair (h1, h2) (expressions and field elements ``h1e``, ``h2e``) whose chain
    is verified for the generator ``generator``: scale = L_{s_g} h1, f1 = s_g / scale, f2,
    the chain x_{1,2} … x_{1,n-1} and ``last`` = L_{f2} x_{1,n} ≠ 0; ``key`` ranks pairs."""

    h1: sp.Expr
    h2: sp.Expr
    h1e: object
    h2e: object
    generator: int
    scale: object
    f1: list
    f2: list
    chain: list
    last: object
    key: tuple
    how: str
    normalisation: Normalisation | None = None
