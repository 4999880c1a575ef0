"""Stage 4: the skew-symmetric chained form (14), (20) and the dynamics (21)."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen.errors import SpecError
from codegen.model.reduction import Check
from codegen.model.transformed import Transformed
from codegen.spec.names import Gain
from codegen.symbolic.core import simp, simp_matrix, zero_test


@dataclass(frozen=True)
class SkewForm:
    """Z = Ψ X with Ψ from (14); M3, C3, G3, B3 of (21) as functions of q and v.

    ``rho[j][i]`` is the symbol of ρ_{j+1,i+1}; ``Zfield`` is Ż = Ψ F(Ψ⁻¹Z, u) in the
    symbols ``zs`` and u, the form (20). ``Lh1_end[j]`` is L_{h1} z_{j,nj} in ``zs``.
    """

    transformed: Transformed
    rho: tuple[tuple[sp.Symbol, ...], ...]
    Psi: sp.Matrix
    Z: sp.Matrix
    zs: tuple[sp.Symbol, ...]
    Zfield: sp.Matrix
    Lh1_end: tuple[sp.Expr, ...]
    z_index: tuple[tuple[int, ...], ...]
    M3: sp.Matrix
    C3: sp.Matrix
    G3: sp.Matrix
    B3: sp.Matrix
    N: sp.Matrix
    checks: tuple[Check, ...]


def psi_matrix(n: int, chains: tuple[tuple[int, ...], ...],
               rho: tuple[tuple[sp.Symbol, ...], ...]) -> sp.Matrix:
    """Ψ of (14)-(15), built from the recursion z_{j,i+3} = ρ_{j,i} z_{j,i+1} + L_{h1} z_{j,i+2}.

    Every z is linear in X and L_{h1} x_{j,i} = x_{j,i+1} (x_{j,nj} ↦ 0), so the recursion
    is run on coefficient rows; NOTES item 7 says to do this rather than trust (15).
    """
    Psi = sp.zeros(n, n)
    Psi[0, 0] = 1

    def lie_h1(row: sp.Matrix, ch: tuple[int, ...]) -> sp.Matrix:
        out = sp.zeros(1, n)
        for a, b in zip(ch[:-1], ch[1:], strict=True):
            out[b] += row[a]
        return out

    for j, ch in enumerate(chains):
        rows: list[sp.Matrix] = []
        for k, idx in enumerate(ch):
            if k < 2:
                r = sp.zeros(1, n)
                r[idx] = 1
            else:
                # z_{j,k+2} = ρ_{j,k-1} z_{j,k} + L_{h1} z_{j,k+1}  (k = i + 1 in (14))
                r = rho[j][k - 2] * rows[k - 2] + lie_h1(rows[k - 1], ch)
            rows.append(r.applyfunc(sp.expand))
        for k, idx in enumerate(ch):
            Psi[idx, :] = rows[k]
    return Psi


def skew_form(tr: Transformed) -> SkewForm:
    """Eqs. (14), (20), (21): M3 = M2, C3 = C2, G3 = G2, B3 = B2 with X = Ψ⁻¹ Z.

    Stays in q: Z(q) = Ψ T1(q), and the dynamics matrices are those of (12), which
    already are functions of q and v. Also N = Ṁ3 − 2C3 with Ṁ3 = Σ ∂M3/∂q_i q̇_i.
    """
    ch = tr.chained
    red = ch.reduced
    spec = red.spec
    n = len(red.q)
    rho_vals = spec.controller.rho
    if len(rho_vals) != len(ch.chains):
        raise SpecError(spec.source, "controller.rho",
                        f"expected {len(ch.chains)} lists (one per chain)")
    rho = []
    for j, c in enumerate(ch.chains):
        nj = len(c) + 1
        need = max(nj - 2, 0)
        if len(rho_vals[j]) != need:
            raise SpecError(spec.source, f"controller.rho[{j}]",
                            f"chain {j + 1} has n_{j + 1} = {nj}: needs n_j - 2 = {need} gains "
                            f"rho_{{{j + 1},1..{need}}}, got {len(rho_vals[j])}")
        rho.append(tuple(Gain(f"rho_{j + 1}_{i + 1}", positive=True) for i in range(need)))
    rho_t = tuple(rho)
    Psi = psi_matrix(n, ch.chains, rho_t)
    Z = simp_matrix(Psi * ch.X)
    zs = tuple(sp.Symbol(f"z{i + 1}", real=True) for i in range(n))
    xs = sp.Matrix(sp.symbols(f"_x1:{n + 1}", real=True))
    from codegen.model.chained import chained_field

    Xz = Psi.inv() * sp.Matrix(zs)
    F = chained_field(xs, ch.u, ch.chains)
    Zfield = (Psi * F.subs(dict(zip(xs, Xz, strict=True)))).applyfunc(sp.expand)
    Lh1_end = tuple(sp.expand(Zfield[c[-1]].coeff(ch.u[0])) for c in ch.chains)
    M3, C3, G3, B3 = tr.M2, tr.C2, tr.G2, tr.B2
    from codegen.model.reduction import time_derivative

    M3dot = time_derivative(M3, red.q, red.qdot)
    N = simp_matrix(M3dot - 2 * C3)
    checks = []
    sk = zero_test(N + N.T, domain=ch.domain)
    checks.append(Check("Mdot3 - 2 C3 skew-symmetric", sk.ok, sk.how, sk.offending))
    sy = zero_test(M3 - M3.T)
    checks.append(Check("M3 symmetric", sy.ok, sy.how, sy.offending))
    z_index = tuple(tuple(c) for c in ch.chains)
    # (20) in closed form: check the structure of Zfield
    expect = sp.zeros(n, 1)
    expect[0] = ch.u[0]
    for j, c in enumerate(ch.chains):
        for k, idx in enumerate(c[:-1]):
            nxt = zs[c[k + 1]]
            prev = (-rho_t[j][k - 1] * zs[c[k - 1]]) if k >= 1 else 0
            expect[idx] = ch.u[0] * (prev + nxt)
        expect[c[-1]] = Lh1_end[j] * ch.u[0] + ch.u[j + 1]
    st = zero_test(Zfield - expect)
    checks.append(Check("skew-symmetric chained form (20)", st.ok, st.how, st.offending))
    return SkewForm(transformed=tr, rho=rho_t, Psi=Psi, Z=Z, zs=zs, Zfield=Zfield,
                    Lh1_end=Lh1_end, z_index=z_index, M3=M3, C3=C3, G3=G3, B3=B3, N=N,
                    checks=tuple(checks))


def substitute_Z(expr: sp.Matrix, sk: SkewForm) -> sp.Matrix:
    """Express a function of q in Z when T1 inverts in closed form (for display only)."""
    red = sk.transformed.chained.reduced
    sol = sp.solve(list(sp.Matrix(sk.zs) - sk.Z), list(red.q), dict=True)
    if not sol:
        return expr
    return simp_matrix(expr.subs(sol[0]))


__all__ = ["SkewForm", "psi_matrix", "skew_form", "substitute_Z", "simp"]
