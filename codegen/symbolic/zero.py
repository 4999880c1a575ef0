"""Zero tests and random sample points.

Every identity the pipeline relies on is established by :func:`zero_test`, which first
tries exact simplification and only then falls back to evaluation at random points, and
says which of the two it used (the verification report records it).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import sympy as sp

from codegen.symbolic import flint_field
from codegen.symbolic.basic import free_symbols_sorted, short
from codegen.symbolic.certify import CERT_POINTS, certified_zeros, describe
from codegen.symbolic.simplify import simp

_EXACT = "symbolic, exact (normal form modulo sin^2 + cos^2 - 1, FLINT)"

#: random points of a numeric zero test
N_POINTS = 24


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


def zero_test(A: sp.Matrix | sp.Expr, *, domain: Sequence[sp.Expr] = (), seed: int = 1,
              simplify: bool = True) -> ZeroResult:
    """Is every entry of ``A`` identically zero?

    Exact first: the normal form modulo sin² + cos² − 1 over FLINT
    (:func:`~codegen.symbolic.flint_field.exact_zeros`), while it stays below
    :data:`~codegen.symbolic.flint_field.ZERO_TEST_TERMS` terms; bigger rational entries
    are certified by exact evaluation at random points modulo random primes
    (:func:`~codegen.symbolic.certify.certified_zeros`, its error bound in ``how``); what
    neither represents (sqrt, exp, ...) is simplified, and what is left is evaluated at
    :data:`N_POINTS` random points inside the domain (relative tolerance 1e-9).
    """
    M = sp.Matrix([A]) if not isinstance(A, sp.MatrixBase) else A
    left = []
    todo = [idx for idx in range(len(M)) if M[idx] != 0]
    # entry by entry, so that a non-zero entry ends the test before the others convert
    F = flint_field.field_for([M[i] for i in todo], flint_field.ZERO_TEST_TERMS)
    used = {"exact": False, "cert": False, "simp": False}
    bound = 0.0
    for idx in todo:
        e = M[idx]
        i, j = divmod(idx, M.cols)
        exact = flint_field.exact_zero(F, e)
        if exact is not None:
            if not exact:
                return ZeroResult(False, _EXACT, f"entry [{i}, {j}] = {short(e)}")
            used["exact"] = True
            continue
        (cert,), b = certified_zeros([e], seed=seed + idx)
        if cert is not None:
            if not cert:  # non-zero at a point: certainly not identically zero
                return ZeroResult(False, "exact evaluation modulo a prime at a random point",
                                  f"entry [{i}, {j}] = {short(e)}")
            used["cert"] = True
            bound = max(bound, b)
            continue
        if simplify:
            e2 = simp(e)
            if e2 == 0:
                used["simp"] = True
                continue
            e = e2
        left.append((idx, e))
    if not left:
        how = [h for h, u in ((_EXACT, used["exact"]),
                              (describe(CERT_POINTS, bound), used["cert"]),
                              ("symbolic (simplification)", used["simp"])) if u]
        return ZeroResult(True, " and ".join(how) or "exact (every entry is 0)")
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
                return ZeroResult(False, "numeric", f"entry [{i}, {j}] = {short(e)}")
    return ZeroResult(True, f"numeric at {len(pts)} random points")
