"""Monte Carlo runs side by side in one compiled loop (SIMD across runs).

A package whose law has the loop in chained coordinates ships ``NAME_batch.c``
(:mod:`codegen.backends.c.batched`): B runs advanced step by step with the run index
innermost. :func:`library` compiles it once per process (``-march=native`` when the
compiler takes it, else the portable flags) and :func:`run_group_batched` drives it for
:func:`codegen.tools.sweep.sweep` with ``engine="batched"``: the same columns as the
scalar groups, each run the same IEEE arithmetic as ``simulate(coordinates="z")``.
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any, cast

import numpy as np

from codegen.build.compile import BATCH_CFLAGS, NATIVE, cc_command, run_compiler
from codegen.errors import SpecError

_LIBS: dict[str, tuple[ctypes.CDLL, Callable[..., None], str]] = {}
_LOCK = threading.Lock()
_DOUBLES = ctypes.POINTER(ctypes.c_double)


class Cancelled(Exception):
    """A group stopped between two chunks because its sweep was interrupted (the scalar
    groups of :mod:`codegen.tools.sweep` raise it too; defined here, below the sweep)."""


def library(pkg: ModuleType, cc: str = "cc") -> tuple[Callable[..., None], str]:
    """The compiled ``NAME_batch_steps`` of ``pkg`` and the flags it was built with."""
    name = pkg.metadata["name"]
    assert pkg.__file__ is not None  # a generated package is imported from its __init__.py
    src = Path(pkg.__file__).parent / f"{name}_batch.c"
    key = f"{src}:{pkg.metadata['spec_sha256']}"
    with _LOCK:
        hit = _LIBS.get(key)
        if hit is None:
            if not src.is_file():
                raise SpecError(str(src.parent), f"{name}_batch.c", "no batched loop in this "
                                "package (its law has no loop in chained coordinates)")
            if shutil.which(cc) is None:
                raise SpecError(str(src.parent), "cc", f"no C compiler {cc!r} on PATH")
            out = Path(tempfile.mkdtemp(prefix=f"nh_{name}_batch_")) / f"{name}_batch.so"
            try:
                for flags in ((*BATCH_CFLAGS, NATIVE), BATCH_CFLAGS):
                    err = run_compiler(cc_command(cc, flags, [str(src)], str(out)))
                    if err is None:
                        break
                else:
                    assert err is not None  # the last try failed
                    raise SpecError(str(src), "", "the batched loop does not compile: "
                                    f"{err.splitlines()[-1]}")
                lib = ctypes.CDLL(str(out))
            finally:  # loaded (mapped) or failed: the files are not needed, none is left
                shutil.rmtree(out.parent, ignore_errors=True)
            fn = getattr(lib, f"{name}_batch_steps")
            fn.restype = None
            fn.argtypes = [ctypes.c_int, ctypes.c_int, _DOUBLES, _DOUBLES, _DOUBLES, _DOUBLES,
                           _DOUBLES, ctypes.c_double, _DOUBLES, _DOUBLES]
            hit = _LIBS[key] = (lib, fn, " ".join(flags))
    return hit[1], hit[2]


def _ptr(a: np.ndarray) -> object:
    assert a.dtype == np.float64 and a.flags.c_contiguous
    return a.ctypes.data_as(_DOUBLES)


def run_group_batched(pkg: ModuleType, cases: list[tuple], T: float, dt: float,
                      p: Any = None, *, stop: Callable[[], bool] | None = None
                      ) -> np.ndarray:
    """The runs ``(q0, theta, seed)`` as lanes of one batched loop.

    Parameters
    ----------
    pkg : module
        The generated package (it must ship ``NAME_batch.c``, see :func:`library`).
    cases : list of tuple
        ``(q0, theta, disturbance seed)`` per run.
    T, dt : float
        Horizon and step.
    p : dict or array, optional
        Runtime parameters of every run, as ``pkg.params(p)`` takes them.
    stop : callable, optional
        Asked before each chunk; when it returns True the group stops with
        :class:`Cancelled`.

    Returns
    -------
    numpy.ndarray
        One row per run, the columns of :func:`codegen.tools.sweep.run_group`: |Z(T)|,
        max |τ|, V(0), V(T), diverged, unphysical, then θ̂(T).
    """
    fn, _ = library(pkg)
    rt = pkg._runtime
    R = len(cases)
    layout = pkg.metadata["state_layout"]
    xb, yb = rt.block_slices(layout["x_z"]), rt.block_slices(layout["y"])
    K = pkg.metadata["chunk"]
    N = int(round(T / dt))
    nchunks = -(-N // K)
    pv = pkg.params(p)
    m = int(rt.port("sim_chunk", "w")["rows"])
    nv = rt.N_V
    x = np.ascontiguousarray(np.array(
        [pkg._simulate._to_xz(rt.initial_state(c[0], np.zeros(nv)), pv) for c in cases]).T)  # nx × R
    nx, ny = x.shape[0], max(sl.stop for sl in yb.values())
    theta = np.ascontiguousarray(np.array([c[1] for c in cases], dtype=float).T)
    W = np.zeros((nchunks * K, m, R))
    for i, c in enumerate(cases):
        W[:N, :, i] = pkg.disturbance_signal(N, dt, c[2])
    tk = np.arange(nchunks * K + 1) * dt
    XS, YS = np.empty((K, nx, R)), np.empty((K, ny, R))
    tau, v_col, th = yb["tau"], yb["V"].start, xb["theta_hat"]
    max_tau, bad = np.zeros(R), np.zeros(R, dtype=bool)
    th_min = x[th].copy()
    V0 = None
    for ck in range(nchunks):
        if stop is not None and stop():
            raise Cancelled
        valid = min(K, N - ck * K)
        t_c = np.ascontiguousarray(tk[ck * K:(ck + 1) * K])
        w_c = np.ascontiguousarray(W[ck * K:(ck + 1) * K])
        fn(K, R, _ptr(x), _ptr(t_c), _ptr(w_c), _ptr(theta), _ptr(pv), dt, _ptr(XS), _ptr(YS))
        xs = XS[:valid]
        bad |= ~((xs.max(axis=(0, 1)) <= rt.BLOW_UP) & (xs.min(axis=(0, 1)) >= -rt.BLOW_UP))
        if V0 is None:
            V0 = YS[0, v_col].copy()
        np.maximum(max_tau, np.abs(YS[:valid, tau]).max(axis=(0, 1)), out=max_tau)
        np.minimum(th_min, xs[:, th].min(axis=0), out=th_min)
        x = np.ascontiguousarray(xs[-1])
    # y at t = T: one more step's outputs (its state is not used)
    t_end = np.array([tk[N]])
    fn(1, R, _ptr(x), _ptr(t_end), _ptr(np.zeros((1, m, R))), _ptr(theta), _ptr(pv), 0.0,
       _ptr(XS), _ptr(YS))
    y_end = YS[0]
    np.maximum(max_tau, np.abs(y_end[tau]).max(axis=0), out=max_tau)
    pt = th.stop - th.start
    positive = np.array(pkg.metadata.get("theta_positive", [False] * pt), dtype=bool)
    unphysical = (th_min[positive] < 0).any(axis=0) if pt else np.zeros(R, dtype=bool)
    out = np.column_stack([np.linalg.norm(y_end[yb["Z"]], axis=0), max_tau, cast(Any, V0),
                           y_end[v_col], bad.astype(float), unphysical.astype(float), x[th].T])
    out[bad, :4] = np.nan
    out[bad, 6:] = np.nan
    return out


__all__ = ["Cancelled", "library", "run_group_batched"]
