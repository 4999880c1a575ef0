"""The standalone C step with a reference, ``NAME_controller_step_ref`` (issue 26 §3): the
tracking step ``step_ref`` of the catalogue in C. Through ctypes it equals the Python
``Controller(reference=...)`` step and the CasADi ``step_ref`` to 1e-12 over a moving
reference, for the unicycle and the car; it refuses what ``NAME_controller_step`` refuses
(with the same codes, τ and the states untouched) and a non-finite reference; with the
reference at rest at the frame's origin it is ``NAME_controller_step``. A spec without
planar symmetry (knife_edge) has no ``_step_ref``."""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen.tools.simulate import import_package

pytestmark = pytest.mark.slow  # compiles the C library

CC = shutil.which("cc")
STRICT = ["-O2", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror",
          "-Wmissing-prototypes", "-shared", "-fPIC"]
STEP_BAD_INPUT, STEP_BAD_DT, STEP_BAD_PARAMETER = 2, 3, 5
SENTINEL = 7.25
GOAL = (0.3, -0.2, 0.1)  # the reference's frame: p's goal entries


def _shim(name: str, states: list[str]) -> str:
    lines = ["#include <stddef.h>", f'#include "{name}_controller.h"',
             "size_t shim_size(void);", "size_t shim_offset(int k);",
             f"size_t shim_size(void) {{ return sizeof({name}_controller_t); }}",
             "size_t shim_offset(int k) {", "  switch (k) {"]
    for k, field in enumerate(["p", *states]):
        lines.append(f"  case {k}: return offsetof({name}_controller_t, {field});")
    lines += ["  default: return 0;", "  }", "}"]
    return "\n".join(lines) + "\n"


class CLib:
    """One model's C controller (a shared library through ctypes) and its instances."""

    def __init__(self, pkg_dir: Path, tmp: Path) -> None:
        assert CC, "a C compiler is needed"
        self.pkg = import_package(pkg_dir)
        self.name = name = self.pkg.metadata["name"]
        self.states = list(self.pkg.metadata["state_layout"]["controller"])
        (tmp / "shim.c").write_text(_shim(name, self.states))
        lib = tmp / f"lib{name}_ctl.so"
        res = subprocess.run([CC, *STRICT, f"-I{pkg_dir}", "-o", str(lib),
                              str(pkg_dir / f"{name}_controller.c"), str(tmp / "shim.c"),
                              "-lm"], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        assert res.stderr == "", res.stderr  # warning-free under the strict flags
        self.lib = ctypes.CDLL(str(lib))
        self.lib.shim_size.restype = ctypes.c_size_t
        self.lib.shim_offset.restype = ctypes.c_size_t
        self.lib.shim_offset.argtypes = [ctypes.c_int]
        d, pd, vp = ctypes.c_double, ctypes.POINTER(ctypes.c_double), ctypes.c_void_p
        getattr(self.lib, f"{name}_controller_step").argtypes = [vp, d, pd, pd, d, pd]
        getattr(self.lib, f"{name}_controller_step_ref").argtypes = [vp, d, pd, pd, d, pd,
                                                                      pd, pd, pd]
        getattr(self.lib, f"{name}_controller_set_goal").argtypes = [vp, d, d, d]

    def new(self) -> ctypes.Array:
        buf = ctypes.create_string_buffer(self.lib.shim_size())
        getattr(self.lib, f"{self.name}_controller_init")(buf)
        return buf

    def field(self, buf, k: int, n: int) -> ctypes.Array:
        """p (k = 0) or the k-th controller state, as a live view into the struct."""
        return (ctypes.c_double * n).from_buffer(buf, self.lib.shim_offset(k))

    def p(self, buf) -> ctypes.Array:
        return self.field(buf, 0, len(self.pkg.P_NAMES))

    def state(self, buf) -> list[float]:
        sizes = [len(self.pkg.Controller().state(s)) for s in self.states]
        return [x for k, n in enumerate(sizes) for x in self.field(buf, k + 1, n)]

    @staticmethod
    def _arr(x) -> ctypes.Array:
        x = [float(a) for a in np.asarray(x, dtype=float).reshape(-1)]
        return (ctypes.c_double * max(len(x), 1))(*x)

    def step(self, buf, t, q, v, dt, tau) -> int:
        return getattr(self.lib, f"{self.name}_controller_step")(
            buf, t, self._arr(q), self._arr(v), dt, tau)

    def step_ref(self, buf, t, q, v, dt, x_ref, u_ref, du_ref, tau) -> int:
        return getattr(self.lib, f"{self.name}_controller_step_ref")(
            buf, t, self._arr(q), self._arr(v), dt, self._arr(x_ref), self._arr(u_ref),
            self._arr(du_ref), tau)


class Moving:
    """A moving reference in the frame GOAL: smooth, of the sizes of the package, and
    away from rest (the tracking law's own regime, no handover)."""

    def __init__(self, n: int, m: int) -> None:
        self.n, self.m = n, m

    def reference(self, t):
        x = [0.2 * math.sin(0.7 * t + k) - 0.4 for k in range(self.n)]
        u = [0.5 + 0.1 * math.cos(1.3 * t + k) for k in range(self.m)]
        du = [-0.13 * math.sin(1.3 * t + k) for k in range(self.m)]
        return GOAL, x, u, du


@pytest.fixture(scope="module")
def clib(shared_package, tmp_path_factory):
    cache: dict[str, CLib] = {}

    def get(name: str) -> CLib:
        if name not in cache:
            cache[name] = CLib(shared_package(name), tmp_path_factory.mktemp(f"cref_{name}"))
        return cache[name]

    return get


def _rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    return float(np.max(np.abs(a - b))) / max(float(np.max(np.abs(b))), 1e-300)


def _casadi_step_ref(pkg, ctl, t, q, v, dt, ref) -> np.ndarray:
    """τ of the catalogue's step_ref evaluated directly, at the controller's states."""
    _, x, u, du = ref
    args = {"t": t, "q": q, "v": v, "p": ctl.p, "dt": dt, "x_ref": x, "u_ref": u,
            "du_ref": du, **ctl.state()}
    return np.asarray(pkg.functions["step_ref"](**args)["tau"]).ravel()


@pytest.mark.parametrize("name", ["unicycle", "car"])
def test_step_ref_equals_python_and_casadi(clib, name):
    c = clib(name)
    pkg = c.pkg
    ref = Moving(pkg.N_Q, pkg.N_V)
    ctl = pkg.Controller(goal=GOAL, reference=ref)  # the goal for the CasADi call's p
    plant = pkg.Plant()
    buf = c.new()
    getattr(c.lib, f"{name}_controller_set_goal")(buf, *GOAL)
    q = np.linspace(0.1, -0.15, pkg.N_Q)
    v = np.full(pkg.N_V, 0.2)
    tau_c = (ctypes.c_double * pkg.N_TAU)()
    dt, steps = 1e-3, 40
    for k in range(steps):
        t = k * dt
        at = ref.reference(t)
        tau_x = _casadi_step_ref(pkg, ctl, t, q, v, dt, at)
        tau_py = ctl.step(t, q, v, dt)
        assert c.step_ref(buf, t, q, v, dt, *at[1:], tau_c) == 0, k
        assert _rel(tau_py, tau_x) <= 1e-12, (k, tau_py, tau_x)
        assert _rel(list(tau_c), tau_py) <= 1e-12, (k, list(tau_c), tau_py)
        want = np.concatenate([ctl.state(s) for s in c.states])
        assert _rel(c.state(buf), want) <= 1e-12, k
        q, v = plant.rk4(q, v, tau_py, dt)
    assert list(c.p(buf)) == list(ctl.p)  # one p, the goal entries included
    # the reference moved the law: the plain step gives another τ from the same state
    plain = pkg.Controller(goal=GOAL)
    plain.set_state(ctl.state())
    assert _rel(plain.step(steps * dt, q, v, dt), ctl.step(steps * dt, q, v, dt)) > 1e-3


@pytest.mark.parametrize("name", ["unicycle", "car"])
def test_reference_at_rest_at_the_origin_is_the_plain_step(clib, name):
    """X_ref = 0, u_ref = du_ref = 0: the handover blend is 1, the law the spec's."""
    c = clib(name)
    pkg = c.pkg
    a, b = c.new(), c.new()
    for buf in (a, b):
        getattr(c.lib, f"{name}_controller_set_goal")(buf, *GOAL)
    q = np.linspace(0.35, 0.05, pkg.N_Q)
    v = np.linspace(0.1, -0.1, pkg.N_V)
    ta, tb = (ctypes.c_double * pkg.N_TAU)(), (ctypes.c_double * pkg.N_TAU)()
    zx, zu = np.zeros(pkg.N_Q), np.zeros(pkg.N_V)
    for k in range(20):
        assert c.step_ref(a, k * 1e-3, q, v, 1e-3, zx, zu, zu, ta) == 0
        assert c.step(b, k * 1e-3, q, v, 1e-3, tb) == 0
        assert _rel(list(ta), list(tb)) <= 1e-12, (k, list(ta), list(tb))
        assert _rel(c.state(a), c.state(b)) <= 1e-12, k
    assert max(abs(x) for x in ta) > 1e-6  # a τ that says something


def test_step_ref_refuses_like_step(clib):
    c = clib("unicycle")
    pkg = c.pkg
    names = list(pkg.P_NAMES)
    buf = c.new()
    q, v, dt = [0.3, -0.2, 0.5], [0.1, 0.0], 1e-3
    _, x, u, du = Moving(3, 2).reference(0.0)
    tau = (ctypes.c_double * 2)()
    assert c.step_ref(buf, 0.0, q, v, dt, x, u, du, tau) == 0  # a state to keep
    nan, inf = float("nan"), float("inf")
    cases = [  # (what, t, q, v, dt, x_ref, u_ref, du_ref, code)
        ("NaN in x_ref", 0.0, q, v, dt, [x[0], nan, x[2]], u, du, STEP_BAD_INPUT),
        ("inf in u_ref", 0.0, q, v, dt, x, [u[0], inf], du, STEP_BAD_INPUT),
        ("-inf in du_ref", 0.0, q, v, dt, x, u, [-inf, du[1]], STEP_BAD_INPUT),
        ("NaN in q", 0.0, [0.3, nan, 0.5], v, dt, x, u, du, STEP_BAD_INPUT),
        ("inf t", inf, q, v, dt, x, u, du, STEP_BAD_INPUT),
        ("dt = 0", 0.0, q, v, 0.0, x, u, du, STEP_BAD_DT),
    ]
    for what, t, qq, vv, h, xr, ur, dur, code in cases:
        before = c.state(buf)
        tau[0] = tau[1] = SENTINEL
        assert c.step_ref(buf, t, qq, vv, h, xr, ur, dur, tau) == code, what
        assert list(tau) == [SENTINEL, SENTINEL], what
        assert c.state(buf) == before, what
        if "ref" not in what:  # the plain step says the same
            assert c.step(buf, t, qq, vv, h, tau) == code, what
            assert list(tau) == [SENTINEL, SENTINEL] and c.state(buf) == before, what
    # a p that breaks a rule (c > 0): both steps refuse it with STEP_BAD_PARAMETER
    p = c.p(buf)
    p[names.index("c")] = -1.0
    before = c.state(buf)
    for run in (lambda: c.step_ref(buf, 0.0, q, v, dt, x, u, du, tau),
                lambda: c.step(buf, 0.0, q, v, dt, tau)):
        assert run() == STEP_BAD_PARAMETER
        assert list(tau) == [SENTINEL, SENTINEL] and c.state(buf) == before
    with pytest.raises(ValueError) as e:  # the rule Python names for the same p
        pkg.Controller().p = {"c": -1.0}
    c.lib.unicycle_controller_rule_id.restype = ctypes.c_char_p
    rule = c.lib.unicycle_controller_rule_id(c.lib.unicycle_controller_check(buf)).decode()
    assert rule and str(e.value).endswith(f"[{rule}]"), (rule, str(e.value))
    p[names.index("c")] = pkg.P_DEFAULT[names.index("c")]
    assert c.step_ref(buf, 0.0, q, v, dt, x, u, du, tau) == 0
    assert list(tau) != [SENTINEL, SENTINEL]


def test_header_says_there_is_no_planner_in_c(shared_package):
    uni = (shared_package("unicycle") / "unicycle_controller.h").read_text()
    assert ("int unicycle_controller_step_ref(unicycle_controller_t* c, unicycle_real t,"
            in uni)
    assert "There is no planner in C" in uni
    assert "#define UNICYCLE_NX_REF 3\n#define UNICYCLE_NU_REF 2\n#define UNICYCLE_NDU_REF 2" in uni
    # no planar symmetry, no step_ref: neither in the header nor in the C
    pkg = shared_package("knife_edge")
    for f in ("knife_edge_controller.h", "knife_edge_controller.c"):
        assert "step_ref" not in (pkg / f).read_text(), f
