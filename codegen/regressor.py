"""Stage 5: the linear-in-parameters regressor (22), with lumping into base parameters.

M3 ξ̇ + C3 ξ + G3 = Φ(q, v, ξ, ξ̇) θ + Y0. The left side is expanded as a polynomial in the
physical unknowns; every monomial (m, I, m·d, m·d², …) is a candidate base parameter, zero
columns are dropped, and columns that are constant combinations of others are merged (so
θ_b = I + m d² appears as one parameter with its definition reported).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from .errors import PropertyError
from .reduction import Check
from .skew import SkewForm
from .symbolic import free_symbols_sorted, poly_coeffs, sample_points, simp, simp_matrix, zero_test


@dataclass(frozen=True)
class BaseParam:
    """A base parameter θ_k: its symbol and its definition in the physical unknowns."""

    symbol: sp.Symbol
    definition: sp.Expr


@dataclass(frozen=True)
class Regressor:
    """Φ (m × p), Y0 (m × 1), θ (base parameters in Φ's column order)."""

    skew: SkewForm
    xi: tuple[sp.Symbol, ...]
    xidot: tuple[sp.Symbol, ...]
    Phi: sp.Matrix
    Y0: sp.Matrix
    theta: tuple[sp.Symbol, ...]
    base: tuple[BaseParam, ...]
    checks: tuple[Check, ...]


def _name(defn: sp.Expr, k: int) -> str:
    if defn.is_Symbol:
        return defn.name
    if defn.is_Mul or defn.is_Pow:
        parts = []
        for f, e in sorted(defn.as_powers_dict().items(), key=lambda fe: str(fe[0])):
            if f.is_number:
                return f"theta{k + 1}"
            parts.append(f"{f}{'' if e == 1 else e}")
        return "_".join(parts)
    return f"theta{k + 1}"


def regressor(sk: SkewForm) -> Regressor:
    """Eq. (22) for general m and p (NOTES item 4: Φ is m × p, affine part Y0)."""
    red = sk.transformed.chained.reduced
    spec = red.spec
    m = len(red.v)
    phys = spec.theta_physical
    xi = tuple(sp.Symbol(f"xi{i + 1}", real=True) for i in range(m))
    xidot = tuple(sp.Symbol(f"xidot{i + 1}", real=True) for i in range(m))
    Y = sk.M3 * sp.Matrix(xidot) + sk.C3 * sp.Matrix(xi) + sk.G3
    monos: dict[tuple[int, ...], sp.Matrix] = {}
    for i in range(m):
        if phys:
            # coefficients of the monomials in the unknowns without expanding the rest
            # (expand + Poly took most of the regressor stage for two trailers)
            coeffs = poly_coeffs(Y[i], phys)
            if coeffs is not None:
                for monom, coeff in coeffs.items():
                    monos.setdefault(monom, sp.zeros(m, 1))[i] += coeff
                continue
        e = sp.expand(Y[i])
        if not phys:
            monos.setdefault((), sp.zeros(m, 1))[i] += e
            continue
        try:
            poly = sp.Poly(e, *phys)
        except sp.PolynomialError:
            poly = None
        if poly is None or any(c.has(*phys) for c in poly.coeffs()):
            raise PropertyError(
                spec.source, "linear in parameters",
                f"component {i + 1} of M3 xi' + C3 xi + G3 = {sp.sstr(simp(Y[i]))} is not a "
                "polynomial in the unknown parameters " + ", ".join(map(str, phys))
                + ": lumping into base parameters cannot fix this", key="parameters.unknown")
        for monom, coeff in poly.terms():
            monos.setdefault(monom, sp.zeros(m, 1))[i] += coeff
    Y0 = simp_matrix(monos.pop(tuple(0 for _ in phys), sp.zeros(m, 1)) if phys
                     else monos.pop((), sp.zeros(m, 1)))
    keys = sorted(monos, key=lambda mo: (sum(mo), [-e for e in mo]))
    cols, defs = [], []
    for mo in keys:
        col = simp_matrix(monos[mo])
        if all(e == 0 for e in col):
            continue
        cols.append(col)
        defs.append(sp.Mul(*[s**e for s, e in zip(phys, mo, strict=True)]))
    cols, defs, merges = _merge_dependent(cols, defs, spec.source)
    theta, base = [], []
    # a lumped parameter gets a name no spec symbol has (else sympy would merge the two)
    used = ({s.name for s in spec.q} | {s.name for s, _ in spec.known}
            | {p.name for p in phys} | set(spec.inputs))
    for k, d in enumerate(defs):
        nm = _name(d, k)
        if not d.is_Symbol:
            tries = iter([f"theta{k + 1}"] + [f"theta{k + 1}_{i}" for i in range(1, len(used) + 2)])
            while nm in used:
                nm = next(tries)
        used.add(nm)
        sym = d if d.is_Symbol else sp.Symbol(nm, real=True)
        theta.append(sym)
        base.append(BaseParam(sym, d))
    Phi = sp.Matrix.hstack(*cols) if cols else sp.zeros(m, 0)
    recon = Phi * sp.Matrix([b.definition for b in base]) + Y0 - Y if cols else Y0 - Y
    rc = zero_test(recon)
    checks = [Check("Phi theta + Y0 reconstructs M3 xi' + C3 xi + G3", rc.ok, rc.how,
                    rc.offending or "; ".join(f"{b.symbol} = {b.definition}" for b in base)
                    + (f"; merged: {merges}" if merges else ""))]
    return Regressor(skew=sk, xi=xi, xidot=xidot, Phi=Phi, Y0=Y0, theta=tuple(theta),
                     base=tuple(base), checks=tuple(checks))


def _merge_dependent(cols: list[sp.Matrix], defs: list[sp.Expr], source: str):
    """Merge columns that are constant linear combinations of earlier ones."""
    if not cols:
        return cols, defs, ""
    syms = free_symbols_sorted(*cols)
    pts = sample_points(syms, n=12, seed=11)
    fs = [sp.lambdify(syms, c, "numpy") for c in cols]
    samples = np.array([[np.array(f(*[p[s] for s in syms]), dtype=float).ravel()
                         for p in pts] for f in fs]).reshape(len(cols), -1).T
    kept: list[int] = []
    comb: dict[int, list[tuple[int, sp.Expr]]] = {}
    for k in range(len(cols)):
        trial = kept + [k]
        if np.linalg.matrix_rank(samples[:, trial], tol=1e-9) == len(trial):
            kept.append(k)
            continue
        coef, *_ = np.linalg.lstsq(samples[:, kept], samples[:, k], rcond=None)
        rat = [sp.nsimplify(c, tolerance=1e-9, rational=True) for c in coef]
        res = cols[k] - sum((r * cols[i] for r, i in zip(rat, kept, strict=True)),
                            sp.zeros(*cols[k].shape))
        if not zero_test(res).ok:
            raise PropertyError(source, "linear in parameters",
                                f"regressor column of {defs[k]} is a non-constant combination "
                                "of the others; lump the parameters by hand",
                                key="parameters.unknown")
        comb[k] = [(i, r) for i, r in zip(kept, rat, strict=True) if r != 0]
    new_defs = {i: defs[i] for i in kept}
    notes = []
    for k, parts in comb.items():
        for i, r in parts:
            new_defs[i] = new_defs[i] + r * defs[k]
        notes.append(f"{defs[k]} merged into " + ", ".join(str(defs[i]) for i, _ in parts))
    return [cols[i] for i in kept], [sp.expand(new_defs[i]) for i in kept], "; ".join(notes)
