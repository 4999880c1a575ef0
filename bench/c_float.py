"""The standalone C in single precision against double: one step at random measurements
and the default closed loop (``tests/test_c_float.py`` holds the build to these numbers).

    python bench/c_float.py     # prints the numbers and writes bench/results/c_float.json

The harness compiles ``NAME_controller.c`` twice (``-DNAME_REAL=float
-fsingle-precision-constant`` and the default double) into shared libraries with a small
shim that converts at its boundary; the closed loop is an RK4 plant in double
(``Plant.rhs``) with τ held per step.
"""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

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


class CBuild:
    """The standalone C of a package (``real`` "double" or "float") with a ctypes shim."""

    def __init__(self, pkg, path, tmp_path, real: str):
        name = pkg.metadata["name"]
        self.nq, self.nv, self.ntau = pkg.N_Q, pkg.N_V, pkg.N_TAU
        src = tmp_path / f"harness_{name}_{real}.c"
        src.write_text(HARNESS.format(name=name, NQ=self.nq, NV=self.nv, NTAU=self.ntau))
        # one file per model and type: the loader returns a library loaded from the same path
        lib = tmp_path / f"harness_{name}_{real}.so"
        flags = [f"-D{name.upper()}_REAL=float", *FLOAT] if real == "float" else []
        res = subprocess.run([CC, *STRICT, *flags, "-O2", "-fPIC", "-shared", f"-I{path}",
                              "-o", str(lib), str(src), str(path / f"{name}_controller.c"),
                              "-lm"], capture_output=True, text=True)
        if res.returncode != 0 or res.stderr:
            raise RuntimeError(f"the {real} build is not clean: {res.stderr}")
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
        if rc != 0:
            raise RuntimeError(f"the controller step returned {rc}")
        return self.tau.copy()


def step_errors(pkg, dbl: CBuild, flt: CBuild, points: int = 300, seed: int = 11,
                s_min: float = 1e-3) -> tuple[float, int]:
    """The largest |τ_float − τ_double| / max(|τ_double|, 1) of one step from the initial
    state at ``points`` random (t, q, v), over the points with min |s| > ``s_min`` (where
    sgn(s) is the same in both precisions), and how many points that was."""
    rng = np.random.default_rng(seed)
    worst, compared = 0.0, 0
    for _ in range(points):
        t = rng.uniform(0, 30)
        q = rng.uniform(-1, 1, pkg.N_Q)
        v = rng.uniform(-1, 1, pkg.N_V)
        dbl.init()
        flt.init()
        td = dbl.step(t, q, v, 1e-3)
        tf = flt.step(t, q, v, 1e-3)
        if np.min(np.abs(dbl.s)) < s_min:
            continue
        compared += 1
        worst = max(worst, float(np.max(np.abs(tf - td))) / max(float(np.max(np.abs(td))), 1.0))
    return worst, compared


def closed_loop(pkg, ctl, T=30.0, dt=1e-3):
    """The spec's default case (no disturbance) with τ held per step, RK4 through Plant."""
    plant = pkg.Plant()
    res0 = pkg.simulate(T=dt, dt=dt, disturbance=None)
    q, v = res0["q"][0].copy(), res0["v"][0].copy()
    ctl.init()
    max_tau = 0.0
    for k in range(int(round(T / dt))):
        tau = ctl.step(k * dt, q, v, dt)
        max_tau = max(max_tau, float(np.max(np.abs(tau))))
        q, v = plant.rk4(q, v, tau, dt)
    Z = np.asarray(pkg.functions["Z"](q, pkg.params())).ravel()
    return q, float(np.linalg.norm(Z)), max_tau


def main() -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from codegen.pipeline import GenerateConfig, generate
    from codegen.tools.simulate import import_package

    out, tmp = Path(tempfile.mkdtemp()), Path(tempfile.mkdtemp())
    results = {}
    for name in ("unicycle", "car"):
        path = generate(name, GenerateConfig(out=out)).path
        pkg = import_package(path)
        dbl, flt = (CBuild(pkg, path, tmp, r) for r in ("double", "float"))
        worst, n = step_errors(pkg, dbl, flt)
        results[name] = {"step_rel_error": worst, "points": n}
        if name == "unicycle":
            _, zd, taud = closed_loop(pkg, dbl)
            _, zf, tauf = closed_loop(pkg, flt)
            results[name].update(Z_end_double=zd, Z_end_float=zf, max_tau_double=taud,
                                 max_tau_float=tauf)
        print(name, json.dumps(results[name]))
    dest = Path(__file__).resolve().parent / "results" / "c_float.json"
    dest.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {dest}")


if __name__ == "__main__":
    main()
