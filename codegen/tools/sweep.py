"""Monte Carlo sweeps of a generated closed loop: many runs per compiled call.

A group of R runs advances one chunk at a time through ``sim_chunk.map(R)``: one call
evaluates the compiled 1000-step chunk of every run, so the per-run work left in Python is
a few numpy reductions per chunk. Groups are tasks for a ``concurrent.futures.Executor``:
by default a thread pool with one thread per core (CasADi releases the GIL while it
evaluates), or any executor the caller hands in (processes, dask, ray, mpi4py.futures).
"""

from __future__ import annotations

import json
import math
import numbers
import os
import tempfile
import time
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import numpy as np

from codegen.errors import ArgumentError, SpecError
from codegen.tools.simulate import PROJECTION_HINT

_CACHE: dict = {}
MAX_STEPS = 10**9  #: steps of one run at most (T / dt)


@dataclass(frozen=True)
class SweepResult:
    """Per-run outcomes and the throughput."""

    final_Z_norm: np.ndarray
    max_tau: np.ndarray
    V0: np.ndarray
    V_end: np.ndarray
    diverged: np.ndarray
    seconds: float
    runs_per_second: float
    workers: int
    meta: dict = field(default_factory=dict)
    #: runs where an estimate that must be positive (a mass, an inertia) went below zero
    unphysical: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def summary(self) -> str:
        """One line: runs, throughput, divergences and the outcome of the finished runs."""
        ok = ~self.diverged
        head = (f"{len(self.diverged)} runs in {self.seconds:.2f} s "
                f"({self.runs_per_second:.1f} runs/s, {self.workers} workers); diverged: "
                f"{int(self.diverged.sum())}")
        if not ok.any():
            text = head + " (every run)"
        else:
            text = (head + f"; |Z(T)| median {np.median(self.final_Z_norm[ok]):.3g}"
                    f", max {np.max(self.final_Z_norm[ok]):.3g}; V(T) < V(0) in "
                    f"{int(np.sum(self.V_end[ok] < self.V0[ok]))} runs")
        if self.unphysical.any():
            text += ("; estimates left the physical region (a mass or inertia below zero) "
                     f"in {int(self.unphysical.sum())} runs: {PROJECTION_HINT}")
        return text

    def to_json(self) -> dict:
        """The numbers :meth:`save` writes (NaN, the diverged runs, as ``null``)."""
        return {
            "runs": len(self.diverged), "T": self.meta.get("T"), "dt": self.meta.get("dt"),
            "seed": self.meta.get("seed"), "seconds": self.seconds,
            "runs_per_second": self.runs_per_second, "workers": self.workers,
            "diverged": int(self.diverged.sum()),
            "final_Z_norm": [None if x != x else x for x in self.final_Z_norm.tolist()],
        }

    def save(self, path: str | Path) -> Path:
        """Write :meth:`to_json` to ``path`` (a .json file, see :func:`check_output`)."""
        path = check_output(path)
        path.write_text(json.dumps(self.to_json(), indent=2))
        return path


def check_output(path: str | Path, suffixes: tuple[str, ...] = (".json",)) -> Path:
    """``path`` as a result file that can be written, checked before any run: a name
    ending in one of ``suffixes`` (.json for :meth:`SweepResult.save`; the CLI checks
    ``simulate --out`` with .npz, .csv), not a directory, in an existing directory where
    a file can be created (tried: permissions alone do not tell, for root or a read-only
    file system). Raises :class:`~codegen.errors.SpecError` naming ``--out``."""
    path = Path(path)
    if path.is_dir():
        raise SpecError(str(path), "--out", "is a directory, not a file name")
    if path.suffix not in suffixes:
        raise SpecError(str(path), "--out", f"must end in {' or '.join(suffixes)}")
    parent = path.parent
    if not parent.is_dir():
        raise SpecError(str(path), "--out", f"directory {str(parent)!r} does not exist")
    try:
        fd, probe = tempfile.mkstemp(dir=parent, prefix=".nhcodegen-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise SpecError(str(path), "--out",
                        f"cannot create a file in {str(parent)!r} ({exc.strerror})") from None
    if path.exists() and not os.access(path, os.W_OK):
        raise SpecError(str(path), "--out", "exists and cannot be overwritten (read-only)")
    return path


def _positive_int(name: str, value: object, *, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ArgumentError(name, f"must be a positive integer, got {value!r}")


def _positive_float(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ArgumentError(name, f"must be a number, got {value!r}")
    if not 0 < float(value) < math.inf:
        raise ArgumentError(name, f"must be positive and finite, got {value!r}")
    return float(value)


def check_horizon(T: float | None, dt: float | None, *, max_steps: int = MAX_STEPS) -> None:
    """Refuse a horizon ``T`` and step ``dt`` no run can use, before anything is computed:
    not positive and finite, ``dt > T`` (no step), or more than ``max_steps`` steps.
    ``None`` (the spec's default, not known here) skips the checks that need the value.
    Raises :class:`~codegen.errors.ArgumentError` naming ``T`` or ``dt``."""
    if T is not None:
        T = _positive_float("T", T)
    if dt is not None:
        dt = _positive_float("dt", dt)
    if T is None or dt is None:
        return
    if dt > T:
        raise ArgumentError("dt", f"{dt:g} is longer than T = {T:g}: no step to take")
    if T / dt > max_steps:
        raise ArgumentError("T", f"T / dt = {T:g} / {dt:g} = {T / dt:.3g} steps, more than "
                            f"{max_steps:.3g}: shorten T or lengthen dt")


def check_arguments(runs: int, *, T: float, dt: float, seed: int = 0,
                    workers: int | None = None, batch: int | None = None,
                    q_spread: float = 0.5, theta_spread: float = 0.5) -> None:
    """The argument checks of :func:`sweep`, callable before the package exists (the CLI
    runs them before generating). Raises :class:`~codegen.errors.ArgumentError` naming the
    argument."""
    _positive_int("runs", runs)
    check_horizon(T, dt)
    _positive_int("workers", workers, allow_none=True)
    _positive_int("batch", batch, allow_none=True)
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ArgumentError("seed", f"must be a non-negative integer, got {seed!r}")
    for name, val in (("q_spread", q_spread), ("theta_spread", theta_spread)):
        if (isinstance(val, bool) or not isinstance(val, numbers.Real)
                or not 0 <= float(val) < math.inf):
            raise ArgumentError(name, f"must be a non-negative finite number, got {val!r}")


def _package(path: str):
    mod = _CACHE.get(path)
    if mod is None:
        from codegen.tools.simulate import import_package

        mod = import_package(path)
        if not hasattr(mod, "_runtime"):
            raise SpecError(path, "", "generated by an older nhcodegen (no _runtime.py); "
                            "regenerate it")
        _CACHE[path] = mod
    return mod


def _mapped(pkg, name: str, R: int):
    key = (pkg.__name__, name, R)
    f = _CACHE.get(key)
    if f is None:
        f = _CACHE[key] = pkg.functions[name].map(R)
    return f


def run_group(pkg: ModuleType, cases: list[tuple], T: float, dt: float) -> np.ndarray:
    """The runs ``(q0, theta, seed)`` of one group, side by side; one row per run.

    Columns: |Z(T)|, max |τ|, V(0), V(T), diverged (1.0/0.0), an estimate that must be
    positive went below zero (1.0/0.0). Each run is the same discrete
    map as ``pkg.simulate(q0=q0, theta=theta, T=T, dt=dt, seed=seed)`` (same compiled chunk,
    same disturbance, the package's own chunk loop and blow-up test), so the numbers agree
    with it to rounding. Every index comes from ``pkg.metadata["state_layout"]``.
    """
    rt = pkg._runtime  # the package's runtime: its chunk loop, blow-up test and layout
    R = len(cases)
    layout = pkg.metadata["state_layout"]
    xb, yb = rt.block_slices(layout["x"]), rt.block_slices(layout["y"])
    K = pkg.metadata["chunk"]
    N = int(round(T / dt))
    nchunks = -(-N // K)
    m = int(rt.port("sim_chunk", "w")["rows"])  # the disturbance's rows
    # CasADi's column-major (rows × R·K) is numpy's row-major (R, K, rows)
    x = np.array([rt.initial_state(c[0], np.zeros(xb["v"].stop - xb["v"].start))
                  for c in cases])
    nx, ny = (max(sl.stop for sl in b.values()) for b in (xb, yb))
    theta = np.array([c[1] for c in cases], dtype=float).reshape(R, -1)
    P = np.tile(pkg.params(), (R, 1))
    W = np.zeros((R, nchunks * K, m))
    for i, c in enumerate(cases):
        W[i, :N] = pkg.disturbance_signal(N, dt, c[2])
    tk = np.arange(nchunks * K + 1) * dt
    tin, win, h = np.empty((R, K)), np.empty((R, K, m)), np.full(R, dt)
    xout, yout = np.empty((R, K, nx)), np.empty((R, K, ny))
    chunk = rt.Bound(_mapped(pkg, "sim_chunk", R), "sim_chunk", x=x, t=tin, w=win,
                     theta=theta, p=P, h=h, x_next=xout, y=yout)
    tau_cols, v_col, th_cols = yb["tau"], yb["V"].start, xb["theta_hat"]
    max_tau = np.zeros(R)
    bad = np.zeros(R, dtype=bool)
    th_min = x[:, th_cols].copy()

    def fill(c: int) -> dict:
        tin[:] = tk[c * K:(c + 1) * K]
        win[:] = W[:, c * K:(c + 1) * K]
        return {}  # the bound arrays stay

    for c, valid, blown in rt.run_chunks(chunk, N, fill):
        bad |= blown
        if c == 0:
            V0 = yout[:, 0, v_col].copy()
        np.maximum(max_tau, np.abs(yout[:, :valid, tau_cols]).max(axis=(1, 2)), out=max_tau)
        np.minimum(th_min, xout[:, :valid, th_cols].min(axis=1), out=th_min)
        x[:] = xout[:, valid - 1]
    # y at t = T (Z, τ and V of the final state), as simulate's last row
    y_end = np.empty((R, ny))
    final = rt.Bound(_mapped(pkg, "sim_step", R), "sim_step", x=x, t=np.full(R, tk[N]),
                     w=np.zeros((R, m)), theta=theta, p=P, h=np.zeros(R),
                     x_next=np.empty((R, nx)), y=y_end)
    final.run()
    np.maximum(max_tau, np.abs(y_end[:, tau_cols]).max(axis=1), out=max_tau)
    pt = th_cols.stop - th_cols.start
    positive = np.array(pkg.metadata.get("theta_positive", [False] * pt), dtype=bool)
    unphysical = (th_min[:, positive] < 0).any(axis=1) if pt else np.zeros(R, dtype=bool)
    out = np.column_stack([np.linalg.norm(y_end[:, yb["Z"]], axis=1), max_tau, V0,
                           y_end[:, v_col], bad.astype(float), unphysical.astype(float)])
    out[bad, :4] = np.nan
    return out


def _batch(path: str, cases: list[tuple], T: float, dt: float) -> np.ndarray:
    return run_group(_package(path), cases, T, dt)


def _batch_simd(path: str, cases: list[tuple], T: float, dt: float) -> np.ndarray:
    from codegen.tools.batched import run_group_batched

    return run_group_batched(_package(path), cases, T, dt)


#: how a sweep advances its runs: CasADi's map of the loop in q ("map"), or the batched
#: loop in chained coordinates with the runs as SIMD lanes ("batched", codegen.tools.batched)
ENGINES = ("map", "batched")


def draw_cases(pkg: ModuleType, runs: int, *, seed: int = 0, q_spread: float = 0.5,
               theta_spread: float = 0.5) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """The sweep's runs ``(q0, theta, disturbance seed)``, drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    sim = pkg.metadata["simulation"]
    base_q = (np.asarray(sim["q0"], dtype=float) if sim["q0"] is not None
              else pkg.q_from_Z(sim["Z0"]))
    cases = []
    for i in range(runs):
        q0 = base_q + rng.uniform(-q_spread, q_spread, size=base_q.size)
        theta = pkg.THETA_TRUE * (1 + rng.uniform(-theta_spread, theta_spread,
                                                  size=pkg.THETA_TRUE.size))
        cases.append((q0, theta, seed + i))
    return cases


def sweep(package: str | Path, runs: int = 1000, *, T: float = 30.0, dt: float | None = None,
          seed: int = 0, q_spread: float = 0.5, theta_spread: float = 0.5,
          executor: Executor | None = None, workers: int | None = None,
          batch: int | None = None, engine: str = "map") -> SweepResult:
    """``runs`` disturbed closed loops with random initial states and parameter errors.

    ``dt=None`` is the spec's ``[simulation] dt``. q0 = spec's initial state +
    U(−q_spread, q_spread) per coordinate; true θ = nominal ·
    (1 + U(−theta_spread, theta_spread)); disturbance seed = run index + seed.

    The runs are cut into groups of ``batch`` (default 32, or runs / workers when that is
    smaller; 256 with ``engine="batched"``), one task each. Without ``executor`` the tasks
    run on a thread pool of ``workers`` threads (default: all cores). ``engine`` is one of
    :data:`ENGINES`.

    Bad arguments (``runs < 1``, ``dt <= 0``, ``T`` shorter than one step, ...) raise
    :class:`~codegen.errors.ArgumentError` (a ``ValueError``) before any run, see
    :func:`check_arguments`.
    """
    check_arguments(runs, T=T, dt=dt, seed=seed, workers=workers, batch=batch,
                    q_spread=q_spread, theta_spread=theta_spread)
    if engine not in ENGINES:
        raise ArgumentError("engine", f"must be one of {', '.join(ENGINES)}, got {engine!r}")
    path = str(Path(package).resolve())
    if engine == "batched":
        from codegen.tools.batched import library

        library(_package(path))  # compiled before the clock starts, refused early
    if dt is None:  # the spec's step: small inertias need less than 1 ms (verify says)
        dt = float(_package(path).metadata["simulation"]["dt"])
        check_horizon(T, dt)
    cases = draw_cases(_package(path), runs, seed=seed, q_spread=q_spread,
                       theta_spread=theta_spread)
    nworkers = workers or os.cpu_count() or 1
    # groups of 32, fewer when that leaves a worker idle
    cap = 256 if engine == "batched" else 32
    bsize = batch or max(1, min(cap, -(-runs // nworkers)))
    task = _batch_simd if engine == "batched" else _batch
    own = executor is None
    if own:
        executor = ThreadPoolExecutor(max_workers=nworkers)
    t0 = time.perf_counter()
    try:
        futs = [executor.submit(task, path, cases[k:k + bsize], T, dt)
                for k in range(0, runs, bsize)]
        rows = np.vstack([f.result() for f in futs])
    finally:
        if own:
            executor.shutdown()
    secs = time.perf_counter() - t0
    return SweepResult(final_Z_norm=rows[:, 0], max_tau=rows[:, 1], V0=rows[:, 2],
                       V_end=rows[:, 3], diverged=rows[:, 4] > 0,
                       unphysical=rows[:, 5] > 0, seconds=secs,
                       runs_per_second=runs / secs, workers=nworkers,
                       meta={"T": T, "dt": dt, "runs": runs, "seed": seed,
                             "executor": type(executor).__name__, "batch": bsize,
                             "engine": engine})
