"""Stage 7: the CasADi functions of a generated package, from a model and a control law.

Nothing here knows the law: it runs the law's straight-line program (:class:`LawDesign`)
through one memoised :class:`~codegen.symbolic.to_casadi.Translator`, integrates the closed
loop with one RK4 (:mod:`codegen.numeric.closed_loop`) and names every input and output;
the state layout x = [q, v, controller states…] comes from the law.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import sympy as sp

from codegen.laws.design import LawDesign
from codegen.numeric.catalogue import (
    MONITORED,
    Block,
    Catalogue,
    Layout,
    StateLayout,
    step_names,
)
from codegen.numeric.chained_loop import chained_layout, chained_loop_steps, q_of_xz
from codegen.numeric.closed_loop import clamp, closed_loop_steps, solve_small
from codegen.numeric.plan_functions import plan_functions
from codegen.numeric.translate import frame_q, run_program, translator
from codegen.symbolic.to_casadi import Translator


@dataclass(frozen=True)
class Symbols:
    """The CasADi inputs shared by the functions of one package."""

    t: ca.SX
    q: ca.SX
    v: ca.SX
    p: ca.SX
    theta: ca.SX
    states: dict[str, ca.SX]


@dataclass(frozen=True)
class CasadiModel:
    """The CasADi functions of one model, named ``{prefix}_{name}`` for the C symbols.

    ``functions`` holds the per-call functions, ``step`` the fused controller step,
    ``sim_step``/``sim_step_sampled`` one closed-loop RK4 step; ``layout`` names x and y.
    """

    prefix: str
    functions: dict
    sim_step: ca.Function
    sim_step_sampled: ca.Function
    step: ca.Function
    layout: StateLayout
    #: x = [Z, u, controller states…] of the loop in chained coordinates (None: no such loop)
    layout_z: StateLayout | None
    n: int
    m: int
    r: int
    p_theta: int
    n_phys: int
    n_params: int

    def catalogue(self, extra: Mapping[str, ca.Function] | None = None) -> Catalogue:
        """Every function (these and ``extra``, e.g. the chunked loops) with the layout."""
        fns = {**self.functions, "step": self.step, "sim_step": self.sim_step,
               "sim_step_sampled": self.sim_step_sampled, **(extra or {})}
        return Catalogue(functions=fns, layout=self.layout)


def controller(des: LawDesign, t: ca.SX, q: ca.SX, v: ca.SX, states: Mapping[str, ca.SX],
               p: ca.SX, theta: ca.SX | None = None,
               inputs: Mapping[str, ca.SX] | None = None) -> dict[str, ca.SX]:
    """The law's outputs at measured (t, q, v); with θ also its monitor (V). ``inputs``
    binds the law's runtime inputs (:attr:`LawDesign.inputs`, e.g. ``x_ref``) by name."""
    tr = translator(des, frame_q(des, q, p), v, p, theta)
    tr.table[des.t] = t
    for name, syms in des.inputs:
        if inputs is None or name not in inputs:
            raise ValueError(f"the law {des.kind!r} needs the runtime input {name!r}")
        tr.table.update({s: inputs[name][i] for i, s in enumerate(syms)})
    for st in des.states:
        tr.table.update({s: states[st.name][i] for i, s in enumerate(st.symbols)})
    run_program(des.program, tr)
    if theta is not None:
        run_program(des.monitor, tr)
    out = {k: ca.vertcat(*[tr.table[s] for s in syms]) if syms else ca.SX(0, 1)
           for k, syms in des.outputs.items() if theta is not None or k != "V"}
    return saturated(des, out, tr) if des.tau_limit else out


def saturated(des: LawDesign, out: dict[str, ca.SX], tr: Translator) -> dict[str, ca.SX]:
    """τ clipped to ±tau_limit (entries of p); while any entry is clipped every controller
    state is frozen (anti-windup: θ̂ and e_w do not integrate a τ that was not applied).

    A raw τ that is not finite is passed on unclipped (fmax(NaN, −L) is −L: clipping
    would turn it into an applied torque), so it is refused as without a limit: the
    step's status STEP_NOT_FINITE, a divergence of the simulated loop."""
    lim = ca.vertcat(*[tr(s) for s in des.tau_limit])
    tau = out["tau"]
    over = ca.SX(0.0)
    for i in range(tau.numel()):
        over = ca.logic_or(over, ca.fabs(tau[i]) > lim[i])
    out = dict(out)
    out["tau"] = ca.if_else(_all_finite(tau), ca.fmin(ca.fmax(tau, -lim), lim), tau)
    out["saturated"] = over
    for st in des.states:
        key = f"{st.name}_dot"
        out[key] = ca.if_else(over, ca.SX.zeros(out[key].shape), out[key])
    return out


def plant(des: LawDesign, q: ca.SX, v: ca.SX, tau: ca.SX, dist: ca.SX, theta: ca.SX,
          p: ca.SX) -> tuple[ca.SX, ca.SX]:
    """q̇ = S v and M1 v̇ = B1 τ − C1 v − G1 − τ_d1 (7)."""
    d = des.derivation
    tr = translator(des, q, v, p, theta)
    S, M1, C1, G1, B1 = (tr.matrix(A) for A in (d.S, d.M1, d.C1, d.G1, d.B1))
    rhs = ca.mtimes(B1, tau) - ca.mtimes(C1, v) - G1 - dist
    vdot = solve_small(M1, rhs)
    return ca.mtimes(S, v), vdot


def plant_rk4(f: ca.Function, args: list[ca.SX], prefix: str) -> ca.Function:
    """One classical RK4 step of ``h`` of the plant (6)-(7), τ and d held over the step:
    (q_next, v_next) from (q, v, tau, d, theta, p, h), the package's ``Plant.rk4`` in one
    compiled call. ``f`` is the ``plant`` function, ``args`` its inputs."""
    q, v, tau, dist, th, P = args
    h = ca.SX.sym("h")

    def rhs(qq: ca.SX, vv: ca.SX) -> tuple[ca.SX, ca.SX]:
        qdot, vdot = f(qq, vv, tau, dist, th, P)
        return qdot, vdot

    k1q, k1v = rhs(q, v)
    k2q, k2v = rhs(q + h / 2 * k1q, v + h / 2 * k1v)
    k3q, k3v = rhs(q + h / 2 * k2q, v + h / 2 * k2v)
    k4q, k4v = rhs(q + h * k3q, v + h * k3v)
    return _function(f"{prefix}_plant_rk4", [q, v, tau, dist, th, P, h],
                     [q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q),
                      v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)],
                     ["q", "v", "tau", "d", "theta", "p", "h"], ["q_next", "v_next"])


def state_layout(des: LawDesign) -> StateLayout:
    """x = [q, v, controller states…] and y = [Z, u, τ, V] (the sampled outputs)."""
    d = des.derivation
    x = Layout.of([Block("q", tuple(s.name for s in d.q)),
                   Block("v", tuple(s.name for s in d.v)),
                   *[Block(st.name, st.names, st.initial, st.lower, st.upper)
                     for st in des.states]])
    y = Layout.of([Block("Z", tuple(s.name for s in des.outputs["Z"])),
                   Block("u", tuple(s.name for s in des.outputs["u"])),
                   Block("tau", tuple(d.spec.inputs)), Block("V", ("V",))])
    return StateLayout(x=x, y=y, controller=tuple(st.name for st in des.states))


def symbols(des: LawDesign) -> Symbols:
    d = des.derivation
    return Symbols(t=ca.SX.sym("t"), q=ca.SX.sym("q", len(d.q)), v=ca.SX.sym("v", len(d.v)),
                   p=ca.SX.sym("p", len(des.parameters)),
                   theta=ca.SX.sym("theta", len(d.spec.unknown)),
                   states={st.name: ca.SX.sym(st.name, len(st.symbols)) for st in des.states})


def build_casadi(des: LawDesign, prefix: str, reference: LawDesign | None = None
                 ) -> CasadiModel:
    """All functions of the generated package, as CasADi SX graphs; with ``reference``
    (the tracking law around ``des``'s, same p and states) also ``step_ref``."""
    d = des.derivation
    sy = symbols(des)
    layout = state_layout(des)
    fns = model_functions(des, sy, prefix)
    fns.update(law_functions(des, sy, prefix))
    fns.update(plan_functions(des, sy.q, sy.p, prefix, _function))  # the planner (issue 26)
    if reference is not None:
        fns["step_ref"] = reference_step(reference, des, sy, prefix)
    fns["spec_info"] = spec_info_function(prefix, d.spec.sha256, d.spec.controller.tau_max)
    sim_step, sim_sampled = closed_loop_steps(des, layout, prefix, controller, plant,
                                              _function)
    layout_z = None
    if des.chained is not None:  # the lean loop in chained coordinates (chained_loop.py)
        layout_z = chained_layout(des, layout.y)
        fns["sim_step_z"], sampled_z = chained_loop_steps(
            des, layout_z, prefix, saturated, _function)
        assert sampled_z is not None  # None only with trig_input
        fns["sim_step_sampled_z"] = sampled_z
        fns["q_of_xz"] = q_of_xz(des, layout_z, prefix, _function)
        batch, _ = chained_loop_steps(des, layout_z, prefix, saturated, _function,
                                      trig_input=True)
        if not _calls_transcendental(batch):  # else it would not vectorise (batched.py)
            fns["sim_step_batch_z"] = batch
        layout = dataclasses.replace(layout, x_z=layout_z.x)
    return CasadiModel(prefix=prefix, functions=fns, sim_step=sim_step,
                       sim_step_sampled=sim_sampled, step=step_function(des, sy, prefix),
                       layout=layout, layout_z=layout_z, n=len(d.q), m=len(d.v),
                       r=d.spec.r,
                       p_theta=len(d.theta), n_phys=len(d.spec.unknown),
                       n_params=len(des.parameters))


def model_functions(des: LawDesign, sy: Symbols, prefix: str) -> dict[str, ca.Function]:
    """M3, C3, G3, B3, N, Φ, Y0, u, the plant and θ_base: functions of the model alone."""
    d = des.derivation
    q, v, P, th = sy.q, sy.v, sy.p, sy.theta
    m = len(d.v)
    tr = translator(des, q, v, P, th)
    tr_frame = translator(des, frame_q(des, q, P), v, P, th)  # u as the law sees it
    fns = {"u": _function(f"{prefix}_u", [q, v, P],
                          [tr_frame.matrix(d.chained_form.T2inv * sp.Matrix(d.v))],
                          ["q", "v", "p"], ["u"])}
    for key, A, ins in (("M3", d.M3, "q theta p"), ("C3", d.C3, "q v theta p"),
                        ("G3", d.G3, "q theta p"), ("B3", d.B3, "q p"),
                        ("N", d.N, "q v theta p")):
        args = {"q": q, "v": v, "theta": th, "p": P}
        fns[key] = _function(f"{prefix}_{key}", [args[a] for a in ins.split()],
                             [tr.matrix(A)], ins.split(), [key])
    xi, xidot = ca.SX.sym("xi", m), ca.SX.sym("xidot", m)
    trx = translator(des, q, v, P)
    trx.table.update({s: xi[i] for i, s in enumerate(d.xi)})
    trx.table.update({s: xidot[i] for i, s in enumerate(d.xidot)})
    reg_in = ["q", "v", "xi", "xidot", "p"]
    fns["Phi"] = _function(f"{prefix}_Phi", [q, v, xi, xidot, P],
                           [trx.matrix(d.Phi) if d.theta else ca.SX(m, 0)], reg_in, ["Phi"])
    fns["Y0"] = _function(f"{prefix}_Y0", [q, v, xi, xidot, P], [trx.matrix(d.Y0)], reg_in,
                          ["Y0"])
    tau, dist = ca.SX.sym("tau", d.spec.r), ca.SX.sym("d", m)
    fns["plant"] = _function(f"{prefix}_plant", [q, v, tau, dist, th, P],
                             list(plant(des, q, v, tau, dist, th, P)),
                             ["q", "v", "tau", "d", "theta", "p"], ["qdot", "vdot"])
    fns["plant_rk4"] = plant_rk4(fns["plant"], [q, v, tau, dist, th, P], prefix)
    base = ca.vertcat(*[tr(b.definition) for b in d.base]) if d.theta else ca.SX(0, 1)
    if des.goal is not None:  # the target pose g q* of the goal in p (codegen.laws.goal)
        fns["goal_q"] = _function(f"{prefix}_goal_q", [P], [tr.matrix(sp.Matrix(des.goal.world))],
                                  ["p"], ["q"])
    S = tr.matrix(d.S)
    qdot = ca.SX.sym("qdot", len(d.q))
    fns["v_of_qdot"] = _function(f"{prefix}_v_of_qdot", [q, qdot, P],  # least squares through S
                                 [ca.solve(ca.mtimes(S.T, S), ca.mtimes(S.T, qdot))],
                                 ["q", "qdot", "p"], ["v"])
    fns["theta_base"] = _function(f"{prefix}_theta_base", [th, P], [base], ["theta", "p"],
                                  ["theta_base"])
    return fns


def law_functions(des: LawDesign, sy: Symbols, prefix: str) -> dict[str, ca.Function]:
    """Z, its Jacobian, the controller and V: functions that need the law."""
    q, P = sy.q, sy.p
    states = [sy.states[st.name] for st in des.states]
    names = [st.name for st in des.states]
    c = controller(des, sy.t, q, sy.v, sy.states, P)
    Zq = c["Z"]
    fns = {"Z": _function(f"{prefix}_Z", [q, P], [Zq], ["q", "p"], ["Z"]),
           "Z_jacobian": _function(f"{prefix}_Z_jacobian", [q, P], [ca.jacobian(Zq, q)],
                                   ["q", "p"], ["dZdq"])}
    outs = ["tau", *des.reported, *[f"{n}_dot" for n in names]]
    fns["controller"] = _function(f"{prefix}_controller", [sy.t, q, sy.v, *states, P],
                                  [c[k] for k in outs], ["t", "q", "v", *names, "p"], outs)
    cv = controller(des, sy.t, q, sy.v, sy.states, P, sy.theta)
    fns["V"] = _function(f"{prefix}_V", [sy.t, q, sy.v, *states, sy.theta, P], [cv["V"]],
                         ["t", "q", "v", *names, "theta", "p"], ["V"])
    return fns


def step_function(des: LawDesign, sy: Symbols, prefix: str, name: str = "step",
                  inputs: Mapping[str, ca.SX] | None = None) -> ca.Function:
    """One fused controller step for the robot loop: τ and the next controller states
    (explicit Euler over dt, clamped into a state's bounds: the projection of θ̂), with a
    status (:func:`step_status`). ``inputs``: the law's runtime inputs, taken after dt
    (and checked for finiteness like the measured ones)."""
    dt = ca.SX.sym("dt")
    extra = dict(inputs or {})
    c = controller(des, sy.t, sy.q, sy.v, sy.states, sy.p, inputs=extra)
    nxt = [clamp(sy.states[st.name] + dt * c[f"{st.name}_dot"], st.lower, st.upper)
           for st in des.states]
    names_in, names_out = step_names([st.name for st in des.states])
    status = step_status(ca.vertcat(sy.t, sy.q, sy.v, dt, *extra.values()), dt,
                         ca.vertcat(c["tau"], *nxt))
    monitored = [c.get(k, ca.SX(0.0)) for k in MONITORED]
    return _function(f"{prefix}_{name}",
                     [sy.t, sy.q, sy.v, *[sy.states[st.name] for st in des.states], sy.p, dt,
                      *extra.values()],
                     [c["tau"], *nxt, status, *monitored], [*names_in, *extra], names_out)


def reference_step(ref: LawDesign, des: LawDesign, sy: Symbols, prefix: str) -> ca.Function:
    """``step_ref``: the fused step of the tracking law ``ref`` (around ``des``'s kinematic
    law), inputs ``t, q, v, <states>, p, dt, x_ref, u_ref, du_ref`` and the outputs of
    ``step``. Its p and states must be ``des``'s (one p for both steps)."""
    if ref.parameter_names != des.parameter_names:
        raise ValueError(f"step_ref: the tracking law's p {ref.parameter_names} is not the "
                         f"step's {des.parameter_names}")
    if [st.name for st in ref.states] != [st.name for st in des.states]:
        raise ValueError("step_ref: the tracking law's controller states are not the step's")
    inputs = {name: ca.SX.sym(name, len(syms)) for name, syms in ref.inputs}
    return step_function(ref, sy, prefix, "step_ref", inputs)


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


def sha256_from_info(values: ca.DM | ca.SX) -> str:
    """The hex digest back from the ``sha256`` output of ``spec_info``."""
    return bytes(int(round(float(x))) for x in ca.DM(values).full().ravel()).hex()


_TRANSCENDENTAL = {ca.OP_SIN, ca.OP_COS, ca.OP_TAN, ca.OP_EXP, ca.OP_LOG, ca.OP_POW,
                   ca.OP_TANH, ca.OP_SINH, ca.OP_COSH, ca.OP_ASIN, ca.OP_ACOS, ca.OP_ATAN,
                   ca.OP_ATAN2, ca.OP_CONSTPOW}


def _calls_transcendental(f: ca.Function) -> bool:
    return any(f.instruction_id(k) in _TRANSCENDENTAL for k in range(f.n_instructions()))


def _function(name: str, ins: list, outs: list, names_in: list, names_out: list) -> ca.Function:
    """A CasADi Function whose outputs went through common-subexpression elimination."""
    return ca.Function(name, ins, ca.cse(outs), names_in, names_out)
