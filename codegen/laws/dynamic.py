"""The dynamic layer (24)-(33), (40) that a kinematic law u_d(Z, t) plugs into.

The paper's law and the homogeneous law differ only in u_d; everything after it is this
layer: e_u = u − u_d (24), u_r = u_d − Λ e_w (26), s = e_u + Λ e_w (27), u̇_d by the chain
rule (u̇_d = ∂u_d/∂Z · Ż(Z, u) + ∂u_d/∂t + ∂u_d/∂e_w · e_u, with Ż from (20) and
ė_w = e_u (25); NOTES item 2), the sliding term c sgn(s) + Σ_j |z_{j,nj}| / Π_i ρ_{j,i}
sgn(s), B3⁺ = B3ᵀ(B3B3ᵀ)⁻¹ (NOTES item 3), the adaptation θ̂̇ (33) with its σ and
projection variants, τ (31) and V2 (35); :mod:`codegen.laws.dynamic_program` turns the
pieces into a :class:`~codegen.laws.design.LawDesign` with V (40) as its monitor.

A kinematic law is a :class:`Kinematic`: hooks that register its gains in p (``leading``
right after the known constants, ``trailing`` after the layer's own gains) and ``ud``,
which returns u_d in the symbols of a :class:`KinematicInput` (Z, t, e_w, the gains).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import sympy as sp

from codegen.errors import SpecError
from codegen.laws.zform import ZForm, z_coordinates, z_form
from codegen.model.bounds import base_bounds
from codegen.model.derive import Derivation
from codegen.model.regressor import BaseParam
from codegen.spec.names import Gain
from codegen.spec.reader import ModelSpec
from codegen.symbolic import right_inverse, simp, simp_matrix

#: ``add(symbol, default)``: registers one entry of p, returns the symbol
Add = Callable[[sp.Symbol, float], sp.Symbol]


@dataclass(frozen=True)
class Gains:
    """Symbols of the runtime parameters p, in the order of the generated ``p`` vector:
    known constants, the kinematic law's leading gains, ρ, c, Λ, Γ, φ, σ, the ablation
    scales, its trailing gains. ``kinematic`` holds what its hooks returned by key."""

    known: tuple[sp.Symbol, ...]
    rho: tuple[sp.Symbol, ...]
    c: sp.Symbol
    Lambda: sp.Matrix
    Gamma_inv: sp.Matrix
    phi: sp.Symbol
    sigma: sp.Symbol
    sliding_scale: sp.Symbol
    adapt_scale: sp.Symbol
    names: tuple[str, ...]
    symbols: tuple[sp.Symbol, ...]
    defaults: tuple[float, ...]
    kinematic: dict[str, Any] = field(default_factory=dict)

    @property
    def k_u(self) -> tuple[sp.Symbol, ...]:
        """The paper's k_u (23) (empty for a kinematic law without them)."""
        return tuple(self.kinematic.get("k_u", ()))

    @property
    def heat(self) -> tuple[sp.Symbol, ...]:
        """The heat function's a, b, β of Remark 3.1 (empty without)."""
        return tuple(self.kinematic.get("heat", ()))

    @property
    def homogeneous(self) -> Any:
        """The homogeneous law's gains (None for another kinematic law)."""
        return self.kinematic.get("homogeneous")


@dataclass(frozen=True)
class KinematicInput:
    """What u_d may be written in: Z (``zs``), t, e_w and the gains; ``rho_by_chain[j]``
    are chain j's ρ_{j,i}."""

    derivation: Derivation
    zform: ZForm
    gains: Gains
    t: sp.Symbol
    zs: tuple[sp.Symbol, ...]
    e_w: tuple[sp.Symbol, ...]
    rho_by_chain: tuple[tuple[sp.Symbol, ...], ...]


@dataclass(frozen=True)
class KinematicPart:
    """u_d (m entries); ``away``: where its formulas hold (None: everywhere), u_d = u̇_d = 0
    elsewhere (the target of a law that is 0/0 there); ``heat``: h of Remark 3.1 (display)."""

    ud: sp.Matrix
    away: sp.Boolean | None = None
    heat: sp.Expr = sp.Integer(0)
    #: runtime inputs u_d is written in besides Z, t, e_w (name → symbols, e.g. the
    #: tracking law's ``x_ref``), given to the controller at each call
    inputs: tuple[tuple[str, tuple[sp.Symbol, ...]], ...] = ()
    #: (symbol, its time derivative) for the inputs: the chain rule's ∂u_d/∂r · ṙ of u̇_d
    rates: tuple[tuple[sp.Symbol, sp.Expr], ...] = ()


def _no_gains(_d: Derivation, _zf: ZForm, _add: Add) -> dict[str, Any]:
    return {}


@dataclass(frozen=True)
class Kinematic:
    """A kinematic law for the dynamic layer.

    - ``ud(inp)``: its :class:`KinematicPart` in the symbols of ``inp``;
    - ``leading``/``trailing(d, zf, add)``: register its gains with ``add`` (before ρ /
      after the layer's gains), returning them by key (into :attr:`Gains.kinematic`);
    - ``smooth_at_target``: False when u_d is not differentiable at Z = 0 (the step size
      is then estimated near the target).
    """

    name: str
    ud: Callable[[KinematicInput], KinematicPart]
    leading: Callable[[Derivation, ZForm, Add], dict[str, Any]] = _no_gains
    trailing: Callable[[Derivation, ZForm, Add], dict[str, Any]] = _no_gains
    smooth_at_target: bool = True


def gamma_matrix(spec: ModelSpec, base: tuple[BaseParam, ...]) -> tuple[tuple[float, ...], ...]:
    """The spec's Γ of (33), one row per base parameter (a number means times I).

    Checked here, in the law stage, where Γ is used: the base parameters are known only
    after the derivation, and a Γ of the wrong size must not stop the model stage (``show
    NAME --what theta``, where a user looks the base parameters up); ``verify`` still
    refuses it, before ``generate`` would."""
    ct, p = spec.controller, len(base)
    Gam = ct.Gamma
    if ct.Gamma_scalar and p:
        Gam = tuple(tuple(Gam[0][0] if i == j else 0.0 for j in range(p)) for i in range(p))
    if p and len(Gam) != p:
        names = ", ".join(f"{b.symbol} = {b.definition}" if b.symbol != b.definition
                          else str(b.symbol) for b in base)
        raise SpecError(spec.source, "controller.Gamma",
                        f"needs {p} x {p} (one entry per base parameter: {names}), got "
                        f"{len(Gam)} x {len(Gam)}")
    return Gam


def _gamma_gains(d: Derivation, add: Add) -> sp.Matrix:
    """Γ's entries of p (its diagonal, or its upper triangle up to 3 x 3) and Γ⁻¹."""
    spec, p = d.spec, len(d.theta)
    Gam = gamma_matrix(spec, d.base)
    diagonal = all(Gam[i][j] == 0 for i in range(p) for j in range(p) if i != j)
    if diagonal:
        gsyms = tuple(add(Gain(f"Gamma_{i + 1}", positive=True), Gam[i][i])
                      for i in range(p))
        return sp.diag(*[1 / g for g in gsyms]) if p else sp.zeros(0, 0)
    if p > 3:
        raise SpecError(spec.source, "controller.Gamma",
                        "a non-diagonal Gamma is supported up to 3 x 3; give a diagonal")
    G = sp.Matrix(p, p, lambda i, j: Gain(f"Gamma_{min(i, j) + 1}_{max(i, j) + 1}",
                                          real=True))
    for i in range(p):
        for j in range(i, p):
            add(G[i, j], Gam[i][j])
    return simp_matrix(G.inv())


def dynamic_gains(d: Derivation, zf: ZForm, kin: Kinematic) -> Gains:
    """The runtime parameters p of the layer with the kinematic law ``kin``'s gains."""
    spec = d.spec
    ct = spec.controller
    m = len(d.v)
    names: list[str] = []
    syms: list[sp.Symbol] = []
    vals: list[float] = []

    def add(sym: sp.Symbol, val: float) -> sp.Symbol:
        names.append(sym.name)
        syms.append(sym)
        vals.append(float(val))
        return sym

    known = tuple(add(s, v) for s, v in spec.known)
    extra = dict(kin.leading(d, zf, add))
    rho = []
    for j, row in enumerate(zf.rho):
        for i, s in enumerate(row):
            rho.append(add(s, ct.rho[j][i]))
    c = add(Gain("c", positive=True), ct.c)
    Lam = sp.Matrix(m, m, lambda i, j: add(Gain(f"Lambda_{i + 1}_{j + 1}", real=True),
                                           ct.Lambda[i][j]))
    Ginv = _gamma_gains(d, add)
    phi = add(Gain("phi", positive=True), ct.phi)
    sigma = add(Gain("sigma", nonnegative=True), ct.sigma)
    # ablation switches (1 = the paper's law): scale the sliding term and the adaptation
    sliding_scale = add(Gain("sliding_scale", nonnegative=True), 1.0)
    adapt_scale = add(Gain("adapt_scale", nonnegative=True), 1.0)
    extra.update(kin.trailing(d, zf, add))
    return Gains(known=known, rho=tuple(rho), c=c, Lambda=Lam, Gamma_inv=Ginv, phi=phi,
                 sigma=sigma, sliding_scale=sliding_scale, adapt_scale=adapt_scale,
                 names=tuple(names), symbols=tuple(syms), defaults=tuple(vals),
                 kinematic=extra)


def switch(s: sp.Expr, kind: str, phi: sp.Symbol) -> sp.Expr:
    """sgn(s) (paper), sat(s/φ) boundary layer, or tanh(s/φ) (Remark 4.1)."""
    if kind == "sign":
        return sp.sign(s)
    if kind == "sat":
        return sp.Max(-1, sp.Min(1, s / phi))
    return sp.tanh(s / phi)


@dataclass(frozen=True)
class ControlLaw:
    """The law as pieces: every matrix is in the symbols named by its docstring field.

    - ``ud`` (23), ``ud_dot``: in zs, us, t, e_w and gains;
    - ``e_u`` (24), ``u_r`` (26), ``s`` (27), ``ur_dot``: same symbols;
    - ``sliding``: c sgn(s) + Σ_j |z_{j,nj}| / Π_i ρ_{j,i} sgn(s), in zs, us, e_w, t;
    - ``Bplus`` = B3ᵀ(B3B3ᵀ)⁻¹ in q (NOTES item 3: a right inverse);
    - ``theta_hat_dot`` (33) in Phi_s (the symbols of Φᵀs) and θ̂;
    - ``V2`` of (35) in zs; V of (40) is assembled in the program's monitor.
    """

    derivation: Derivation
    zform: ZForm
    gains: Gains
    t: sp.Symbol
    zs: tuple[sp.Symbol, ...]
    us: tuple[sp.Symbol, ...]
    e_w: tuple[sp.Symbol, ...]
    theta_hat: tuple[sp.Symbol, ...]
    heat: sp.Expr
    ud: sp.Matrix
    ud_dot: sp.Matrix
    e_u: sp.Matrix
    u_r: sp.Matrix
    ur_dot: sp.Matrix
    s: sp.Matrix
    sliding: sp.Matrix
    Bplus: sp.Matrix
    phis: tuple[sp.Symbol, ...]
    theta_hat_dot: sp.Matrix
    V2: sp.Expr
    switching: str
    adaptation: str
    Phi_z: sp.Matrix | None = None
    Y0_z: sp.Matrix | None = None
    Bplus_z: sp.Matrix | None = None
    #: the plant (21) in (Z, u) for the closed loop in chained coordinates: M3, C3, G3, B3
    #: and q = T1⁻¹(Ψ⁻¹ Z), each verified against the q-form (None: T1 not inverted)
    plant_z: tuple[sp.Matrix, sp.Matrix, sp.Matrix, sp.Matrix, sp.Matrix] | None = None
    #: the kinematic law u_d came from
    kinematic: Kinematic | None = None
    #: the runtime inputs of u_d besides Z, t, e_w (:attr:`KinematicPart.inputs`)
    inputs: tuple[tuple[str, tuple[sp.Symbol, ...]], ...] = ()


def dynamic_law(d: Derivation, kin: Kinematic) -> ControlLaw:
    """Eqs. (24)-(27), (31), (33) and (35) around the kinematic law ``kin`` for ``d``."""
    spec = d.spec
    ct = spec.controller
    sk = z_form(d)
    g = dynamic_gains(d, sk, kin)
    n, m, p = len(d.q), len(d.v), len(d.theta)
    t = sp.Symbol("t", real=True)
    zs = sk.zs
    us = d.u
    e_w = tuple(sp.Symbol(f"e_w{i + 1}", real=True) for i in range(m))
    th = tuple(sp.Symbol(f"theta_hat{i + 1}", real=True) for i in range(p))
    Lam = g.Lambda
    ew = sp.Matrix(e_w)
    rho_it = iter(g.rho)
    rho_by_chain = tuple(tuple(next(rho_it) for _ in row) for row in sk.rho)
    part = kin.ud(KinematicInput(derivation=d, zform=sk, gains=g, t=t, zs=zs, e_w=e_w,
                                 rho_by_chain=rho_by_chain))
    ud, away = part.ud, part.away
    sliding_gain = g.c
    for j, ch in enumerate(sk.z_index):
        sliding_gain = sliding_gain + sp.Abs(zs[ch[-1]]) / sp.Mul(*rho_by_chain[j])
    us_m = sp.Matrix(us)
    e_u = us_m - ud
    Zdot = sk.Zfield
    ud_dot = (ud.jacobian(zs) * Zdot + ud.diff(t) + ud.jacobian(e_w) * e_u)
    if part.rates:  # inputs that move with t (a reference): their chain-rule terms
        r_syms = [sym for sym, _ in part.rates]
        ud_dot = ud_dot + ud.jacobian(r_syms) * sp.Matrix([rate for _, rate in part.rates])
    u_r = ud - Lam * ew
    ur_dot = ud_dot - Lam * e_u
    s = e_u + Lam * ew
    if away is not None:  # u_d = u̇_d = 0 at the target, where the formulas are 0/0
        ud, ud_dot, e_u, u_r, ur_dot, s = _guarded(
            away, (ud, ud_dot, e_u, u_r, ur_dot, s),
            (sp.zeros(m, 1), sp.zeros(m, 1), us_m, -Lam * ew, -Lam * us_m, us_m + Lam * ew))
    sliding = sp.Matrix([g.sliding_scale * sliding_gain * switch(s[i], ct.switching, g.phi)
                         for i in range(m)])
    Bplus = right_inverse(d.B3)  # NOTES item 3: B3 B3⁺ = I
    phis = tuple(sp.Symbol(f"_phis{i + 1}", real=True) for i in range(p))
    theta_hat_dot = _adaptation(d, g, phis, th)
    V2 = sp.Integer(0)
    for j, ch in enumerate(sk.z_index):
        w = sp.Integer(1)
        for k, idx in enumerate(ch):
            if k >= 1:
                w = w / rho_by_chain[j][k - 1]
            V2 += sp.Rational(1, 2) * w * zs[idx] ** 2
    assert n == len(zs)
    Phi_z, Y0_z, Bplus_z, plant_z = _chained_versions(d, sk, Bplus)
    return ControlLaw(derivation=d, zform=sk, gains=g, t=t, zs=zs, us=us, e_w=e_w, theta_hat=th,
                      heat=part.heat, ud=ud, ud_dot=ud_dot, e_u=e_u, u_r=u_r,
                      ur_dot=ur_dot, s=s, sliding=sliding, Bplus=Bplus,
                      phis=phis, theta_hat_dot=theta_hat_dot, V2=simp(V2),
                      switching=ct.switching, adaptation=ct.adaptation, Phi_z=Phi_z,
                      Y0_z=Y0_z, Bplus_z=Bplus_z, plant_z=plant_z, kinematic=kin,
                      inputs=part.inputs)


def _adaptation(d: Derivation, g: Gains, phis: tuple[sp.Symbol, ...],
                th: tuple[sp.Symbol, ...]) -> sp.Matrix:
    """θ̂̇ (33) in Φᵀs (``phis``): plain, σ-modified, or projected into the bounds."""
    ct, p = d.spec.controller, len(th)
    raw = -g.adapt_scale * g.Gamma_inv * sp.Matrix(phis) if p else sp.zeros(0, 1)
    if ct.adaptation == "sigma":
        raw = -g.adapt_scale * g.Gamma_inv * (sp.Matrix(phis) + g.sigma * sp.Matrix(th))
    if ct.adaptation != "projection":
        return raw
    lo, hi = _bounds(d)
    return sp.Matrix([
        sp.Piecewise((0, sp.And(th[i] <= lo[i], raw[i] < 0)),
                     (0, sp.And(th[i] >= hi[i], raw[i] > 0)), (raw[i], True))
        for i in range(p)])


def _guarded(away: sp.Boolean, formulas: tuple[sp.Matrix, ...],
             at_target: tuple[sp.Matrix, ...]) -> tuple[sp.Matrix, ...]:
    """Each entry ``Piecewise((formula, away), (value at the target, True))``.

    The guard wraps the finished u_d, u̇_d, e_u, u_r, u̇_r, s rather than u_d alone, so the
    formulas keep their sympy form (a Piecewise inside would change how the sums are
    flattened, hence their rounding): away from the target the CasADi if_else selects the
    same floats as before, at the target the values with u_d = u̇_d = 0.
    """
    return tuple(sp.Matrix(A.rows, A.cols, lambda i, j, A=A, B=B: sp.Piecewise(
        (A[i, j], away), (B[i, j], True))) for A, B in zip(formulas, at_target, strict=True))


#: above this many coordinates the closed-form inverse of T1 is not attempted
MAX_N_CHAINED_COORDS = 4


def _chained_versions(d: Derivation, zf: ZForm, Bplus: sp.Matrix):
    """Φ, Y0 and B3⁺ in (Z, u) when T1 inverts in closed form, verified against the q-forms.

    The controller computes Z and u anyway, and these forms are much smaller (for the
    unicycle M3 is [[I0 + m0 z2², m0 z2], [m0 z2, m0]] instead of a trigonometric sum).
    """
    from codegen.model.chained_coords import in_chained_coordinates, invert_T1
    from codegen.symbolic import zero_test

    none = (None, None, None, None)
    if len(d.q) > MAX_N_CHAINED_COORDS:
        return none
    sub = invert_T1(d, zf.Z, zf.zs)
    if sub is None:
        return none
    out: list[sp.Matrix] = []
    back = {z: zf.Z[i] for i, z in enumerate(zf.zs)}
    u_q = d.chained_form.T2inv * sp.Matrix(d.v)
    back.update({u: u_q[i] for i, u in enumerate(d.u)})
    for A in (d.Phi, d.Y0, Bplus, d.M3, d.C3, d.G3, d.B3):
        Az = in_chained_coordinates(d, A, sub)
        if Az is None or Az.has(*d.q) or Az.has(*d.v):
            return none if len(out) < 3 else (*out[:3], None)
        if not zero_test(Az.subs(back) - A, domain=d.domain).ok:
            return none if len(out) < 3 else (*out[:3], None)
        out.append(Az)
    q_of_Z = sp.Matrix([sub[q] for q in d.q])
    return (*out[:3], (*out[3:], q_of_Z))


def theta_bounds(d: Derivation) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """[lower, upper] of each base parameter (floats, ±inf where no bound follows): the
    physical bounds of the spec, through the lumping expression for a lumped one
    (m0 + Iw/R**2) by exact interval arithmetic (:mod:`codegen.model.bounds`)."""
    spec = d.spec
    pairs = [base_bounds(b.definition, spec.unknown, dict(spec.known)) for b in d.base]
    return tuple(lo for lo, _ in pairs), tuple(hi for _, hi in pairs)


def _bounds(d: Derivation) -> tuple[list[sp.Expr], list[sp.Expr]]:
    """Projection bounds (33) of each base parameter, as sympy numbers (−oo, oo: none)."""
    lo, hi = theta_bounds(d)
    return ([sp.Float(x) if math.isfinite(x) else -sp.oo for x in lo],
            [sp.Float(x) if math.isfinite(x) else sp.oo for x in hi])


__all__ = ["ControlLaw", "Gains", "Kinematic", "KinematicInput", "KinematicPart", "ZForm",
           "dynamic_gains", "dynamic_law", "gamma_matrix", "switch", "theta_bounds",
           "z_coordinates", "z_form"]
