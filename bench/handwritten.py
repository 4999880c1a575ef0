"""The paper's Section 4 unicycle controller, written by hand with numpy (the baseline).

This is what a user would write without the generator: eqs. (23)-(33) specialised to the
unicycle of Section 4 (chained form (57), M3, C3, B3, Φ of (57)-(58)), the reduced plant
(56) and a fixed-step RK4 loop in Python. It is deliberately plain numpy, one state at a
time: no vectorisation across runs, no numba, no hand-tuned scalar arithmetic.

Conventions are the generated package's: q = (x, y, θ), v = (v1, v2) (forward speed, turn
rate), closed-loop state x = (q, v, θ̂, e_w), θ = (m0, I0), u_d1 as printed in (23)
(NOTES item 2), the corrected B (NOTES item 1), C1 = 0, G1 = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Gains:
    """The paper's Section 4 values (and the wheel geometry); the options of the spec's
    controller (switching, adaptation, the boundary layer φ, σ, the ablation scales) at
    the package's defaults."""

    k1: float = 0.2
    k2: float = 1.0
    rho: float = 1.0
    c: float = 0.5
    Lam: np.ndarray = field(default_factory=lambda: np.eye(2))
    Gam: np.ndarray = field(default_factory=lambda: 10.0 * np.eye(2))
    R: float = 0.1
    L: float = 1.0
    phi: float = 0.05
    sigma: float = 0.0
    sliding_scale: float = 1.0
    adapt_scale: float = 1.0
    switching: str = "sign"
    adaptation: str = "plain"

    @classmethod
    def from_p(cls, names, p, switching: str = "sign", adaptation: str = "plain") -> Gains:
        """The gains of a generated package's parameter vector ``p`` (names ``P_NAMES``)."""
        g = dict(zip(names, (float(x) for x in p), strict=True))
        return cls(k1=g["k_u1"], k2=g["k_u2"], rho=g["rho_1_1"], c=g["c"],
                   Lam=np.array([[g["Lambda_1_1"], g["Lambda_1_2"]],
                                 [g["Lambda_2_1"], g["Lambda_2_2"]]]),
                   Gam=np.diag([g["Gamma_1"], g["Gamma_2"]]), R=g["R"], L=g["L"],
                   phi=g["phi"], sigma=g["sigma"], sliding_scale=g["sliding_scale"],
                   adapt_scale=g["adapt_scale"], switching=switching, adaptation=adaptation)


def switch(s, g: Gains):
    """sgn(s), or the boundary layers sat(s/φ), tanh(s/φ) of Remark 4.1."""
    if g.switching == "sign":
        return np.sign(s)
    if g.switching == "sat":
        return np.clip(s / g.phi, -1.0, 1.0)
    assert g.switching == "tanh", g.switching
    return np.tanh(s / g.phi)


PAPER = Gains()
THETA_TRUE = np.array([1.0, 1.0])  # m0, I0
THETA_HAT0 = np.array([0.5, 0.5])


def chained(q):
    """Z = T1(q) (Ψ = I): z1 = θ, z2 = x sinθ − y cosθ, z3 = x cosθ + y sinθ."""
    x, y, th = q
    return np.array([th, x * np.sin(th) - y * np.cos(th), x * np.cos(th) + y * np.sin(th)])


@dataclass(frozen=True)
class Homogeneous:
    """Gains of the homogeneous kinematic law (the unicycle's: one chain, N = 2)."""

    k: float = 0.5
    a: float = 2.0
    omega: float = 1.0
    eps: float = 0.1
    delta: float = 0.3
    lam: float = 2.0
    U: float = 1.0

    @classmethod
    def from_p(cls, names, p) -> Homogeneous:
        key = {"lam": "hom_lambda"}
        return cls(**{f: float(p[list(names).index(key.get(f, f"hom_{f}"))])
                      for f in ("k", "a", "omega", "eps", "delta", "lam", "U")})


def homogeneous_ud(z, t, h: Homogeneous):
    """u_d of the homogeneous law for z1' = u1, z2' = z3 u1, z3' = u2 (weights 1, 2, 1,
    P = 2): ρ⁴ = (δ z1)⁴ + z2² + z3⁴; written so that complex arguments give the complex
    step derivative."""
    z1, z2, z3 = z
    rho = ((h.delta * z1) ** 4 + z2**2 + z3**4) ** 0.25
    u1 = -h.k * z1 + h.a * rho * np.cos(h.omega * t)
    psi = np.sqrt(u1**2 + h.eps**2 * rho**2)
    S = h.lam**2 * (u1 / psi) * z2 / rho**2 + 2 * h.lam * z3 / rho
    return np.array([u1, -psi * h.U * np.tanh(S / h.U)])


def controller(t, q, v, theta_hat, e_w, g: Gains = PAPER, hom: Homogeneous | None = None):
    """τ, s, u_d, θ̂̇, ė_w of (23)-(27), (31), (33) at the measured (q, v); with ``hom`` the
    homogeneous u_d, whose u̇_d is the complex-step derivative along (Ż, 1)."""
    theta_hat, e_w = np.asarray(theta_hat, dtype=float), np.asarray(e_w, dtype=float)
    z1, z2, z3 = chained(q)
    # u = T2⁻¹ v: u1 = v2, u2 = v1 − v2 z2
    u = np.array([v[1], v[0] - v[1] * z2])
    u1, u2 = u
    lam_ew = g.Lam @ e_w
    # (23) with h = (z2² + z3²) sin t
    h = (z2**2 + z3**2) * np.sin(t)
    ud1 = -g.k1 * z1 + h
    ud2 = -g.rho * z2 * ud1 - g.k2 * z3 + lam_ew[1]
    u_d = np.array([ud1, ud2])
    if hom is not None:
        u_d = homogeneous_ud((z1, z2, z3), t, hom)
    e_u = u - u_d                       # (24)
    e_w_dot = e_u                       # (25)
    u_r = u_d - lam_ew                  # (26)
    s = e_u + lam_ew                    # (27)
    # u̇_d by the chain rule: ż1 = u1, ż2 = z3 u1, ż3 = u2, ∂/∂t, ė_w = e_u
    zd1, zd2, zd3 = u1, z3 * u1, u2
    hd = (2 * z2 * zd2 + 2 * z3 * zd3) * np.sin(t) + (z2**2 + z3**2) * np.cos(t)
    udd1 = -g.k1 * zd1 + hd
    udd2 = (-g.rho * zd2 * ud1 - g.rho * z2 * udd1 - g.k2 * zd3
            + (g.Lam @ e_w_dot)[1])
    if hom is not None:
        step = 1e-30
        zc = np.array([z1, z2, z3]) + 1j * step * np.array([zd1, zd2, zd3])
        udd1, udd2 = np.imag(homogeneous_ud(zc, t + 1j * step, hom)) / step
    ur_dot = np.array([udd1, udd2]) - g.Lam @ e_u
    ur1 = u_r[0]
    urd1, urd2 = ur_dot
    # Φ of (58), θ = (m0, I0)
    Phi = np.array([
        [z2**2 * urd1 + z2 * urd2 + z2 * zd2 * ur1, urd1],
        [z2 * urd1 + urd2 + zd2 * ur1, 0.0],
    ])
    # B3 of (57) (square here, so B3⁺ = B3⁻¹)
    B3 = np.array([[z2 + g.L, z2 - g.L], [1.0, 1.0]]) / g.R
    sliding = g.sliding_scale * (g.c + abs(z3) / g.rho) * switch(s, g)
    tau = np.linalg.solve(B3, Phi @ theta_hat - sliding)            # (31)
    raw = Phi.T @ s
    if g.adaptation == "sigma":                                     # σ-modification
        raw = raw + g.sigma * theta_hat
    else:
        assert g.adaptation == "plain", g.adaptation
    theta_hat_dot = -g.adapt_scale * np.linalg.solve(g.Gam, raw)   # (33)
    return tau, s, u_d, theta_hat_dot, e_w_dot


def lyapunov(t, q, v, theta_hat, e_w, theta, g: Gains = PAPER) -> float:
    """V of (40) with the 1/2 of (34): ½ sᵀM3 s + ½ θ̃ᵀΓθ̃ + ½ (z2² + z3²/ρ1)."""
    _, s, _, _, _ = controller(t, q, v, theta_hat, e_w, g)
    _, z2, z3 = chained(q)
    m0, I0 = theta
    M3 = np.array([[z2**2 * m0 + I0, z2 * m0], [z2 * m0, m0]])
    tt = np.asarray(theta_hat) - np.asarray(theta)
    return float(0.5 * s @ M3 @ s + 0.5 * tt @ g.Gam @ tt + 0.5 * (z2**2 + z3**2 / g.rho))


def plant(q, v, tau, theta, g: Gains = PAPER, d=None):
    """(56): q̇ = S(q) v, M1 v̇ = B1 τ − τ_d1 with M1 = diag(m0, I0), C1 = 0, G1 = 0."""
    m0, I0 = theta
    th = q[2]
    S = np.array([[np.cos(th), 0.0], [np.sin(th), 0.0], [0.0, 1.0]])
    M1 = np.diag([m0, I0])
    B1 = np.array([[1.0, 1.0], [g.L, -g.L]]) / g.R
    rhs = B1 @ tau if d is None else B1 @ tau - d
    return S @ v, np.linalg.solve(M1, rhs)


def closed_loop(t, x, theta=THETA_TRUE, g: Gains = PAPER):
    """ẋ for x = (q, v, θ̂, e_w), no disturbance."""
    q, v, th_hat, e_w = x[:3], x[3:5], x[5:7], x[7:9]
    tau, _s, _ud, th_hat_dot, e_w_dot = controller(t, q, v, th_hat, e_w, g)
    qdot, vdot = plant(q, v, tau, theta, g)
    return np.concatenate([qdot, vdot, th_hat_dot, e_w_dot])


def simulate_rk4(x0, T, dt, theta=THETA_TRUE, g: Gains = PAPER):
    """Fixed-step RK4 of :func:`closed_loop`; returns t (N+1,) and X (N+1, 9)."""
    N = int(round(T / dt))
    X = np.empty((N + 1, len(x0)))
    X[0] = x = np.asarray(x0, dtype=float)
    for k in range(N):
        t = k * dt
        k1 = closed_loop(t, x, theta, g)
        k2 = closed_loop(t + dt / 2, x + dt / 2 * k1, theta, g)
        k3 = closed_loop(t + dt / 2, x + dt / 2 * k2, theta, g)
        k4 = closed_loop(t + dt, x + dt * k3, theta, g)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        X[k + 1] = x
    return np.arange(N + 1) * dt, X
