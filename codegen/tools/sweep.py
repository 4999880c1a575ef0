"""Monte Carlo sweeps of a generated closed loop: many runs per compiled call.

A group of R runs advances one chunk at a time through ``sim_chunk.map(R)``: one call
evaluates the compiled 1000-step chunk of every run, so the per-run work left in Python is
a few numpy reductions per chunk. Groups are tasks for a ``concurrent.futures.Executor``:
by default a thread pool with one thread per core (CasADi releases the GIL while it
evaluates), or any executor the caller hands in (processes, dask, ray, mpi4py.futures).

``progress`` reports the finished runs as the groups complete (a tqdm bar on stderr in the
CLI); Ctrl-C cancels the groups not yet started, stops the running ones of the thread pool
at their next chunk, and raises :class:`SweepInterrupted` carrying the finished runs. The
JSON that :meth:`SweepResult.save` writes is described in :mod:`codegen.tools.sweep_io`.
"""

from __future__ import annotations

import contextlib
import json
import math
import numbers
import os
import tempfile
import time
import uuid
from collections.abc import Callable, Mapping
from concurrent.futures import Executor, Future, ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from codegen.errors import ArgumentError, SpecError
from codegen.tools.batched import Cancelled, library, run_group_batched
from codegen.tools.simulate import PROJECTION_HINT, projection_hint, write_file
from codegen.tools.sweep_io import result_json

_CACHE: dict = {}
MAX_STEPS = 10**9  #: steps of one run at most (T / dt)
#: sweeps interrupted in this process: their groups still running stop at the next chunk
_CANCELLED: set[str] = set()


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`sweep`: ``result`` is a :class:`SweepResult` of the runs that
    finished (``interrupted=True``, ``index`` their run numbers)."""

    def __init__(self, result: SweepResult) -> None:
        super().__init__(f"interrupted: {len(result.diverged)} of {result.meta.get('runs')} "
                         "runs finished")
        self.result = result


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
    #: θ̂(T) per run (one row each, NaN where the run diverged)
    theta_hat_end: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    #: the run numbers of the rows (0 … runs − 1; fewer when interrupted)
    index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    #: each run's initial configuration, true θ and disturbance seed (see draw_cases)
    q0: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    theta: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    run_seed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    #: True when Ctrl-C stopped the sweep: the rows are the runs that finished
    interrupted: bool = False
    #: the advice of the summary for estimates below zero (:func:`projection_hint`)
    hint: str = PROJECTION_HINT

    def summary(self) -> str:
        """One line: runs, throughput, divergences and the outcome of the finished runs."""
        ok = ~self.diverged
        runs = len(self.diverged)
        done = (f"{runs} of {self.meta.get('runs')} runs (interrupted)" if self.interrupted
                else f"{runs} runs")
        head = (f"{done} in {self.seconds:.2f} s "
                f"({self.runs_per_second:.1f} runs/s, {self.workers} workers); diverged: "
                f"{int(self.diverged.sum())}")
        if not runs:
            text = head
        elif not ok.any():
            text = head + " (every run)"
        else:
            text = (head + f"; |Z(T)| median {np.median(self.final_Z_norm[ok]):.3g}"
                    f", max {np.max(self.final_Z_norm[ok]):.3g}; V(T) < V(0) in "
                    f"{int(np.sum(self.V_end[ok] < self.V0[ok]))} runs")
        if self.unphysical.any():
            text += ("; estimates left the physical region (a mass or inertia below zero) "
                     f"in {int(self.unphysical.sum())} runs: {self.hint}")
        return text

    def to_json(self) -> dict:
        """The document :meth:`save` writes: the sweep's settings, the summary and every
        run (NaN, the diverged runs, as ``null``); see :mod:`codegen.tools.sweep_io`."""
        return result_json(self)

    def save(self, path: str | Path) -> Path:
        """Write :meth:`to_json` to ``path`` (a .json file, see :func:`check_output`)."""
        path = check_output(path)
        text = json.dumps(self.to_json(), indent=1, allow_nan=False).encode("utf-8")
        write_file(path, lambda fh: fh.write(text))  # a full disk: one line naming --out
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


def check_plot_dir(path: str | Path) -> Path:
    """``simulate --plot DIR`` checked before the run: DIR is a directory where files can
    be created, or does not exist and can be made (its nearest existing ancestor is a
    directory where one can be created; tried, nothing is left). SpecError naming
    ``--plot``."""
    path = Path(path)
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            raise SpecError(str(path), "--plot", "exists and is not a directory")
        probe_dir = path
    else:
        probe_dir = next((a for a in path.parents if a.exists() or a.is_symlink()), Path("."))
        if not probe_dir.is_dir():
            raise SpecError(str(path), "--plot", f"{str(probe_dir)!r} is not a directory")
    try:
        made = tempfile.mkdtemp(dir=probe_dir, prefix=".nhcodegen-probe-")
        os.rmdir(made)
    except OSError as exc:
        raise SpecError(str(path), "--plot",
                        f"cannot create in {str(probe_dir)!r} ({exc.strerror})") from None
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


def check_arguments(runs: int, *, T: float | None, dt: float | None, seed: int = 0,
                    workers: int | None = None, batch: int | None = None,
                    q_spread: float = 0.5, theta_spread: float = 0.5) -> None:
    """The argument checks of :func:`sweep`, callable before the package exists (the CLI
    runs them before generating). ``T`` or ``dt`` None (the spec's, not known yet) skips
    the checks that need it. Raises :class:`~codegen.errors.ArgumentError` naming the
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


def check_params(pkg: ModuleType, p: Mapping[str, float] | None) -> np.ndarray:
    """The runtime parameter vector of every run of a sweep.

    Parameters
    ----------
    pkg : module
        The generated package.
    p : dict, optional
        Overrides NAME → value of the package's defaults.

    Returns
    -------
    numpy.ndarray
        ``pkg.params(p)``.

    Raises
    ------
    codegen.errors.ArgumentError
        Named ``p`` (the CLI's ``--p``): an unknown name (the message lists the known
        ones) or a value the spec's rules refuse.
    """
    if p is None:
        return pkg.params()
    if not isinstance(p, Mapping):
        raise ArgumentError("p", f"must be a dict NAME -> value, got {type(p).__name__}")
    for k in p:
        if k not in pkg.P_NAMES:
            raise ArgumentError("p", f"unknown parameter {k!r}; known: "
                                f"{', '.join(pkg.P_NAMES)}")
    try:
        return pkg.params(dict(p))
    except ValueError as exc:
        raise ArgumentError("p", str(exc)) from None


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


def run_group(pkg: ModuleType, cases: list[tuple], T: float, dt: float, p: Any = None, *,
              stop: Callable[[], bool] | None = None) -> np.ndarray:
    """The runs ``(q0, theta, seed)`` of one group, side by side; one row per run.

    Columns: |Z(T)|, max |τ|, V(0), V(T), diverged (1.0/0.0), an estimate that must be
    positive went below zero (1.0/0.0), then θ̂(T) (NaN where the run diverged). Each run
    is the same discrete map as ``pkg.simulate(q0=q0, theta=theta, T=T, dt=dt, seed=seed,
    p=p)`` (same compiled chunk, same disturbance, the package's own chunk loop and blow-up
    test), so the numbers agree with it to rounding. Every index comes from
    ``pkg.metadata["state_layout"]``. ``stop`` is asked before each chunk: True stops the
    group with :class:`Cancelled`.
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
    P = np.tile(pkg.params(p), (R, 1))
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
        if stop is not None and stop():
            raise Cancelled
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
                           y_end[:, v_col], bad.astype(float), unphysical.astype(float),
                           x[:, th_cols]])
    out[bad, :4] = np.nan
    out[bad, 6:] = np.nan
    return out


def _stopper(token: str | None) -> Callable[[], bool] | None:
    return None if token is None else (lambda: token in _CANCELLED)


def _batch(path: str, cases: list[tuple], T: float, dt: float, p: Any = None,
           token: str | None = None) -> np.ndarray:
    return run_group(_package(path), cases, T, dt, p, stop=_stopper(token))


def _batch_simd(path: str, cases: list[tuple], T: float, dt: float, p: Any = None,
                token: str | None = None) -> np.ndarray:
    return run_group_batched(_package(path), cases, T, dt, p, stop=_stopper(token))


#: how a sweep advances its runs: CasADi's map of the loop in q ("map"), or the batched
#: loop in chained coordinates with the runs as SIMD lanes ("batched", codegen.tools.batched)
ENGINES = ("map", "batched")


def draw_cases(pkg: ModuleType, runs: int, *, seed: int = 0, q_spread: float = 0.5,
               theta_spread: float = 0.5, p: Any = None
               ) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """The sweep's runs ``(q0, theta, disturbance seed)``, drawn from ``seed``; a spec
    whose start is a Z0 gives q0 through ``pkg.q_from_Z(Z0, p=p)``, as ``simulate``."""
    rng = np.random.default_rng(seed)
    sim = pkg.metadata["simulation"]
    base_q = (np.asarray(sim["q0"], dtype=float) if sim["q0"] is not None
              else pkg.q_from_Z(sim["Z0"], p=p))
    cases = []
    for i in range(runs):
        q0 = base_q + rng.uniform(-q_spread, q_spread, size=base_q.size)
        theta = pkg.THETA_TRUE * (1 + rng.uniform(-theta_spread, theta_spread,
                                                  size=pkg.THETA_TRUE.size))
        cases.append((q0, theta, seed + i))
    return cases


Progress = Callable[[int, int], None]


def _reporter(progress: bool | Progress | None, runs: int) -> tuple[Progress, Callable]:
    """(report(done, total), close()) for ``progress``: a tqdm bar on stderr for True."""
    if callable(progress):
        return progress, lambda: None
    if not progress:
        return (lambda done, total: None), lambda: None
    from tqdm import tqdm

    bar = tqdm(total=runs, unit="run", desc="sweep", leave=True, dynamic_ncols=True)

    def report(done: int, total: int) -> None:
        bar.update(done - bar.n)

    return report, bar.close


def checked_rows(got: object, runs: int, ncols: int, group: int) -> np.ndarray:
    """A group's answer as it must be: a plain float64 array of ``runs`` rows and ``ncols``
    columns (:func:`run_group`); anything else (from a cluster worker that runs another
    code) is refused in one line, ArgumentError naming ``executor``."""
    if type(got) is np.ndarray and got.dtype == np.float64 and got.shape == (runs, ncols):
        return got
    what = (f"an array of dtype {got.dtype} and shape {got.shape}"
            if type(got) is np.ndarray else f"a {type(got).__name__}")
    raise ArgumentError("executor", f"group {group} came back as {what}, not a float64 "
                        f"array of shape ({runs}, {ncols}): the executor's workers do not "
                        "run this sweep's code")


def _collect(futs: list[Future], sizes: list[int], report: Progress,
             rows: dict[int, np.ndarray], ncols: int) -> None:
    """Fill ``rows`` (group number → its rows, checked) as the groups finish, calling
    ``report`` after each one: what finished is kept when Ctrl-C interrupts the wait."""
    number = {f: i for i, f in enumerate(futs)}
    total, done = sum(sizes), 0
    for f in as_completed(futs):
        i = number[f]
        rows[i] = checked_rows(f.result(), sizes[i], ncols, i)
        done += sizes[i]
        report(done, total)


def _cancel(futs: list[Future], token: str, rows: dict[int, np.ndarray], sizes: list[int],
            ncols: int) -> None:
    """Stop the sweep: groups not started are cancelled, the running ones of this process
    stop at their next chunk; the groups that finished meanwhile join ``rows``."""
    _CANCELLED.add(token)
    for f in futs:
        f.cancel()
    for i, f in enumerate(futs):
        if i not in rows and f.done() and not f.cancelled() and f.exception() is None:
            with contextlib.suppress(ArgumentError):  # a malformed one is not a finished run
                rows[i] = checked_rows(f.result(), sizes[i], ncols, i)


def _run_groups(executor: Executor | None, nworkers: int, task: Callable, groups: list,
                args: tuple, report: Progress, ncols: int
                ) -> tuple[dict[int, np.ndarray], bool]:
    """Every group as a task of ``executor`` (own thread pool when None); the rows by
    group number (each checked: ``ncols`` columns, :func:`checked_rows`), and whether
    Ctrl-C stopped the sweep (the rows then are those that finished)."""
    own = executor is None
    ex: Executor = ThreadPoolExecutor(max_workers=nworkers) if executor is None else executor
    token = uuid.uuid4().hex
    futs: list[Future] = []
    rows: dict[int, np.ndarray] = {}
    stopped = False
    sizes = [len(g) for g in groups]
    try:
        for g in groups:
            futs.append(ex.submit(task, args[0], g, *args[1:], token))
        _collect(futs, sizes, report, rows, ncols)
    except KeyboardInterrupt:
        stopped = True
        _cancel(futs, token, rows, sizes, ncols)
    except BaseException:
        stopped = True
        _cancel(futs, token, rows, sizes, ncols)
        raise
    finally:
        if own:
            ex.shutdown(wait=not stopped, cancel_futures=stopped)
    return rows, stopped


def _result(rows: dict[int, np.ndarray], groups: list, bsize: int, secs: float,
            nworkers: int, meta: dict, interrupted: bool,
            hint: str = PROJECTION_HINT) -> SweepResult:
    order = sorted(rows)
    nq, nth = len(groups[0][0][0]), len(groups[0][0][1])  # q0 and θ of a run
    cases = [c for i in order for c in groups[i]]
    R = np.vstack([rows[i] for i in order]) if order else np.zeros((0, 6 + nth))
    index = np.array([i * bsize + j for i in order for j in range(len(groups[i]))], dtype=int)
    return SweepResult(final_Z_norm=R[:, 0], max_tau=R[:, 1], V0=R[:, 2], V_end=R[:, 3],
                       diverged=R[:, 4] > 0, unphysical=R[:, 5] > 0,
                       theta_hat_end=R[:, 6:], seconds=secs,
                       runs_per_second=len(index) / secs if secs > 0 else math.inf,
                       workers=nworkers, meta=meta, index=index,
                       q0=np.array([c[0] for c in cases], dtype=float).reshape(-1, nq),
                       theta=np.array([c[1] for c in cases], dtype=float).reshape(-1, nth),
                       run_seed=np.array([c[2] for c in cases], dtype=int),
                       interrupted=interrupted, hint=hint)


def sweep(package: str | Path, runs: int = 1000, *, T: float | None = None,
          dt: float | None = None, seed: int = 0, q_spread: float = 0.5,
          theta_spread: float = 0.5, executor: Executor | None = None,
          workers: int | None = None, batch: int | None = None, engine: str = "map",
          p: Mapping[str, float] | None = None,
          progress: bool | Progress | None = None) -> SweepResult:
    """``runs`` disturbed closed loops with random initial states and parameter errors.

    Parameters
    ----------
    package : str or Path
        The generated package directory.
    runs : int
        Number of runs.
    T, dt : float, optional
        Horizon and step; None is the spec's ``[simulation] T`` and ``dt``.
    seed : int
        Draws the cases: q0 = spec's initial state + U(−q_spread, q_spread) per
        coordinate, true θ = nominal · (1 + U(−theta_spread, theta_spread)), disturbance
        seed = run index + seed (see :func:`draw_cases`).
    q_spread, theta_spread : float
        Half-widths of the draws above.
    executor : concurrent.futures.Executor, optional
        Runs the groups (processes, dask, ...); default a thread pool of ``workers``
        threads (default: all cores).
    workers : int, optional
        Threads of the own pool; also sizes the groups.
    batch : int, optional
        Runs per group (one task each): default 32 (256 with ``engine="batched"``), or
        runs / workers or 1 % of the runs (at least 1) when that is smaller.
    engine : str
        One of :data:`ENGINES`.
    p : dict, optional
        Runtime parameter overrides (NAME → value) of every run, as ``simulate(p=...)``.
    progress : bool or callable, optional
        None or False: silent; True: a tqdm bar on stderr; a callable
        ``progress(runs_finished, runs)`` is called as each group finishes (by default
        a group is at most 1 % of the runs).

    Returns
    -------
    SweepResult
        One row per run, in run order whatever the order the groups finish in, bit for
        bit the same for any executor and group size.

    Raises
    ------
    SweepInterrupted
        Ctrl-C (KeyboardInterrupt) while waiting: the groups not yet started are
        cancelled (the running ones of the own thread pool stop at their next chunk);
        ``.result`` holds the finished runs.
    codegen.errors.ArgumentError
        Bad arguments (``runs < 1``, ``dt <= 0``, ``T`` shorter than one step, an unknown
        ``p``, ...), a ``ValueError``, before any run: see :func:`check_arguments` and
        :func:`check_params`.
    """
    check_arguments(runs, T=T, dt=dt, seed=seed, workers=workers, batch=batch,
                    q_spread=q_spread, theta_spread=theta_spread)
    if engine not in ENGINES:
        raise ArgumentError("engine", f"must be one of {', '.join(ENGINES)}, got {engine!r}")
    path = str(Path(package).resolve())
    pkg = _package(path)
    pv = check_params(pkg, p)
    if engine == "batched":
        library(pkg)  # compiled before the clock starts, refused early
    sim = pkg.metadata["simulation"]
    T = float(sim["T"]) if T is None else T
    dt = float(sim["dt"]) if dt is None else dt  # small inertias need < 1 ms (verify says)
    check_horizon(T, dt)
    cases = draw_cases(pkg, runs, seed=seed, q_spread=q_spread, theta_spread=theta_spread,
                       p=pv)
    nworkers = workers or os.cpu_count() or 1
    # groups of 32, fewer when that leaves a worker idle, and at most 1 % of the runs: the
    # progress (one report per group) then advances in steps of at most 1 %
    cap = 256 if engine == "batched" else 32
    bsize = batch or max(1, min(cap, -(-runs // nworkers), runs // 100))
    groups = [cases[k:k + bsize] for k in range(0, runs, bsize)]
    task = _batch_simd if engine == "batched" else _batch
    report, close = _reporter(progress, runs)
    meta = {"T": T, "dt": dt, "runs": runs, "seed": seed, "q_spread": q_spread,
            "theta_spread": theta_spread, "p": {k: float(v) for k, v in (p or {}).items()},
            "executor": type(executor).__name__ if executor is not None
            else "ThreadPoolExecutor", "batch": bsize, "engine": engine,
            "package": pkg.metadata["name"], "package_dir": path,
            "spec_sha256": pkg.metadata.get("spec_sha256"),
            "generator": pkg.metadata.get("generator")}
    t0 = time.perf_counter()
    try:
        rows, stopped = _run_groups(executor, nworkers, task, groups, (path, T, dt, pv),
                                    report, 6 + len(pkg.metadata["theta_names"]))
    finally:
        close()
    res = _result(rows, groups, bsize, time.perf_counter() - t0, nworkers, meta, stopped,
                  projection_hint(pkg.metadata))
    if stopped:
        raise SweepInterrupted(res)
    return res
