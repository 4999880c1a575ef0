"""``simulate``: a model's closed loop from Python in one call (what ``nhcodegen simulate``
does): the package for the target, generated when missing or stale, then its simulation."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from codegen.tools.simulate import ensure_package, import_package


def simulate(target: str | Path, *, out: str | Path | None = None, **options: Any) -> Any:
    """Simulate the closed loop of ``target`` (a bundled model name, a spec file or a
    generated package directory) with the package's ``simulate(**options)``.

    The package comes from :func:`~codegen.tools.simulate.ensure_package`: an existing
    package as it is; for a spec, ``OUT/NAME`` regenerated unless it is up to date, where
    OUT defaults to the per-user cache :func:`~codegen.tools.simulate.cache_dir` (never
    ``./generated``: that is the CLI's ``--gen-dir`` default). The
    options are those of the generated ``simulate`` (``T``, ``dt``, ``q0``/``Z0``, ``v0``,
    ``theta``, ``disturbance``, ``seed``, ``p``, ``sampled``, ``theta_hat0``); the result
    is the package's ``SimResult`` (a dict, its keys also attributes) holding the arrays
    ``t, q, v, Z, u, tau, theta_hat, e_w, V``.

    Examples
    --------
    >>> import tempfile, numpy as np, codegen
    >>> out = tempfile.mkdtemp()
    >>> res = codegen.simulate("unicycle", out=out, T=1.0, disturbance=None)
    >>> float(res["t"][-1]), res["Z"].shape
    (1.0, (1001, 3))
    >>> bool(res["V"][-1] < res["V"][0])  # V (40) decreases
    True
    """
    return import_package(ensure_package(target, out=out)).simulate(**options)


__all__ = ["simulate"]
