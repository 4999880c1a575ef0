"""Tracking the package references (issue 26): circle r = 2 m and figure-eight a = 2 at
0.5 m/s, from 0.5 m to the right of the reference's start at rest, with and without the
paper's disturbance (``disturbance_signal``), on the unicycle, the car and
``unicycle_trailer``: ``Controller(reference=...)`` + ``Plant.rk4`` by hand, dt = 1 ms.

Per run: the steady error of the position point (max over the last 10 s), max |τ| (all of
it and after the first 5 s), the frame switches and the τ jump at them: max over the
switches after 5 s of |τ_k+1 − τ_k| at the switch over the largest step-to-step change in
the 100 ms before it (≤ 1: no kick).

    python bench/tracking.py [--models unicycle car ...] [--refs circle figure8] [--T 40]
        [--gen DIR]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

MODELS = ("unicycle", "car", "unicycle_trailer")


def run(pkg, ref, T: float, dt: float, dist: bool) -> dict:
    ctl, plant = pkg.Controller(reference=ref), pkg.Plant()
    q = ref.at(0.0).q.copy()
    h = q[2]
    q[0] += 0.5 * math.sin(h)
    q[1] -= 0.5 * math.cos(h)
    v = np.zeros(pkg.N_V)
    N = int(round(T / dt))
    W = pkg.disturbance_signal(N, dt) if dist else None
    err, taus, frames = np.zeros(N), np.zeros((N, pkg.N_TAU)), []
    for k in range(N):
        taus[k] = ctl.step(k * dt, q, v, dt)
        frames.append(tuple(ref.reference(k * dt)[0]))
        q, v = plant.rk4(q, v, taus[k], dt, None if W is None else W[k])
        err[k] = np.hypot(*(q[:2] - ref.at((k + 1) * dt).q[:2]))
    jumps = np.abs(np.diff(taus, axis=0)).max(axis=1)  # jumps[i] = |τ_{i+1} − τ_i|
    sw = [k for k in range(1, N) if frames[k] != frames[k - 1]]
    late = [k for k in sw if k * dt >= 5.0 and k > 101]
    ratio = max((jumps[k - 1] / max(jumps[k - 101:k - 1].max(), 1e-300) for k in late),
                default=math.nan)
    return {"steady": float(err[-int(10.0 / dt):].max()), "tau": float(np.abs(taus).max()),
            "tau_late": float(np.abs(taus[int(5.0 / dt):]).max()), "switches": len(sw),
            "jump": max((float(jumps[k - 1]) for k in late), default=math.nan),
            "jump_ratio": float(ratio)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="*", default=list(MODELS))
    ap.add_argument("--refs", nargs="*", default=["circle", "figure8"])
    ap.add_argument("--T", type=float, default=40.0)
    ap.add_argument("--gen")
    a = ap.parse_args()
    from codegen.pipeline import GenerateConfig, generate
    from codegen.tools.simulate import import_package

    gen = Path(a.gen) if a.gen else Path(tempfile.mkdtemp(prefix="nh_track_"))
    print(f"{'model':18} {'ref':8} {'dist':5} {'steady err':>11} {'max|tau|':>9} "
          f"{'after 5s':>9} {'switches':>8} {'jump':>8} {'jump/prev':>9} {'wall':>6}")
    for name in a.models:
        if not (gen / name / "metadata.json").is_file():
            generate(name, GenerateConfig(out=gen))
        pkg = import_package(gen / name)
        for kind in a.refs:
            ref = pkg.circle(2.0, 0.5) if kind == "circle" else pkg.figure8(2.0, 0.5)
            for dist in (False, True):
                t0 = time.perf_counter()
                try:
                    r = run(pkg, ref, a.T, 1e-3, dist)
                except ValueError as exc:
                    print(f"{name:18} {kind:8} {dist!s:5} failed: {exc}"[:160])
                    continue
                print(f"{name:18} {kind:8} {dist!s:5} {r['steady']:11.3g} {r['tau']:9.3g} "
                      f"{r['tau_late']:9.3g} {r['switches']:8d} {r['jump']:8.3g} "
                      f"{r['jump_ratio']:9.3g} {time.perf_counter() - t0:5.0f}s", flush=True)


if __name__ == "__main__":
    main()
