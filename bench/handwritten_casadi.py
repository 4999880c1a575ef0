"""A hand-written CasADi closed loop of the paper's unicycle: the baseline of the generated
loops (``bench/run.py`` section 1).

Typed in from Section 4: chained coordinates z1 = θ, z2 = x sinθ − y cosθ, z3 = x cosθ +
y sinθ (Ψ = I), u1 = v2, u2 = v1 − v2 z2; the plant (21) with M3, C3, B3 of (57) and
G3 = 0; the law (23)-(33) with h = ‖Z2‖² sin t and Φ of (58). State x = [Z, u, θ̂, e_w],
fixed-step RK4 with τ continuous in the stages, outputs y = [Z, u, τ, V] like the
generated ``sim_step``; compiled with ``cc -O3`` and run 1000 steps per call through the
buffer interface. Only numpy and casadi.
"""

from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

import casadi as ca

# paper gains and constants (Section 4)
K1, K2, RHO, C, R, L = 0.2, 1.0, 1.0, 0.5, 0.1, 1.0
GAMMA = (10.0, 10.0)


def _law(t, Z, u, th, ew):
    """τ, θ̂̇, ė_w and s of (23)-(33) for the unicycle in chained coordinates."""
    z1, z2, z3 = Z[0], Z[1], Z[2]
    u1, u2 = u[0], u[1]
    h = (z2 * z2 + z3 * z3) * ca.sin(t)
    ud1 = -K1 * z1 + h
    ud2 = -RHO * z2 * ud1 - K2 * z3 + ew[1]
    e1, e2 = u1 - ud1, u2 - ud2
    ur1 = ud1 - ew[0]  # u_r1 (26); u_r2 does not enter Phi (58)
    s1, s2 = e1 + ew[0], e2 + ew[1]
    zd2, zd3 = z3 * u1, u2
    hd = (2 * z2 * zd2 + 2 * z3 * zd3) * ca.sin(t) + (z2 * z2 + z3 * z3) * ca.cos(t)
    udd1 = -K1 * u1 + hd
    udd2 = -RHO * zd2 * ud1 - RHO * z2 * udd1 - K2 * zd3 + e2
    urd1, urd2 = udd1 - e1, udd2 - e2
    phi11 = z2 * z2 * urd1 + z2 * urd2 + z2 * zd2 * ur1
    phi21 = z2 * urd1 + urd2 + zd2 * ur1
    k = C + ca.fabs(z3) / RHO
    f1 = phi11 * th[0] + urd1 * th[1] - k * ca.sign(s1)
    f2 = phi21 * th[0] - k * ca.sign(s2)
    # B3 = [[z2 + L, z2 - L], [1, 1]] / R: τ = B3⁻¹ f
    det = 2 * L / R / R
    tau1 = (f1 / R - (z2 - L) / R * f2) / det
    tau2 = ((z2 + L) / R * f2 - f1 / R) / det
    thd = ca.vertcat(-(phi11 * s1 + phi21 * s2) / GAMMA[0], -(urd1 * s1) / GAMMA[1])
    return ca.vertcat(tau1, tau2), thd, ca.vertcat(e1, e2), ca.vertcat(s1, s2)


def _field(t, x, theta, w):
    Z, u, th, ew = x[0:3], x[3:5], x[5:7], x[7:9]
    tau, thd, ewd, s = _law(t, Z, u, th, ew)
    m0, I0 = theta[0], theta[1]
    z2, z3, u1 = Z[1], Z[2], u[0]
    M3 = ca.vertcat(ca.horzcat(I0 + m0 * z2 * z2, m0 * z2), ca.horzcat(m0 * z2, m0))
    C3u = ca.vertcat(m0 * u1 * z2 * z3 * u1, m0 * u1 * z3 * u1)
    B3tau = ca.vertcat(((z2 + L) * tau[0] + (z2 - L) * tau[1]) / R, (tau[0] + tau[1]) / R)
    rhs = B3tau - C3u - w
    det = M3[0, 0] * M3[1, 1] - M3[0, 1] * M3[1, 0]
    udot = ca.vertcat((M3[1, 1] * rhs[0] - M3[0, 1] * rhs[1]) / det,
                      (M3[0, 0] * rhs[1] - M3[1, 0] * rhs[0]) / det)
    Zdot = ca.vertcat(u1, z3 * u1, u[1])
    tt = ca.vertcat(th[0] - m0, th[1] - I0)
    V = (0.5 * ca.mtimes(s.T, ca.mtimes(M3, s)) + 0.5 * (z2 * z2 + z3 * z3 / RHO)
         + 0.5 * (GAMMA[0] * tt[0] ** 2 + GAMMA[1] * tt[1] ** 2))
    return ca.vertcat(Zdot, udot, thd, ewd), ca.vertcat(Z, u, tau, V)


def step_function() -> ca.Function:
    """One RK4 step (x, t, w, theta, h) → (x_next, y)."""
    x, t, h = ca.SX.sym("x", 9), ca.SX.sym("t"), ca.SX.sym("h")
    w, theta = ca.SX.sym("w", 2), ca.SX.sym("theta", 2)
    k1, y = _field(t, x, theta, w)
    k2 = _field(t + h / 2, x + h / 2 * k1, theta, w)[0]
    k3 = _field(t + h / 2, x + h / 2 * k2, theta, w)[0]
    k4 = _field(t + h, x + h * k3, theta, w)[0]
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("hand_step", [x, t, w, theta, h], ca.cse([x_next, y]),
                       ["x", "t", "w", "theta", "h"], ["x_next", "y"])


def compiled_chunk(K: int = 1000, cc: str = "cc") -> ca.Function:
    """K steps as one compiled function (x0, t 1×K, w 2×K, theta, h) → (xs, ys)."""
    step = step_function()
    acc = step.mapaccum("hand_acc", K)
    x0, t = ca.MX.sym("x", 9), ca.MX.sym("t", 1, K)
    w, th, h = ca.MX.sym("w", 2, K), ca.MX.sym("theta", 2), ca.MX.sym("h")
    f = ca.Function("hand_chunk", [x0, t, w, th, h], list(acc(x0, t, w, th, h)),
                    ["x", "t", "w", "theta", "h"], ["x_next", "y"])
    tmp = Path(tempfile.mkdtemp(prefix="hand_casadi_"))
    f.generate("hand_chunk.c", {"with_header": False})
    src = Path("hand_chunk.c")
    target = tmp / "hand_chunk.c"
    src.replace(target)
    lib = tmp / "hand_chunk.so"
    subprocess.run([cc, "-O3", "-shared", "-fPIC", str(target), "-o", str(lib), "-lm"],
                   check=True)
    return ca.external("hand_chunk", str(lib))


__all__ = ["compiled_chunk", "step_function"]
