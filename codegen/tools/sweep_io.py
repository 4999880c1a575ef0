"""The JSON a sweep writes (``SweepResult.save``, ``sweep --out FILE.json``).

One document::

    {"settings": {"package", "package_dir", "spec_sha256", "generator", "nhcodegen",
                  "runs", "T", "dt", "seed", "q_spread", "theta_spread", "engine", "batch",
                  "workers", "executor", "p"},
     "interrupted": false, "runs_finished": 1000,
     "runs": 1000, "T": 30.0, "dt": 0.001, "seed": 0, "seconds": ..., "runs_per_second": ...,
     "workers": 2, "diverged": 0, "unphysical": 0, "final_Z_norm_median": ...,
     "final_Z_norm_max": ...,
     "per_run": [{"index", "seed", "q0", "theta", "diverged", "unphysical",
                  "final_Z_norm", "max_tau", "V0", "V_end", "theta_hat_end"}, ...]}

``settings`` are the sweep's arguments (``runs`` the runs asked for, ``p`` the runtime
parameter overrides, ``batch`` the group size used) and the package they ran on;
:func:`sweep_arguments` turns them back into the keyword arguments of
:func:`codegen.tools.sweep.sweep`, which repeat the sweep number for number. The top-level
``runs`` … ``final_Z_norm_max`` are the summary (``runs`` counts the runs in the file; the
median and max of |Z(T)| are over the runs that did not diverge, ``null`` if none; each
run's own |Z(T)| is in ``per_run`` only); each
``per_run`` entry is one run in run order: ``index`` its run number, ``seed`` its
disturbance seed, ``q0`` and ``theta`` the drawn initial configuration and true θ, then its
outcome with θ̂(T) as ``theta_hat_end``. A sweep stopped by Ctrl-C has ``"interrupted":
true`` and only the runs that finished (``runs_finished`` of them). NaN (the outcome of a
diverged run) is written as ``null``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from codegen.tools.sweep import SweepResult

#: the keys of ``settings`` that are arguments of ``sweep``
SWEEP_ARGUMENTS = ("runs", "T", "dt", "seed", "q_spread", "theta_spread", "engine", "batch",
                   "p")


def _num(x: Any) -> Any:
    """A JSON value: NaN and ±inf as ``None``, numpy scalars and arrays as Python's."""
    if isinstance(x, np.ndarray):
        return [_num(v) for v in x.tolist()]
    if isinstance(x, (list, tuple)):
        return [_num(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def _row(a: np.ndarray, i: int) -> Any:
    return _num(a[i]) if i < len(a) else None


def per_run(res: SweepResult) -> list[dict]:
    """One entry per run of ``res`` (see the module docstring); ``None`` where ``res`` does
    not hold a value (a result built by hand without the cases)."""
    n = len(res.diverged)
    index = res.index if len(res.index) == n else np.arange(n)
    return [{"index": int(index[i]), "seed": _row(res.run_seed, i), "q0": _row(res.q0, i),
             "theta": _row(res.theta, i), "diverged": bool(res.diverged[i]),
             "unphysical": _row(res.unphysical, i), "final_Z_norm": _num(res.final_Z_norm[i]),
             "max_tau": _num(res.max_tau[i]), "V0": _num(res.V0[i]),
             "V_end": _num(res.V_end[i]), "theta_hat_end": _row(res.theta_hat_end, i)}
            for i in range(n)]


def settings(res: SweepResult) -> dict:
    """The sweep's settings: its arguments, the package and the generator versions."""
    from codegen import __version__

    m = res.meta
    keys = ("package", "package_dir", "spec_sha256", "generator", "runs", "T", "dt", "seed",
            "q_spread", "theta_spread", "engine", "batch", "executor")
    out = {k: _num(m.get(k)) for k in keys}
    out.update(workers=res.workers, p=dict(m.get("p") or {}), nhcodegen=__version__)
    return out


def result_json(res: SweepResult) -> dict:
    """The document of the module docstring for ``res``."""
    n = len(res.diverged)
    return {
        "settings": settings(res), "interrupted": bool(res.interrupted), "runs_finished": n,
        "runs": n, "T": _num(res.meta.get("T")), "dt": _num(res.meta.get("dt")),
        "seed": res.meta.get("seed"), "seconds": res.seconds,
        "runs_per_second": _num(res.runs_per_second), "workers": res.workers,
        "diverged": int(res.diverged.sum()), "unphysical": int(res.unphysical.sum()),
        **_z_summary(res), "per_run": per_run(res),
    }


def _z_summary(res: SweepResult) -> dict:
    """The median and max of |Z(T)| over the runs that did not diverge (``None`` if none)."""
    z = np.asarray(res.final_Z_norm, dtype=float)[~np.asarray(res.diverged, dtype=bool)]
    z = z[np.isfinite(z)]
    return {"final_Z_norm_median": _num(np.median(z)) if z.size else None,
            "final_Z_norm_max": _num(np.max(z)) if z.size else None}


def sweep_arguments(doc: dict) -> dict:
    """The keyword arguments of ``sweep`` that repeat the sweep of the document ``doc``
    (what :func:`result_json` wrote, read back with ``json.load``)."""
    s = doc["settings"]
    out = {k: s[k] for k in SWEEP_ARGUMENTS if k in s}
    out["p"] = out.get("p") or None
    return out


__all__ = ["SWEEP_ARGUMENTS", "per_run", "result_json", "settings", "sweep_arguments"]
