"""Benchmarks of nhcodegen: closed loop, controller call, generation time, Monte Carlo.

A script, not part of the test suite. Run from the repository root:

    python bench/run.py            # everything (several minutes)
    python bench/run.py --quick    # smoke run: shorter horizons, fewer calls and runs
    python bench/run.py --only 1   # one section: 1/closed-loop, 2/controller,
                                   # 3/generation, 4/monte-carlo (repeatable, or 1,3)

Prints one table per section and the targets (met / missed by how much), and writes
everything with the machine info to ``bench/results/latest.json``. See bench/README.md.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
import timeit
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

RESULTS = HERE / "results" / "latest.json"
#: where ``--quick`` writes (not tracked: .gitignore)
QUICK_RESULTS = HERE / "results" / "quick.json"
SECTIONS = {"1": "closed-loop", "2": "controller", "3": "generation", "4": "monte-carlo"}
Z0 = (1.0, 1.0, 1.0)          # NOTES item 8
THETA_HAT0 = (0.5, 0.5)
THETA_TRUE = (1.0, 1.0)
DT = 1e-3
GEN_TIMEOUT = 600.0           # seconds per generation (section 3)

# Targets from the issue: (key, label, target value, unit, "max" = at most, "min" = at least)
TARGETS = {
    "closed_loop_us_per_step": ("closed loop, generated simulate", 0.5, "us/step", "max"),
    "closed_loop_floor_us_per_step": ("closed loop, sim_chunk via buffer (info: floor)", 0.5,
                                      "us/step", "max"),
    "speedup_vs_numpy": ("speed-up of generated vs numpy RK4 loop", 1000.0, "x", "min"),
    "controller_step_us": ("Controller.step", 1.0, "us/call", "max"),
    "plant_rhs_ratio": ("Plant.rhs / hand buffer wrapper (same run)", 1.5, "x", "max"),
    "lean_loop_ratio": ("sim_chunk_z / hand CasADi loop (same run)", 0.5, "x", "max"),
    "monte_carlo_batched_ratio": ("batched sweep / threads sweep, runs/s (same run)", 3.0,
                                  "x", "min"),
    "generate_unicycle_s": ("unicycle spec -> compiled package", 3.0, "s", "max"),
    "generate_two_trailers_s": ("two-trailer (n = 5) spec -> compiled package", 30.0, "s",
                                "max"),
    "monte_carlo_runs_per_s": ("Monte Carlo, 30 s runs", 200.0, "runs/s", "min"),
}


# ----------------------------------------------------------------------------- output

def table(title: str, head: list[str], rows: list[list], note: str = "") -> str:
    """A plain-text table (right-aligned numbers, left-aligned first column)."""
    cells = [[_fmt(c) for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h)
              for i, h in enumerate(head)]
    line = "  ".join(h.ljust(w) if i == 0 else h.rjust(w)
                     for i, (h, w) in enumerate(zip(head, widths, strict=True)))
    out = [f"\n== {title} ==", line, "-" * len(line)]
    for r in cells:
        out.append("  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                             for i, (c, w) in enumerate(zip(r, widths, strict=True))))
    if note:
        out.append(textwrap.fill(note, width=max(len(line), 72)))
    text = "\n".join(out)
    print(text, flush=True)
    return text


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        x = float(x)
        if not math.isfinite(x):
            return str(x)
        if x == 0:
            return "0"
        if abs(x) >= 1e5 or abs(x) < 1e-3:
            return f"{x:.3g}"
        if abs(x) >= 100:
            return f"{x:.0f}"
        return f"{x:.3g}"
    return str(x)


def verdict(key: str, value: float | None) -> dict:
    """Compare one measurement with its target: met, or missed by a factor."""
    label, target, unit, kind = TARGETS[key]
    out = {"key": key, "what": label, "target": target, "unit": unit, "kind": kind,
           "measured": value}
    if value is None or not math.isfinite(value):
        out.update(met=False, text="not measured")
        return out
    ok = value <= target if kind == "max" else value >= target
    factor = (value / target if kind == "max" else target / value) if value else math.inf
    if ok:
        margin = (target / value if kind == "max" else value / target) if value else math.inf
        out.update(met=True, factor=factor, text=f"met ({margin:.2g}x margin)")
    else:
        out.update(met=False, factor=factor,
                   text=f"MISSED by {factor:.3g}x ({'slower' if kind == 'max' else 'short'})")
    return out


def target_rows(verdicts: list[dict]) -> list[list]:
    sign = {"max": "<=", "min": ">="}
    return [[v["what"], v["measured"], f"{sign[v['kind']]} {v['target']:g} {v['unit']}",
             v["text"]] for v in verdicts]


# ----------------------------------------------------------------------------- machine

def machine_info() -> dict:
    import casadi
    import scipy
    import sympy

    cpu = ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break

    def git(*args: str) -> str:
        try:
            r = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                               timeout=20)
            return r.stdout.rstrip() if r.returncode == 0 else ""
        except (OSError, subprocess.TimeoutExpired):
            return ""

    dirty = git("status", "--porcelain", "--untracked-files=no")
    return {
        "processor": platform.processor(),
        "cpu_model": cpu,
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "casadi": casadi.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "sympy": sympy.__version__,
        "git_commit": git("rev-parse", "HEAD"),
        "git_dirty": bool(dirty),
        "git_dirty_files": dirty.splitlines() if dirty else [],
        "loadavg_start": list(os.getloadavg()),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


# ----------------------------------------------------------------------------- package

def make_package(workdir: Path, name: str = "unicycle") -> tuple[Path, dict]:
    """A fresh compiled package of ``name`` from the current code (not ``generated/``)."""
    from codegen.pipeline import GenerateConfig, generate

    g = generate(name, GenerateConfig(out=workdir))
    if not g.compiled:
        print(f"WARNING: {name} was not compiled; the package uses the CasADi VM",
              file=sys.stderr)
    return g.path, dict(g.timings)


def best_of(fn, repeat: int) -> tuple[float, object]:
    """Minimum wall time over ``repeat`` calls, and the last result."""
    best, res = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = fn()
        best = min(best, time.perf_counter() - t0)
    return best, res


# ----------------------------------------------------------------------------- section 1

def sympy_closed_loop(name: str = "unicycle"):
    """The usual sympy workflow: one closed-loop ẋ(t, x) expression, lambdified to numpy.

    Built from the derivation's pieces (Z(q), u = T2⁻¹v, u_r, u̇_r, s, Φ, B3⁺ and the
    plant M1 v̇ = B1 τ − C1 v − G1), all substituted into one expression with the paper's
    numbers for the gains and the true θ; then ``sympy.lambdify`` (default: no CSE).
    """
    import sympy as sp

    import codegen
    from codegen.laws.paper import control_law

    d = codegen.derive(name)
    law = control_law(d)
    sub1 = {z: law.zform.Z[i] for i, z in enumerate(law.zs)}
    uq = d.chained_form.T2inv * sp.Matrix(d.v)
    sub1.update({u: uq[i] for i, u in enumerate(law.us)})
    u_r, ur_dot = law.u_r.xreplace(sub1), law.ur_dot.xreplace(sub1)
    s, e_u = law.s.xreplace(sub1), law.e_u.xreplace(sub1)
    sub2 = {x: u_r[i] for i, x in enumerate(d.xi)}
    sub2.update({x: ur_dot[i] for i, x in enumerate(d.xidot)})
    Phi, Y0 = d.Phi.xreplace(sub2), d.Y0.xreplace(sub2)
    tau = law.Bplus * (Phi * sp.Matrix(law.theta_hat) + Y0 - law.sliding.xreplace(sub1))
    Phis = Phi.T * s
    thd = law.theta_hat_dot.xreplace({p: Phis[i] for i, p in enumerate(law.phis)})
    v = sp.Matrix(d.v)
    vdot = d.M1.LUsolve(d.B1 * tau - d.C1 * v - d.G1)
    rhs = sp.Matrix.vstack(d.S * v, vdot, thd, e_u)
    nums = dict(zip(law.gains.symbols, law.gains.defaults, strict=True))
    nums.update({p.symbol: p.true for p in d.spec.unknown})
    rhs = rhs.xreplace({k: sp.Float(val) for k, val in nums.items()})
    state = [*d.q, *d.v, *law.theta_hat, *law.e_w]
    f = sp.lambdify((law.t, state), list(rhs), "numpy")
    return f, int(sp.count_ops(rhs))


def check_handwritten(pkg, g, n_points: int = 200, seed: int = 1) -> dict:
    """Hand-written numpy law/plant vs the generated functions at random points (1e-10)."""
    import handwritten as hw

    rng = np.random.default_rng(seed)
    ctrl, plant = pkg.functions["controller"], pkg.functions["plant"]
    p = pkg.params()
    worst_c = worst_p = 0.0
    for _ in range(n_points):
        t = rng.uniform(0, 30)
        q = rng.uniform(-2, 2, 3)
        q[2] = rng.uniform(-np.pi, np.pi)
        v = rng.uniform(-2, 2, 2)
        th = rng.uniform(0.2, 2, 2)
        ew = rng.uniform(-1, 1, 2)
        got = [np.asarray(a).ravel() for a in ctrl(t, q, v, th, ew, p)]
        ref = hw.controller(t, q, v, th, ew, g)
        for a, b in zip(got, ref, strict=True):
            err = np.max(np.abs(a - b) / (1 + np.abs(b)))
            worst_c = max(worst_c, float(err))
        tau = rng.uniform(-1, 1, 2)
        theta = rng.uniform(0.5, 2, 2)
        gotp = [np.asarray(a).ravel() for a in plant(q, v, tau, np.zeros(2), theta, p)]
        refp = hw.plant(q, v, tau, theta, g)
        for a, b in zip(gotp, refp, strict=True):
            worst_p = max(worst_p, float(np.max(np.abs(a - b) / (1 + np.abs(b)))))
    assert worst_c < 1e-10, f"hand-written controller disagrees: {worst_c:.3g}"
    assert worst_p < 1e-10, f"hand-written plant disagrees: {worst_p:.3g}"
    return {"points": n_points, "controller_max_rel_err": worst_c, "plant_max_rel_err": worst_p}


def _with_functions(pkg, replacement: dict):
    """Temporarily swap entries of ``pkg.functions`` (simulate looks them up per call)."""
    @contextlib.contextmanager
    def cm():
        old = {k: pkg.functions[k] for k in replacement}
        pkg.functions.update(replacement)
        try:
            yield
        finally:
            pkg.functions.update(old)
    return cm()


def run_chunks_plain(chunk, x0, N: int, p) -> np.ndarray:
    """N closed-loop steps (no disturbance) by plain ``sim_chunk`` calls; the final state."""
    K = chunk.size2_in(1)
    W = np.zeros((chunk.size1_in(2), K))
    th = np.asarray(THETA_TRUE, dtype=float)
    x = np.asarray(x0, dtype=float)
    for c in range(N // K):
        tk = (np.arange(K) + c * K).reshape(1, -1) * DT
        xs, ys = chunk(x, tk, W, th, p, DT)
        xs = np.asarray(xs)
        np.asarray(ys)
        x = xs[:, -1]
    return x


def run_chunks_buffer(chunk, x0, N: int, p) -> np.ndarray:
    """The same through ``Function.buffer()``: results land in preallocated numpy arrays."""
    K = chunk.size2_in(1)
    nx, ny = chunk.size1_out(0), chunk.size1_out(1)
    xin = np.array(x0, dtype=float)
    tk = np.zeros(K)
    W = np.zeros(chunk.size1_in(2) * K)
    th = np.array(THETA_TRUE, dtype=float)
    pv = np.array(p, dtype=float)
    h = np.array([DT])
    XS = np.empty((K, nx))          # column-major nx x K == row-major K x nx
    YS = np.empty((K, ny))
    buf, ev = chunk.buffer()
    for i, a in enumerate((xin, tk, W, th, pv, h)):
        buf.set_arg(i, memoryview(a))
    buf.set_res(0, memoryview(XS.reshape(-1)))
    buf.set_res(1, memoryview(YS.reshape(-1)))
    steps = np.arange(K) * DT
    for c in range(N // K):
        tk[:] = steps + c * K * DT
        ev()
        xin[:] = XS[-1]
    return xin.copy()


def run_chunks_named(chunk, x0, N: int, inputs: dict) -> np.ndarray:
    """N steps of any chunked loop through its buffer, its inputs by name (x and t are
    filled here, w is zero), every output bound; the final state."""
    K = chunk.size2_in(chunk.index_in("t"))
    arrays = {"x": np.array(x0, dtype=float), "t": np.zeros(K),
              "w": np.zeros(chunk.nnz_in(chunk.index_in("w"))), "h": np.array([DT])}
    arrays.update({k: np.array(v, dtype=float) for k, v in inputs.items()})
    outs = [np.empty(chunk.nnz_out(i)) for i in range(chunk.n_out())]
    buf, ev = chunk.buffer()
    for i, name in enumerate(chunk.name_in()):
        buf.set_arg(i, memoryview(arrays[name]))
    for i, a in enumerate(outs):
        buf.set_res(i, memoryview(a))
    XS = outs[0].reshape(K, -1)
    steps = np.arange(K) * DT
    for c in range(N // K):
        arrays["t"][:] = steps + c * K * DT
        ev()
        arrays["x"][:] = XS[-1]
    return arrays["x"].copy()


def _op_counts(f) -> tuple[int, int]:
    """(instructions, sin + cos calls) of one closed-loop step (an SX function)."""
    import casadi as ca

    names = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}
    ops = [names.get(f.instruction_id(k)) for k in range(f.n_instructions())]
    return len(ops), ops.count("OP_SIN") + ops.count("OP_COS")


def section_lean_loop(pkg, pkg_dir: Path, quick: bool) -> dict:
    """The loop in chained coordinates against the hand-written CasADi loop, same run."""
    import casadi as ca
    import handwritten_casadi as hc

    T = 5.0 if quick else 30.0
    N = int(round(T / DT))
    reps = 3 if quick else 7
    p = pkg.params()
    th = np.asarray(THETA_TRUE, dtype=float)
    q0 = pkg.q_from_Z(Z0, p=p)
    x0 = pkg._runtime.initial_state(q0, np.zeros(2))
    xz0 = pkg._runtime._to_xz(x0, p)
    hand = hc.compiled_chunk(pkg.metadata["chunk"])
    runs = {
        "h": ("hand-written CasADi loop in (Z, u), buffer (baseline)",
              lambda: run_chunks_named(hand, xz0, N, {"theta": th})),
        "z_buffer": ("generated loop in (Z, u): sim_chunk_z via buffer",
                     lambda: run_chunks_named(pkg.functions["sim_chunk_z"], xz0, N,
                                              {"theta": th, "p": p})),
        "zs_buffer": ("... tau held over each step (sim_chunk_sampled_z: the law once "
                      "per step)", lambda: run_chunks_named(
                          pkg.functions["sim_chunk_sampled_z"], xz0, N, {"theta": th, "p": p})),
        "q_buffer": ("generated loop in (q, v): sim_chunk via buffer",
                     lambda: run_chunks_named(pkg.functions["sim_chunk"], x0, N,
                                              {"theta": th, "p": p})),
        "z": ('simulate(coordinates="z")',
              lambda: pkg.simulate(q0=q0, T=T, dt=DT, disturbance=None, coordinates="z")),
        "q": ("simulate() (the loop in q, the default)",
              lambda: pkg.simulate(q0=q0, T=T, dt=DT, disturbance=None)),
    }
    # interleaved repeats: the same machine state for every row
    best = {k: math.inf for k in runs}
    results = {}
    for _ in range(reps):
        for k, (_, fn) in runs.items():
            t0 = time.perf_counter()
            results[k] = fn()
            best[k] = min(best[k], time.perf_counter() - t0)
    us = {k: best[k] / N * 1e6 for k in runs}
    counts = {"h": _op_counts(hc.step_function()),
              "z_buffer": _op_counts(ca.Function.load(str(pkg_dir / "casadi" /
                                                          "sim_step_z.casadi"))),
              "q_buffer": _op_counts(ca.Function.load(str(pkg_dir / "casadi" /
                                                          "sim_step.casadi")))}
    counts["z"], counts["q"] = counts["z_buffer"], counts["q_buffer"]
    counts["zs_buffer"] = _op_counts(ca.Function.load(str(pkg_dir / "casadi" /
                                                           "sim_step_sampled_z.casadi")))
    gap = float(np.max(np.abs(results["h"][[0, 1, 2, 5, 6, 7, 8]]
                              - results["z_buffer"][[0, 1, 2, 5, 6, 7, 8]])))
    rows = [[label, us[k], us[k] / us["h"], *counts[k]] for k, (label, _) in runs.items()]
    text = table("1b. the lean closed loop (unicycle, chained coordinates) vs a hand-written "
                 "CasADi loop", ["loop", "us/step", "x hand loop", "instructions/step",
                                 "sin+cos/step"], rows,
                 f"{N} RK4 steps of 1 ms, no disturbance, min of {reps} interleaved repeats; "
                 f"hand loop and sim_chunk_z end {gap:.2g} apart in Z, theta_hat, e_w at "
                 f"t = {T:g} s (rounding amplified by the chattering of sgn(s)).")
    return {"table": text, "us_per_step": us, "ratio_vs_hand": {k: us[k] / us["h"]
                                                                 for k in runs},
            "instructions": {k: c[0] for k, c in counts.items()},
            "transcendental": {k: c[1] for k, c in counts.items()}, "state_gap": gap,
            "lean_ratio": us["z_buffer"] / us["h"]}


def section_closed_loop(pkg, pkg_dir: Path, quick: bool) -> dict:
    import casadi as ca
    import handwritten as hw
    from scipy.integrate import solve_ivp

    T = 30.0
    T_hand = 1.0 if quick else 5.0       # numpy loop horizon (timing)
    T_cmp = 0.2 if quick else 1.0        # agreement time (the RK45 run's horizon)
    reps = 3
    p = pkg.params()
    names = list(pkg.P_NAMES)
    g = hw.Gains()
    # the hand-written gains are the paper's; they must be the package's defaults
    pd = dict(zip(names, p, strict=True))
    expect = {"R": g.R, "L": g.L, "k_u1": g.k1, "k_u2": g.k2, "rho_1_1": g.rho, "c": g.c,
              "Lambda_1_1": 1.0, "Lambda_1_2": 0.0, "Lambda_2_1": 0.0, "Lambda_2_2": 1.0,
              "Gamma_1": g.Gam[0, 0], "Gamma_2": g.Gam[1, 1], "sliding_scale": 1.0,
              "adapt_scale": 1.0}
    for k, val in expect.items():
        assert pd[k] == val, f"package default {k} = {pd[k]} != paper {val}"
    assert np.allclose(pkg.THETA_HAT0, THETA_HAT0) and np.allclose(pkg.THETA_TRUE, THETA_TRUE)
    chk = check_handwritten(pkg, g)
    q0 = pkg.q_from_Z(Z0, p=p)
    blocks = [b["name"] for b in pkg.metadata["state_layout"]["x"]]  # the catalogue's x
    start = {"q": q0, "v": np.zeros(2), "theta_hat": np.asarray(THETA_HAT0, dtype=float)}
    x0 = np.concatenate([start.get(b["name"], b.get("initial"))
                         for b in pkg.metadata["state_layout"]["x"]])
    N = int(round(T / DT))
    i_cmp = int(round(T_cmp / DT))

    def state(res, i):
        return np.concatenate([res[b][i] for b in blocks])

    def run_a():
        return pkg.simulate(q0=q0, v0=np.zeros(2), T=T, dt=DT, theta=THETA_TRUE,
                            theta_hat0=THETA_HAT0, disturbance=None, p=p)

    run_a()  # warm-up
    t_a, res_a = best_of(run_a, reps)
    x_a_cmp, x_a_end = state(res_a, i_cmp), state(res_a, N)

    # (a') the compiled kernel alone: the same sim_chunk calls without the Python wrapper,
    # plain calls (numpy in, casadi DM out, converted back as simulate does), and (a'')
    # through the buffer interface (no argument/result conversion: the compute floor)
    chunk = pkg.functions["sim_chunk"]
    t_kernel, x_kernel = best_of(lambda: run_chunks_plain(chunk, x0, N, p), reps)
    t_buf, x_buf = best_of(lambda: run_chunks_buffer(chunk, x0, N, p), reps)

    # (b) the hand-written numpy RK4 loop
    t_b, (_, X_b) = best_of(lambda: hw.simulate_rk4(x0, T_hand, DT, np.asarray(THETA_TRUE), g),
                            1)
    x_b_cmp = X_b[i_cmp]

    # (c) sympy -> lambdify -> solve_ivp(RK45)
    t0 = time.perf_counter()
    f_sym, n_ops = sympy_closed_loop("unicycle")
    t_build = time.perf_counter() - t0
    N_c = int(round(T_cmp / DT))
    t_eval = np.arange(N_c + 1) * DT
    t0 = time.perf_counter()
    sol = solve_ivp(f_sym, (0.0, T_cmp), x0, method="RK45", t_eval=t_eval, max_step=DT,
                    rtol=1e-8)
    t_c = time.perf_counter() - t0
    assert sol.status == 0, sol.message
    x_c_cmp = sol.y[:, -1]

    # (d) the same sim_chunk (and sim_step) from the serialized .casadi files: CasADi VM
    vm = {k: ca.Function.load(str(pkg_dir / "casadi" / f"{k}.casadi"))
          for k in ("sim_chunk", "sim_step")}
    with _with_functions(pkg, vm):
        run_a()  # warm-up
        t_d, res_d = best_of(run_a, reps)
    t_dk, x_dk = best_of(lambda: run_chunks_buffer(vm["sim_chunk"], x0, N, p), 1)
    x_d_cmp, x_d_end = state(res_d, i_cmp), state(res_d, N)

    us = {"a": t_a / N * 1e6, "a_kernel": t_kernel / N * 1e6, "a_buffer": t_buf / N * 1e6,
          "b": t_b / round(T_hand / DT) * 1e6, "c": t_c / N_c * 1e6, "d": t_d / N * 1e6,
          "d_kernel": t_dk / N * 1e6}
    diff = {
        "b_vs_a": float(np.max(np.abs(x_b_cmp - x_a_cmp))),
        "c_vs_a": float(np.max(np.abs(x_c_cmp - x_a_cmp))),
        "d_vs_a": float(np.max(np.abs(x_d_cmp - x_a_cmp))),
        "kernel_vs_a_T": float(np.max(np.abs(x_kernel - x_a_end))),
        "buffer_vs_a_T": float(np.max(np.abs(x_buf - x_a_end))),
        "vm_buffer_vs_a_T": float(np.max(np.abs(x_dk - x_a_end))),
        "d_vs_a_T": float(np.max(np.abs(x_d_end - x_a_end))),
    }
    # Tolerances (see README): the RK4 codes run the same discrete map and differ only by
    # rounding (measured ~1e-15 over 5 s: the sgn(s) switches fall on the same steps; a
    # flipped switch would show as ~1e-4). RK45 (adaptive, rtol 1e-8) against RK4 at 1 ms:
    # equal to ~1e-14 while s != 0; once a component of s reaches 0 (t ~ 0.59 s) RK4 chatters
    # in a band of O(dt * a_sw), a_sw ~ (c + |z3|/rho) |M3^-1| ~ 3 (u-units/s^2), i.e.
    # ~3e-3 in v and e_w, while RK45 resolves every switch; hence 1e-2 at t = 1 s.
    tol = {"rk4": 1e-9, "rk45": 1e-2}
    agree = {"b": diff["b_vs_a"] <= tol["rk4"], "c": diff["c_vs_a"] <= tol["rk45"],
             "d": diff["d_vs_a"] <= tol["rk4"]}
    rows = [
        ["(a) generated simulate(), compiled C", T, N, t_a, us["a"], 1.0, 0.0, "ref"],
        ["(a') sim_chunk plain calls only", T, N, t_kernel, us["a_kernel"],
         us["a_kernel"] / us["a"], diff["kernel_vs_a_T"], "at T"],
        ["(a'') sim_chunk via buffer (floor)", T, N, t_buf, us["a_buffer"],
         us["a_buffer"] / us["a"], diff["buffer_vs_a_T"], "at T"],
        ["(b) hand-written numpy RK4 loop", T_hand, round(T_hand / DT), t_b, us["b"],
         us["b"] / us["a"], diff["b_vs_a"], agree["b"]],
        ["(c) sympy lambdify + solve_ivp RK45", T_cmp, N_c, t_c, us["c"], us["c"] / us["a"],
         diff["c_vs_a"], agree["c"]],
        ["(d) sim_chunk from .casadi (VM)", T, N, t_d, us["d"], us["d"] / us["a"],
         diff["d_vs_a"], agree["d"]],
        ["(d') VM sim_chunk via buffer", T, N, t_dk, us["d_kernel"], us["d_kernel"] / us["a"],
         diff["vm_buffer_vs_a_T"], "at T"],
    ]
    note = (f"Unicycle, Z0 = (1,1,1), v0 = 0, theta_hat0 = (0.5,0.5), theta = (1,1), no "
            f"disturbance, dt = 1 ms. 'x slower' = us/step relative to (a). 'max |dx|' = "
            f"max abs difference of the state (q, v, theta_hat, e_w) from (a) at t = "
            f"{T_cmp:g} s (rows marked 'at T': at t = {T:g} s); tolerance {tol['rk4']:g} for the "
            f"RK4 codes, {tol['rk45']:g} for RK45. Hand-written law = generated controller "
            f"at {chk['points']} random points (max rel. err {chk['controller_max_rel_err']:.2g}"
            f", plant {chk['plant_max_rel_err']:.2g}). sympy: {n_ops} ops, built and "
            f"lambdified in {t_build:.2f} s; solve_ivp used {sol.nfev} RHS evaluations "
            f"({t_c / sol.nfev * 1e6:.0f} us each). (d) vs (a) at t = {T:g} s: "
            f"{diff['d_vs_a_T']:.2g}.")
    text = table("1. closed loop, unicycle (paper Sec. 4)",
                 ["method", "horizon s", "steps", "wall s", "us/step", "x slower",
                  "max |dx|", "agrees"], rows, note)
    return {
        "table": text, "us_per_step": us,
        "wall_s": {"a": t_a, "a_kernel": t_kernel, "a_buffer": t_buf, "b": t_b, "c": t_c, "d": t_d,
                   "d_kernel": t_dk, "sympy_build": t_build},
        "horizons_s": {"a": T, "b": T_hand, "c": T_cmp, "d": T, "compare_at": T_cmp},
        "speedup_vs_a": {k: us[k] / us["a"] for k in ("b", "c", "d")},
        "max_abs_state_diff": diff, "tolerance": tol, "agree": agree,
        "handwritten_check": chk, "sympy_ops": n_ops, "solve_ivp_nfev": int(sol.nfev),
        "final_state_a": x_a_end.tolist(), "state_at_compare_a": x_a_cmp.tolist(),
        "state_at_compare_c": x_c_cmp.tolist(),
    }


# ----------------------------------------------------------------------------- section 2

def section_controller(pkg, pkg_dir: Path, quick: bool) -> dict:
    import casadi as ca
    import handwritten as hw

    n_step = 10_000 if quick else 100_000
    n_plain = 2_000 if quick else 20_000
    reps = 3
    p = pkg.params()
    q = pkg.q_from_Z(Z0, p=p)
    v = np.array([0.1, -0.2])
    th = np.asarray(THETA_HAT0, dtype=float)
    ew = np.zeros(2)
    ctl = pkg.Controller(p=p)

    def per_call(fn, number):
        fn()
        return min(timeit.repeat(fn, number=number, repeat=reps)) / number * 1e6

    ctrl, step = pkg.functions["controller"], pkg.functions["step"]
    buf, ev = step.buffer()
    keep = [np.array([0.1]), q.copy(), v.copy(), th.copy(), ew.copy(), p.copy(),
            np.array([DT]), np.zeros(2), np.zeros(2), np.zeros(2)]
    for i in range(7):
        buf.set_arg(i, memoryview(keep[i]))
    for i in range(3):
        buf.set_res(i, memoryview(keep[7 + i]))
    vm_ctrl = ca.Function.load(str(pkg_dir / "casadi" / "controller.casadi"))
    g = hw.Gains()
    rows_spec = [
        ("Controller.step(t, q, v, dt)", lambda: ctl.step(0.1, q, v, DT), n_step),
        ('functions["controller"](t, q, v, th, ew, p)', lambda: ctrl(0.1, q, v, th, ew, p),
         n_plain),
        ('functions["step"](t, q, v, th, ew, p, dt)', lambda: step(0.1, q, v, th, ew, p, DT),
         n_plain),
        ('functions["step"] buffer eval only (floor)', ev, n_step),
        ("controller from .casadi (VM), plain call", lambda: vm_ctrl(0.1, q, v, th, ew, p),
         n_plain),
        ("hand-written numpy controller()", lambda: hw.controller(0.1, q, v, th, ew, g),
         n_plain),
    ]
    res, rows = {}, []
    base = None
    for label, fn, number in rows_spec:
        us = per_call(fn, number)
        base = base or us
        res[label] = us
        rows.append([label, number, us, us / base])
    text = table("2. controller call from Python (unicycle)",
                 ["call", "calls", "us/call", "x Controller.step"], rows,
                 f"min over {reps} repeats of timeit; numpy float64 arguments.")
    plant_rows, plant_res = _plant_calls(pkg, q, v, per_call, n_step, n_plain)
    text += "\n" + table("2b. plant call from Python (unicycle): rhs for your own integrator",
                         ["call", "calls", "us/call", "x hand buffer wrapper"], plant_rows,
                         "the same run; the baseline binds the buffers once and copies "
                         "q, v, tau in through memoryviews and qdot, vdot out.")
    return {"table": text, "us_per_call": {**res, **plant_res},
            "controller_step_us": res["Controller.step(t, q, v, dt)"],
            "plant_rhs_ratio": plant_res["Plant.rhs(q, v, tau)"]
            / plant_res["hand buffer wrapper (baseline)"]}


def _plant_calls(pkg, q, v, per_call, n_fast: int, n_plain: int):
    """Plant.rhs against a minimal hand-written buffer wrapper and the plain call."""
    f = pkg.functions["plant"]
    plant = pkg.Plant()
    tau = np.array([0.1, -0.05])
    buf, ev = f.buffer()
    arrays = [np.zeros(3), np.zeros(2), np.zeros(2), np.zeros(2), pkg.THETA_TRUE.copy(),
              pkg.params(), np.zeros(3), np.zeros(2)]
    views = [memoryview(a) for a in arrays]
    for i in range(6):
        buf.set_arg(i, views[i])
    for i in range(2):
        buf.set_res(i, views[6 + i])
    qm, vm, tm = views[0], views[1], views[2]

    def hand():
        qm[:] = q
        vm[:] = v
        tm[:] = tau
        ev()
        return arrays[6].copy(), arrays[7].copy()

    d0, th, p = np.zeros(2), pkg.THETA_TRUE, pkg.params()
    spec = [("hand buffer wrapper (baseline)", hand, n_fast),
            ("Plant.rhs(q, v, tau)", lambda: plant.rhs(q, v, tau), n_fast),
            ('functions["plant"](q, v, tau, d, theta, p)', lambda: f(q, v, tau, d0, th, p),
             n_plain)]
    res, rows, base = {}, [], None
    for label, fn, number in spec:
        us = per_call(fn, number)
        base = base or us
        res[label] = us
        rows.append([label, number, us, us / base])
    return rows, res


# ----------------------------------------------------------------------------- section 3

def trailer_spec(k: int) -> str:
    """TOML of the differential-drive tractor towing k trailers hitched at axle midpoints.

    q = (x, y, θ0, …, θk); P0 = (x, y) is the tractor's axle midpoint; trailer i's axle
    midpoint is P_i = P_{i−1} − d_i (cos θ_i, sin θ_i). No side slip at every axle (one J
    row per axle: n − 2 rows); S explicit with θ̇_i = Π_{j<i} cos(θ_{j−1} − θ_j) sin(θ_{i−1} − θ_i)
    / d_i v1. Kinetic energy: mass m_i at P_i and inertia I_i on every body, all unknown.
    Chained data h = the last trailer's axle midpoint P_k.
    """
    assert k >= 1
    th = [f"theta{i}" for i in range(k + 1)]
    q = ["x", "y", *th]
    n = len(q)

    def pdot(i: int) -> tuple[str, str]:
        xs = ["x_dot"] + [f"d{ll}*sin(theta{ll})*theta{ll}_dot" for ll in range(1, i + 1)]
        ys = ["y_dot"] + [f"d{ll}*cos(theta{ll})*theta{ll}_dot" for ll in range(1, i + 1)]
        return " + ".join(xs), " - ".join(ys)

    K = ["m0/2*(x_dot**2 + y_dot**2) + I0/2*theta0_dot**2"]
    for i in range(1, k + 1):
        px, py = pdot(i)
        K.append(f"m{i}/2*(({px})**2 + ({py})**2) + I{i}/2*theta{i}_dot**2")
    J = [["sin(theta0)", "-cos(theta0)", *([0] * (k + 1))]]
    for i in range(1, k + 1):
        row = [f"sin(theta{i})", f"-cos(theta{i})", 0]
        row += [f"d{ll}*cos(theta{ll} - theta{i})" for ll in range(1, i)]
        row += [f"d{i}"] + [0] * (k - i)
        J.append(row)
    S1 = ["cos(theta0)", "sin(theta0)", 0]
    for i in range(1, k + 1):
        prod = "".join(f"cos(theta{j - 1} - theta{j})*" for j in range(1, i))
        S1.append(f"{prod}sin(theta{i - 1} - theta{i})/d{i}")
    S = [[S1[r], 1 if r == 2 else 0] for r in range(n)]
    B = [["cos(theta0)/R", "cos(theta0)/R"], ["sin(theta0)/R", "sin(theta0)/R"],
         ["L/R", "-L/R"]] + [[0, 0]] * k
    unknown = ["m0 = { true = 30.0, estimate = 20.0 }", "I0 = { true = 1.5, estimate = 1.0 }"]
    for i in range(1, k + 1):
        unknown += [f"m{i} = {{ true = 15.0, estimate = 10.0 }}",
                    f"I{i} = {{ true = 0.8, estimate = 0.5 }}"]
    known = [f"d{i} = 0.8" for i in range(1, k + 1)] + ["R = 0.1", "L = 0.25"]
    h1 = "x - " + " - ".join(f"d{i}*cos(theta{i})" for i in range(1, k + 1))
    h2 = "y - " + " - ".join(f"d{i}*sin(theta{i})" for i in range(1, k + 1))
    q0 = [1.0, -0.5] + [round(0.2 * (k + 1 - i), 3) for i in range(k + 1)]

    def mat(rows):
        return "[" + ",\n     ".join(json.dumps(r) for r in rows) + "]"

    return "\n".join([
        f"# generated by bench/run.py: unicycle tractor towing {k} trailer(s)",
        f'name = "tractor_trailers_k{k}"',
        f'summary = "differential-drive tractor towing {k} trailer(s) (benchmark)"',
        "", "[coordinates]", f"q = {json.dumps(q)}", f"angles = {json.dumps(th)}",
        "", "[inputs]", 'names = ["tau1", "tau2"]',
        "", "[parameters.unknown]", *unknown,
        "", "[parameters.known]", *known,
        "", "[dynamics]", f"kinetic_energy = {json.dumps(' + '.join(K))}", f"B = {mat(B)}",
        "", "[constraints]", f"J = {mat(J)}", f"S = {mat(S)}",
        "", "[chained]", f"h1 = {json.dumps(h1)}", f"h2 = {json.dumps(h2)}",
        "", "[controller]", "k_u = [0.5, 1.0]", f"rho = [{json.dumps([1.0] * (n - 2))}]",
        "c = 0.5", "tau_max = 0.15", "Lambda = [1.0, 1.0]",
        "Gamma = 5.0", 'heat = "norm2_sin"',  # times I: one per base parameter
        "", "[simulation]", f"q0 = {json.dumps(q0)}", "v0 = [0.0, 0.0]", "T = 30.0",
        "dt = 0.001", "disturbance = 0.1", "hold = 0.01", "seed = 0", "",
    ])


def _worker_generate(spec: str, out: str) -> None:
    """Child process of section 3: generate once, cold, print timings as JSON."""
    t0 = time.perf_counter()
    import codegen.pipeline as pipeline

    t_import = time.perf_counter() - t0
    real = pipeline.derive
    seen = {}

    def derive_and_keep(*a, **kw):
        d = real(*a, **kw)
        seen["d"] = d
        return d

    pipeline.derive = derive_and_keep
    t1 = time.perf_counter()

    def say(stage: str) -> None:  # lets the parent say where a timed-out run was
        print(f"@@STAGE@@{time.perf_counter() - t1:.3f} {stage}", flush=True)

    g = pipeline.generate(spec, pipeline.GenerateConfig(out=Path(out)), progress=say)
    d = seen["d"]
    print("@@RESULT@@" + json.dumps({
        "timings": g.timings, "derive_stages": d.timings, "import_s": t_import,
        "compiled": g.compiled, "n": len(d.q), "m": len(d.v), "p": len(d.theta),
    }))


def _run_generate(spec: str, out: Path, timeout: float) -> dict:
    """One cold generation in a fresh interpreter, killed (its process group) on timeout."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--_worker-generate", spec, str(out)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        stdout, _ = proc.communicate()
        stages = _stages(stdout)
        return {"status": "timeout", "wall_s": time.perf_counter() - t0,
                "stages_started": stages,
                "stuck_in": stages[-1][1] if stages else "import",
                "stuck_since_s": stages[-1][0] if stages else 0.0}
    wall = time.perf_counter() - t0
    for line in stdout.splitlines():
        if line.startswith("@@RESULT@@"):
            r = json.loads(line[len("@@RESULT@@"):])
            r.update(status="ok", wall_s=wall)
            return r
    err = (stderr.strip().splitlines() or ["no output"])[-1]
    return {"status": "error", "error": err[:300], "wall_s": wall}


def _stages(stdout: str) -> list[tuple[float, str]]:
    """(seconds since generate() started, stage) lines printed by the worker."""
    out = []
    for line in (stdout or "").splitlines():
        if line.startswith("@@STAGE@@"):
            t, _, name = line[len("@@STAGE@@"):].partition(" ")
            out.append((float(t), name))
    return out


def _fit(ns: list[int], ts: list[float]) -> dict:
    """time ∝ a^n (fit log t vs n) and time ∝ n^b (fit log t vs log n)."""
    if len(ns) < 2:
        return {}
    n = np.asarray(ns, dtype=float)
    lt = np.log(np.asarray(ts, dtype=float))
    s1, c1 = np.polyfit(n, lt, 1)
    s2, c2 = np.polyfit(np.log(n), lt, 1)
    return {"a": float(np.exp(s1)), "a_prefactor": float(np.exp(c1)), "b": float(s2),
            "b_prefactor": float(np.exp(c2)), "points": len(ns)}


def section_generation(quick: bool) -> dict:
    import codegen

    tmp = Path(tempfile.mkdtemp(prefix="nhbench-gen-"))
    try:
        models = ["unicycle"] if quick else list(codegen.list_models())
        ks = [0, 1] if quick else [0, 1, 2, 3]
        timeout = 180.0 if quick else GEN_TIMEOUT
        per_model = {}
        rows = []
        stage_cols = ["reduce (7)", "chained form (8)", "transform dynamics (12)",
                      "skew-symmetric form (14), (21)", "regressor (22)", "properties"]
        short = ["reduce", "chained", "transf.", "skew", "regr.", "props"]
        for name in models:
            print(f"   generating {name} ...", flush=True)
            r = _run_generate(name, tmp / "models", timeout)
            per_model[name] = r
            rows.append(_gen_row(name, r, stage_cols))
        text1 = table("3a. generation time per bundled model (s, cold, one process each)",
                      ["model", "n", "p", *short, "derive", "law", "codegen", "compile",
                       "total", "+import"], rows,
                      "derive = the sum of the stages on its left; law = control law + "
                      "CasADi graphs; codegen = C/templates; compile = cc -O3 (2 files "
                      "in parallel) + link; total = generate() wall; +import = process "
                      "wall incl. imports."
                      + _errors(per_model))
        growth, grows = {}, []
        for k in ks:
            prev = growth.get(k - 1)
            if prev is not None and prev["status"] == "timeout":
                growth[k] = {"status": "skipped", "k": k,
                             "reason": f"k = {k - 1} took > {timeout:.0f} s"}
                grows.append(_gen_row(f"k = {k} (n = {k + 3})", growth[k], stage_cols))
                continue
            if k == 0:
                spec = "unicycle"
            else:
                path = tmp / f"tractor_trailers_k{k}.toml"
                path.write_text(trailer_spec(k))
                spec = str(path)
            print(f"   generating unicycle + {k} trailer(s) (n = {k + 3}) ...", flush=True)
            r = _run_generate(spec, tmp / "growth", timeout)
            r["k"] = k
            growth[k] = r
            grows.append(_gen_row(f"k = {k} (n = {k + 3})", r, stage_cols))
        ok = [(growth[k]["n"], growth[k]["timings"]["total"]) for k in ks
              if growth[k]["status"] == "ok"]
        fit = _fit([a for a, _ in ok], [b for _, b in ok])
        fit_d = _fit([growth[k]["n"] for k in ks if growth[k]["status"] == "ok"],
                     [growth[k]["timings"]["derive"] for k in ks
                      if growth[k]["status"] == "ok"])
        note = f"timeout {timeout:.0f} s per generation."
        if fit:
            note += (f" Fit of total over n = {[a for a, _ in ok]}: time ~ a^n with a = "
                     f"{fit['a']:.3g} (x{fit['a']:.3g} per added trailer); time ~ n^b "
                     f"with b = {fit['b']:.3g}.")
            if fit_d:
                note += f" derive alone: a = {fit_d['a']:.3g}, b = {fit_d['b']:.3g}."
            if fit["points"] == 2:
                note += " (two points only: a rough rate.)"
            for k in ks:
                if growth[k]["status"] in ("timeout", "skipped"):
                    n = k + 3
                    note += (f" Extrapolated to n = {n}: {fit['a_prefactor'] * fit['a'] ** n:.3g}"
                             f" s (a^n), {fit['b_prefactor'] * n ** fit['b']:.3g} s (n^b).")
        text2 = table("3b. growth: unicycle towing k trailers (s)",
                      ["system", "n", "p", *short, "derive", "law", "codegen", "compile",
                       "total", "+import"], grows,
                      note + _errors({f"k = {k}": v for k, v in growth.items()}))
        return {"table": text1 + "\n" + text2, "per_model": per_model,
                "trailers": {str(k): v for k, v in growth.items()}, "fit_total": fit,
                "fit_derive": fit_d, "timeout_s": timeout,
                "trailer_spec_k2": trailer_spec(2)}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _errors(results: dict) -> str:
    """Notes on the rows that failed or were killed."""
    out = ""
    errs = [f"{name}: {r['error']}" for name, r in results.items() if r["status"] == "error"]
    if errs:
        out += " Errors: " + "; ".join(errs) + "."
    for name, r in results.items():
        if r["status"] == "timeout":
            out += (f" {name}: killed after {r['wall_s']:.0f} s in stage '{r['stuck_in']}' "
                    f"(entered at {r['stuck_since_s']:.0f} s).")
        elif r["status"] == "skipped":
            out += f" {name}: not run ({r['reason']})."
    return out


def _gen_row(label: str, r: dict, stage_cols: list[str]) -> list:
    if r["status"] == "timeout":
        st = dict((name, t) for t, name in r.get("stages_started", []))
        # durations of the stages that finished (the next one started)
        names = [n for _, n in r.get("stages_started", [])]
        done = {a: st[b] - st[a] for a, b in zip(names, names[1:], strict=False)}
        return [label, None, None, *[done.get(c) for c in stage_cols], None, None, None, None,
                f"> {r['wall_s']:.0f} s", None]
    if r["status"] == "skipped":
        return [label, None, None, *([None] * len(stage_cols)), None, None, None, None,
                "not run", None]
    if r["status"] != "ok":
        return [label, None, None, *([None] * len(stage_cols)), None, None, None, None,
                "error (below)", None]
    tm, st = r["timings"], r["derive_stages"]
    return [label, r["n"], r["p"], *[st.get(c) for c in stage_cols], tm["derive"], tm["law"],
            tm["codegen"], tm.get("compile"), tm["total"], r["wall_s"]]


# ----------------------------------------------------------------------------- section 4

def section_monte_carlo(pkg_dir: Path, quick: bool) -> dict:
    from concurrent.futures import ProcessPoolExecutor

    from codegen.tools.sweep import sweep

    runs = 50 if quick else 1000
    workers = os.cpu_count() or 1
    r = sweep(pkg_dir, runs, T=30.0, workers=workers)
    # the same runs through the Executor interface, on processes (pool start-up included)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as ex:
        rp = sweep(pkg_dir, runs, T=30.0, executor=ex, workers=workers)
    wall_p = time.perf_counter() - t0
    same = bool(np.array_equal(r.final_Z_norm, rp.final_Z_norm, equal_nan=True))
    # the batched engine (SIMD lanes, loop in chained coordinates), same runs, same run
    rb = sweep(pkg_dir, runs, T=30.0, workers=workers, engine="batched")
    r2 = sweep(pkg_dir, runs, T=30.0, workers=workers)  # map again: the machine's drift
    map_best = max(r.runs_per_second, r2.runs_per_second)
    gap = float(np.nanmax(np.abs(rb.final_Z_norm - r.final_Z_norm)))

    def row(label, res, wall):
        return [label, workers, wall, runs / wall, wall * workers / runs / 30000 * 1e6,
                int(res.diverged.sum())]

    rows = [row(f"{runs} x 30 s, threads (default)", r, r.seconds),
            row(f"{runs} x 30 s, ProcessPoolExecutor", rp, wall_p),
            row(f"{runs} x 30 s, engine='batched' ({rb.meta['batch']} SIMD lanes)", rb,
                rb.seconds),
            row(f"{runs} x 30 s, threads again", r2, r2.seconds)]
    text = table("4. Monte Carlo sweep, unicycle (codegen.sweep)",
                 ["runs (dt 1 ms, disturbed)", "workers", "wall s", "runs/s", "core-us/step",
                  "diverged"], rows,
                 r.summary() + f". Groups of {r.meta['batch']} runs go through "
                 f"sim_chunk.map({r.meta['batch']}), one task per group; the default runs "
                 "the tasks on a thread pool (CasADi releases "
                 "the GIL). The process row includes the pool start-up and one package "
                 f"import per worker; identical results: {same}. The batched engine runs "
                 "the loop in chained coordinates (each lane equals simulate(coordinates="
                 f"'z') bit for bit; |Z(T)| within {gap:.2g} of the loop in q): "
                 f"{rb.runs_per_second / map_best:.2f}x the better threads row.")
    return {"table": text, "runs": runs, "workers": workers, "seconds": r.seconds,
            "batched_runs_per_second": rb.runs_per_second,
            "batched_ratio": rb.runs_per_second / map_best,
            "runs_per_second": r.runs_per_second, "diverged": int(r.diverged.sum()),
            "processes_seconds": wall_p, "processes_runs_per_second": runs / wall_p,
            "identical": same, "summary": r.summary()}


# ----------------------------------------------------------------------------- main

def _parse_only(values: list[str] | None) -> list[str]:
    if not values:
        return list(SECTIONS)
    by_name = {v: k for k, v in SECTIONS.items()}
    out = []
    for val in values:
        for part in val.split(","):
            part = part.strip().lower()
            key = part if part in SECTIONS else by_name.get(part)
            if key is None:
                raise SystemExit(f"--only: unknown section {part!r}; choose from "
                                 + ", ".join(f"{k}/{v}" for k, v in SECTIONS.items()))
            if key not in out:
                out.append(key)
    return sorted(out)


def _write_json(data: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default) + "\n")
    os.replace(tmp, path)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    return str(o)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Sections: " + ", ".join(
                                     f"{k} = {v}" for k, v in SECTIONS.items()))
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: shorter horizons, fewer calls, 50 Monte Carlo runs, "
                         "only the unicycle and k <= 1 trailers in section 3")
    ap.add_argument("--only", action="append", metavar="SECTION",
                    help="run only this section (number or name; repeatable or comma list)")
    ap.add_argument("--package", type=Path, default=None,
                    help="use this generated unicycle package instead of generating a "
                         "fresh one into a temp dir")
    ap.add_argument("--out", type=Path, default=None,
                    help=f"JSON output (default {RESULTS}; with --quick {QUICK_RESULTS}, so a "
                         "smoke run never replaces the tracked results)")
    ap.add_argument("--_worker-generate", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.out is None:
        args.out = QUICK_RESULTS if args.quick else RESULTS
    if args._worker_generate:
        _worker_generate(*args._worker_generate)
        return 0
    only = _parse_only(args.only)
    info = machine_info()
    print(f"nhcodegen benchmarks ({'quick' if args.quick else 'full'}), sections "
          f"{', '.join(SECTIONS[k] for k in only)}")
    print(f"machine: {info['cpu_model'] or info['processor']} x {info['cpu_count']}, python "
          f"{info['python']}, casadi {info['casadi']}, numpy {info['numpy']}; commit "
          f"{info['git_commit'][:12]}{' (dirty)' if info['git_dirty'] else ''}; load average "
          f"{info['loadavg_start'][0]:.2f}")
    if info["loadavg_start"][0] > 0.5 * (info["cpu_count"] or 1):
        print("WARNING: the machine is busy (load average above half the cores): timings "
              "are not representative; rerun on a quiet machine.")
    out: dict = {"machine": info, "quick": args.quick, "sections_run": only, "sections": {},
                 "targets": []}
    verdicts: list[dict] = []
    failures: list[str] = []
    tmp = None
    pkg = pkg_dir = None
    try:
        if any(k in only for k in ("1", "2", "4")):
            from codegen.tools.simulate import import_package

            if args.package is not None:
                pkg_dir = args.package.resolve()
                out["package"] = {"path": str(pkg_dir), "generated": False}
            else:
                tmp = Path(tempfile.mkdtemp(prefix="nhbench-"))
                pkg_dir, gt = make_package(tmp)
                out["package"] = {"path": str(pkg_dir), "generated": True, "timings": gt}
            pkg = import_package(pkg_dir)
            out["package"]["compiled"] = bool(pkg.compiled)
        if "1" in only:
            r = section_closed_loop(pkg, pkg_dir, args.quick)
            out["sections"]["closed-loop"] = r
            verdicts.append(verdict("closed_loop_us_per_step", r["us_per_step"]["a"]))
            bad = [k for k, ok in r["agree"].items() if not ok]
            if bad:
                failures.append(f"section 1: ({', '.join(bad)}) disagree with (a) beyond the "
                                "tolerance")
            verdicts.append(verdict("closed_loop_floor_us_per_step",
                                    r["us_per_step"]["a_buffer"]))
            verdicts.append(verdict("speedup_vs_numpy", r["speedup_vs_a"]["b"]))
            lean = section_lean_loop(pkg, pkg_dir, args.quick)
            out["sections"]["lean-loop"] = lean
            verdicts.append(verdict("lean_loop_ratio", lean["lean_ratio"]))
        if "2" in only:
            r = section_controller(pkg, pkg_dir, args.quick)
            out["sections"]["controller"] = r
            verdicts.append(verdict("controller_step_us", r["controller_step_us"]))
            verdicts.append(verdict("plant_rhs_ratio", r["plant_rhs_ratio"]))
        if "3" in only:
            r = section_generation(args.quick)
            out["sections"]["generation"] = r
            uni = r["per_model"].get("unicycle", {})
            verdicts.append(verdict("generate_unicycle_s", uni.get("timings", {}).get("total")))
            two = r["trailers"].get("2")
            if two is None:
                verdicts.append(verdict("generate_two_trailers_s", None))
            elif two["status"] == "timeout":
                v = verdict("generate_two_trailers_s", two["wall_s"])
                v["text"] = f"MISSED: > {two['wall_s']:.0f} s (timeout)"
                verdicts.append(v)
            else:
                verdicts.append(verdict("generate_two_trailers_s",
                                        two.get("timings", {}).get("total")))
        if "4" in only:
            r = section_monte_carlo(pkg_dir, args.quick)
            out["sections"]["monte-carlo"] = r
            verdicts.append(verdict("monte_carlo_runs_per_s", r["runs_per_second"]))
            verdicts.append(verdict("monte_carlo_batched_ratio", r["batched_ratio"]))
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    if verdicts:
        out["targets_table"] = table("targets (from the issue)",
                                     ["target", "measured", "target", "verdict"],
                                     target_rows(verdicts))
    out["targets"] = verdicts
    out["machine"]["loadavg_end"] = list(os.getloadavg())
    out["failures"] = failures
    _write_json(out, args.out)
    print(f"\nwrote {args.out}")
    for f in failures:
        print(f"FAILED: {f}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
