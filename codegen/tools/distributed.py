"""Sweeps on a Dask cluster: ``sweep(..., executor=client.get_executor())``.

:func:`codegen.tools.sweep.sweep` takes any :class:`concurrent.futures.Executor`; a
``dask.distributed`` client gives one. The tasks are module-level functions that import
the generated package by its path, so every worker must see the package directory at the
same path (a shared file system, or the same machine as with a ``LocalCluster``); the
results equal the thread pool's bit for bit (``tests/test_distributed.py``).

Example (two local worker processes)::

    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1) as cluster, Client(cluster) as c:
        r = codegen.sweep("generated/unicycle", 1000, executor=c.get_executor())
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from concurrent.futures import Executor

from codegen.errors import ArgumentError


@contextlib.contextmanager
def cluster_executor(address: str, timeout: float = 10.0) -> Iterator[tuple[Executor, int]]:
    """An executor on the Dask scheduler at ``address`` and its number of worker threads."""
    try:
        from distributed import Client
    except ImportError:
        raise ArgumentError("scheduler", "needs dask.distributed: pip install "
                            "'nhcodegen[dask]' (or '.[dask]' in a checkout)") from None
    try:
        client = Client(address, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise ArgumentError("scheduler", f"cannot reach {address}: {exc}") from None
    try:
        nthreads = sum(client.nthreads().values()) or 1
        yield client.get_executor(), nthreads
    finally:
        client.close()


__all__ = ["cluster_executor"]
