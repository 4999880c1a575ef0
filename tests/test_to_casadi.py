"""sympy → CasADi: the Translator on small exact cases, and every bundled model's generated
functions against direct numeric evaluation of the derivation's sympy expressions."""

from __future__ import annotations

import zlib

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from conftest import GENERATED_MODELS as MODELS  # noqa: E402

from codegen.errors import GenerationError
from codegen.laws.paper import z_form
from codegen.symbolic.to_casadi import Translator
from codegen.tools.simulate import import_package

RTOL = 1e-10


@pytest.fixture(scope="session")
def package(shared_package):
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = import_package(shared_package(name))
        return cache[name]

    return get


# ---------------------------------------------------------------------------------------
# Translator on small exact cases
# ---------------------------------------------------------------------------------------

x, y = sp.symbols("x y", real=True)
X, Y = ca.SX.sym("x"), ca.SX.sym("y")
ANY = (-2.0, 2.0)
POS = (0.1, 3.0)

CASES = [
    ("sin_cos", sp.sin(x) * sp.cos(y) + sp.cos(x), ANY),
    ("tan_exp_log", sp.tan(x / 2) + sp.exp(y) - sp.log(x**2 + 1), ANY),
    ("hyperbolic", sp.tanh(x) + sp.sinh(y) * sp.cosh(x), ANY),
    ("inverse_trig", sp.asin(x / 3) + sp.acos(y / 3) + sp.atan(x * y), ANY),
    ("atan2", sp.atan2(y, x), ANY),
    ("abs", sp.Abs(x) + sp.Abs(x - y) * y, ANY),
    ("sign", sp.sign(x) * y + sp.sign(x - y), ANY),
    ("piecewise", sp.Piecewise((x**2, x < 0), (y, x <= 1), (x + y, True)), ANY),
    ("piecewise_and_or", sp.Piecewise((1, sp.And(x > 0, y >= 0)), (2, sp.Or(x < -1, y < -1)),
                                      (3, True)), ANY),
    ("max", sp.Max(x, y, sp.Rational(1, 2)), ANY),
    ("min", sp.Min(x, 2 * y) + sp.Min(x, -1), ANY),
    ("sat", sp.Max(-1, sp.Min(1, x / sp.Rational(1, 3))), ANY),
    ("integer_powers", x**3 - 2 * x**2 * y + y**5, ANY),
    ("negative_powers", x**-3 + y / x**2 + 1 / (x * y**2), POS),
    ("sqrt", sp.sqrt(x) + x ** sp.Rational(-1, 2) * y, POS),
    ("rational_powers", x ** sp.Rational(3, 2) + y ** sp.Rational(-3, 2)
     + x ** sp.Rational(1, 3), POS),
    ("symbolic_exponent", x**y, POS),
    ("constants", sp.pi * x + sp.E * y + sp.Rational(1, 3) + sp.Float(0.25) * x * y, ANY),
    ("nested", sp.sin(sp.cos(x) ** 2 + sp.Abs(y)) / (1 + x**2), ANY),
]


def _both(expr):
    f = ca.Function("f", [X, Y], [Translator({x: X, y: Y})(expr)])
    g = sp.lambdify((x, y), expr, "numpy")
    return f, g


@pytest.mark.parametrize("label, expr, box", CASES, ids=[c[0] for c in CASES])
def test_translator_matches_lambdify(label, expr, box):
    f, g = _both(expr)
    rng = np.random.default_rng(zlib.crc32(label.encode()))
    pts = [tuple(rng.uniform(*box, 2)) for _ in range(100)]
    if box == ANY:  # the edges of sign, Abs, Piecewise and Max/Min
        pts += [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0), (-1.0, 0.5), (0.5, 0.5),
                (1.0, -1.0), (-1.0, -1.0), (2.0, 1.0), (1.0 / 3.0, -0.25)]
    for a, b in pts:
        got = float(f(a, b))
        exp = float(g(a, b))
        assert abs(got - exp) <= 1e-13 * max(1.0, abs(exp)), (label, a, b, got, exp)


def test_sign_of_zero_and_piecewise_boundaries():
    f, _ = _both(sp.sign(x))
    assert float(f(0.0, 0.0)) == 0.0 and float(f(-3.0, 0)) == -1.0 and float(f(2.0, 0)) == 1.0
    pw, _ = _both(sp.Piecewise((10, x < 0), (20, x <= 1), (30, True)))
    assert [float(pw(a, 0.0)) for a in (-1e-300, 0.0, 1.0, 1.0 + 1e-15)] == [10, 20, 20, 30]


def test_translator_shares_subexpressions():
    tr = Translator({x: X, y: Y})
    e = sp.sin(x * y)
    assert tr(e) is tr(e)
    f = ca.Function("f", [X, Y], [tr(e**2 + 3 * e + sp.cos(e))])
    # one sin node in the algorithm: the memo keeps shared subexpressions shared
    alg = [f.instruction_id(k) for k in range(f.n_instructions())]
    assert alg.count(ca.OP_SIN) == 1


@pytest.mark.parametrize("expr, name", [(sp.gamma(x), "gamma"), (sp.zeta(x), "zeta"),
                                        (sp.sin(x) + sp.besselj(1, y), "besselj")])
def test_unsupported_expression_raises_naming_it(expr, name):
    with pytest.raises(GenerationError) as exc:
        Translator({x: X, y: Y})(expr)
    assert name in str(exc.value), str(exc.value)


def test_unknown_symbol_raises_naming_it():
    z = sp.Symbol("zz_unknown")
    with pytest.raises(GenerationError, match="zz_unknown"):
        Translator({x: X})(sp.sin(x) + z)


def test_piecewise_without_default_branch_raises():
    with pytest.raises(GenerationError, match="Piecewise"):
        Translator({x: X})(sp.Piecewise((x, x > 0)))


# ---------------------------------------------------------------------------------------
# every bundled model: generated functions vs lambdified sympy
# ---------------------------------------------------------------------------------------

def _sampler(d, meta, seed):
    """Random q inside the transform's domain (|domain factors| > 0.05), plus v, ξ, ξ̇, τ, d."""
    compile_ = _numeric(d, meta)
    dom = [compile_(sp.Matrix([e])) for e in d.domain]
    rng = np.random.default_rng(seed)
    n, m, r = len(d.q), len(d.v), d.spec.r

    def draw():
        for _ in range(10000):
            q = rng.uniform(-1.2, 1.2, n)
            if all(abs(f({"q": q})[0, 0]) > 0.05 for f in dom):
                return dict(q=q, v=rng.uniform(-1.0, 1.0, m), xi=rng.uniform(-1.0, 1.0, m),
                            xidot=rng.uniform(-1.0, 1.0, m), tau=rng.uniform(-1.0, 1.0, r),
                            d=rng.uniform(-0.2, 0.2, m))
        raise AssertionError(f"{d.spec.name}: no random point inside the domain {d.domain}")

    return draw


def _numeric(d, meta):
    """Numeric evaluation of a sympy matrix of the derivation: known constants, p and the true
    physical parameters substituted (matched by name with the package's metadata); returns
    ``compile(A) -> (point -> ndarray)``, lambdified once per matrix."""
    by_name = dict(zip(meta["p_names"], meta["p_default"], strict=True))
    by_name.update(dict(zip(meta["physical_names"], meta["theta_true"], strict=True)))
    slots = {}
    for key, syms in (("q", d.q), ("v", d.v), ("xi", d.xi), ("xidot", d.xidot)):
        for i, s in enumerate(syms):
            slots[s] = (key, i)

    def compile_(A):
        A = sp.Matrix(A)
        consts = {}
        for s in A.free_symbols - set(slots):
            if s.name not in by_name:
                raise AssertionError(f"{d.spec.name}: symbol {s} of {A} is neither a state "
                                     "nor a runtime parameter")
            consts[s] = by_name[s.name]
        A = A.subs(consts)
        args = sorted(A.free_symbols, key=lambda s: s.name)
        f = sp.lambdify(args, A, "numpy")

        def ev(pt):
            vals = [pt[slots[s][0]][slots[s][1]] for s in args]
            return np.array(f(*vals), dtype=float).reshape(A.shape)

        return ev

    return compile_


def _rel(a, b) -> float:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    assert a.size == b.size, (a.shape, b.shape)
    a, b = a.reshape(-1), b.reshape(-1)
    if not b.size:
        return 0.0
    return float(np.max(np.abs(a - b))) / max(float(np.max(np.abs(b))), 1e-12)


def _call(f, **kw):
    out = f.call({k: ca.DM(np.atleast_1d(np.asarray(v, dtype=float))) for k, v in kw.items()})
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("name", MODELS)
def test_functions_match_sympy(name, derived, package):
    d = derived(name)
    pkg = package(name)
    meta = pkg.metadata
    fn = pkg.functions
    p = np.array(meta["p_default"])
    theta = np.array(meta["theta_true"])
    draw = _sampler(d, meta, seed=11)
    compile_ = _numeric(d, meta)
    exact = {k: compile_(A) for k, A in (("Z", z_form(d).Z), ("u", d.T2.inv() * sp.Matrix(d.v)),
                                         ("M3", d.M3), ("C3", d.C3), ("G3", d.G3),
                                         ("B3", d.B3), ("N", d.N), ("Phi", d.Phi))}
    for _ in range(50):
        pt = draw()
        q, v = pt["q"], pt["v"]
        checks = {
            "Z": (_call(fn["Z"], q=q, p=p)["Z"], exact["Z"](pt)),
            "u": (_call(fn["u"], q=q, v=v, p=p)["u"], exact["u"](pt)),
            "M3": (_call(fn["M3"], q=q, theta=theta, p=p)["M3"], exact["M3"](pt)),
            "C3": (_call(fn["C3"], q=q, v=v, theta=theta, p=p)["C3"], exact["C3"](pt)),
            "G3": (_call(fn["G3"], q=q, theta=theta, p=p)["G3"], exact["G3"](pt)),
            "B3": (_call(fn["B3"], q=q, p=p)["B3"], exact["B3"](pt)),
            "N": (_call(fn["N"], q=q, v=v, theta=theta, p=p)["N"], exact["N"](pt)),
            "Phi": (_call(fn["Phi"], q=q, v=v, xi=pt["xi"], xidot=pt["xidot"], p=p)["Phi"],
                    exact["Phi"](pt)),
        }
        for key, (got, exp) in checks.items():
            assert got.shape == exp.shape or got.size == exp.size, (key, got.shape, exp.shape)
            err = _rel(got, exp)
            assert err <= RTOL, (f"{name}: {key} at q={q}, v={v}: generated {got.ravel()} vs "
                                 f"sympy {exp.ravel()} (relative error {err:.3g})")


@pytest.mark.parametrize("name", MODELS)
def test_plant_is_the_reduced_dynamics(name, derived, package):
    """plant: q̇ = S v and M1 v̇ + C1 v + G1 + d = B1 τ (known constants, true θ)."""
    d = derived(name)
    pkg = package(name)
    meta = pkg.metadata
    p = np.array(meta["p_default"])
    theta = np.array(meta["theta_true"])
    draw = _sampler(d, meta, seed=12)
    compile_ = _numeric(d, meta)
    mats = [compile_(A) for A in (d.S, d.M1, d.C1, d.G1, d.B1)]
    f = pkg.functions["plant"]
    assert f.name_in() == ["q", "v", "tau", "d", "theta", "p"]
    assert f.name_out() == ["qdot", "vdot"]
    for _ in range(50):
        pt = draw()
        out = _call(f, q=pt["q"], v=pt["v"], tau=pt["tau"], d=pt["d"], theta=theta, p=p)
        qdot, vdot = out["qdot"].ravel(), out["vdot"].ravel()
        S, M1, C1, G1, B1 = (ev(pt) for ev in mats)
        assert _rel(qdot, S @ pt["v"]) <= RTOL, (name, pt)
        lhs = M1 @ vdot + C1 @ pt["v"] + G1.ravel() + pt["d"]
        rhs = B1 @ pt["tau"]
        scale = max(np.abs(M1 @ vdot).max(), np.abs(C1 @ pt["v"]).max(), np.abs(G1).max(),
                    np.abs(rhs).max(), 1e-12)
        assert np.abs(lhs - rhs).max() <= RTOL * scale, (name, pt, lhs, rhs)


@pytest.mark.parametrize("name", MODELS)
def test_N_is_skew_symmetric(name, derived, package):
    """Property 2.5 (NOTES item 7): Ṁ3 − 2C3 skew, through the compiled function N."""
    d = derived(name)
    pkg = package(name)
    meta = pkg.metadata
    p = np.array(meta["p_default"])
    theta = np.array(meta["theta_true"])
    draw = _sampler(d, meta, seed=13)
    K = 1000
    pts = [draw() for _ in range(K)]
    Q = np.array([pt["q"] for pt in pts]).T
    V = np.array([pt["v"] for pt in pts]).T
    f = pkg.functions["N"]
    assert f.name_in() == ["q", "v", "theta", "p"]
    Ns = np.array(f.map(K)(Q, V, np.tile(theta[:, None], K), np.tile(p[:, None], K)))
    m = len(d.v)
    assert Ns.shape == (m, m * K)
    for k in range(K):
        N = Ns[:, k * m:(k + 1) * m]
        assert np.all(np.isfinite(N)), (name, pts[k])
        err = np.linalg.norm(N + N.T) / (1 + np.linalg.norm(N))
        assert err <= 1e-9, (f"{name}: N + N^T = {N + N.T} at q={pts[k]['q']}, "
                             f"v={pts[k]['v']}")


@pytest.mark.parametrize("name", MODELS)
def test_N_is_Mdot3_minus_2C3(name, derived, package):
    """N = Ṁ3 − 2C3 with Ṁ3 = Σ ∂M3/∂q_i q̇_i, q̇ = S v (central differences of M3)."""
    d = derived(name)
    pkg = package(name)
    meta = pkg.metadata
    fn = pkg.functions
    p = np.array(meta["p_default"])
    theta = np.array(meta["theta_true"])
    draw = _sampler(d, meta, seed=14)
    for _ in range(20):
        pt = draw()
        q, v = pt["q"], pt["v"]
        qdot = np.array(fn["plant"](q, v, np.zeros(d.spec.r), np.zeros(len(v)), theta,
                                    p)[0]).ravel()
        h = 1e-6
        Mdot = (np.array(fn["M3"](q + h * qdot, theta, p))
                - np.array(fn["M3"](q - h * qdot, theta, p))) / (2 * h)
        N = np.array(fn["N"](q, v, theta, p))
        C3 = np.array(fn["C3"](q, v, theta, p))
        scale = 1 + np.abs(Mdot).max() + np.abs(C3).max()
        assert np.abs(N - (Mdot - 2 * C3)).max() <= 1e-6 * scale, (name, q, v)


@pytest.mark.parametrize("name", MODELS)
def test_controller_and_fused_step_agree(name, derived, package):
    """The fused ``step`` is τ of ``controller`` plus one Euler step of θ̂ and e_w."""
    d = derived(name)
    pkg = package(name)
    meta = pkg.metadata
    p = np.array(meta["p_default"])
    draw = _sampler(d, meta, seed=15)
    rng = np.random.default_rng(15)
    fc, fs = pkg.functions["controller"], pkg.functions["step"]
    pt_ = len(meta["theta_names"])
    for _ in range(50):
        pt = draw()
        t, dt = rng.uniform(0, 10), 1e-3
        th = np.array(meta["theta_hat0"]) * rng.uniform(0.5, 1.5, pt_)
        ew = rng.uniform(-0.2, 0.2, len(d.v))
        c = _call(fc, t=t, q=pt["q"], v=pt["v"], theta_hat=th, e_w=ew, p=p)
        s = _call(fs, t=t, q=pt["q"], v=pt["v"], theta_hat=th, e_w=ew, p=p, dt=dt)
        for k in ("tau", "s", "u_d", "theta_hat_dot", "e_w_dot"):
            assert np.all(np.isfinite(c[k])), (name, k, pt)
        assert _rel(s["tau"], c["tau"]) <= RTOL
        assert _rel(s["theta_hat_next"], th + dt * c["theta_hat_dot"].ravel()) <= RTOL
        assert _rel(s["e_w_next"], ew + dt * c["e_w_dot"].ravel()) <= RTOL
