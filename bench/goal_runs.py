"""Planned goal runs (issue 26 targets): ``simulate(q0=0, goal=G, plan=True)`` with the
paper's disturbance, for the spec's law and the homogeneous variant.

Per model and goal: the plan's duration and segments, ‖q − goal_q‖ at the planned
duration + 10 s (the target: ≤ 1e-3), the largest tracking error of the position point
during the plan, the error at the plan's end (the handover), the least domain value
relative to its value at the chained origin (> 0: never left the domain) and max |τ|.

    python bench/goal_runs.py [--models unicycle car unicycle_trailer] [--laws spec hom]
                              [--out bench/results/goal_runs.json]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
GOALS = {"goal (2, -1, 0.5)": (2.0, -1.0, 0.5), "parallel parking (0, 1, 0)": (0.0, 1.0, 0.0),
         "turn-around (-2, 0, pi)": (-2.0, 0.0, math.pi)}


def _package(target: str, law: str, out: Path):
    from codegen.pipeline import GenerateConfig, generate
    from codegen.spec.variant import controller_variant
    from codegen.tools.simulate import ensure_package, import_package

    if law == "spec":
        return import_package(ensure_package(target, out=out))
    spec = out / f"{target}_hom.toml"
    spec.write_text(controller_variant(target, "hom", law="homogeneous"))
    return import_package(generate(str(spec), GenerateConfig(out=out)).path)


def measure(pkg, goal: tuple[float, float, float]) -> dict:
    """One planned run from q = 0 to ``goal`` (see the module docstring)."""
    t0 = time.perf_counter()
    try:
        res = pkg.simulate(q0=np.zeros(pkg.N_Q), goal=goal, plan=True)
    except pkg.SimulationError as exc:
        return {"diverged": str(exc)[:160]}
    except ValueError as exc:
        return {"refused": str(exc)[:160]}
    tr, t = res["plan"], res["t"]
    err = np.linalg.norm(res["q"] - pkg.goal_q(goal), axis=1)
    during = t <= tr.duration
    k_end = int(np.argmin(np.abs(t - tr.duration)))
    dom0 = np.array(pkg.metadata.get("domain_origin") or [], dtype=float)
    margin = math.inf
    if dom0.size:  # every sample, in the frame of the goal (the plan's segments: theirs)
        D = np.asarray(pkg.functions["domain"].map(len(t))(res["q"].T,
                                                                res["p_steps"].T), dtype=float)
        margin = float(np.min(np.abs(D) / np.abs(dom0)[:, None]))
    return {"duration": tr.duration, "segments": len(tr.segments),
            "final_error": float(err[-1]), "handover_error": float(err[k_end]),
            "max_tracking_error": float(res["position_error"][during].max()),
            "domain_margin": margin, "max_tau": float(np.abs(res["tau"]).max()),
            "seconds": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", nargs="+", default=["unicycle", "car", "unicycle_trailer"])
    ap.add_argument("--laws", nargs="+", default=["spec", "hom"], choices=["spec", "hom"])
    ap.add_argument("--out", default=str(HERE / "results" / "goal_runs.json"))
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for model in args.models:
            for law in args.laws:
                pkg = _package(model, law, Path(tmp))
                for label, goal in GOALS.items():
                    row = {"model": model, "law": law, "case": label, **measure(pkg, goal)}
                    rows.append(row)
                    print(json.dumps(row), flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
