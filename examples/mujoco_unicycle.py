"""Drive a MuJoCo differential-drive robot with the generated ``unicycle`` controller.

The model spec ``codegen/models/unicycle.toml`` is the paper's Section 4 robot: pose
q = (x, y, theta) of the axle midpoint Q and the heading, velocities v = (v1, v2) =
(forward speed of Q along the heading, turn rate), wheel torques tau = (tau1, tau2), mass
m0 = 1 kg and yaw inertia I0 = 1 kg m^2 about Q (unknown to the controller, which adapts
estimates), wheel radius R = 0.1 m, half axle length L = 1 m. The wheels push along the
heading with (tau1 + tau2)/R and turn the body with L (tau1 - tau2)/R, so tau1 drives the
right wheel (body y = -L) and tau2 the left one (body y = +L). The ideal model has no side
slip at all: that is the constraint the controller was derived for.

The MuJoCo model below (``mjcf()``) is that robot as rigid bodies with contacts:

- a chassis body with a free joint whose frame origin is Q, at axle height R; its inertia
  is set explicitly (``<inertial>``) so that chassis plus wheels total m0 and, about the
  vertical axis through Q, I0 (``mass_properties()`` reads the totals back from the
  compiled model); the box geom is visual only;
- two wheels (cylinders of radius R, 10 g each) on hinge joints about the body y axis at
  y = -L (``right``) and y = +L (``left``); a positive hinge rotation about +y rolls the
  wheel forward, so ``motor`` actuators with gear 1 make actuator force = wheel torque =
  tau with the spec's sign; the wheels' spin inertia adds 2 I_spin / R^2 to the mass and
  2 I_spin L^2 / R^2 to the yaw inertia the motors see (1 % here, reported as
  "effective");
- two frictionless casters (spheres with condim 1 and priority over the floor) ahead of
  and behind the axle that keep the chassis level;
- a floor plane with friction 1 (sliding), 0.005 (torsional), 0.0001 (rolling), gravity.

Mapping, once per control step (1 ms, one ``mj_step`` each): x, y = the chassis position,
theta = the yaw of its quaternion (unwrapped, so it is continuous like the model's
heading), v1 = the velocity of Q (the free joint's world-frame linear velocity) along the
heading, v2 = the world z component of the angular velocity (the free joint gives it in
the body frame), and v_lat = the velocity of Q across the heading: the side slip, which
the wheels' contact friction keeps small but not zero. Then ``tau = ctl.step(t, q, v, dt)``
goes to ``data.ctrl`` (optionally clipped to ``--tau-limit``).

Run ``python examples/mujoco_unicycle.py --T 10`` (generates the package into a temporary
directory with the ``cli.py`` next to ``examples/``), ``--package DIR`` to use a generated
package in ``DIR/NAME``, ``--name`` for the package name (a variant spec with another
law), ``--goal x,y,theta``, ``--figure PATH``. ``run()`` is the same as a function.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import math
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

#: the bundled unicycle's physical constants (codegen/models/unicycle.toml); a package's own
#: are read by ``robot_of``
M0, I0, R, L = 1.0, 1.0, 0.1, 1.0
#: wheel mass and width, per kg of robot and per m of wheel radius (0.01 kg and 2 cm for
#: the unicycle); the chassis takes the rest of m0 and I0
WHEEL_MASS, WHEEL_HALF_WIDTH = 0.01, 0.02
#: casters: radius, distance ahead of / behind the axle, clearance above the floor at rest
#: (the wheels carry the weight; a caster touches only when the chassis pitches); radius
#: and distance are for R = 0.1 m and scale with R
CASTER_RADIUS, CASTER_X, CASTER_GAP = 0.05, 0.3, 0.001
FRICTION = "1 0.005 0.0001"
ROOT = Path(__file__).resolve().parent.parent
#: the known-constant names ``robot_of`` takes for the wheel radius and the half axle
RADIUS_NAMES = ("R", "r", "wheel_radius", "radius")
HALF_AXLE_NAMES = ("L", "b", "half_axle", "half_track")
#: a rest pose (x, y, heading) of the bundled unicycle's q = (x, y, theta)
POSE = (0, 1, 2)


class Robot(NamedTuple):
    """A differential drive: wheel radius R, half axle L, mass m, yaw inertia I about the
    axle midpoint Q; ``pose`` the indices of (x, y, heading) of Q in q; ``S0`` the map
    v -> (forward, lateral, turn rate) of Q in the body frame (S of q_dot = S v at heading
    0, the rows turned into the body frame)."""

    name: str
    R: float = R
    L: float = L
    mass: float = M0
    yaw_inertia: float = I0
    pose: tuple[int, int, int] = POSE
    S0: tuple[tuple[float, float], ...] = ((1.0, 0.0), (0.0, 0.0), (0.0, 1.0))


UNICYCLE = Robot("unicycle")


def _wheel_inertia(robot: Robot = UNICYCLE) -> tuple[float, float, float]:
    """(mass, spin, diametral inertia) of a solid disc wheel about its centre."""
    mass, half_width = WHEEL_MASS * (robot.mass / M0), WHEEL_HALF_WIDTH * (robot.R / R)
    spin = 0.5 * mass * robot.R**2
    diam = mass * (3 * robot.R**2 + (2 * half_width) ** 2) / 12
    return mass, spin, diam


def mjcf(start: Sequence[float] = (0.0, 0.0, 0.0), timestep: float = 0.001,
         wheel_contact: str = "sphere", robot: Robot = UNICYCLE) -> str:
    """The MJCF of ``robot`` (default: the bundled unicycle) with Q at ``start`` =
    (x, y, theta).

    ``wheel_contact``: ``"sphere"`` (default) collides each wheel as a sphere of radius R,
    one contact point under the hub like the model's thin wheel (the cylinder is drawn
    only); ``"cylinder"`` collides the 4 cm wide cylinder itself, two contact points across
    its width that scrub in turns (open loop, tau = (0.1, -0.1) for 1 s turns the robot
    0.93 rad instead of 0.99).
    """
    if wheel_contact not in ("sphere", "cylinder"):
        raise ValueError(f"wheel_contact must be 'sphere' or 'cylinder', got {wheel_contact!r}")
    r_w, l_w = robot.R, robot.L
    wheel_mass, spin, diam = _wheel_inertia(robot)
    scale = r_w / R
    half_width = WHEEL_HALF_WIDTH * scale
    chassis_mass = robot.mass - 2 * wheel_mass
    # yaw inertia about Q: chassis + 2 (wheel about its own vertical axis + m_w L^2)
    chassis_izz = robot.yaw_inertia - 2 * (diam + wheel_mass * l_w**2)
    if chassis_izz <= 0:
        raise ValueError(f"{robot.name}: the yaw inertia {robot.yaw_inertia:g} is below "
                         f"that of the wheels alone ({2 * (diam + wheel_mass * l_w**2):g})")
    # a bar along y: Ixx close to Izz, Iyy small (Ixx + Iyy >= Izz for a physical body)
    chassis_ixx, chassis_iyy = 0.9 * chassis_izz, 0.15 * chassis_izz
    x0, y0, th0 = (float(s) for s in start)
    quat = f"{math.cos(th0 / 2):.17g} 0 0 {math.sin(th0 / 2):.17g}"
    drawn = ' contype="0" conaffinity="0"' if wheel_contact == "sphere" else ""
    wheel = (f'<inertial pos="0 0 0" mass="{wheel_mass:.17g}" '
             f'diaginertia="{diam:.17g} {spin:.17g} {diam:.17g}"/>\n'
             f'        <geom type="cylinder" size="{r_w:.17g} {half_width:.17g}" '
             f'zaxis="0 1 0" friction="{FRICTION}" rgba="0.1 0.1 0.1 1"{drawn}/>')
    if wheel_contact == "sphere":
        wheel += (f'\n        <geom type="sphere" size="{r_w:.17g}" friction="{FRICTION}" '
                  f'rgba="0 0 0 0"/>')
    caster_r, caster_x = CASTER_RADIUS * scale, CASTER_X * scale
    caster_z = caster_r - r_w + CASTER_GAP
    caster = (f'type="sphere" size="{caster_r:.17g}" condim="1" priority="1" '
              f'friction="0 0 0" rgba="0.6 0.6 0.6 1"')
    return f"""
<mujoco model="diff_drive_{robot.name}">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{timestep}" gravity="0 0 -9.81" integrator="implicitfast"/>
  <worldbody>
    <light pos="0 0 5" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="20 20 0.1" friction="{FRICTION}"/>
    <body name="chassis" pos="{x0:.17g} {y0:.17g} {r_w:.17g}" quat="{quat}">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="{chassis_mass:.17g}"
                diaginertia="{chassis_ixx:.17g} {chassis_iyy:.17g} {chassis_izz:.17g}"/>
      <geom name="deck" type="box" size="{3.5 * r_w:.17g} {l_w - 2 * half_width:.17g} 0.02"
            contype="0" conaffinity="0" rgba="0.2 0.4 0.8 1"/>
      <site name="Q" pos="0 0 0" size="0.02"/>
      <geom name="caster_front" pos="{caster_x:.17g} 0 {caster_z:.17g}" {caster}/>
      <geom name="caster_rear" pos="{-caster_x:.17g} 0 {caster_z:.17g}" {caster}/>
      <body name="wheel_right" pos="0 {-l_w:.17g} 0">
        <joint name="right" type="hinge" axis="0 1 0"/>
        {wheel}
      </body>
      <body name="wheel_left" pos="0 {l_w:.17g} 0">
        <joint name="left" type="hinge" axis="0 1 0"/>
        {wheel}
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau1" joint="right" gear="1"/>
    <motor name="tau2" joint="left" gear="1"/>
  </actuator>
</mujoco>
"""


def mass_properties(model: Any, data: Any, robot: Robot = UNICYCLE) -> dict[str, float]:
    """Total mass and yaw inertia about Q of the compiled robot (after ``mj_forward``), and
    the effective values the motors see (plus the wheels' reflected spin inertia)."""
    import mujoco

    chassis = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "chassis")
    qx, qy = data.xpos[chassis][:2]
    mass = izz = 0.0
    for b in range(model.nbody):
        if b != chassis and model.body_parentid[b] != chassis:
            continue
        m = float(model.body_mass[b])
        rot = data.ximat[b].reshape(3, 3)
        inertia = rot @ np.diag(model.body_inertia[b]) @ rot.T
        dx, dy = data.xipos[b][:2] - (qx, qy)
        mass += m
        izz += float(inertia[2, 2]) + m * (dx * dx + dy * dy)
    spin = 0.0
    for j in ("right", "left"):
        body = model.jnt_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]
        spin += float(model.body_inertia[body][1])  # about the wheel axle (body y)
    return {"mass": mass, "yaw_inertia": izz, "mass_effective": mass + spin / robot.R**2,
            "yaw_inertia_effective": izz + spin * robot.L**2 / robot.R**2}


#: the [limits] of the example's plan variant: the default limits (speed 1 m/s, lateral
#: acceleration 4.905 m/s^2) give the plan to (2, -1, 0.5) a 0.43 s turning segment at up
#: to 2.5 rad/s, for which the tracking law asks 21 N m where the wheels' friction carries
#: 0.49 N m (mu m g / 2 times R): the wheels spin and slide. A turn-rate bound keeps it.
PLAN_LIMITS = {"v2": 0.5}


def _variant_with_limits(spec: str, suffix: str, limits: dict[str, float]) -> str:
    """``spec``'s text renamed SPEC_SUFFIX with a ``[limits]`` table (it must have none)."""
    import re

    sys.path.insert(0, str(ROOT))
    from codegen.spec.variant import spec_text

    text = spec_text(spec)
    if re.search(r"(?m)^\[limits\]", text):
        raise ValueError(f"{spec}: has a [limits] table already; generate it yourself")
    text, n = re.subn(r'(?m)^name = "([^"]*)"', lambda m: f'name = "{m.group(1)}_{suffix}"',
                      text, count=1)
    if n != 1:
        raise ValueError(f"{spec}: no name line")
    rows = "".join(f"{k} = {float(v)!r}\n" for k, v in limits.items())
    return text.rstrip("\n") + "\n\n[limits]\n" + rows


def generate_package(out_dir: str | Path, spec: str = "unicycle",
                     law: str = "paper", limits: dict[str, float] | None = None) -> str:
    """``python cli.py generate SPEC --out OUT_DIR`` with the cli.py of this checkout; with
    ``law="homogeneous"`` the spec's variant with ``[controller] kinematic =
    "homogeneous"`` (named SPEC_hom); with ``limits`` a variant with that ``[limits]``
    table (named SPEC_lim, e.g. ``PLAN_LIMITS``). Returns the package name."""
    name = spec
    text = None
    if law == "homogeneous":
        sys.path.insert(0, str(ROOT))
        from codegen.spec.variant import controller_variant

        name, text = f"{spec}_hom", controller_variant(spec, "hom", law="homogeneous")
    elif limits:
        name, text = f"{spec}_lim", _variant_with_limits(spec, "lim", limits)
    if text is not None:
        path = Path(out_dir) / f"{name}.toml"
        path.write_text(text)
        spec = str(path)
    cmd = [sys.executable, str(ROOT / "cli.py"), "generate", spec, "--out", str(out_dir),
           "--quiet"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return name


def load_package(package_dir: str | Path, name: str = "unicycle") -> ModuleType:
    """Import the generated package ``package_dir/name`` (anew if another one of that name
    was imported before)."""
    package_dir = str(Path(package_dir).resolve())
    old = sys.modules.get(name)
    if old is not None and not str(getattr(old, "__file__", "")).startswith(package_dir):
        for key in [k for k in sys.modules if k == name or k.startswith(name + ".")]:
            del sys.modules[key]
    if package_dir in sys.path:
        sys.path.remove(package_dir)
    sys.path.insert(0, package_dir)
    return importlib.import_module(name)


def _known(meta: dict, names: Sequence[str], what: str) -> float:
    known = meta.get("known") or {}
    for nm in names:
        if nm in known:
            return float(known[nm])
    raise ValueError(f"{meta['name']}: not a differential drive for this example: no known "
                     f"constant for the {what} ([parameters.known] {' or '.join(names)}; "
                     f"it has {', '.join(known) or 'none'})")


def robot_of(pkg: ModuleType) -> Robot:
    """The differential drive of a generated package: R and L from its known constants
    (``RADIUS_NAMES``, ``HALF_AXLE_NAMES``), m and I from its plant at the true theta
    (tau = (1, 1) accelerates Q forward by 2 / (R m), tau = (1, -1) turns it by
    2 L / (R I)). ValueError, one line naming what is missing, when the package is not a
    differential drive: no pose (x, y, heading), not two wheel torques and two
    velocities, side slip allowed, or tau acting otherwise."""
    meta = pkg.metadata
    name = meta["name"]
    planar = meta.get("planar") or {}
    if not planar.get("positions") or not planar.get("headings"):
        raise ValueError(f"{name}: not a differential drive for this example: no pose "
                         "(x, y, heading) in [coordinates] position and headings")
    if (pkg.N_Q, pkg.N_V, pkg.N_TAU) != (3, 2, 2):
        raise ValueError(f"{name}: not a differential drive for this example: needs q = "
                         "(x, y, heading), two velocities and two wheel torques, got sizes "
                         f"{pkg.N_Q}, {pkg.N_V}, {pkg.N_TAU}")
    coords = list(meta["coordinates"])
    (px, py), head = planar["positions"][0], planar["headings"][0]
    pose = (coords.index(px), coords.index(py), coords.index(head))
    radius = _known(meta, RADIUS_NAMES, "wheel radius")
    half = _known(meta, HALF_AXLE_NAMES, "half axle")
    plant = pkg.Plant()
    q0, zero = np.zeros(3), np.zeros(2)
    # q_dot = S v at heading 0 is already in the body frame: (forward, lateral, turn rate)
    S0 = np.stack([plant.rhs(q0, e, zero)[0][list(pose)] for e in np.eye(2)], axis=1)
    acc = [S0 @ plant.rhs(q0, zero, np.array(tau))[1] for tau in ((1.0, 1.0), (1.0, -1.0))]
    scale = float(np.max(np.abs(S0)))
    tol = 1e-9 * max(1.0, *(float(np.max(np.abs(a))) for a in acc))
    why = None
    if np.max(np.abs(S0[1])) > 1e-12 * scale or np.linalg.matrix_rank(S0[[0, 2]]) < 2:
        why = "its velocities are not (forward, turn rate) of a point without side slip"
    elif abs(acc[0][1]) + abs(acc[0][2]) > tol or acc[0][0] <= 0:
        why = "tau = (1, 1) does not push the pose point straight forward"
    elif abs(acc[1][0]) + abs(acc[1][1]) > tol or acc[1][2] <= 0:
        why = "tau = (1, -1) does not turn it to the left on the spot"
    if why:
        raise ValueError(f"{name}: not a differential drive for this example: {why}")
    return Robot(name, R=radius, L=half, mass=2.0 / (radius * float(acc[0][0])),
                 yaw_inertia=2.0 * half / (radius * float(acc[1][2])), pose=pose,
                 S0=tuple(tuple(float(x) for x in row) for row in S0))


def _wrap(a: np.ndarray | float) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def to_goal_frame(q: np.ndarray, goal: Sequence[float]) -> np.ndarray:
    """Poses (..., 3) in the frame of the goal pose (the planar motion taking goal to 0)."""
    gx, gy, gth = goal
    q = np.asarray(q, dtype=float)
    c, s = math.cos(gth), math.sin(gth)
    dx, dy = q[..., 0] - gx, q[..., 1] - gy
    return np.stack([c * dx + s * dy, -s * dx + c * dy, q[..., 2] - gth], axis=-1)


def from_goal_frame(q: np.ndarray, goal: Sequence[float]) -> np.ndarray:
    """The inverse of ``to_goal_frame``."""
    gx, gy, gth = goal
    q = np.asarray(q, dtype=float)
    c, s = math.cos(gth), math.sin(gth)
    return np.stack([gx + c * q[..., 0] - s * q[..., 1], gy + s * q[..., 0] + c * q[..., 1],
                     q[..., 2] + gth], axis=-1)


def _lyapunov(pkg: ModuleType, ctl: Any, t: float, q_world: np.ndarray, v: np.ndarray,
              theta: np.ndarray) -> float | None:
    """The package's V(t, q, v, theta_hat, e_w, theta, p) at the controller's state, or None
    when the package has no V of those inputs."""
    f = pkg.functions.get("V")
    if f is None:
        return None
    args = {"t": t, "q": q_world, "v": v, "theta": theta, "p": ctl.p}
    try:
        for name in f.name_in():
            if name not in args:
                args[name] = ctl.state(name)
        return float(f(**{k: args[k] for k in f.name_in()})["V"])
    except (KeyError, RuntimeError):
        return None


def ideal_run(pkg: ModuleType, goal: Sequence[float], start: Sequence[float], T: float,
              dt: float, robot: Robot = UNICYCLE) -> dict[str, np.ndarray]:
    """The package's ``simulate`` of the ideal model from ``start``: no disturbance (the
    MuJoCo run has none), tau held over each step like the MuJoCo loop (``sampled``). A
    goal other than 0 goes to ``simulate(goal=...)`` when it takes one, else the run is
    made in the goal frame and mapped back (the model is invariant under planar motions)."""
    goal = tuple(float(g) for g in goal)
    kwargs: dict[str, Any] = {"T": T, "dt": dt, "disturbance": None, "sampled": True}
    if any(goal) and "goal" in inspect.signature(pkg.simulate).parameters:
        names = pkg.metadata["coordinates"]
        sim = pkg.simulate(q0=_q_of(robot, start), goal=dict(zip(
            names, _q_of(robot, goal), strict=True)), **kwargs)
        return {"t": np.asarray(sim["t"]), "q": np.asarray(sim["q"])}
    sim = pkg.simulate(q0=_q_of(robot, to_goal_frame(np.asarray(start), goal)), **kwargs)
    q = np.array(sim["q"], dtype=float)
    q[:, list(robot.pose)] = from_goal_frame(q[:, list(robot.pose)], goal)
    return {"t": np.asarray(sim["t"]), "q": q}


def parse_track(pkg: ModuleType, text: str) -> Any:
    """A built-in reference of the package from ``circle:r=2,v=0.5`` or ``figure8:a=2,v=0.5``
    (the keywords of ``pkg.circle`` / ``pkg.figure8``); ValueError naming the problem."""
    kind, _, rest = text.partition(":")
    if kind not in ("circle", "figure8"):
        raise ValueError(f"--track {text!r}: expected circle:r=R,v=V or figure8:a=A,v=V")
    kwargs: dict[str, float] = {}
    for item in filter(None, rest.split(",")):
        key, eq, val = item.partition("=")
        try:
            kwargs[key.strip()] = float(val)
        except ValueError:
            eq = ""
        if not eq:
            raise ValueError(f"--track {text!r}: {item!r} is not KEY=NUMBER")
    try:
        return getattr(pkg, kind)(**kwargs)
    except TypeError as exc:
        raise ValueError(f"--track {text!r}: {exc}") from None


def lateral_acceleration(robot: Robot, v: np.ndarray) -> np.ndarray:
    """The acceleration of Q across its path on a rolling drive: forward speed times turn
    rate (the no-slip kinematics; rows of v (..., 2) in the package's velocities)."""
    body = np.asarray(v) @ np.asarray(robot.S0).T
    return body[..., 0] * body[..., 2]


def _controller(pkg: ModuleType, goal: tuple, start: tuple, robot: Robot, plan: bool,
                track: str | None) -> tuple[Any, Any]:
    """The controller of a run and its reference (None: the spec's law toward the goal)."""
    meta = pkg.metadata
    goal_kw = dict(zip(meta["coordinates"], _q_of(robot, goal), strict=True))
    ref = None
    if track is not None:
        ref = parse_track(pkg, track)
    elif plan:
        ref = pkg.plan(_q_of(robot, start), goal_kw)
    if ref is not None or any(goal):
        if "goal" not in inspect.signature(pkg.Controller).parameters:
            raise ValueError(f"{meta['name']}: this package's Controller takes no goal= "
                             "(generated by an older nhcodegen): only the origin goal")
    if ref is not None:
        return pkg.Controller(goal=goal_kw, reference=ref), ref
    return (pkg.Controller(goal=goal_kw) if any(goal) else pkg.Controller()), None


def _q_of(robot: Robot, pose: Sequence[float]) -> np.ndarray:
    q = np.zeros(3)
    q[list(robot.pose)] = pose
    return q


def _loop(model: Any, data: Any, ctl: Any, robot: Robot, start: tuple, N: int, dt: float,
          tau_limit: float | None) -> dict[str, Any]:
    """N control steps of dt, one ``mj_step`` each: the measured q, v, side slip, tau."""
    import mujoco

    t = np.arange(N + 1) * dt
    q, v = np.empty((N + 1, 3)), np.empty((N + 1, 2))
    v_lat, tau = np.empty(N + 1), np.zeros((N + 1, 2))
    solve = np.linalg.inv(np.asarray(robot.S0)[[0, 2]])  # (forward, turn rate) -> v
    heading, clipped = start[2], 0
    wall = time.perf_counter()
    for k in range(N + 1):
        pos, quat = data.qpos[0:3], data.qpos[3:7]
        w, qx, qy, qz = quat
        yaw = math.atan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        heading += float(_wrap(yaw - heading))  # unwrapped: continuous like the model's
        c, s = math.cos(heading), math.sin(heading)
        vx, vy = data.qvel[0], data.qvel[1]  # world frame, of the body origin Q
        omega_z = data.xmat[1].reshape(3, 3)[2] @ data.qvel[3:6]  # body frame -> world z
        q[k, list(robot.pose)] = (pos[0], pos[1], heading)
        v[k] = solve @ np.array([c * vx + s * vy, omega_z])
        v_lat[k] = -s * vx + c * vy
        if k == N:
            break
        u = ctl.step(t[k], q[k], v[k], dt)
        tau[k] = u
        if tau_limit is not None:
            clipped += bool(np.any(np.abs(u) > tau_limit))
            u = np.clip(u, -tau_limit, tau_limit)
        data.ctrl[:] = u
        mujoco.mj_step(model, data)
    tau[N] = tau[N - 1]
    # MuJoCo resets a diverged simulation (a warning, not an error): count it as diverged
    unstable = int(data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number
                   + data.warning[mujoco.mjtWarning.mjWARN_BADCTRL].number)
    return {"t": t, "q": q, "v": v, "v_lat": v_lat, "tau": tau, "clipped_steps": clipped,
            "unstable": unstable, "wall_time": time.perf_counter() - wall}


def _ideal_reference_run(pkg: ModuleType, ref: Any, goal_kw: dict, robot: Robot,
                         start: tuple, N: int, dt: float) -> dict[str, np.ndarray]:
    """The ideal model (``Plant.rk4``, no disturbance) under a fresh controller of the same
    reference, tau held over each step like the MuJoCo loop."""
    ctl, plant = pkg.Controller(goal=goal_kw, reference=ref), pkg.Plant()
    q, v = _q_of(robot, start), np.zeros(2)
    qs = [q]
    for k in range(N):
        q, v = plant.rk4(q, v, ctl.step(k * dt, q, v, dt), dt)
        qs.append(q)
    return {"t": np.arange(N + 1) * dt, "q": np.array(qs)}


def _reference_numbers(ref: Any, robot: Robot, run: dict, limit: float | None
                       ) -> dict[str, Any]:
    """The reference along the run and how well the robot kept it."""
    pts = [ref.at(t) for t in run["t"]]
    q_ref = np.array([pt.q for pt in pts])
    ix, iy, _ = robot.pose
    err = np.hypot(run["q"][:, ix] - q_ref[:, ix], run["q"][:, iy] - q_ref[:, iy])
    t = run["t"]
    end = float(getattr(ref, "duration", math.inf))
    steady = t >= (t[-1] - min(10.0, t[-1] / 2) if not math.isfinite(end) else end)
    if not np.any(steady):
        steady = t >= t[-1]
    return {"q_ref": q_ref, "track_err": err, "track_err_max": float(np.max(err)),
            "track_err_steady": float(np.max(err[steady])),
            "ref_lat_acc_max": float(np.max(np.abs(lateral_acceleration(
                robot, np.array([pt.v for pt in pts]))))),
            "duration": end, "lat_acc_limit": limit}


def run(package_dir: str | Path, name: str = "unicycle",
        goal: Sequence[float] = (0.0, 0.0, 0.0), start: Sequence[float] = (0.5, 0.5, 0.3),
        T: float = 10.0, dt: float = 0.001, law_label: str | None = None,
        tau_limit: float | None = None, settle: float = 0.2,
        ideal: bool = True, plan: bool = False, track: str | None = None) -> dict[str, Any]:
    """Run the MuJoCo robot of the package (``robot_of``) under its controller for T s.

    ``dt`` is both the MuJoCo timestep and the control period. The robot first rests
    ``settle`` seconds with zero torque (the contacts settle), then t = 0. ``plan``: the
    controller follows ``pkg.plan(start, goal)`` and holds the goal after it; ``track``
    (``circle:r=2,v=0.5``, ``figure8:a=2,v=0.5``): it tracks that reference. Returns the
    trajectory (t, q, v, v_lat, lat_acc, tau, pos_err, head_err, znorm), the summary
    numbers (see ``summary_line``), the mass properties, with a reference q_ref and the
    tracking error, and the ideal run as ``ideal`` (t, q). ``tau`` is the controller's
    output; with ``tau_limit`` the motors get it clipped.
    """
    import mujoco

    pkg = load_package(package_dir, name)
    meta = pkg.metadata
    robot = robot_of(pkg)
    goal = tuple(float(g) for g in goal)
    start = tuple(float(s) for s in start)
    ctl, ref = _controller(pkg, goal, start, robot, plan, track)
    mode = "plan" if ref is not None and track is None else track
    label = law_label or (f"{name} ({meta.get('kinematic', 'paper')} kinematic law"
                          + (f", {mode})" if mode else ")"))

    model = mujoco.MjModel.from_xml_string(mjcf(start, dt, robot=robot))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    props = mass_properties(model, data, robot)
    for _ in range(round(settle / dt)):
        mujoco.mj_step(model, data)
    N = round(T / dt)
    sim = _loop(model, data, ctl, robot, start, N, dt, tau_limit)
    q, v, t = sim["q"], sim["v"], sim["t"]

    pose = q[:, list(robot.pose)]
    q_rel = to_goal_frame(pose, goal)
    pos_err = np.hypot(q_rel[:, 0], q_rel[:, 1])
    head_err = _wrap(q_rel[:, 2])
    znorm = np.linalg.norm(q_rel, axis=1)  # the pose error norm (unwrapped heading)
    theta_true = np.asarray(pkg.THETA_TRUE, dtype=float)
    V0 = _lyapunov(pkg, pkg.Controller(), 0.0, _q_of(robot, q_rel[0]), v[0], theta_true)
    # the package's V applies the goal frame of ctl.p itself: the world q goes in
    VT = _lyapunov(pkg, ctl, float(t[N]), q[N], v[N], theta_true)
    lat_acc = lateral_acceleration(robot, v)
    limit = (meta.get("limits") or {}).get("lateral_acceleration")
    out: dict[str, Any] = {
        **sim, "label": label, "name": name, "goal": goal, "start": start, "T": T, "dt": dt,
        "robot": robot, "mode": mode, "pos_err": pos_err, "head_err": head_err,
        "znorm": znorm, "V0": V0, "VT": VT, "lat_acc": lat_acc,
        "finite": bool(np.all(np.isfinite(q)) and np.all(np.isfinite(v))
                       and not sim["unstable"]),
        "pos_err0": float(pos_err[0]), "pos_errT": float(pos_err[N]),
        "head_err0": float(head_err[0]), "head_errT": float(head_err[N]),
        "znorm0": float(znorm[0]), "znormT": float(znorm[N]),
        "slip_max": float(np.max(np.abs(sim["v_lat"]))),
        "slip_rms": float(np.sqrt(np.mean(sim["v_lat"] ** 2))),
        "v1_max": float(np.max(np.abs(v[:, 0]))), "v2_max": float(np.max(np.abs(v[:, 1]))),
        "lat_acc_max": float(np.max(np.abs(lat_acc))), "lat_acc_limit": limit,
        "tau_max": float(np.max(np.abs(sim["tau"]))), "tau_limit": tau_limit,
        "theta_hat": ctl.theta_hat, **props,
    }
    if ref is not None:
        out.update(_reference_numbers(ref, robot, sim, limit))
    if ideal:
        goal_kw = dict(zip(meta["coordinates"], _q_of(robot, goal), strict=True))
        ideal_sim = (ideal_run(pkg, goal, start, T, dt, robot) if ref is None else
                     _ideal_reference_run(pkg, ref, goal_kw, robot, start, N, dt))
        qi = ideal_sim["q"]
        n = min(len(qi), N + 1)
        out["ideal"] = ideal_sim
        out["ideal_znormT"] = float(np.linalg.norm(
            to_goal_frame(qi[-1, list(robot.pose)], goal)))
        out["deviation_max"] = float(np.max(np.linalg.norm(q[:n] - qi[:n], axis=1)))
        out["deviation_T"] = float(np.linalg.norm(q[n - 1] - qi[n - 1]))
    return out


def summary_line(r: dict[str, Any]) -> str:
    """One line of the numbers of a run."""
    line = (f"{r['label']}: |pos err| {r['pos_err0']:.3f} -> {r['pos_errT']:.4f} m, "
            f"heading err {r['head_err0']:+.3f} -> {r['head_errT']:+.4f} rad, "
            f"||q - goal|| {r['znorm0']:.3f} -> {r['znormT']:.4f}")
    if r["V0"] is not None and r["VT"] is not None:
        line += f", V {r['V0']:.4g} -> {r['VT']:.4g}"
    line += (f", side slip max {r['slip_max']:.2e} rms {r['slip_rms']:.2e} m/s "
             f"(max |v1| {r['v1_max']:.3f} m/s), max |tau| {r['tau_max']:.4f} N m")
    if r["tau_limit"] is not None:
        line += f" (clipped to {r['tau_limit']:g} on {r['clipped_steps']} steps)"
    lim = r["lat_acc_limit"]
    line += (f", lateral acceleration max {r['lat_acc_max']:.3f} m/s^2"
             + (f" (limit {lim:g})" if lim is not None else ""))
    if "track_err" in r:
        what = "plan" if r["mode"] == "plan" else "reference"
        line += (f"; {what}: asked lateral acceleration max {r['ref_lat_acc_max']:.3f} "
                 f"m/s^2, position error to it max {r['track_err_max']:.4f} m, steady "
                 f"{r['track_err_steady']:.4f} m")
        if r["mode"] == "plan":
            line += f" (duration {r['duration']:.3f} s)"
    if "ideal" in r:
        line += (f"; ideal ||q(T) - goal|| {r['ideal_znormT']:.4f} vs MuJoCo "
                 f"{r['znormT']:.4f}, max |q_mj - q_ideal| {r['deviation_max']:.4f}")
    if r["unstable"]:
        line += f"; DIVERGED (MuJoCo reset the simulation {r['unstable']} times)"
    return line + f"; {r['wall_time']:.2f} s wall"


def _figure_style() -> tuple[int, Any]:
    """(dpi, line style of a declared limit) of ``codegen.tools.figures``: one figure
    style for the project (fallbacks when this checkout's codegen is not importable)."""
    sys.path.insert(0, str(ROOT))
    try:
        from codegen.tools.figures import DPI, LIMIT_STYLE
    except ImportError:
        return 110, (0, (4, 2, 1, 2))
    return DPI, LIMIT_STYLE


def figure(results: Sequence[dict[str, Any]], path: str | Path) -> bool:
    """x-y path (and the plan or reference), pose or tracking error, side slip and lateral
    acceleration (with the [limits] bound) vs time, in the style of the project's figures;
    False when matplotlib is missing."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        return False
    dpi, limit_style = _figure_style()
    fig = Figure(figsize=(14, 8), layout="constrained")
    ax0, ax1, ax2, ax3 = fig.subplots(2, 2).ravel()
    for i, r in enumerate(results):
        color = f"C{i}"
        ix, iy, _ = r["robot"].pose
        ax0.plot(r["q"][:, ix], r["q"][:, iy], color=color, label=f"{r['label']} (MuJoCo)")
        if "ideal" in r:
            ax0.plot(r["ideal"]["q"][:, ix], r["ideal"]["q"][:, iy], "--", color=color,
                     lw=0.9, label=f"{r['label']} (ideal model)")
        if "q_ref" in r:
            ax0.plot(r["q_ref"][:, ix], r["q_ref"][:, iy], ":", color="0.3", lw=1.2,
                     label=f"{r['label']}: {'plan' if r['mode'] == 'plan' else 'reference'}")
            ax1.plot(r["t"], r["track_err"], "--", color=color,
                     label=f"{r['label']}: distance to the reference (m)")
        ax0.plot(*r["start"][:2], "o", color=color)
        ax1.plot(r["t"], r["pos_err"], color=color, label=f"{r['label']}: position error (m)")
        ax1.plot(r["t"], np.abs(r["head_err"]), ":", color=color,
                 label=f"{r['label']}: |heading error| (rad)")
        ax2.plot(r["t"], r["v_lat"], color=color, label=r["label"])
        ax3.plot(r["t"], r["lat_acc"], color=color, label=r["label"])
    for i, g in enumerate(dict.fromkeys(r["goal"] for r in results if r["mode"] is None
                                        or r["mode"] == "plan")):
        ax0.plot(g[0], g[1], marker="*", ms=13, color="C3", ls="none", zorder=5,
                 label="goal" if i == 0 else None)
        ax0.annotate("", xy=(g[0] + 0.3 * math.cos(g[2]), g[1] + 0.3 * math.sin(g[2])),
                     xytext=g[:2], zorder=5,
                     arrowprops={"arrowstyle": "-|>", "color": "C3", "lw": 1.6})
    for k, bound in enumerate(dict.fromkeys(r["lat_acc_limit"] for r in results
                                            if r["lat_acc_limit"] is not None)):
        for j, sign in enumerate((1.0, -1.0)):
            ax3.axhline(sign * bound, color="0.35", lw=0.9, ls=limit_style,
                        label="[limits] lateral_acceleration" if j == k == 0 else None)
    ax0.set(xlabel="x (m)", ylabel="y (m)", title="path of Q", aspect="equal")
    ax1.set(xlabel="t (s)", ylabel="error (m), (rad)", title="pose error")
    ax2.set(xlabel="t (s)", ylabel="lateral velocity of Q (m/s)",
            title="side slip (ideal model: 0)")
    ax3.set(xlabel="t (s)", ylabel="forward speed x turn rate (m/s²)",
            title="lateral acceleration of Q")
    for ax in (ax0, ax1, ax2, ax3):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=dpi, metadata={"Software": None} if str(path).endswith(".png")
                else None)
    return True


def _triple(text: str) -> tuple[float, float, float]:
    parts = [float(p) for p in text.split(",")]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected x,y,theta, got {text!r}")
    return parts[0], parts[1], parts[2]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--package", help="directory holding the generated package NAME/ "
                    "(default: generate it into a temporary directory)")
    ap.add_argument("--name", default=None, help="with --package: package name(s) in it, "
                    "comma-separated, one run each")
    ap.add_argument("--laws", default="paper,homogeneous", help="without --package: the "
                    "kinematic laws to generate and compare (default paper,homogeneous)")
    ap.add_argument("--spec", help="spec or bundled model to generate when --package is not "
                    "given (default: NAME)")
    ap.add_argument("--goal", type=_triple, default=(1.0, -0.5, 0.5), metavar="X,Y,THETA",
                    help="goal pose (default 1,-0.5,0.5)")
    ap.add_argument("--start", type=_triple, default=(0.0, 0.0, 0.0), metavar="X,Y,THETA",
                    help="start pose of Q (default 0,0,0)")
    ap.add_argument("--T", type=float, default=20.0, help="seconds (default 20)")
    ap.add_argument("--dt", type=float, default=0.001, help="timestep = control period")
    ap.add_argument("--tau-limit", type=float, help="clip |tau| to this (default: no clip)")
    ap.add_argument("--figure", help="save a figure (needs matplotlib)")
    ap.add_argument("--plan", action="store_true", help="follow pkg.plan(start, goal) and "
                    "hold the goal after it; without --package: the spec's variant with "
                    "PLAN_LIMITS (SPEC_lim) with the plan against the homogeneous law "
                    "without one")
    ap.add_argument("--track", metavar="REF", help="track circle:r=R,v=V or "
                    "figure8:a=A,v=V (without --package: the spec's own law)")
    args = ap.parse_args(argv)
    if args.plan and args.track:
        ap.error("--plan and --track exclude each other")

    with tempfile.TemporaryDirectory(prefix="mujoco_unicycle_") as tmp:
        package_dir = Path(args.package) if args.package else Path(tmp)
        spec = args.spec or "unicycle"
        runs: list[tuple[str, dict[str, Any]]]
        if args.package:
            kw = {"plan": args.plan, "track": args.track}
            runs = [(n, kw) for n in (args.name or "unicycle").split(",") if n]
        elif args.plan:
            runs = [(generate_package(package_dir, spec, limits=PLAN_LIMITS), {"plan": True}),
                    (generate_package(package_dir, spec, "homogeneous"), {})]
        elif args.track:
            runs = [(generate_package(package_dir, spec), {"track": args.track})]
        else:
            runs = [(generate_package(package_dir, spec, law), {})
                    for law in args.laws.split(",") if law]
        results: list[dict[str, Any]] = []
        for name, kw in runs:
            try:
                r = run(package_dir, name, goal=args.goal, start=args.start, T=args.T,
                        dt=args.dt, tau_limit=args.tau_limit, **kw)
            except ValueError as exc:  # a refused argument (the package says which)
                print(f"error: {exc}", file=sys.stderr)
                return 2
            if not results or r["robot"][1:] != results[-1]["robot"][1:]:
                rb = r["robot"]
                print(f"MuJoCo robot: mass {r['mass']:.6f} kg, yaw inertia about Q "
                      f"{r['yaw_inertia']:.6f} kg m^2 (effective, with the wheels' spin: "
                      f"{r['mass_effective']:.6f}, {r['yaw_inertia_effective']:.6f}); "
                      f"tau limit: {args.tau_limit if args.tau_limit else 'none'}; wheel "
                      f"radius {rb.R:g} m, half axle {rb.L:g} m (from {rb.name})")
            print(summary_line(r))
            results.append(r)
    if args.figure:
        if figure(results, args.figure):
            print(f"wrote {args.figure}")
        else:
            print("matplotlib is not importable: no figure")
    return 0 if all(r["finite"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
