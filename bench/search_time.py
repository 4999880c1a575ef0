"""Time of the automatic chained-form search (issue 5) per bundled two-input model.

Usage: python bench/search_time.py  (prints a table; run on a quiet machine)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import codegen  # noqa: E402
from codegen.model.reduction import reduce_dynamics  # noqa: E402
from codegen.model.search import find_chained_hints  # noqa: E402


def main() -> None:
    print(f"{'model':<24}{'n':>3}  {'search s':>9}  h1 | h2")
    for name in codegen.list_models():
        spec = codegen.load_model(name)
        if spec.m != 2:
            continue
        red = reduce_dynamics(spec)
        t0 = time.perf_counter()
        hints = find_chained_hints(red.q, red.S, spec.angles, model=name)
        dt = time.perf_counter() - t0
        print(f"{name:<24}{spec.n:>3}  {dt:>9.2f}  {hints.h1} | {hints.h2}")


if __name__ == "__main__":
    main()
