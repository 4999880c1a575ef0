"""The planner (issue 26) on every bundled planar model: time per plan, segments, duration.

Each model is generated once (into a temporary folder, or ``--gen DIR``); then from
q = 0 at rest ``plan`` is called toward (2, -1, 0.5), parallel parking (0, 1, 0) and the
turn-around (-2, 0, pi), each ``--repeat`` times after one warm-up call (which builds the
mapped functions); the median wall and CPU time per plan are reported with the machine's
load (the CPU time of this process is the better measure on a busy machine).

    python bench/plan.py [--models car unicycle ...] [--gen DIR] [--repeat 5]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

GOALS = {"goal": (2.0, -1.0, 0.5), "parallel": (0.0, 1.0, 0.0), "turn": (-2.0, 0.0, math.pi)}


def planar_models() -> list[str]:
    from codegen.spec.reader import list_models, load_model

    return [m for m in list_models() if load_model(m).planar is not None]


def bench(name: str, gen: Path, repeat: int) -> list[dict]:
    from codegen.pipeline import GenerateConfig, generate
    from codegen.tools.simulate import import_package

    if not (gen / name / "metadata.json").is_file():
        generate(name, GenerateConfig(out=gen))
    pkg = import_package(gen / name)
    q0 = np.zeros(pkg.N_Q)
    rows = []
    for case, goal in GOALS.items():
        try:
            pkg.plan(q0, goal)
        except ValueError as exc:
            rows.append({"model": name, "case": case, "refused": str(exc)})
            continue
        times, cpu = [], []
        for _ in range(repeat):
            t, c = time.perf_counter(), time.process_time()
            tr = pkg.plan(q0, goal)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        rows.append({"model": name, "case": case, "ms": 1e3 * float(np.median(times)),
                     "cpu_ms": 1e3 * float(np.median(cpu)),
                     "segments": len(tr.segments), "duration": tr.duration})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="*")
    ap.add_argument("--gen")
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    gen = Path(a.gen) if a.gen else Path(tempfile.mkdtemp(prefix="nh_plan_"))
    print(f"load average before: {os.getloadavg()}")
    for name in a.models or planar_models():
        for r in bench(name, gen, a.repeat):
            if "refused" in r:
                print(f"{r['model']:24s} {r['case']:9s} refused: {r['refused']}")
            else:
                print(f"{r['model']:24s} {r['case']:9s} {r['ms']:7.1f} ms "
                      f"(cpu {r['cpu_ms']:5.1f} ms)  "
                      f"{r['segments']} segment(s)  T = {r['duration']:.2f} s")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
