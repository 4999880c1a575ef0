"""The dynamic layer's pieces (:mod:`codegen.laws.dynamic`) as a :class:`LawDesign`.

The program mirrors the order of the paper: Z = Ψ T1(q) and u = T2⁻¹ v; u_d (23), e_u (24),
u_r (26), s (27); Φ and Y0 (22) at ξ = u_r, ξ̇ = u̇_r; τ = B3⁺(Φθ̂ + Y0 − sliding) (31);
θ̂̇ (33) and ė_w = e_u (25). V (40) = ½ sᵀM3 s + V2 (35) + ½ θ̃ᵀΓθ̃ is the monitor. The
shared entries of p (τ limits, goal pose) are appended by :func:`codegen.laws.shared.with_shared`.
"""

from __future__ import annotations

import sympy as sp

from codegen.laws.design import ChainedLoop, ControllerState, LawDesign, Let, Parameter
from codegen.laws.dynamic import ControlLaw, theta_bounds
from codegen.laws.shared import with_shared
from codegen.model.regressor import base_value

_MEASURED = ("Z", "u")


def _named(stem: str, A: sp.Matrix) -> tuple[Let, sp.Matrix]:
    """``A`` bound to fresh symbols ``_stem_i_j``; the symbol matrix of the same shape."""
    syms = sp.Matrix(A.rows, A.cols,
                     lambda i, j: sp.Symbol(f"_{stem}_{i + 1}_{j + 1}", real=True))
    return Let(tuple(syms.T), A.T.reshape(A.rows * A.cols, 1)), syms


def _col(stem: str, A: sp.Matrix) -> tuple[Let, tuple[sp.Symbol, ...]]:
    syms = tuple(sp.Symbol(f"_{stem}{i + 1}", real=True) for i in range(A.rows))
    return Let(syms, A), syms


def design_from(law: ControlLaw, kind: str | None = None) -> LawDesign:
    """The program of ``law`` (the pieces of :func:`~codegen.laws.dynamic.dynamic_law`),
    as the law ``kind`` (default: the kinematic law's name)."""
    kin = law.kinematic
    d = law.derivation
    m, pt = len(d.v), len(d.theta)
    lets: list[Let] = [Let(law.zs, law.zform.Z),
                       Let(law.us, d.chained_form.T2inv * sp.Matrix(d.v))]
    outs: dict[str, tuple[sp.Symbol, ...]] = {"Z": law.zs, "u": law.us}
    for key, A in (("u_d", law.ud), ("s", law.s), ("u_r", law.u_r), ("ur_dot", law.ur_dot),
                   ("e_w_dot", law.e_u)):
        let, outs[key] = _col(key, A)
        lets.append(let)
    lets.append(Let(tuple(d.xi), sp.Matrix(outs["u_r"])))
    lets.append(Let(tuple(d.xidot), sp.Matrix(outs["ur_dot"])))
    chained = law.Phi_z is not None  # cheaper forms in (Z, u), verified in dynamic_law
    let_phi, Phi = _named("Phi", law.Phi_z if chained else d.Phi)
    let_y0, Y0 = _named("Y0", law.Y0_z if chained else d.Y0)
    let_sl, sliding = _named("sliding", law.sliding)
    let_bp, Bplus = _named("Bplus", law.Bplus_z if chained else law.Bplus)
    lets += [let_phi, let_y0, let_sl, let_bp]
    th = sp.Matrix(law.theta_hat) if pt else sp.zeros(0, 1)
    let, outs["tau"] = _col("tau", Bplus * ((Phi * th if pt else sp.zeros(m, 1)) + Y0 - sliding))
    lets.append(let)
    s = sp.Matrix(outs["s"])
    if pt:
        lets.append(Let(law.phis, Phi.T * s))
    let, outs["theta_hat_dot"] = _col("theta_hat_dot", law.theta_hat_dot)
    lets.append(let)
    let, outs["V2"] = _col("V2", sp.Matrix([law.V2]))  # monitored by the step
    lets.append(let)
    monitor = _monitor(law, s)
    outs["V"] = monitor[-1].symbols
    chained_loop = None
    if law.plant_z is not None and chained:  # lets 0, 1 bind Z and u from q, v
        M3z, C3z, G3z, B3z, q_of_Z = law.plant_z
        m_let = Let(monitor[0].symbols, M3z.T.reshape(M3z.rows * M3z.cols, 1))
        chained_loop = ChainedLoop(program=tuple(lets[2:]), monitor=(m_let, *monitor[1:]),
                                   Zdot=law.zform.Zfield, M3=M3z, C3=C3z, G3=G3z, B3=B3z,
                                   q_of_Z=q_of_Z, T2=d.T2)
    # projection: θ̂ is also clamped into its bounds after each step (the continuous
    # projection of theta_hat_dot alone lets one finite step overshoot a bound)
    lower, upper = theta_bounds(d) if law.adaptation == "projection" else (None, None)
    states = (
        ControllerState("theta_hat", law.theta_hat,
                        tuple(base_value(b, d.spec, "estimate") for b in d.base),
                        tuple(f"{b.symbol.name}_hat" for b in d.base), lower, upper),
        ControllerState("e_w", law.e_w, (0.0,) * m, tuple(s.name for s in law.e_w)),
    )
    params = tuple(Parameter(nm, sym, val) for nm, sym, val in
                   zip(law.gains.names, law.gains.symbols, law.gains.defaults, strict=True))
    kind = kind or (kin.name if kin is not None else "paper")
    shared = with_shared(d, params, law.zform.checks, kind)
    return LawDesign(kind=kind, derivation=d,
                     t=law.t, parameters=shared.parameters, states=states,
                     program=tuple(lets), monitor=monitor, outputs=outs, goal=shared.goal,
                     tau_limit=shared.tau_limit,
                     smooth_at_target=kin is None or kin.smooth_at_target,
                     chained=chained_loop, checks=shared.checks, switching=law.switching,
                     reported=("s", "u_d"),
                     smoothing=_smoothed if law.switching == "sign" else None, detail=law,
                     inputs=law.inputs)


def _monitor(law: ControlLaw, s: sp.Matrix) -> tuple[Let, ...]:
    """V of (40) from the program's s, with M3 and the base parameters at the true θ."""
    d = law.derivation
    pt = len(d.theta)
    let_m, M3 = _named("M3", d.M3)
    V = sp.Rational(1, 2) * (s.T * M3 * s)[0] + law.V2
    if pt:
        tilde = sp.Matrix(law.theta_hat) - sp.Matrix([b.definition for b in d.base])
        Gamma = law.gains.Gamma_inv.inv()
        V += sp.Rational(1, 2) * (tilde.T * Gamma * tilde)[0]
    return (let_m, Let((sp.Symbol("_V", real=True),), sp.Matrix([V])))


def _smoothed(des: LawDesign) -> LawDesign:
    """sgn(s) replaced by its boundary layer tanh(s/φ) (Remark 4.1)."""
    law = des.detail
    assert isinstance(law, ControlLaw)
    phi = law.gains.phi
    sliding = law.sliding.replace(sp.sign, lambda a: sp.tanh(a / phi))
    smooth = design_from(ControlLaw(**{**law.__dict__, "sliding": sliding,
                                       "switching": "tanh"}), des.kind)
    return smooth


__all__ = ["design_from"]
