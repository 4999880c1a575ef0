"""Stage 7: sympy → CasADi SX, and the CasADi functions of a generated package.

The translator walks the sympy tree with a memo, so a subexpression shared in sympy is one
node in CasADi. Anything it does not know fails loudly with the expression named.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import sympy as sp

from codegen.errors import GenerationError
from codegen.laws.paper import ControlLaw

_UNARY = {
    sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.exp: ca.exp, sp.log: ca.log,
    sp.tanh: ca.tanh, sp.sinh: ca.sinh, sp.cosh: ca.cosh, sp.asin: ca.asin, sp.acos: ca.acos,
    sp.atan: ca.atan, sp.Abs: ca.fabs, sp.sign: ca.sign,
}


class Translator:
    """Translate sympy expressions to CasADi SX given a symbol table."""

    def __init__(self, table: Mapping[sp.Symbol, ca.SX]):
        self.table = dict(table)
        self.memo: dict[sp.Basic, ca.SX] = {}

    def __call__(self, e: sp.Basic) -> ca.SX:
        e = sp.sympify(e)
        hit = self.memo.get(e)
        if hit is not None:
            return hit
        out = self._walk(e)
        self.memo[e] = out
        return out

    def matrix(self, A: sp.MatrixBase) -> ca.SX:
        out = ca.SX.zeros(A.rows, A.cols)
        for i in range(A.rows):
            for j in range(A.cols):
                out[i, j] = self(A[i, j])
        return out

    def _walk(self, e: sp.Basic) -> ca.SX:
        if e.is_Symbol:
            if e not in self.table:
                raise GenerationError("to_casadi", str(e),
                                      f"symbol {e} has no CasADi counterpart")
            return self.table[e]
        if e.is_Number:
            if e in (sp.oo, -sp.oo, sp.nan, sp.zoo):
                return ca.SX(float(e)) if e != sp.zoo else ca.SX(float("nan"))
            return ca.SX(float(e))
        if e is sp.pi:
            return ca.SX(float(sp.pi))
        if e is sp.E:
            return ca.SX(float(sp.E))
        if e.is_Add:
            args = [self(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = out + a
            return out
        if e.is_Mul:
            num, den = [], []
            for a in e.args:
                if a.is_Pow and a.exp.is_Number and a.exp < 0:
                    den.append(self(a.base ** (-a.exp)))
                else:
                    num.append(self(a))
            out = num[0] if num else ca.SX(1.0)
            for a in num[1:]:
                out = out * a
            for a in den:
                out = out / a
            return out
        if e.is_Pow:
            b, x = e.base, e.exp
            if x.is_Integer:
                k = int(x)
                if k < 0:
                    return 1 / self(b ** (-k))
                if k == 2:
                    bb = self(b)
                    return bb * bb
                return ca.constpow(self(b), k)
            if x == sp.Rational(1, 2):
                return ca.sqrt(self(b))
            if x == -sp.Rational(1, 2):
                return 1 / ca.sqrt(self(b))
            return ca.power(self(b), self(x))
        fn = _UNARY.get(type(e)) or _UNARY.get(e.func)
        if fn is not None and len(e.args) == 1:
            return fn(self(e.args[0]))
        if isinstance(e, sp.atan2):
            return ca.atan2(self(e.args[0]), self(e.args[1]))
        if isinstance(e, sp.Max):
            args = [self(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = ca.fmax(out, a)
            return out
        if isinstance(e, sp.Min):
            args = [self(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = ca.fmin(out, a)
            return out
        if isinstance(e, sp.Piecewise):
            out = None
            for val, cond in reversed(e.args):
                v = self(val)
                if cond is sp.true:
                    out = v
                else:
                    if out is None:
                        raise GenerationError("to_casadi", "Piecewise",
                                              f"no default branch in {e}")
                    out = ca.if_else(self._cond(cond), v, out)
            return out
        raise GenerationError("to_casadi", type(e).__name__,
                              f"cannot translate {sp.sstr(e)[:120]} to CasADi")

    def _cond(self, c: sp.Basic) -> ca.SX:
        if isinstance(c, sp.And):
            out = self._cond(c.args[0])
            for a in c.args[1:]:
                out = ca.logic_and(out, self._cond(a))
            return out
        if isinstance(c, sp.Or):
            out = self._cond(c.args[0])
            for a in c.args[1:]:
                out = ca.logic_or(out, self._cond(a))
            return out
        ops = {sp.StrictLessThan: lambda a, b: a < b, sp.LessThan: lambda a, b: a <= b,
               sp.StrictGreaterThan: lambda a, b: a > b, sp.GreaterThan: lambda a, b: a >= b}
        for k, op in ops.items():
            if isinstance(c, k):
                return op(self(c.lhs), self(c.rhs))
        raise GenerationError("to_casadi", "condition", f"cannot translate {c}")


@dataclass(frozen=True)
class CasadiModel:
    """The CasADi functions of one model, named ``{prefix}_{name}`` for the C symbols."""

    prefix: str
    functions: dict
    sim_step: ca.Function
    sim_step_sampled: ca.Function
    step: ca.Function
    n: int
    m: int
    r: int
    p_theta: int
    n_phys: int
    n_params: int


def build_casadi(law: ControlLaw, prefix: str) -> CasadiModel:
    """All functions of the generated package, as CasADi SX graphs."""
    d = law.derivation
    spec = d.spec
    g = law.gains
    n, m, r, pt = len(d.q), len(d.v), spec.r, len(d.theta)
    nphys = len(spec.unknown)
    npar = len(g.symbols)

    q = ca.SX.sym("q", n)
    v = ca.SX.sym("v", m)
    t = ca.SX.sym("t")
    th_hat = ca.SX.sym("theta_hat", pt)
    e_w = ca.SX.sym("e_w", m)
    P = ca.SX.sym("p", npar)
    theta = ca.SX.sym("theta", nphys)
    xi = ca.SX.sym("xi", m)
    xidot = ca.SX.sym("xidot", m)
    tau = ca.SX.sym("tau", r)
    dist = ca.SX.sym("d", m)

    def translator(qq, vv, pp, thph=None) -> Translator:
        table = {s: qq[i] for i, s in enumerate(d.q)}
        table.update({s: vv[i] for i, s in enumerate(d.v)})
        table.update({s: pp[i] for i, s in enumerate(g.symbols)})
        if thph is not None:
            table.update({p.symbol: thph[i] for i, p in enumerate(spec.unknown)})
        return Translator(table)

    def phys_to_base(tr: Translator) -> ca.SX:
        return ca.vertcat(*[tr(b.definition) for b in d.base]) if pt else ca.SX(0, 1)

    def controller_graph(tt, qq, vv, thh, eww, pp):
        """τ, s, u_d, θ̂̇, ė_w and the intermediate Z, u from measured (t, q, v)."""
        tr = translator(qq, vv, pp)
        Zq = tr.matrix(d.Z)
        uq = tr.matrix(d.chained_form.T2inv * sp.Matrix(d.v))
        table2 = dict(tr.table)
        table2.update({z: Zq[i] for i, z in enumerate(law.zs)})
        table2.update({u: uq[i] for i, u in enumerate(law.us)})
        table2.update({w: eww[i] for i, w in enumerate(law.e_w)})
        table2.update({s: thh[i] for i, s in enumerate(law.theta_hat)})
        table2[law.t] = tt
        tl = Translator(table2)
        ud = tl.matrix(law.ud)
        s = tl.matrix(law.s)
        u_r = tl.matrix(law.u_r)
        ur_dot = tl.matrix(law.ur_dot)
        e_u = tl.matrix(law.e_u)
        table3 = dict(table2)
        table3.update({x: u_r[i] for i, x in enumerate(d.xi)})
        table3.update({x: ur_dot[i] for i, x in enumerate(d.xidot)})
        tp = Translator(table3)
        chained = law.Phi_z is not None  # cheaper forms in (Z, u), verified in control_law
        Phi = tp.matrix(law.Phi_z if chained else d.Phi) if pt else ca.SX(m, 0)
        Y0 = tp.matrix(law.Y0_z if chained else d.Y0)
        sliding = tl.matrix(law.sliding)
        Bplus = tl.matrix(law.Bplus_z if chained else law.Bplus)
        tau_ = ca.mtimes(Bplus, (ca.mtimes(Phi, thh) if pt else 0) + Y0 - sliding)
        Phis = ca.mtimes(Phi.T, s) if pt else ca.SX(0, 1)
        table4 = dict(table2)
        table4.update({ps: Phis[i] for i, ps in enumerate(law.phis)})
        thd = Translator(table4).matrix(law.theta_hat_dot) if pt else ca.SX(0, 1)
        return dict(tau=tau_, s=s, u_d=ud, theta_hat_dot=thd, e_w_dot=e_u, Z=Zq, u=uq, tl=tl)

    def plant_graph(qq, vv, tt, dd, thph, pp):
        tr = translator(qq, vv, pp, thph)
        S = tr.matrix(d.S)
        M1 = tr.matrix(d.M1)
        C1 = tr.matrix(d.C1)
        G1 = tr.matrix(d.G1)
        B1 = tr.matrix(d.B1)
        qdot = ca.mtimes(S, vv)
        rhs = ca.mtimes(B1, tt) - ca.mtimes(C1, vv) - G1 - dd
        vdot = ca.solve(M1, rhs) if m > 2 else _solve2(M1, rhs)
        return qdot, vdot

    def V_graph(tt, qq, vv, thh, eww, thph, pp):
        c = controller_graph(tt, qq, vv, thh, eww, pp)
        tr = translator(qq, vv, pp, thph)
        M3 = tr.matrix(d.M3)
        s = c["s"]
        tilde = thh - phys_to_base(tr)
        tl = c["tl"]
        Gm = _gamma_matrix(law, tl) if pt else None
        V = 0.5 * ca.mtimes([s.T, M3, s]) + tl(law.V2)
        if pt:
            V = V + 0.5 * ca.mtimes([tilde.T, Gm, tilde])
        return V

    fns = {}
    tr0 = translator(q, v, P, theta)
    fns["Z"] = _function(f"{prefix}_Z", [q, P], [tr0.matrix(d.Z)], ["q", "p"], ["Z"])
    Zq = tr0.matrix(d.Z)
    fns["Z_jacobian"] = _function(f"{prefix}_Z_jacobian", [q, P], [ca.jacobian(Zq, q)],
                                    ["q", "p"], ["dZdq"])
    fns["u"] = _function(f"{prefix}_u", [q, v, P],
                           [tr0.matrix(d.chained_form.T2inv * sp.Matrix(d.v))],
                           ["q", "v", "p"], ["u"])
    fns["M3"] = _function(f"{prefix}_M3", [q, theta, P], [tr0.matrix(d.M3)],
                            ["q", "theta", "p"], ["M3"])
    fns["C3"] = _function(f"{prefix}_C3", [q, v, theta, P], [tr0.matrix(d.C3)],
                            ["q", "v", "theta", "p"], ["C3"])
    fns["G3"] = _function(f"{prefix}_G3", [q, theta, P], [tr0.matrix(d.G3)],
                            ["q", "theta", "p"], ["G3"])
    fns["B3"] = _function(f"{prefix}_B3", [q, P], [tr0.matrix(d.B3)], ["q", "p"], ["B3"])
    fns["N"] = _function(f"{prefix}_N", [q, v, theta, P], [tr0.matrix(d.N)],
                           ["q", "v", "theta", "p"], ["N"])
    trx = translator(q, v, P)
    trx.table.update({s: xi[i] for i, s in enumerate(d.xi)})
    trx.table.update({s: xidot[i] for i, s in enumerate(d.xidot)})
    fns["Phi"] = _function(f"{prefix}_Phi", [q, v, xi, xidot, P],
                             [trx.matrix(d.Phi) if pt else ca.SX(m, 0)],
                             ["q", "v", "xi", "xidot", "p"], ["Phi"])
    fns["Y0"] = _function(f"{prefix}_Y0", [q, v, xi, xidot, P], [trx.matrix(d.Y0)],
                            ["q", "v", "xi", "xidot", "p"], ["Y0"])
    cg = controller_graph(t, q, v, th_hat, e_w, P)
    fns["controller"] = _function(
        f"{prefix}_controller", [t, q, v, th_hat, e_w, P],
        [cg["tau"], cg["s"], cg["u_d"], cg["theta_hat_dot"], cg["e_w_dot"]],
        ["t", "q", "v", "theta_hat", "e_w", "p"],
        ["tau", "s", "u_d", "theta_hat_dot", "e_w_dot"])
    qd, vd = plant_graph(q, v, tau, dist, theta, P)
    fns["plant"] = _function(f"{prefix}_plant", [q, v, tau, dist, theta, P], [qd, vd],
                               ["q", "v", "tau", "d", "theta", "p"], ["qdot", "vdot"])
    Vx = V_graph(t, q, v, th_hat, e_w, theta, P)
    fns["V"] = _function(f"{prefix}_V", [t, q, v, th_hat, e_w, theta, P], [Vx],
                           ["t", "q", "v", "theta_hat", "e_w", "theta", "p"], ["V"])
    tr_base = translator(q, v, P, theta)
    fns["theta_base"] = _function(f"{prefix}_theta_base", [theta, P], [phys_to_base(tr_base)],
                                    ["theta", "p"], ["theta_base"])

    # one fused controller step for the robot loop: τ and the next θ̂, e_w (explicit Euler)
    dt = ca.SX.sym("dt")
    tau_s = cg["tau"]
    th_next = th_hat + dt * cg["theta_hat_dot"]
    ew_next = e_w + dt * cg["e_w_dot"]
    step = _function(
        f"{prefix}_step", [t, q, v, th_hat, e_w, P, dt],
        [tau_s, th_next, ew_next,
         step_status(ca.vertcat(t, q, v, dt), dt, ca.vertcat(tau_s, th_next, ew_next))],
        ["t", "q", "v", "theta_hat", "e_w", "p", "dt"],
        ["tau", "theta_hat_next", "e_w_next", "status"])
    fns["spec_info"] = spec_info_function(prefix, spec.sha256, spec.controller.tau_max)

    # closed-loop RK4 step; x = [q, v, θ̂, e_w]; w = τ_d3 (held over the step)
    nx = n + m + pt + m
    x = ca.SX.sym("x", nx)
    w = ca.SX.sym("w", m)

    def split(xx):
        return (xx[:n], xx[n:n + m], xx[n + m:n + m + pt], xx[n + m + pt:])

    A_T = translator(q, v, P).matrix(d.chained_form.T2inv)

    def f_closed(tt, xx, tau_fixed=None):
        qq, vv, thh, eww = split(xx)
        c = controller_graph(tt, qq, vv, thh, eww, P)
        tq = c["tau"] if tau_fixed is None else tau_fixed
        dd = ca.mtimes(ca.substitute(A_T, q, qq).T, w)  # τ_d1 = T2⁻ᵀ τ_d3
        qd_, vd_ = plant_graph(qq, vv, tq, dd, theta, P)
        return ca.vertcat(qd_, vd_, c["theta_hat_dot"], c["e_w_dot"]), c

    h = ca.SX.sym("h")
    k1, c1 = f_closed(t, x)
    k2, _ = f_closed(t + h / 2, x + h / 2 * k1)
    k3, _ = f_closed(t + h / 2, x + h / 2 * k2)
    k4, _ = f_closed(t + h, x + h * k3)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    qq, vv, thh, eww = split(x)
    Vx0 = V_graph(t, qq, vv, thh, eww, theta, P)
    y = ca.vertcat(c1["Z"], c1["u"], c1["tau"], Vx0)
    sim_step = _function(f"{prefix}_sim_step", [x, t, w, theta, P, h], [x_next, y],
                           ["x", "t", "w", "theta", "p", "h"], ["x_next", "y"])
    tau_hold = c1["tau"]
    s1, _ = f_closed(t, x, tau_hold)
    s2, _ = f_closed(t + h / 2, x + h / 2 * s1, tau_hold)
    s3, _ = f_closed(t + h / 2, x + h / 2 * s2, tau_hold)
    s4, _ = f_closed(t + h, x + h * s3, tau_hold)
    # sampled: the plant integrates with τ held; the controller states advance by Euler
    xs_next = x + h / 6 * (s1 + 2 * s2 + 2 * s3 + s4)
    xs_next = ca.vertcat(xs_next[:n + m], x[n + m:] + h * k1[n + m:])
    sim_step_sampled = _function(f"{prefix}_sim_step_sampled", [x, t, w, theta, P, h],
                                   [xs_next, y], ["x", "t", "w", "theta", "p", "h"],
                                   ["x_next", "y"])
    return CasadiModel(prefix=prefix, functions=fns, sim_step=sim_step,
                       sim_step_sampled=sim_step_sampled, step=step, n=n, m=m, r=r,
                       p_theta=pt, n_phys=nphys, n_params=npar)


#: codes of the ``status`` output of the fused ``step`` (also the return codes of the
#: standalone C ``NAME_controller_step``; 1 there means the evaluation itself failed)
STEP_OK = 0
STEP_EVAL_FAILED = 1
STEP_BAD_INPUT = 2
STEP_BAD_DT = 3
STEP_NOT_FINITE = 4


def _all_finite(x: ca.SX) -> ca.SX:
    """1 when every entry of ``x`` is finite (|x| < inf is false for NaN and ±inf)."""
    ok = ca.SX(1.0)
    for i in range(x.numel()):
        ok = ca.logic_and(ok, ca.fabs(x[i]) < float("inf"))
    return ok


def step_status(measured: ca.SX, dt: ca.SX, results: ca.SX) -> ca.SX:
    """The ``status`` of one controller step: STEP_OK, or why its results must not be used
    (a measured input not finite, dt <= 0, or a non-finite τ or next state)."""
    bad_out = ca.if_else(_all_finite(results), STEP_OK, STEP_NOT_FINITE)
    bad_dt = ca.if_else(dt > 0, bad_out, STEP_BAD_DT)
    return ca.if_else(_all_finite(measured), bad_dt, STEP_BAD_INPUT)


def spec_info_function(prefix: str, sha256: str, tau_max: float) -> ca.Function:
    """A function without inputs that returns facts of the spec the code was built from:
    ``sha256`` (the spec's 32 hash bytes, as numbers 0..255) and ``tau_max``. Compiled with
    the others, it tells a loaded library's provenance apart from ``metadata.json``."""
    sha = ca.SX(ca.DM(list(bytes.fromhex(sha256)))) if sha256 else ca.SX(0, 1)
    return ca.Function(f"{prefix}_spec_info", [], [sha, ca.SX(float(tau_max))], [],
                       ["sha256", "tau_max"])


def sha256_from_info(values: object) -> str:
    """The hex digest back from the ``sha256`` output of ``spec_info``."""
    return bytes(int(round(float(x))) for x in ca.DM(values).full().ravel()).hex()


def _function(name: str, ins: list, outs: list, names_in: list, names_out: list) -> ca.Function:
    """A CasADi Function whose outputs went through common-subexpression elimination."""
    return ca.Function(name, ins, ca.cse(outs), names_in, names_out)


def _solve2(A: ca.SX, b: ca.SX) -> ca.SX:
    """Closed-form solve for a 2×2 (or 1×1) system: cheaper than a generic QR."""
    if A.shape[0] == 1:
        return b / A
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return ca.vertcat((A[1, 1] * b[0] - A[0, 1] * b[1]) / det,
                      (A[0, 0] * b[1] - A[1, 0] * b[0]) / det)


def _gamma_matrix(law: ControlLaw, tl: Translator) -> ca.SX:
    """Γ itself (for V), from the runtime parameters."""
    Ginv = law.gains.Gamma_inv
    G = Ginv.inv() if Ginv.shape[0] else Ginv
    return tl.matrix(sp.Matrix(G))
