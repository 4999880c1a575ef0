"""The step size: the fastest closed-loop time constant and the largest safe dt.

The closed loop x' = f(t, x), x = [q, v, θ̂, e_w], is linearised with the law made smooth
by its boundary layer: the paper's sgn(s) becomes tanh(s/φ) with the spec's φ (a spec
with ``switching = "sat"`` or ``"tanh"`` keeps its own law). Inside the layer the sliding
dynamics M3 ṡ ≈ −K sat(s/φ), K = c + Σ_j |z_j,nj| / Π_i ρ_j,i, are linear with the
rate K / φ relative to M3, and the Jacobian sees them. It is evaluated

- at the spec's initial state (t = 0), where s is usually outside the layer (the law
  saturated: the transient's own rates),
- at the target Z = 0, u = 0, e_w = 0, θ̂ = θ̂(0) (at several t, for the heat function),
  where s = 0 and the sliding rate K / φ (K = c there) relative to M3 is fully seen.

Between the two the trajectory does not sit on s = 0 (the parameter error keeps s inside
the layer but off the surface, where tanh' < 1/φ), so the target's rate is the one the
terminal phase runs at; a spec whose default case misbehaves anyway is caught by the
closed-loop run below.

Rules, for an eigenvalue λ:

- **RK4** (``simulate``): the largest h with |R(hλ)| ≤ 1 along the ray through λ, R the
  RK4 stability polynomial (2.785 / |λ| on the negative real axis, 2√2 / |λ| on the
  imaginary axis). An eigenvalue with Re λ ≥ 0 (the slow drift of the time-varying
  loop) is taken mirrored into the left half plane: the step must still resolve it.
- **sampled controller** (``simulate(sampled=True)``, ``Controller.step``: τ held and
  θ̂, e_w advanced by explicit Euler over each step): |λ| h ≤ 2, the real-axis extent of
  explicit Euler's stability disc (exact for the real, fast sliding modes).

The safe dt is the smallest over all eigenvalues and points, rounded down to three
significant digits; the suggested dt is the largest 1, 2 or 5 × 10^k not above it.
:func:`closed_loop_run` is the other half of the check: a short undisturbed run of the
spec's default case with the spec's own law, whose Lyapunov function V (40) must decrease.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from codegen.laws.design import LawDesign
from codegen.model.derive import Derivation
from codegen.model.reduction import Check
from codegen.numeric.functions import CasadiModel, build_casadi

#: |hλ| where RK4's stability region ends on the negative real axis
RK4_REAL_LIMIT = 2.785293563405282
#: ... and on the imaginary axis (2√2)
RK4_IMAG_LIMIT = 2.0 * math.sqrt(2.0)
#: |hλ| ≤ 2: explicit Euler's stability disc on the real axis (the sampled controller)
EULER_LIMIT = 2.0
#: times at which the Jacobian is evaluated at the target (the heat function depends on t)
TARGET_TIMES = tuple(2.0 * math.pi * k / 8 for k in range(8))
#: for a law not differentiable at the target: the Jacobian at q* + NEAR_TARGET (q0 - q*)
NEAR_TARGET = 0.01
#: the closed-loop check's horizon (s), or the spec's T when shorter
CHECK_T = 2.0
#: a state entry beyond this counts as divergence (as in the generated ``simulate``)
BLOWUP = 1e8


def rk4_amplification(z: complex) -> complex:
    """R(z) = 1 + z + z²/2 + z³/6 + z⁴/24: one RK4 step of y' = λ y is y ← R(hλ) y."""
    return 1 + z * (1 + z * (0.5 + z * (1 / 6 + z / 24)))


def rk4_ray_limit(direction: complex) -> float:
    """The first ρ > 0 where |R(ρ w)| exceeds 1, w = direction / |direction| taken into
    the closed left half plane (Re w ≤ 0 by mirroring). 2.785 for w = −1, 2√2 for ±i."""
    w = complex(-abs(direction.real), direction.imag)
    w /= abs(w)
    grid = np.linspace(1e-3, 4.0, 4000)
    mag = np.abs(rk4_amplification(grid * w))
    above = np.nonzero(mag > 1.0)[0]
    if above.size == 0:  # pragma: no cover - every ray leaves the region before 4
        return 4.0
    lo = grid[above[0] - 1] if above[0] > 0 else 0.0
    hi = grid[above[0]]
    for _ in range(60):  # bisection on the crossing, deterministic
        mid = 0.5 * (lo + hi)
        if abs(rk4_amplification(mid * w)) > 1.0:
            hi = mid
        else:
            lo = mid
    return lo


def rk4_limit(lam: complex) -> float:
    """The largest RK4 step h with |R(h λ)| ≤ 1 (inf for λ = 0)."""
    a = abs(lam)
    return math.inf if a == 0 else rk4_ray_limit(lam) / a


def sampled_limit(lam: complex) -> float:
    """The largest step of the sampled controller for λ: |λ| h ≤ 2 (inf for λ = 0)."""
    a = abs(lam)
    return math.inf if a == 0 else EULER_LIMIT / a


def round_down(x: float, digits: int = 3) -> float:
    """``x`` rounded down to ``digits`` significant digits (stable bytes in metadata)."""
    if not math.isfinite(x) or x <= 0:
        return x
    e = math.floor(math.log10(x)) - digits + 1
    scaled = math.floor(x / 10.0 ** e * (1 + 1e-12))
    return float(f"{scaled}e{e}")


def nice_step(x: float) -> float:
    """The largest 1, 2 or 5 × 10^k that is not above ``x`` (a suggested dt)."""
    if not math.isfinite(x) or x <= 0:
        return x
    e = math.floor(math.log10(x))
    for mant in (5, 2, 1):
        cand = float(f"{mant}e{e}")
        if cand <= x * (1 + 1e-12):
            return cand
    return float(f"5e{e - 1}")  # pragma: no cover - 1e{e} <= x always


def smooth_law(law: LawDesign) -> LawDesign:
    """The law with sgn(s) replaced by its boundary layer tanh(s/φ) (Remark 4.1); a law
    that is already "sat" or "tanh" is returned as it is."""
    return law.smooth()


def closed_loop_jacobian(cm: CasadiModel) -> ca.Function:
    """J(t, x, theta, p) = ∂f/∂x of the undisturbed closed loop x' = f(t, x), and f itself
    (the right-hand side that ``sim_step`` integrates, composed from the package's
    ``controller`` and ``plant``)."""
    lay = cm.layout
    x = ca.SX.sym("x", lay.x.size)
    t = ca.SX.sym("t")
    theta = ca.SX.sym("theta", cm.n_phys)
    p = ca.SX.sym("p", cm.n_params)
    parts = lay.x.split(x)
    out = cm.functions["controller"](t=t, p=p, **parts)
    qd, vd = cm.functions["plant"](parts["q"], parts["v"], out["tau"], ca.DM.zeros(cm.m),
                                   theta, p)
    f = ca.vertcat(qd, vd, *[out[f"{name}_dot"] for name in lay.controller])
    return ca.Function("closed_loop_jacobian", [t, x, theta, p], [ca.jacobian(f, x), f],
                       ["t", "x", "theta", "p"], ["J", "f"])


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


@dataclass(frozen=True)
class Point:
    """The closed-loop spectrum at one state."""

    label: str
    eigenvalues: tuple[complex, ...]
    dt_rk4: float
    dt_sampled: float
    fastest: complex


@dataclass(frozen=True)
class StepSize:
    """The largest safe dt of the spec's closed loop, and where it comes from."""

    switching: str  # of the law the Jacobian was taken of
    phi: float
    points: tuple[Point, ...]
    dt_rk4: float  # rounded down, 3 significant digits
    dt_sampled: float
    spec_dt: float

    @property
    def limiting(self) -> Point:
        return min(self.points, key=lambda pt: pt.dt_rk4)

    @property
    def suggested_rk4(self) -> float:
        return nice_step(self.dt_rk4)

    @property
    def suggested_sampled(self) -> float:
        return nice_step(self.dt_sampled)

    @property
    def ok(self) -> bool:
        return self.spec_dt <= self.dt_rk4

    def how(self) -> str:
        law = (f"boundary-layer law {self.switching}(s/phi), phi = {self.phi:g}"
               if self.switching == "tanh" else
               f"boundary-layer law sat(s/phi), phi = {self.phi:g}")
        return ("numeric: eigenvalues of the closed-loop Jacobian at q0 and at the target "
                f"({law}); RK4: |R(dt lambda)| <= 1, "
                "sampled: |lambda| dt <= 2")

    def detail(self) -> str:
        lim = self.limiting
        lam = lim.fastest
        rate = abs(lam)
        tc = f"time constant {1 / rate:.3g} s" if rate > 0 else "no finite time constant"
        lam_txt = (f"{lam.real:.4g}" if lam.imag == 0 else
                   f"{lam.real:.4g} {'+' if lam.imag > 0 else '-'} {abs(lam.imag):.4g}i")
        head = (f"fastest eigenvalue {lam_txt} 1/s at {lim.label} ({tc}); safe dt: RK4 "
                f"{self.dt_rk4:.3g} s, sampled controller {self.dt_sampled:.3g} s")
        if self.ok:
            tail = f"; simulation.dt = {self.spec_dt:g} s satisfies the RK4 limit"
            if self.spec_dt > self.dt_sampled:
                tail += (f" (not the sampled one: use dt <= {self.suggested_sampled:g} with "
                         "sampled=True or Controller.step)")
            return head + tail
        return (head + f"; simulation.dt = {self.spec_dt:g} s exceeds the RK4 limit: set "
                f"simulation.dt = {self.suggested_rk4:g} (or smaller)")

    def check(self) -> Check:
        return Check("step size (fastest closed-loop time constant)", self.ok, self.how(),
                     self.detail())

    def as_metadata(self) -> dict:
        """What the generated package needs (JSON): the safe and suggested steps."""
        return {"rk4": self.dt_rk4, "sampled": self.dt_sampled,
                "suggested_rk4": self.suggested_rk4,
                "suggested_sampled": self.suggested_sampled,
                "fastest_rate": round_down(abs(self.limiting.fastest), 4)}


def _point(label: str, J: ca.Function, times: tuple[float, ...], x: np.ndarray,
           case: Case) -> Point:
    eigs: list[complex] = []
    for t in times:
        Jx = np.asarray(J(t, x, case.theta, case.p)[0], dtype=float)
        if not np.all(np.isfinite(Jx)):
            raise ValueError(f"the closed-loop Jacobian at {label} is not finite")
        eigs.extend(complex(e) for e in np.linalg.eigvals(Jx))
    rk4 = [rk4_limit(e) for e in eigs]
    k = min(range(len(eigs)), key=lambda i: (rk4[i], -abs(eigs[i])))
    return Point(label=label, eigenvalues=tuple(eigs), dt_rk4=rk4[k],
                 dt_sampled=min(map(sampled_limit, eigs)), fastest=eigs[k])


def estimate_step_size(d: Derivation, law: LawDesign, cm: CasadiModel | None = None
                       ) -> StepSize:
    """The closed-loop spectrum at the initial state and at the target, and the largest
    safe dt for RK4 and for the sampled controller.

    ``cm`` (the functions of ``law``) is used for the states; the Jacobian is taken of
    the boundary-layer law, built here when the spec's law is the sign law.
    """
    cm = cm if cm is not None else build_casadi(law, d.spec.name)
    smooth = smooth_law(law)
    cm_s = cm if smooth is law else build_casadi(smooth, d.spec.name)
    J = closed_loop_jacobian(cm_s)
    case = default_case(d, law, cm)
    target = ("the target" if law.smooth_at_target else
              f"q* + {NEAR_TARGET:g} (q0 - q*) (the law is not differentiable at the target)")
    points = (
        _point("the initial state", J, (0.0,), case.x0, case),
        _point(target, J, TARGET_TIMES, case.x_target, case),
    )
    return StepSize(switching=smooth.switching, phi=float(case.p[law.parameter_names.index("phi")]),
                    points=points, dt_rk4=round_down(min(pt.dt_rk4 for pt in points)),
                    dt_sampled=round_down(min(pt.dt_sampled for pt in points)),
                    spec_dt=case.dt)


@dataclass(frozen=True)
class ClosedLoopRun:
    """A short undisturbed run of the default case: V at every step, or where it diverged."""

    T: float
    dt: float
    steps: int
    V: np.ndarray
    diverged_at: float | None

    @property
    def rises(self) -> int:
        """Steps over which V rose."""
        return int(np.count_nonzero(np.diff(self.V) > 0))

    @property
    def ok(self) -> bool:
        """Finite, V(T) < V(0), and V rose over at most half of the steps (a dt too coarse
        for the loop shows as V rising over most steps while it still ends lower)."""
        return (self.diverged_at is None and bool(np.all(np.isfinite(self.V)))
                and bool(self.V[-1] < self.V[0]) and 2 * self.rises <= self.steps)

    def check(self) -> Check:
        how = (f"simulation, T = {self.T:g} s, dt = {self.dt:g} s (the spec's default case "
               "without disturbance, RK4, the spec's law)")
        if self.diverged_at is not None:
            detail = f"the closed loop diverged at t = {self.diverged_at:.4g} s"
        else:
            detail = (f"V: {self.V[0]:.4g} -> {self.V[-1]:.4g}, rose over {self.rises} of "
                      f"{self.steps} steps")
            if not self.ok:
                detail += ("; V must decrease, and rise over at most half of the steps: "
                           "shorten dt (see the step-size check) or retune the gains")
        return Check("closed loop: V (40) decreases", self.ok, how, detail)


def closed_loop_run(d: Derivation, law: LawDesign, cm: CasadiModel, T: float | None = None,
                    dt: float | None = None, chunk: int = 1000) -> ClosedLoopRun:
    """Run ``cm.sim_step`` (CasADi VM, no compiler) from the spec's initial state without
    disturbance for T (default min(2 s, simulation.T)) at dt (default simulation.dt)."""
    case = default_case(d, law, cm)
    dt = case.dt if dt is None else float(dt)
    T = min(CHECK_T, case.T) if T is None else float(T)
    N = max(1, round(T / dt))
    K = min(chunk, N)
    acc = cm.sim_step.mapaccum("closed_loop_check", K)
    m = cm.m
    x = case.x0
    V = np.empty(N + 1)
    w = ca.DM.zeros(m, K)
    done = 0
    while done < N:
        k = min(K, N - done)
        ts = ca.DM((done + np.arange(K)) * dt).T
        X, Y = acc(x, ts, w, case.theta, case.p, dt)
        X = np.asarray(X)[:, :k]
        V[done:done + k] = np.asarray(Y)[-1, :k]
        bad = ~np.all(np.isfinite(X) & (np.abs(X) <= BLOWUP), axis=0)
        if bad.any():
            i = int(np.argmax(bad))
            return ClosedLoopRun(T=T, dt=dt, steps=N, V=V[:done + i + 1],
                                 diverged_at=(done + i + 1) * dt)
        x = X[:, k - 1]
        done += k
    _, y = cm.sim_step(x, N * dt, ca.DM.zeros(m), case.theta, case.p, dt)
    V[N] = float(np.asarray(y)[-1, 0])
    return ClosedLoopRun(T=T, dt=dt, steps=N, V=V, diverged_at=None)


def step_checks(d: Derivation, law: LawDesign | None = None,
                cm: CasadiModel | None = None) -> tuple[Check, ...]:
    """The two checks of ``verify``: the step size and the closed-loop run."""
    from codegen.laws import design_law

    law = law if law is not None else design_law(d)
    cm = cm if cm is not None else build_casadi(law, d.spec.name)
    out = []
    for name, how, run in (
            ("step size (fastest closed-loop time constant)",
             "numeric: eigenvalues of the closed-loop Jacobian at q0 and at the target",
             lambda: estimate_step_size(d, law, cm).check()),
            ("closed loop: V (40) decreases", "simulation of the spec's default case",
             lambda: closed_loop_run(d, law, cm).check())):
        try:
            out.append(run())
        except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
            # no initial state or target q (Newton), a singular or non-finite Jacobian
            out.append(Check(name, False, how, f"could not be evaluated: {exc}"))
    return tuple(out)
