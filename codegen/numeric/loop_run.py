"""The closed-loop checks of ``verify`` that run the loop: V (40) and its parts, dt vs dt/4.

A short undisturbed run of the spec's default case with the spec's own law (RK4, the
package's ``sim_step`` in the CasADi VM, no compiler) records at every step

- V (40) = ½ sᵀM3 s + V2 + ½ θ̃ᵀΓθ̃ (NOTES item 7: with the ½) and its three parts: the
  kinematic part V2 (35) in Z, the sliding part ½ sᵀM3 s, the parameter part ½ θ̃ᵀΓθ̃;
- Z, the chained coordinates.

The V row (:meth:`ClosedLoopRun.check`) states its criterion: with τ_d3 = 0, (44)-(45) give
V̇ ≤ −Σ k z² − c|s| ≤ 0, so V must fall and may rise by at most RISE_FRACTION of its
total variation (the chattering of sgn(s) at a coarse dt), and the kinematic part V2 must
drop by at least V2_DECREASE of V2(0): V alone says nothing when ½ θ̃ᵀΓθ̃ dominates it (a
heavy vehicle: V ≈ 1.45e8 throughout, the parameter part, which no horizon of this length
moves). The sliding and parameter parts are reported, not bounded one by one: they
exchange energy through θ̃ᵀΦᵀs, which (33) cancels only in their sum.

The step-size row of a sign law (:func:`compare_runs`) compares the run at the spec's dt
with one at dt/4: sgn(s) has no linearisation, so the spectrum of its boundary-layer
relative (:mod:`codegen.numeric.stepsize`) is only a hint there.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from codegen.laws.design import LawDesign
from codegen.model.derive import Derivation
from codegen.model.reduction import Check
from codegen.numeric.functions import CasadiModel
from codegen.numeric.translate import frame_q, run_program, translator

#: the closed-loop check's horizon (s), or the spec's T when shorter
CHECK_T = 2.0
#: a state entry beyond this counts as divergence (as in the generated ``simulate``)
BLOWUP = 1e8
#: for a law not differentiable at the target: the Jacobian at q* + NEAR_TARGET (q0 - q*)
NEAR_TARGET = 0.01
#: V may rise over the run by at most this fraction of its total variation (the upward
#: part of Σ|ΔV|): in continuous time V̇ ≤ 0 (44)-(45), what rises is chattering of sgn(s)
RISE_FRACTION = 0.05
#: the kinematic part V2 (35) must drop by at least this fraction of V2(0) over the horizon
V2_DECREASE = 0.01
#: V(0) is "dominated" by the parameter part above this fraction (said in the row)
DOMINATED = 0.99
#: dt and dt/4 agree when Z and V2 + ½ sᵀM3 s differ by at most this fraction of their
#: largest value over the horizon (and V by at most this fraction of its variation)
AGREE = 0.05
#: the finer run's step, a fraction of the spec's dt
REFINE = 4


def q_from_Z(cm: CasadiModel, Z0: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Z(q) = Z0 by Newton's method from q = 0, as the generated package's ``q_from_Z``."""
    q = np.zeros(cm.n)
    Zf, Jf = cm.functions["Z"], cm.functions["Z_jacobian"]
    for _ in range(100):
        r = np.asarray(Zf(q, p)).reshape(-1) - Z0
        if np.linalg.norm(r) < 1e-12:
            return q
        q = q - np.linalg.solve(np.asarray(Jf(q, p)), r)
    raise ValueError(f"no q with Z(q) = {Z0.tolist()} found from q = 0")


@dataclass(frozen=True)
class Case:
    """The numbers of the spec's default case: x(0), the target state, θ, p, dt."""

    x0: np.ndarray
    x_target: np.ndarray
    theta: np.ndarray
    p: np.ndarray
    dt: float
    T: float


def default_case(d: Derivation, law: LawDesign, cm: CasadiModel) -> Case:
    """x = [q, v, controller states] at the spec's initial state and at the target (Z = 0,
    u = 0, the controller states at their initial values: θ̂ = θ̂(0), e_w = 0); q from
    ``simulation.q0`` or from Z0 as the package computes it."""
    spec = d.spec
    sim = spec.simulation
    p = np.array(law.defaults, dtype=float)
    theta = np.array([u.true for u in spec.unknown], dtype=float)
    lay = cm.layout.x
    init = np.concatenate([np.zeros(0)] + [np.array(lay.block(k).initial, dtype=float)
                                         for k in cm.layout.controller])
    if sim.q0 is not None:
        q0 = np.array(sim.q0, dtype=float)
    else:
        Z0 = np.array(sim.Z0, dtype=float) if sim.Z0 is not None else np.zeros(cm.n)
        q0 = q_from_Z(cm, Z0, p)
    v0 = np.array(sim.v0, dtype=float) if sim.v0 is not None else np.zeros(cm.m)
    q_star = q_from_Z(cm, np.zeros(cm.n), p)
    if not law.smooth_at_target:  # no Jacobian at the target itself: a point close to it
        q_star = q_star + NEAR_TARGET * (q0 - q_star)
    return Case(x0=np.concatenate([q0, v0, init]),
                x_target=np.concatenate([q_star, np.zeros(cm.m), init]),
                theta=theta, p=p, dt=float(sim.dt), T=float(sim.T))


def lyapunov_parts(law: LawDesign, cm: CasadiModel) -> ca.Function:
    """(t, x, θ, p) → (V, V2, ½ sᵀM3 s, ½ θ̃ᵀΓθ̃): V (40) of the law's monitor, its
    kinematic part V2 (35) and its sliding part from the law's outputs, the parameter part
    as the rest (exact to rounding of V: it dominates V whenever the other two are lost
    in V's last digits)."""
    d = law.derivation
    lay = cm.layout.x
    t, x = ca.SX.sym("t"), ca.SX.sym("x", lay.size)
    theta, p = ca.SX.sym("theta", cm.n_phys), ca.SX.sym("p", cm.n_params)
    parts = lay.split(x)
    tr = translator(law, frame_q(law, parts["q"], p), parts["v"], p, theta)
    tr.table[law.t] = t
    for st in law.states:
        tr.table.update({s: parts[st.name][i] for i, s in enumerate(st.symbols)})
    run_program(law.program, tr)
    run_program(law.monitor, tr)
    V = tr.table[law.outputs["V"][0]]
    V2 = tr.table[law.outputs["V2"][0]] if "V2" in law.outputs else ca.SX(0.0)
    s = ca.vertcat(*[tr.table[sym] for sym in law.outputs["s"]])
    Vs = 0.5 * ca.mtimes(ca.mtimes(s.T, tr.matrix(d.M3)), s)
    return ca.Function("lyapunov_parts", [t, x, theta, p], [V, V2, Vs, V - V2 - Vs],
                       ["t", "x", "theta", "p"], ["V", "V2", "V_s", "V_theta"])


@dataclass(frozen=True)
class ClosedLoopRun:
    """A short undisturbed run of the default case: V and its parts at every step, Z, or
    where it diverged (the arrays then end at the last finite step)."""

    T: float
    dt: float
    steps: int
    V: np.ndarray
    diverged_at: float | None
    #: V2 (35), ½ sᵀM3 s, ½ θ̃ᵀΓθ̃ at every step (rows), as V
    parts: np.ndarray | None = None
    #: Z at every step (columns)
    Z: np.ndarray | None = None
    #: the estimates that left the physical region and what to do (:func:`estimate_warning`)
    warning: str = ""

    @property
    def rises(self) -> int:
        """Steps over which V rose."""
        return int(np.count_nonzero(np.diff(self.V) > 0))

    @property
    def rise_fraction(self) -> float:
        """The upward part of V's total variation, Σ max(ΔV, 0) / Σ |ΔV| (0 when V is
        constant): 0 for a V that only falls."""
        dV = np.diff(self.V)
        tv = float(np.abs(dV).sum())
        return float(np.clip(dV, 0, None).sum()) / tv if tv > 0 else 0.0

    @property
    def W(self) -> np.ndarray | None:
        """V2 + ½ sᵀM3 s: the part of V the law drives (V less the parameter part)."""
        return None if self.parts is None else self.parts[0] + self.parts[1]

    @property
    def V2_decrease(self) -> float | None:
        """(V2(0) − V2(T)) / V2(0), the relative decrease of the kinematic part (None when
        V2(0) = 0 or the parts are unknown)."""
        if self.parts is None or not self.parts[0][0] > 0:
            return None
        V2 = self.parts[0]
        return float((V2[0] - V2[-1]) / V2[0])

    @property
    def finite(self) -> bool:
        return self.diverged_at is None and bool(np.all(np.isfinite(self.V)))

    @property
    def ok(self) -> bool:
        """Finite, V(T) < V(0), V rose over at most RISE_FRACTION of its total variation,
        and the kinematic part V2 dropped by at least V2_DECREASE of V2(0)."""
        v2 = self.V2_decrease
        return (self.finite and bool(self.V[-1] < self.V[0])
                and self.rise_fraction <= RISE_FRACTION
                and (v2 is None or v2 >= V2_DECREASE))

    def _parts_text(self) -> str:
        if self.parts is None:
            return ""
        V2, Vs, Vth = self.parts
        v2 = self.V2_decrease
        out = (f"; V2 (35): {V2[0]:.4g} -> {V2[-1]:.4g}, relative decrease "
               + (f"{v2:.3g} (at least {V2_DECREASE:g})" if v2 is not None else
                  "not checked (V2(0) = 0)")
               + f"; s^T M3 s/2: {Vs[0]:.4g} -> {Vs[-1]:.4g}; theta~^T Gamma theta~/2: "
               f"{Vth[0]:.4g} -> {Vth[-1]:.4g} (these two exchange energy through "
               "theta~^T Phi^T s, (44): only V must fall)")
        if self.V[0] > 0 and Vth[0] > DOMINATED * self.V[0]:
            out += (f"; V(0) is {Vth[0] / self.V[0]:.2%} the parameter part: V's own "
                    "decrease says little, V2 carries the verdict")
        return out

    def check(self) -> Check:
        how = (f"simulation, T = {self.T:g} s, dt = {self.dt:g} s (the spec's default case "
               "without disturbance, RK4, the spec's law); criterion: V(T) < V(0), V rises "
               f"by at most {RISE_FRACTION:g} of its total variation (V' <= 0 in theory, "
               f"(44)), V2 (35) drops by at least {V2_DECREASE:g} of V2(0)")
        if self.diverged_at is not None:
            detail = f"the closed loop diverged at t = {self.diverged_at:.4g} s"
            return Check("closed loop: V (40) decreases", False, how, detail, self.warning)
        rel = (self.V[0] - self.V[-1]) / abs(self.V[0]) if self.V[0] else 0.0
        detail = (f"V: {self.V[0]:.4g} -> {self.V[-1]:.4g} (relative decrease {rel:.3g}), "
                  f"rose over {self.rises} of {self.steps} steps, by {self.rise_fraction:.3g}"
                  f" of its total variation (at most {RISE_FRACTION:g})"
                  + self._parts_text())
        if not self.ok:
            detail += ("; failed: shorten dt (see the step-size check), retune the gains or "
                       "lengthen the horizon")
        return Check("closed loop: V (40) decreases", self.ok, how, detail, self.warning)


def _run_arrays(cm: CasadiModel, case: Case, dt: float, N: int, chunk: int
                ) -> tuple[np.ndarray, np.ndarray, float | None]:
    """x at steps 0..N (columns; fewer when the loop diverged), y at steps 0..N−1, and the
    time of divergence (None if none)."""
    K = min(chunk, N)
    acc = cm.sim_step.mapaccum("closed_loop_check", K)
    w = ca.DM.zeros(cm.m, K)
    xs, ys = [case.x0[:, None]], []
    x, done = case.x0, 0
    while done < N:
        k = min(K, N - done)
        ts = ca.DM((done + np.arange(K)) * dt).T
        X, Y = acc(x, ts, w, case.theta, case.p, dt)
        X, Y = np.asarray(X)[:, :k], np.asarray(Y)[:, :k]
        bad = ~np.all(np.isfinite(X) & (np.abs(X) <= BLOWUP), axis=0)
        if bad.any():
            i = int(np.argmax(bad))
            xs.append(X[:, :i])
            ys.append(Y[:, :i + 1])
            return np.hstack(xs), np.hstack(ys), (done + i + 1) * dt
        xs.append(X)
        ys.append(Y)
        x = X[:, k - 1]
        done += k
    return np.hstack(xs), np.hstack(ys), None


def closed_loop_run(d: Derivation, law: LawDesign, cm: CasadiModel, T: float | None = None,
                    dt: float | None = None, chunk: int = 1000) -> ClosedLoopRun:
    """Run ``cm.sim_step`` (CasADi VM, no compiler) from the spec's initial state without
    disturbance for T (default min(2 s, simulation.T)) at dt (default simulation.dt)."""
    case = default_case(d, law, cm)
    dt = case.dt if dt is None else float(dt)
    T = min(CHECK_T, case.T) if T is None else float(T)
    N = max(1, round(T / dt))
    X, _, diverged = _run_arrays(cm, case, dt, N, chunk)
    k = X.shape[1]
    f = lyapunov_parts(law, cm).map(k)
    V, V2, Vs, Vth = (np.asarray(a).ravel()
                      for a in f(ca.DM(np.arange(k) * dt).T, X, case.theta, case.p))
    Z = np.asarray(cm.functions["Z"].map(k)(X[:cm.n], case.p))
    return ClosedLoopRun(T=T, dt=dt, steps=N, V=V, diverged_at=diverged,
                         parts=np.vstack([V2, Vs, Vth]), Z=Z,
                         warning=estimate_warning(d, cm, X, dt))


def estimate_warning(d: Derivation, cm: CasadiModel, X: np.ndarray, dt: float) -> str:
    """Which estimates θ̂ of base parameters that must be positive (a mass, an inertia:
    :func:`~codegen.model.regressor.must_be_positive`) went below zero over the run ``X``
    (states at every step, columns), and the remedy: where the spec gives bounds in
    [parameters.unknown], the projection (``[controller] adaptation = "projection"``)
    that keeps the estimates within them. Empty when every estimate stayed physical."""
    from codegen.model.regressor import must_be_positive

    try:
        rows = cm.layout.x.slice("theta_hat")
    except KeyError:  # a law without estimates
        return ""
    th = X[rows]
    bad = []
    for k, b in enumerate(d.base):
        if k < th.shape[0] and th.shape[1] and must_be_positive(b, d.spec) \
                and np.nanmin(th[k]) < 0:
            i = int(np.nanargmin(th[k]))
            bad.append(f"{b.symbol} estimate {th[k, i]:.4g} at t = {i * dt:.4g} s")
    if not bad:
        return ""
    return f"estimates left the physical region in this run ({', '.join(bad)}); " + \
        _remedy(d)


def _remedy(d: Derivation) -> str:
    """What keeps the estimates physical, by what the spec already has."""
    spec = d.spec
    if spec.controller.adaptation == "projection":
        return ('adaptation = "projection" is on, but these estimates have no lower bound or '
                "one below zero: give their physical parameters lower bounds >= 0 in "
                "[parameters.unknown]")
    if any(p.lower is not None or p.upper is not None for p in spec.unknown):
        return ("the spec gives bounds in [parameters.unknown]: [controller] adaptation = "
                '"projection" keeps the estimates within them')
    return ('use [controller] adaptation = "projection" with lower bounds in '
            "[parameters.unknown] to keep the estimates physical")


@dataclass(frozen=True)
class Agreement:
    """How far the run at dt is from the run at dt/REFINE, on the coarse run's times."""

    coarse: ClosedLoopRun
    fine: ClosedLoopRun
    #: max_t ‖Z_dt − Z_fine‖ / max_t ‖Z_fine‖
    Z: float
    #: max_t |W_dt − W_fine| / max_t W_fine, W = V2 + ½ sᵀM3 s
    W: float
    #: max_t |V_dt − V_fine| / (max V_fine − min V_fine)
    V: float

    @property
    def ok(self) -> bool:
        return (self.coarse.finite and self.fine.finite
                and max(self.Z, self.W, self.V) <= AGREE)

    def text(self) -> str:
        c, f = self.coarse, self.fine
        if not c.finite or not f.finite:
            which = [f"dt = {r.dt:g} s at t = {r.diverged_at:.4g} s" for r in (c, f)
                     if not r.finite]
            return "the run diverged: " + ", ".join(which)
        assert c.Z is not None and f.Z is not None  # closed_loop_run records Z
        zc, zf = float(np.linalg.norm(c.Z[:, -1])), float(np.linalg.norm(f.Z[:, -1]))
        return (f"runs at dt = {c.dt:g} s and dt/{REFINE} = {f.dt:g} s over T = {c.T:g} s: "
                f"|Z(T)| {zc:.4g} vs {zf:.4g}; largest differences: Z {self.Z:.3g} of max |Z|"
                f", W = V2 + s^T M3 s/2 {self.W:.3g} of max W, V {self.V:.3g} of V's range "
                f"(each at most {AGREE:g}: {'agree' if self.ok else 'disagree'})")


def _rel(a: np.ndarray, b: np.ndarray, scale: float) -> float:
    diff = float(np.max(np.abs(a - b))) if a.size else 0.0
    return diff / scale if scale > 0 else (0.0 if diff == 0 else np.inf)


def compare_runs(d: Derivation, law: LawDesign, cm: CasadiModel,
                 coarse: ClosedLoopRun | None = None) -> Agreement:
    """The run at the spec's dt against the run at dt/REFINE over the same horizon, on the
    coarse run's times: Z, W = V2 + ½ sᵀM3 s and V (a step too coarse for the law that
    runs shows as a different trajectory; sgn(s) chattering at dt shrinks with dt)."""
    coarse = coarse if coarse is not None else closed_loop_run(d, law, cm)
    fine = closed_loop_run(d, law, cm, T=coarse.steps * coarse.dt,
                           dt=coarse.dt / REFINE)
    if not coarse.finite or not fine.finite:
        return Agreement(coarse, fine, np.inf, np.inf, np.inf)
    Wc, Wfine = coarse.W, fine.W
    # closed_loop_run records Z and the parts of V
    assert coarse.Z is not None and fine.Z is not None and Wc is not None and Wfine is not None
    Zf, Wf, Vf = fine.Z[:, ::REFINE], Wfine[::REFINE], fine.V[::REFINE]
    zn = np.linalg.norm(coarse.Z - Zf, axis=0)
    eZ = float(zn.max()) / float(np.linalg.norm(fine.Z, axis=0).max() or 1.0)
    eW = _rel(Wc, Wf, float(np.max(np.abs(Wfine))))
    eV = _rel(coarse.V, Vf, float(fine.V.max() - fine.V.min()))
    return Agreement(coarse, fine, eZ, eW, eV)
