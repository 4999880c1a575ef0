"""The standalone C in single precision (``-DNAME_REAL=float``) against the double build:
every value of the controller in float, libm in float (no double arithmetic left: the build
is clean under -Wdouble-promotion with -fsingle-precision-constant), the same τ to the
stated tolerance, and the same closed loop on the spec's default case."""

import ctypes
import shutil
import subprocess

import numpy as np
import pytest

from codegen.tools.simulate import import_package

CC = shutil.which("cc")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-Wmissing-prototypes"]
FLOAT = ["-fsingle-precision-constant", "-Wdouble-promotion"]

#: a ctypes-friendly shim over one static controller, in double at its boundary
HARNESS = r"""
#include "{name}_controller.h"
static {name}_controller_t c;
void h_init(void);
int h_step(double t, const double* q, const double* v, double dt, double* tau, double* s);
void h_init(void) {{ {name}_controller_init(&c); }}
int h_step(double t, const double* q, const double* v, double dt, double* tau, double* s) {{
  {name}_real qq[{NQ}], vv[{NV}], tt[{NTAU}];
  int i, rc;
  for (i = 0; i < {NQ}; ++i) qq[i] = ({name}_real)q[i];
  for (i = 0; i < {NV}; ++i) vv[i] = ({name}_real)v[i];
  rc = {name}_controller_step(&c, ({name}_real)t, qq, vv, ({name}_real)dt, tt);
  for (i = 0; i < {NTAU}; ++i) tau[i] = tt[i];
  for (i = 0; i < {NV}; ++i) s[i] = c.s[i];
  return rc;
}}
"""

#: tolerances this test holds the float build to (measured: see the README)
STEP_RTOL = 1e-4


class _Build:
    def __init__(self, pkg, path, tmp_path, real: str):
        name = pkg.metadata["name"]
        self.nq, self.nv, self.ntau = pkg.N_Q, pkg.N_V, pkg.N_TAU
        src = tmp_path / f"harness_{real}.c"
        src.write_text(HARNESS.format(name=name, NQ=self.nq, NV=self.nv, NTAU=self.ntau))
        lib = tmp_path / f"harness_{real}.so"
        flags = [f"-D{name.upper()}_REAL=float", *FLOAT] if real == "float" else []
        res = subprocess.run([CC, *STRICT, *flags, "-O2", "-fPIC", "-shared", f"-I{path}",
                              "-o", str(lib), str(src), str(path / f"{name}_controller.c"),
                              "-lm"], capture_output=True, text=True)
        assert res.returncode == 0 and res.stderr == "", res.stderr
        self.lib = ctypes.CDLL(str(lib))
        dp = ctypes.POINTER(ctypes.c_double)
        self.lib.h_step.argtypes = [ctypes.c_double, dp, dp, ctypes.c_double, dp, dp]
        self.tau, self.s = np.zeros(self.ntau), np.zeros(self.nv)
        self._dp = dp

    def init(self) -> None:
        self.lib.h_init()

    def step(self, t, q, v, dt):
        q, v = np.ascontiguousarray(q, float), np.ascontiguousarray(v, float)
        rc = self.lib.h_step(t, q.ctypes.data_as(self._dp), v.ctypes.data_as(self._dp), dt,
                             self.tau.ctypes.data_as(self._dp), self.s.ctypes.data_as(self._dp))
        assert rc == 0, rc
        return self.tau.copy()


@pytest.fixture(scope="module")
def builds(shared_package, tmp_path_factory):
    assert CC, "a C compiler 'cc' is needed"
    out = {}
    for name in ("unicycle", "car"):
        path = shared_package(name)
        pkg = import_package(path)
        tmp = tmp_path_factory.mktemp(f"float_{name}")
        out[name] = (pkg, _Build(pkg, path, tmp, "double"), _Build(pkg, path, tmp, "float"))
    return out


@pytest.mark.parametrize("name", ["unicycle", "car"])
def test_float_step_agrees_with_double(builds, name):
    """One step from the initial controller state at 300 random measurements: τ relative to
    max(|τ|, 1) within STEP_RTOL, away from the switching surface (|s| > 1e-3, where sgn(s)
    is the same in both precisions); the double build is the Python Controller's."""
    pkg, dbl, flt = builds[name]
    rng = np.random.default_rng(11)
    worst, compared = 0.0, 0
    for _ in range(300):
        t = rng.uniform(0, 30)
        q = rng.uniform(-1, 1, pkg.N_Q)
        v = rng.uniform(-1, 1, pkg.N_V)
        dbl.init()
        flt.init()
        td = dbl.step(t, q, v, 1e-3)
        assert np.allclose(td, pkg.Controller().step(t, q, v, 1e-3), rtol=1e-12, atol=1e-14)
        tf = flt.step(t, q, v, 1e-3)
        if np.min(np.abs(dbl.s)) < 1e-3:
            continue
        compared += 1
        worst = max(worst, float(np.max(np.abs(tf - td))) / max(float(np.max(np.abs(td))), 1.0))
    assert compared > 200
    assert worst <= STEP_RTOL, worst
    assert worst > 0  # the float build is really in float


def _closed_loop(pkg, ctl, T=30.0, dt=1e-3):
    """The spec's default case (no disturbance) with τ held per step, RK4 through Plant."""
    plant = pkg.Plant()
    res0 = pkg.simulate(T=dt, dt=dt, disturbance=None)
    q, v = res0["q"][0].copy(), res0["v"][0].copy()
    ctl.init()
    max_tau = 0.0
    for k in range(int(round(T / dt))):
        tau = ctl.step(k * dt, q, v, dt)
        max_tau = max(max_tau, float(np.max(np.abs(tau))))

        def f(qq, vv, tau=tau):
            return plant.rhs(qq, vv, tau)

        k1 = f(q, v)
        k2 = f(q + dt / 2 * k1[0], v + dt / 2 * k1[1])
        k3 = f(q + dt / 2 * k2[0], v + dt / 2 * k2[1])
        k4 = f(q + dt * k3[0], v + dt * k3[1])
        q = q + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    Z = np.asarray(pkg.functions["Z"](q, pkg.params())).ravel()
    return q, float(np.linalg.norm(Z)), max_tau


def test_float_closed_loop_matches_double(builds):
    """30 s of the unicycle's default case driven by each build: the double loop is
    simulate(sampled=True) (same arithmetic); the float loop ends at the same |Z| to 1e-3
    relative and the same max |τ|, i.e. single precision keeps the closed loop."""
    pkg, dbl, flt = builds["unicycle"]
    qd, zd, taud = _closed_loop(pkg, dbl)
    ref = pkg.simulate(T=30.0, dt=1e-3, disturbance=None, sampled=True)
    assert np.allclose(qd, ref["q"][-1], rtol=1e-7, atol=1e-9)
    qf, zf, tauf = _closed_loop(pkg, flt)
    assert zd < 0.5 * np.linalg.norm(ref["Z"][0])  # it converges
    assert abs(zf - zd) <= 1e-3 * zd, (zf, zd)
    assert abs(tauf - taud) <= 1e-4 * taud, (tauf, taud)
