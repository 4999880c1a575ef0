"""What one RK4 plant step costs next to one ``rhs`` (issue 28 §3: ``Plant.rk4`` at most
6x ``Plant.rhs`` in the same run).

    python bench/plant_rk4.py [MODEL] [CALLS]   # default: unicycle, 20000

Generates MODEL into a temporary directory and times, in one process and alternating
five rounds of CALLS calls each: ``Plant.rhs``, ``Plant.rk4`` (one call of the compiled
``plant_rk4``) and the RK4 step written in Python over four ``rhs`` calls (what
``Plant.rk4`` was before). Prints µs per call (fastest round), the ratios, and the largest
difference between the compiled step and the Python one (0 when the compiled arithmetic
is the same, operation for operation).
"""

from __future__ import annotations

import sys
import tempfile
import time

import numpy as np

import codegen
from codegen.pipeline import GenerateConfig
from codegen.tools.simulate import import_package


def main(model: str = "unicycle", calls: int = 20000) -> None:
    out = tempfile.mkdtemp(prefix="nh_rk4_")
    pkg = import_package(codegen.generate(model, GenerateConfig(out=out)).path)
    plant = pkg.Plant()
    rng = np.random.default_rng(0)
    q, v = rng.uniform(-1, 1, pkg.N_Q), rng.uniform(-1, 1, pkg.N_V)
    tau, h = rng.uniform(-1, 1, pkg.N_TAU), 1e-3

    def python_rk4(q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k1q, k1v = plant.rhs(q, v, tau)
        k2q, k2v = plant.rhs(q + h / 2 * k1q, v + h / 2 * k1v, tau)
        k3q, k3v = plant.rhs(q + h / 2 * k2q, v + h / 2 * k2v, tau)
        k4q, k4v = plant.rhs(q + h * k3q, v + h * k3v, tau)
        return (q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q),
                v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))

    cases = {"rhs": lambda: plant.rhs(q, v, tau), "rk4": lambda: plant.rk4(q, v, tau, h),
             "python rk4": lambda: python_rk4(q, v)}
    best = dict.fromkeys(cases, float("inf"))
    for _ in range(5):
        for key, fn in cases.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            best[key] = min(best[key], (time.perf_counter() - t0) / calls * 1e6)
    diff = max(float(np.abs(a - b).max())
               for a, b in zip(plant.rk4(q, v, tau, h), python_rk4(q, v), strict=True))
    print(f"{model}: " + ", ".join(f"{k} {t:.2f} us" for k, t in best.items()))
    print(f"rk4 / rhs = {best['rk4'] / best['rhs']:.2f} (at most 6); python rk4 / rhs = "
          f"{best['python rk4'] / best['rhs']:.2f}; max |compiled - python| = {diff:g}")


if __name__ == "__main__":
    main(*(sys.argv[1:2] or ["unicycle"]), *[int(a) for a in sys.argv[2:3]])
