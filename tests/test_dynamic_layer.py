"""The dynamic layer (codegen.laws.dynamic) with a kinematic law plugged in (issue 25 §2).

A kinematic law supplies u_d and its gains; e_u, u_r, s, u̇_d, the sliding term, B3⁺, the
adaptation, τ (31) and V (40) are the layer's. Checked here with u_d = 0 on the unicycle
against (24)-(33) typed in with numpy (nothing from codegen on the expected side)."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import codegen
from codegen.errors import SpecError
from codegen.laws.dynamic import Kinematic, KinematicPart, dynamic_law
from codegen.laws.dynamic_program import design_from
from codegen.numeric.functions import build_casadi
from codegen.spec.names import Gain


def _zero_ud(inp):
    return KinematicPart(ud=sp.zeros(len(inp.derivation.v), 1))


def _lead(_d, _zf, add):
    return {"kx": add(Gain("kx", positive=True), 2.0)}


def _trail(_d, _zf, add):
    return {"ky": add(Gain("ky", positive=True), 3.0)}


ZERO = Kinematic(name="zero", ud=_zero_ud, leading=_lead, trailing=_trail)


@pytest.fixture(scope="module")
def zero_law(derived):
    des = design_from(dynamic_law(derived("unicycle"), ZERO))
    return des, build_casadi(des, "zero").functions["controller"]


def test_kinematic_gains_take_their_places_in_p(zero_law):
    des, _ = zero_law
    assert des.kind == "zero"
    assert des.parameter_names == (
        "R", "L", "kx", "rho_1_1", "c", "Lambda_1_1", "Lambda_1_2", "Lambda_2_1",
        "Lambda_2_2", "Gamma_1", "Gamma_2", "phi", "sigma", "sliding_scale", "adapt_scale",
        "ky", "goal_x", "goal_y", "goal_theta", "track_k1", "track_a", "track_eps")
    assert des.defaults[2] == 2.0 and des.defaults[15] == 3.0
    assert des.detail.gains.kinematic == {"kx": des.parameters[2].symbol,
                                         "ky": des.parameters[15].symbol}


def _by_hand(t, q, v, th, ew, g):
    """(24)-(27), (31), (33) with u_d = 0 for the unicycle (57)-(58), Ψ = I (ρ = 1)."""
    x, y, a = q
    z2, z3 = x * np.sin(a) - y * np.cos(a), x * np.cos(a) + y * np.sin(a)
    u = np.array([v[1], v[0] - v[1] * z2])
    Lam = np.array([[g["Lambda_1_1"], g["Lambda_1_2"]], [g["Lambda_2_1"], g["Lambda_2_2"]]])
    s = u + Lam @ ew                      # e_u = u − 0, s = e_u + Λ e_w
    ur1 = (-Lam @ ew)[0]                  # u_r = u_d − Λ e_w
    urd1, urd2 = -Lam @ u                 # u̇_r = u̇_d − Λ e_u
    zd2 = z3 * u[0]
    Phi = np.array([[z2**2 * urd1 + z2 * urd2 + z2 * zd2 * ur1, urd1],
                    [z2 * urd1 + urd2 + zd2 * ur1, 0.0]])
    B3 = np.array([[z2 + g["L"], z2 - g["L"]], [1.0, 1.0]]) / g["R"]
    sliding = (g["c"] + abs(z3) / g["rho_1_1"]) * np.sign(s)
    tau = np.linalg.solve(B3, Phi @ th - sliding)
    th_dot = -np.array([1 / g["Gamma_1"], 1 / g["Gamma_2"]]) * (Phi.T @ s)
    return tau, s, np.zeros(2), th_dot, u


def test_layer_with_zero_ud_agrees_with_the_equations_by_hand(zero_law):
    des, f = zero_law
    names, p = list(des.parameter_names), np.array(des.defaults)
    g = dict(zip(names, p, strict=True))
    rng = np.random.default_rng(3)
    for _ in range(30):
        t = rng.uniform(0, 5)
        q, v = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 2)
        th, ew = rng.uniform(0.3, 2, 2), rng.uniform(-0.5, 0.5, 2)
        got = [np.array(x).ravel() for x in f(t, q, v, th, ew, p)]
        for a, b in zip(got, _by_hand(t, q, v, th, ew, g), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)


def test_a_kinematic_gain_named_like_a_known_constant_is_refused(derived):
    d = derived("unicycle")

    def clash(_d, _zf, add):
        return {"R": add(Gain("R", positive=True), 1.0)}

    with pytest.raises(SpecError) as exc:
        design_from(dynamic_law(d, Kinematic(name="clash", ud=_zero_ud, leading=clash)))
    assert str(exc.value) == (
        f"{d.spec.source}: controller.law: the runtime parameters p have two entries 'R' "
        "(a known constant named like a gain of the law 'clash'); rename it")


def test_paper_and_homogeneous_are_the_layer_with_their_kinematic_law(derived):
    """Both bundled laws are the layer around their u_d: same pieces after u_d."""
    from codegen.laws.homogeneous import homogeneous_kinematic
    from codegen.laws.paper import PAPER, control_law

    d = derived("unicycle")
    paper = control_law(d)
    assert paper.kinematic is PAPER
    hom = dynamic_law(d, homogeneous_kinematic())
    assert hom.kinematic.name == "homogeneous" and not hom.kinematic.smooth_at_target
    assert hom.Bplus == paper.Bplus and hom.V2 == paper.V2
    assert hom.gains.names[:len(paper.gains.names)] == paper.gains.names
    assert codegen.laws.load_law("homogeneous").design(d, None).kind == "homogeneous"


def test_monitored_outputs_are_read_from_the_catalogue_by_python_and_c(tmp_path, derived):
    """MONITORED is declared once (numeric/catalogue.py): the generated C struct and step,
    and the Python controller, follow the step's ports after ``status``."""
    import importlib
    import json
    import re

    from codegen.backends.c import monitored_ports
    from codegen.numeric.catalogue import MONITORED
    from codegen.pipeline import BuildOptions, GenerateConfig, generate
    from codegen.tools.simulate import import_package

    g = generate(derived("unicycle"), GenerateConfig(out=tmp_path,
                                                     build=BuildOptions(compile=False)))
    meta = json.loads((g.path / "metadata.json").read_text())
    assert monitored_ports(meta) == [("Z", 3), ("u_d", 2), ("s", 2), ("V2", 1),
                                     ("saturated", 1)]
    assert [k for k, _ in monitored_ports(meta)] == list(MONITORED)
    h = (g.path / "unicycle_controller.h").read_text()
    struct = h[h.index("p_checked_ok;"):h.index("} unicycle_controller_t;")]
    assert re.findall(r"unicycle_real (\w+)(?:\[(\d+)\])?;", struct) == [
        ("Z", "3"), ("u_d", "2"), ("s", "2"), ("V2", ""), ("saturated", "")]
    c = (g.path / "unicycle_controller.c").read_text()
    assert "unicycle_real mon_Z[3], mon_u_d[2], mon_s[2], mon_V2, mon_saturated;" in c
    for k, size in monitored_ports(meta):
        copy = (f"for (i = 0; i < {size}; ++i) c->{k}[i] = mon_{k}[i];" if size > 1
                else f"c->{k} = mon_{k};")
        assert copy in c
    pkg = import_package(g.path)
    ctl = importlib.import_module(f"{pkg.__name__}._controller")
    assert ctl.MONITORED == MONITORED
