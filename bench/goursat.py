"""The automatic chained form for m >= 3 inputs (issue 27 targets): search time and the
closed loop with the found transform against the spec's own.

Per model: the time of the extended Goursat search (``find_multichain``, its steps; the
target is <= 60 s on two cores), the found T1 beside the spec's, and ‖q(T) − q*‖ of the
package's ``simulate`` (the spec's case, T = 30 s, the paper's disturbance) for the package
generated with the spec's T1 and with ``--chained auto``, from the same q0 (the spec's
q0, or the given-T1 run's start for a spec that gives Z0).

    python bench/goursat.py [--models mobile_manipulator parallel_carts fire_truck
                             tests/models/tractor_steered_trailer.toml]
                            [--out bench/results/goursat.json]

Wall-clock times: report the machine's load (recorded in the JSON) with them.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import sympy as sp

HERE = Path(__file__).resolve().parent
MODELS = ["mobile_manipulator", "parallel_carts", "fire_truck",
          str(HERE.parent / "tests" / "models" / "tractor_steered_trailer.toml")]


def search(target: str) -> dict:
    """The search alone, timed, and the transform it constructs."""
    import codegen
    from codegen.model.reduction import reduce_dynamics
    from codegen.model.search.goursat import construct_multichain, find_multichain

    spec = codegen.load_model(target)
    red = reduce_dynamics(spec)
    t0 = time.perf_counter()
    mc = find_multichain(red.q, red.S, spec.angles, model=spec.source)
    seconds = time.perf_counter() - t0
    X, chains, _ = construct_multichain(red.q, red.S, mc)
    given = [sp.sstr(e) for e in spec.chained.T1] if spec.chained.T1 is not None else None
    return {"name": spec.name, "search_s": round(seconds, 2),
            "steps": [(s, round(t, 2)) for s, t in mc.steps], "flag": list(mc.flag),
            "lengths": list(mc.lengths), "T1_auto": [sp.sstr(e) for e in X],
            "chains_auto": [list(c) for c in chains], "T1_given": given,
            "chains_given": [list(c) for c in spec.chained.chains] if given else None}


def closed_loop(target: str, chained: str, out: Path, q0=None) -> dict:
    """Generate with ``chained`` ("spec" or "auto") and run the spec's case."""
    from codegen.pipeline import DeriveOptions, GenerateConfig, generate
    from codegen.tools.simulate import import_package

    t0 = time.perf_counter()
    g = generate(target, GenerateConfig(out=out / chained,
                                        derive=DeriveOptions(chained=chained)))
    gen_s = time.perf_counter() - t0
    pkg = import_package(g.path)
    t0 = time.perf_counter()
    res = pkg.simulate() if q0 is None else pkg.simulate(q0=q0)
    q = np.asarray(res["q"])
    return {"generate_s": round(gen_s, 1), "simulate_s": round(time.perf_counter() - t0, 1),
            "T": float(res["t"][-1]), "q0": q[0].tolist(),
            # q* = 0: the target of these specs (verify's "target inside the domain")
            "final_error": float(np.linalg.norm(q[-1]))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", nargs="+", default=MODELS)
    ap.add_argument("--out", default=str(HERE / "results" / "goursat.json"))
    args = ap.parse_args()
    rows = []
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        for target in args.models:
            row = search(target)
            given = closed_loop(target, "spec", Path(tmp))
            auto = closed_loop(target, "auto", Path(tmp), q0=np.asarray(given["q0"]))
            row.update(given=given, auto=auto)
            rows.append(row)
            print(f"{row['name']}: search {row['search_s']:.1f} s, ‖q(T) − q*‖ given "
                  f"{given['final_error']:.3e}, auto {auto['final_error']:.3e}", flush=True)
    print()
    print(f"{'model':26} {'flag':10} {'chains':8} {'search s':>8} {'|q(T)-q*| given':>16} "
          f"{'auto':>10}  same T1")
    for r in rows:
        same = r["T1_given"] is not None and all(
            sp.simplify(sp.sympify(a) - sp.sympify(b)) == 0
            for a, b in zip(r["T1_auto"], r["T1_given"], strict=True))
        r["same_T1"] = bool(same)
        print(f"{r['name']:26} {','.join(map(str, r['flag'])):10} "
              f"{','.join(map(str, r['lengths'])):8} {r['search_s']:8.1f} "
              f"{r['given']['final_error']:16.3e} {r['auto']['final_error']:10.3e}  "
              f"{'yes' if same else 'no'}")
    print()
    for r in rows:
        print(f"{r['name']}: transforms side by side (auto | given)")
        for i, a in enumerate(r["T1_auto"]):
            b = r["T1_given"][i] if r["T1_given"] else "-"
            print(f"  X{i + 1}: {a:55} | {b}")
    result = {"load_before": load, "load_after": os.getloadavg(), "cpus": os.cpu_count(),
              "rows": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
