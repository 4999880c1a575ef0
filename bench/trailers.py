"""The N-trailer family at scale: spec -> compiled package for trailers:K, stage by stage.

Each K runs in a fresh process (cold caches, its own peak memory) with a wall-clock budget;
the parent records the time of every stage (the derivation's stages, the law and its CasADi
functions, the C code, the compile), the peak resident memory and where a run that did not
finish was. Then the growth per added trailer and the fitted exponent of t ~ n^p.

    python bench/trailers.py [--K 0 1 2 3] [--budget 1200] [--out bench/results/trailers.json]

Report the machine's load (``uptime``) with the numbers: they are wall-clock times.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _child(target: str, out: str, budget: str) -> None:
    """Generate ``target`` into ``out`` (derivation limit ``budget`` s), printing one JSON
    line per stage as it starts."""
    import resource

    t0 = time.perf_counter()

    def say(stage: str) -> None:
        print(json.dumps({"at": time.perf_counter() - t0, "stage": stage}), flush=True)

    from codegen.pipeline import DeriveOptions, GenerateConfig, generate

    cfg = GenerateConfig(out=Path(out), derive=DeriveOptions(time_limit=float(budget)))
    g = generate(target, cfg, progress=say)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"done": True, "timings": g.timings, "peak_mib": peak,
                      "compiled": g.compiled}), flush=True)


def run_one(K: int, budget: float) -> dict:
    """One cold generation of trailers:K within ``budget`` seconds."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--_child", f"trailers:{K}", out,
               str(budget)]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            stdout, stderr = proc.communicate(timeout=budget)
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, stderr = proc.communicate()
        wall = time.perf_counter() - t0
    events = [json.loads(line) for line in stdout.splitlines() if line.startswith("{")]
    done = next((e for e in events if e.get("done")), None)
    stages = [e for e in events if "stage" in e]
    row = {"K": K, "n": K + 3, "wall_s": round(wall, 2), "finished": done is not None,
           "stages": [(e["stage"], round(e["at"], 2)) for e in stages]}
    if done:
        row.update(timings={k: round(v, 2) for k, v in done["timings"].items()},
                   peak_mib=round(done["peak_mib"], 1), compiled=done["compiled"])
    else:
        row["stopped_in"] = stages[-1]["stage"] if stages else "start"
        row["error"] = (stderr.strip().splitlines() or [""])[-1][:300]
    return row


def growth(rows: list[dict]) -> dict:
    """Ratio of total time per added trailer and the exponent p of t ~ n^p (least squares
    on the finished runs with K >= 1, where the derivation dominates)."""
    done = [r for r in rows if r["finished"] and r["K"] >= 1]
    if len(done) < 2:
        return {}
    ts = [r["timings"]["total"] for r in done]
    ns = [r["n"] for r in done]
    ratios = [round(b / a, 2) for a, b in zip(ts, ts[1:], strict=False)]
    xs, ys = [math.log(n) for n in ns], [math.log(t) for t in ts]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    p = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sum(
        (x - mx) ** 2 for x in xs)
    return {"ratio_per_trailer": ratios, "exponent_in_n": round(p, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--K", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    ap.add_argument("--budget", type=float, default=1200.0, help="seconds per K")
    ap.add_argument("--total", type=float, default=1200.0, help="seconds for all K")
    ap.add_argument("--out", default=str(HERE / "results" / "trailers.json"))
    ap.add_argument("--_child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._child:
        _child(*args._child)
        return
    load = os.getloadavg()
    rows, start = [], time.perf_counter()
    for K in args.K:
        left = args.total - (time.perf_counter() - start)
        if left <= 1:
            break
        row = run_one(K, min(args.budget, left))
        rows.append(row)
        t = row.get("timings", {}).get("total")
        print(f"K = {K} (n = {K + 3}): " + (f"{t:.1f} s, peak {row['peak_mib']:.0f} MiB, "
                                             + ", ".join(f"{k} {v:.1f}" for k, v in
                                                         row["timings"].items())
                                             if row["finished"] else
                                             f"not finished in {row['wall_s']:.0f} s "
                                             f"(in {row['stopped_in']})"), flush=True)
        if not row["finished"]:
            break
    result = {"load_before": load, "load_after": os.getloadavg(), "rows": rows,
              "growth": growth(rows)}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["growth"]))


if __name__ == "__main__":
    main()
