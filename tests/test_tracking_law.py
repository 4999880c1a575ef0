"""The tracking law (codegen.laws.tracking) through the package's ``step_ref``: u_d and τ
against an independent numpy evaluation of the formulas, and b = 1 inside ε/2."""

from __future__ import annotations

import math

import numpy as np
import pytest

from codegen.laws.registry import known_laws, load_law
from codegen.laws.tracking.law import chain_gains
from codegen.tools.simulate import import_package


def test_registered_and_gains():
    assert "tracking" in known_laws()
    assert load_law("tracking").name == "tracking"
    assert chain_gains(3, 2) == (8, 12, 6)  # (λ + 2)³ = λ³ + 6λ² + 12λ + 8


def _X(name, q, p):
    """T1(q) of the bundled unicycle and car, written out (goal 0: q is the frame)."""
    if name == "unicycle":
        x, y, th = q
        return np.array([th, x * math.sin(th) - y * math.cos(th),
                         x * math.cos(th) + y * math.sin(th)])
    x, y, th, ph = q
    ell = p["l"]
    return np.array([x, y, math.tan(th), math.tan(ph) / (ell * math.cos(th) ** 3)])


def _u(name, q, v, p):
    """u = T2⁻¹ v of the bundled unicycle and car, written out."""
    if name == "unicycle":
        x, y, th = q
        return np.array([v[1], v[0] + (-x * math.sin(th) + y * math.cos(th)) * v[1]])
    x, y, th, ph = q
    ell = p["l"]
    return np.array([math.cos(th) * v[0],
                     3 * math.sin(ph) ** 2 * math.sin(th)
                     / (ell**2 * math.cos(ph) ** 2 * math.cos(th) ** 4) * v[0]
                     + v[1] / (ell * math.cos(ph) ** 2 * math.cos(th) ** 3)])


def _ut_and_rate(X, u, xr, wr, dwr, k1, a):
    """u_t and u̇_t for one chain X[1:] (the module docstring's formulas, by hand)."""
    e = X - xr
    L = len(X) - 1
    ks = [math.comb(L, i) * a ** (L - i) for i in range(L)]
    ut = np.array([wr[0] - k1 * e[0], 0.0])
    rate = np.array([dwr[0] - k1 * (u[0] - wr[0]), 0.0])
    fb, dfb = 0.0, 0.0
    for i in range(L):
        odd = (L - 1 - i) % 2 == 1
        f = wr[0] if odd else abs(wr[0])
        df = dwr[0] if odd else math.copysign(1.0, wr[0]) * dwr[0]
        idx = 1 + i
        de = (u[0] * X[idx + 1] - wr[0] * xr[idx + 1]) if i < L - 1 else u[1] - wr[1]
        fb += ks[i] * f * e[idx]
        dfb += ks[i] * (df * e[idx] + f * de)
    ut[1] = wr[1] - fb
    rate[1] = dwr[1] - dfb
    return ut, rate


def _state(pkg, rng):
    ns = {s: rng.uniform(-0.2, 0.2, np.asarray(pkg.metadata["state_layout"]["x"][i]
                                               ["initial"]).size)
          for i, s in ((2, "theta_hat"), (3, "e_w"))}
    ns["theta_hat"] = ns["theta_hat"] + 1.0
    return ns


@pytest.mark.parametrize("name", ["unicycle", "car"])
def test_step_ref_agrees_with_numpy(name, shared_package):
    pkg = import_package(shared_package(name))
    f = pkg.functions
    pn = list(pkg.metadata["p_names"])
    pv = pkg.params()
    P = dict(zip(pn, pv, strict=True))
    k1, a = P["track_k1"], P["track_a"]
    n, m = pkg.N_Q, pkg.N_V
    rng = np.random.default_rng(7)
    for _ in range(4):
        q = rng.uniform(-0.4, 0.4, n)
        v = rng.uniform(-0.5, 0.5, m)
        xr = rng.uniform(-0.5, 0.5, n) + 0.5  # ‖(X_r, w_r)‖ > ε: b = 0, u_d = u_t
        wr = rng.uniform(0.2, 0.6, m) * rng.choice([-1.0, 1.0], m)
        dwr = rng.uniform(-0.3, 0.3, m)
        st = _state(pkg, rng)
        out = f["step_ref"](t=0.3, q=q, v=v, p=pv, dt=1e-3, x_ref=xr, u_ref=wr, du_ref=dwr,
                            **st)
        assert float(out["status"]) == 0
        X, u = _X(name, q, P), _u(name, q, v, P)
        ut, ut_dot = _ut_and_rate(X, u, xr, wr, dwr, k1, a)
        np.testing.assert_allclose(np.ravel(out["u_d"]), ut, rtol=1e-12, atol=1e-12)
        # τ (31) from u_d, u̇_d by hand: u_r = u_d − Λe_w, s = e_u + Λe_w, Φ, Y0, B3 of the model
        Lam = np.array([[P[f"Lambda_{i + 1}_{j + 1}"] for j in range(m)] for i in range(m)])
        ew = st["e_w"]
        e_u = u - ut
        ur, ur_dot, s = ut - Lam @ ew, ut_dot - Lam @ e_u, e_u + Lam @ ew
        np.testing.assert_allclose(np.ravel(out["s"]), s, rtol=1e-12, atol=1e-12)
        Phi = np.asarray(f["Phi"](q=q, v=v, xi=ur, xidot=ur_dot, p=pv)["Phi"])
        Y0 = np.ravel(f["Y0"](q=q, v=v, xi=ur, xidot=ur_dot, p=pv)["Y0"])
        B3 = np.asarray(f["B3"](q=q, p=pv)["B3"])
        Z = np.ravel(out["Z"])
        rho = [P[k] for k in pn if k.startswith("rho_1_")]
        gain = P["c"] + abs(Z[-1]) / np.prod(rho)
        sliding = P["sliding_scale"] * gain * np.sign(s)
        tau = B3.T @ np.linalg.solve(B3 @ B3.T, Phi @ st["theta_hat"] + Y0 - sliding)
        np.testing.assert_allclose(np.ravel(out["tau"]), tau, rtol=1e-9, atol=1e-9)


def test_step_ref_at_rest_is_the_step(shared_package):
    """Reference at rest at the origin: b = 1 exactly, so step_ref is the spec's step. Equal
    to 1e-12 relative, not bit for bit: the blend (1 − b) u_t + b u_stab orders the sums of
    u_d and u̇_d differently."""
    pkg = import_package(shared_package("unicycle"))
    f, pv = pkg.functions, pkg.params()
    rng = np.random.default_rng(3)
    zero = np.zeros(pkg.N_V)
    for _ in range(3):
        q, v = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 2)
        st = _state(pkg, rng)
        a = f["step"](t=1.1, q=q, v=v, p=pv, dt=1e-3, **st)
        b = f["step_ref"](t=1.1, q=q, v=v, p=pv, dt=1e-3, x_ref=np.zeros(3), u_ref=zero,
                          du_ref=zero, **st)
        for k in ("tau", "theta_hat_next", "e_w_next", "u_d", "s"):
            np.testing.assert_allclose(np.ravel(b[k]), np.ravel(a[k]), rtol=1e-12,
                                       atol=1e-12, err_msg=k)


def test_step_ref_refuses_a_non_finite_reference(shared_package):
    pkg = import_package(shared_package("unicycle"))
    out = pkg.functions["step_ref"](t=0, q=np.zeros(3), v=np.zeros(2), p=pkg.params(), dt=1e-3,
                                    theta_hat=pkg.THETA_HAT0, e_w=np.zeros(2),
                                    x_ref=[0, np.nan, 0], u_ref=[0, 0], du_ref=[0, 0])
    assert float(out["status"]) == pkg.STEP_BAD_INPUT
    assert pkg.metadata["p_names"][-3:] == ["track_k1", "track_a", "track_eps"]
    assert "step_ref" in pkg.metadata["functions"]
