"""Does the derivation take the same time under every hash seed? (issue 14)

For each bundled model (and any extra targets) run ``derive`` and the control law in a
fresh process under PYTHONHASHSEED = 0 … 7 and record the wall time of each; a randomised
or hash-seed-dependent algorithm shows as a spread (a stall as an outlier). The report is
the min, median and max per model and max / min.

    python bench/seeds.py [--extra trailers:3] [--seeds 8] [--out bench/results/seeds.json]

Report the machine's load (``uptime``) with the numbers: they are wall-clock times.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
_CHILD = """
import time, json
t0 = time.perf_counter()
import codegen
from codegen.laws import design_law
t1 = time.perf_counter()
design_law(codegen.derive({target!r}))
print(json.dumps({{"import": t1 - t0, "derive_and_law": time.perf_counter() - t1}}))
"""


def run(target: str, seed: int) -> float:
    """Seconds of derive + law for ``target`` under PYTHONHASHSEED = seed (fresh process)."""
    res = subprocess.run([sys.executable, "-c", _CHILD.format(target=target)],
                         env={**os.environ, "PYTHONHASHSEED": str(seed)},
                         capture_output=True, text=True, check=True, cwd=HERE.parent)
    return json.loads(res.stdout.strip().splitlines()[-1])["derive_and_law"]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--extra", nargs="*", default=["trailers:3"])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "seeds.json")
    a = ap.parse_args(argv)
    sys.path.insert(0, str(HERE.parent))
    import codegen

    rows = []
    load_before = os.getloadavg()
    for target in [*codegen.list_models(), *a.extra]:
        times = [run(target, s) for s in range(a.seeds)]
        row = {"target": target, "seconds": [round(t, 3) for t in times],
               "min": round(min(times), 3), "median": round(statistics.median(times), 3),
               "max": round(max(times), 3), "max_over_min": round(max(times) / min(times), 3)}
        rows.append(row)
        print(f"{target:24s} min {row['min']:8.2f}  median {row['median']:8.2f}  "
              f"max {row['max']:8.2f}  max/min {row['max_over_min']:.2f}", flush=True)
    out = {"load_before": load_before, "load_after": os.getloadavg(), "seeds": a.seeds,
           "rows": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
