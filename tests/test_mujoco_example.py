"""examples/mujoco_unicycle.py: the generated unicycle controller drives a MuJoCo
differential-drive robot (contacts, soft friction, gravity) close to the ideal model.

Measured on the development machine (mujoco 4.2.0, dt = 1 ms, 10 s from (0.5, 0.5, 0.3)
toward the origin, the paper's law): position error 0.707 -> 0.286 m, ||q|| 0.768 ->
0.315, V 2.947 -> 2.556, side slip RMS 1.3e-4 m/s and max 5.9e-4 m/s (max forward speed
0.50 m/s), max |tau| 0.128 N m, largest distance to the ideal ``simulate`` trajectory
8e-4, ||q(T)|| 0.3148 (MuJoCo) vs 0.3146 (ideal); about 0.3 s of stepping. The bounds
below leave a margin of 5x or more on each.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # a MuJoCo simulation

mujoco = pytest.importorskip("mujoco")

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "mujoco_unicycle.py"
START = (0.5, 0.5, 0.3)
#: the circle's steady tracking error bound (m); see test_tracks_a_circle
STEADY_CIRCLE = 0.03


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("mujoco_unicycle_example", EXAMPLE)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def package_dir(shared_package):
    """The directory holding the generated ``unicycle/`` (the session's shared package)."""
    return shared_package("unicycle").parent


@pytest.fixture(scope="module", autouse=True)
def _private_import_state():
    """The example imports ``unicycle`` by name via sys.path: undo that afterwards."""
    path, before = list(sys.path), set(sys.modules)
    yield
    sys.path[:] = path
    for key in set(sys.modules) - before:
        if key == "unicycle" or key.startswith("unicycle."):
            del sys.modules[key]


@pytest.fixture(scope="module")
def result(example, package_dir):
    return example.run(package_dir, "unicycle", goal=(0.0, 0.0, 0.0), start=START, T=10.0,
                       dt=0.001)


def test_robot_matches_the_spec_mass_and_inertia(result):
    assert result["mass"] == pytest.approx(1.0, abs=1e-9)
    assert result["yaw_inertia"] == pytest.approx(1.0, abs=1e-9)
    # the wheels' spin inertia is 1 % of what the motors move
    assert result["mass_effective"] == pytest.approx(1.01, abs=1e-9)
    assert result["yaw_inertia_effective"] == pytest.approx(1.01, abs=1e-9)


def test_actuator_signs_follow_the_spec(example):
    """Open loop, 0.5 s: tau1 = tau2 > 0 drives forward, tau1 > tau2 turns left (yaw +),
    like the ideal model with m = I = 1.01: x = 0.2475 m, theta = 0.2475 rad (measured
    0.2482 and 0.2481)."""
    for tau, k in (((0.1, 0.1), 0), ((0.1, -0.1), 2)):
        model = mujoco.MjModel.from_xml_string(example.mjcf((0.0, 0.0, 0.0)))
        data = mujoco.MjData(model)
        for _ in range(200):  # contacts settle
            mujoco.mj_step(model, data)
        for _ in range(500):
            data.ctrl[:] = tau
            mujoco.mj_step(model, data)
        w, _, _, z = data.qpos[3:7]
        pose = np.array([data.qpos[0], data.qpos[1], 2 * math.atan2(z, w)])
        expected = np.zeros(3)
        expected[k] = 0.5 * (2 * 0.1 / 0.1 / 1.01) * 0.5**2
        np.testing.assert_allclose(pose, expected, atol=0.01)


def test_stays_finite_and_approaches_the_goal(result):
    assert result["finite"]
    assert np.all(np.isfinite(result["tau"]))
    # measured: 0.707 -> 0.286 m (ratio 0.40), ||q|| 0.768 -> 0.315 (0.41), V -0.39
    assert result["pos_errT"] < 0.6 * result["pos_err0"]
    assert result["znormT"] < 0.6 * result["znorm0"]
    assert result["V0"] is not None and result["VT"] < result["V0"] - 0.1
    assert abs(result["head_errT"]) < 0.3  # measured 0.13
    assert 0.05 < result["tau_max"] < 0.5  # measured 0.128


def test_side_slip_is_small(result):
    """The ideal model has none; friction 1 and 5 N on each wheel keep it at creep level."""
    assert result["slip_max"] > 0  # a real contact simulation, not the ideal model
    assert result["slip_rms"] < 1e-3  # measured 1.3e-4 m/s
    assert result["slip_max"] < 5e-3  # measured 5.9e-4 m/s
    assert result["slip_rms"] < 0.01 * result["v1_max"]  # v1 reaches 0.50 m/s


def test_agrees_loosely_with_the_ideal_model(result):
    ideal = result["ideal"]
    assert ideal["q"].shape == result["q"].shape
    np.testing.assert_allclose(ideal["q"][0], START)
    assert result["deviation_max"] < 0.02  # measured 8e-4
    assert abs(result["znormT"] - result["ideal_znormT"]) < 0.01  # measured 2e-4


def test_script_prints_one_line_per_run(example, package_dir, capsys, tmp_path):
    fig = tmp_path / "fig.png"
    args = ["--package", str(package_dir), "--T", "1", "--tau-limit", "0.5", "--figure",
            str(fig), "--start", "0.5,0.5,0.3", "--goal", "0,0,0"]
    assert example.main(args) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("MuJoCo robot: mass 1.000000 kg")
    assert out[1].startswith("unicycle (paper kinematic law): |pos err| 0.707 ->")
    assert "ideal ||q(T) - goal||" in out[1] and "clipped to 0.5 on 0 steps" in out[1]
    if importlib.util.find_spec("matplotlib") is not None:
        assert fig.stat().st_size > 0


def test_goal_pose(example, package_dir, result):
    """With a goal g, the run from g∘START must be the origin run moved by g (the robot and
    the floor are invariant under planar motions)."""
    goal = (2.0, -1.0, 0.5)
    start = tuple(example.from_goal_frame(np.array(START), goal))
    r = example.run(package_dir, goal=goal, start=start, T=10.0)
    assert r["pos_errT"] == pytest.approx(result["pos_errT"], abs=0.01)
    assert r["head_errT"] == pytest.approx(result["head_errT"], abs=0.01)
    assert r["deviation_max"] < 0.02


@pytest.fixture(scope="module")
def hom_dir(example, tmp_path_factory):
    """The unicycle with law = "homogeneous", generated by the example's helper."""
    out = tmp_path_factory.mktemp("mujoco_hom")
    assert example.generate_package(out, "unicycle", "homogeneous") == "unicycle_hom"
    return out


def test_homogeneous_law_parks_the_robot_at_a_goal(example, package_dir, hom_dir):
    """From rest at 0 to (1, -0.5, 0.5) in 10 s. Measured: homogeneous law position error
    1.118 -> 0.023 m, ||q - goal|| 1.225 -> 0.056, side slip max 1.3e-2 m/s (v1 up to
    0.97 m/s), gap to the ideal model 8e-3; the paper law ends at ||q - goal|| 0.59."""
    goal, start = (1.0, -0.5, 0.5), (0.0, 0.0, 0.0)
    hom = example.run(hom_dir, "unicycle_hom", goal=goal, start=start, T=10.0)
    paper = example.run(package_dir, "unicycle", goal=goal, start=start, T=10.0,
                        ideal=False)
    assert hom["finite"] and paper["finite"]
    assert hom["pos_errT"] < 0.1 and hom["znormT"] < 0.2
    assert hom["znormT"] < 0.25 * paper["znormT"]
    assert 0 < hom["slip_max"] < 0.05
    assert hom["deviation_max"] < 0.05


# --------------------------------------------------------------------------------------
# issue 26 §4: the planner and tracking on the physics engine; issue 28: any differential
# drive package. Measured on the development machine (mujoco 4.2.0, dt = 1 ms):
# - plan to (2, -1, 0.5) from rest at 0 with the example's PLAN_LIMITS variant
#   (``[limits] v2 = 0.5``), 12 s: ||q - goal|| 2.291 -> 0.0036, position error 0.0019 m,
#   side slip max 2.05e-3 rms 8.9e-4 m/s, lateral acceleration max 0.186 m/s^2 (plan
#   0.185, limit 4.905), max |tau| 0.289 N m, distance to the plan max 0.0091 m;
# - circle r = 2 m at 0.5 m/s from 0.5 m off, 30 s: steady error (last 10 s) 0.0062 m.


@pytest.fixture(scope="module")
def plan_dir(example, tmp_path_factory):
    out = tmp_path_factory.mktemp("mujoco_plan")
    assert example.generate_package(out, "unicycle", limits=example.PLAN_LIMITS) == \
        "unicycle_lim"
    return out


def test_plan_reaches_the_far_goal_without_sliding(example, plan_dir):
    goal = (2.0, -1.0, 0.5)
    r = example.run(plan_dir, "unicycle_lim", goal=goal, start=(0.0, 0.0, 0.0), T=12.0,
                    plan=True, ideal=False)
    assert r["mode"] == "plan" and r["finite"]
    assert r["duration"] == pytest.approx(10.544, abs=0.01)  # measured 10.5438
    assert r["pos_err0"] == pytest.approx(math.hypot(2, 1), abs=1e-6)
    assert r["pos_errT"] < 0.02  # measured 0.0019 m
    assert abs(r["head_errT"]) < 0.02  # measured 0.0031 rad
    assert r["slip_max"] < 0.01  # measured 2.05e-3 m/s (the default plan: 0.19)
    assert r["track_err_max"] < 0.05  # measured 0.0091 m
    assert r["lat_acc_limit"] == pytest.approx(4.905)
    assert r["lat_acc_max"] < 0.5 and r["ref_lat_acc_max"] < 0.5  # v2 <= 0.5, |v1| <= 1
    assert r["tau_max"] < 0.49  # below what friction carries (mu m g / 2 * R); 0.289


def test_tracks_a_circle(example, package_dir):
    """circle:r=2,v=0.5 from 0.5 m off (start (0, -0.5, 0)), 30 s; steady = the last
    10 s. Measured: steady error 0.0062 m (bound 0.03), side slip max 2.4e-3 m/s."""
    r = example.run(package_dir, "unicycle", start=(0.0, -0.5, 0.0), T=30.0,
                    track="circle:r=2,v=0.5", ideal=False)
    assert r["mode"] == "circle:r=2,v=0.5" and r["finite"]
    assert r["track_err"][0] == pytest.approx(0.5, abs=1e-6)
    assert r["track_err_steady"] < STEADY_CIRCLE
    assert r["slip_max"] < 0.01
    # on the circle v1 w = v^2 / r = 0.125 m/s^2
    assert r["ref_lat_acc_max"] == pytest.approx(0.125, rel=1e-6)


def test_variant_drive_follows_its_own_constants(example, tmp_path):
    """A unicycle spec with R = 0.05 m, L = 0.5 m (named unicycle_small): the MuJoCo robot
    takes them from the package, and the run toward the origin behaves like the ideal
    model of that package."""
    from codegen.spec.variant import spec_text

    text = spec_text("unicycle").replace('name = "unicycle"', 'name = "unicycle_small"')
    text = text.replace("R = 0.1\n", "R = 0.05\n").replace("L = 1.0\n", "L = 0.5\n")
    spec = tmp_path / "unicycle_small.toml"
    spec.write_text(text)
    import subprocess

    subprocess.run([sys.executable, str(EXAMPLE.parents[1] / "cli.py"), "generate",
                    str(spec), "--out", str(tmp_path), "--quiet"], check=True,
                   stdout=subprocess.DEVNULL)
    r = example.run(tmp_path, "unicycle_small", start=START, T=3.0)
    assert r["robot"][1:5] == (0.05, 0.5, 1.0, 1.0)
    assert r["mass"] == pytest.approx(1.0, abs=1e-9)
    assert r["yaw_inertia"] == pytest.approx(1.0, abs=1e-9)
    model = mujoco.MjModel.from_xml_string(example.mjcf(robot=r["robot"]))
    right = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "wheel_right")
    np.testing.assert_allclose(model.body_pos[right], [0.0, -0.5, 0.0])
    wheel = model.geom_bodyid == right
    assert np.all(np.isclose(model.geom_size[wheel, 0], 0.05))
    assert r["finite"] and r["deviation_max"] < 0.02


class _Fake:
    """What robot_of reads of a package, for the refusals."""

    def __init__(self, n_q=3, n_v=2, n_tau=2, planar=True, known=None):
        self.N_Q, self.N_V, self.N_TAU = n_q, n_v, n_tau
        self.metadata = {"name": "fake", "coordinates": ["x", "y", "theta"][:n_q],
                         "planar": {"positions": [["x", "y"]], "headings": ["theta"]}
                         if planar else None,
                         "known": {"R": 0.1, "L": 1.0} if known is None else known}


@pytest.mark.parametrize("fake, message", [
    (_Fake(planar=False), "fake: not a differential drive for this example: no pose "
     "(x, y, heading) in [coordinates] position and headings"),
    (_Fake(n_tau=3), "fake: not a differential drive for this example: needs q = (x, y, "
     "heading), two velocities and two wheel torques, got sizes 3, 2, 3"),
    (_Fake(known={"L": 1.0}), "fake: not a differential drive for this example: no known "
     "constant for the wheel radius ([parameters.known] R or r or wheel_radius or radius; "
     "it has L)"),
    (_Fake(known={"R": 0.1}), "fake: not a differential drive for this example: no known "
     "constant for the half axle ([parameters.known] L or b or half_axle or half_track; "
     "it has R)"),
])
def test_refuses_what_is_not_a_differential_drive(example, fake, message):
    with pytest.raises(ValueError) as exc:
        example.robot_of(fake)
    assert str(exc.value) == message


def test_script_plan_and_track_flags(example, package_dir, capsys):
    args = ["--package", str(package_dir), "--T", "0.5", "--plan", "--goal", "2,-1,0.5"]
    assert example.main(args) == 0
    line = capsys.readouterr().out.splitlines()[1]
    assert line.startswith("unicycle (paper kinematic law, plan): |pos err| 2.236 ->")
    assert "lateral acceleration max" in line and "(limit 4.905)" in line
    assert "plan: asked lateral acceleration max" in line and "(duration 8.827 s)" in line
    args = ["--package", str(package_dir), "--T", "0.5", "--track", "circle:r=2,v=0.5"]
    assert example.main(args) == 0
    assert "reference: asked lateral acceleration max 0.125 m/s^2" in \
        capsys.readouterr().out
    assert example.main(["--package", str(package_dir), "--track", "circle:r=2,w=1"]) == 2
    assert "--track 'circle:r=2,w=1': " in capsys.readouterr().err
