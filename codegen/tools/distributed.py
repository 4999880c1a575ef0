"""Sweeps on a Dask cluster: ``sweep(..., executor=client.get_executor())``.

:func:`codegen.tools.sweep.sweep` takes any :class:`concurrent.futures.Executor`; a
``dask.distributed`` client gives one. The tasks are module-level functions that import
the generated package by its path, so every worker must see the package directory at the
same path (a shared file system, or the same machine as with a ``LocalCluster``); the
results equal the thread pool's bit for bit (``tests/test_distributed.py``).

``sweep --scheduler local`` (one worker process per core) or ``local:N`` starts a
``LocalCluster`` here (:func:`cluster_executor`). Example (two local worker processes)::

    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1) as cluster, Client(cluster) as c:
        r = codegen.sweep("generated/unicycle", 1000, executor=c.get_executor())

Trust: Dask moves pickles, so the scheduler and its workers are trusted like your own
machine (a rogue worker's answer runs code in this client when it is unpickled). What can
be checked cheaply is: each group comes back as a plain float64 array of the expected
shape, or the sweep stops with one line (:func:`codegen.tools.sweep.sweep`).
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import re
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import Executor
from urllib.parse import urlsplit

from codegen.errors import ArgumentError

#: the address forms ``--scheduler`` takes: a running scheduler, or a LocalCluster started here
FORM = "expected tcp://HOST:PORT, local or local:N"
#: most worker processes ``local:N`` starts
MAX_LOCAL_WORKERS = 256
_LOCAL = re.compile(r"local(?::([0-9]{1,4}))?")
#: schemes Dask knows that ``sweep --scheduler`` does not support (security, transport)
UNSUPPORTED_SCHEMES = ("tls", "inproc", "ucx", "ucxx", "ws", "wss")
#: seconds without a worker after which one line on stderr says so (the wait goes on)
NO_WORKERS_AFTER = 30.0


def local_workers(address: str) -> int | None:
    """The worker processes of ``local`` (one per core) or ``local:N`` (N in 1 ..
    :data:`MAX_LOCAL_WORKERS`); None for another address. ArgumentError naming
    ``scheduler`` for a ``local:`` address with a bad N."""
    if address != "local" and not address.startswith("local:"):
        return None
    m = _LOCAL.fullmatch(address)
    if m is None:
        n = 0  # local:two, local:-1, local:
    else:
        n = int(m.group(1)) if m.group(1) is not None else (os.cpu_count() or 1)
    if not 0 < n <= MAX_LOCAL_WORKERS:
        raise ArgumentError("scheduler", f"malformed address {ascii(address[:80])}: local:N "
                            f"needs N workers, 1 to {MAX_LOCAL_WORKERS}; {FORM}")
    return n


def check_address(address: object) -> str:
    """``address`` if it is ``tcp://HOST:PORT`` (PORT 1-65535), ``local`` or ``local:N``
    (:func:`local_workers`), else ArgumentError naming ``scheduler``: a malformed address,
    or a Dask scheme this tool does not support."""
    shown = ascii(address) if not isinstance(address, str) or len(address) <= 80 \
        else ascii(address[:80]) + "..."
    if isinstance(address, str) and local_workers(address) is not None:
        return address
    if not isinstance(address, str) or "://" not in address:
        raise ArgumentError("scheduler", f"malformed address {shown}: {FORM}")
    scheme = address.split("://", 1)[0].lower()
    if scheme in UNSUPPORTED_SCHEMES:
        raise ArgumentError("scheduler", f"{shown}: the Dask scheme {scheme}:// is not "
                            f"supported here; {FORM}")
    if scheme != "tcp":
        raise ArgumentError("scheduler", f"malformed address {shown}: unknown scheme "
                            f"{ascii(scheme)}; {FORM}")
    try:
        parts = urlsplit(address)
        host, port = parts.hostname, parts.port
    except ValueError as exc:  # tcp://[::1, a port out of range
        raise ArgumentError("scheduler", f"malformed address {shown} ({exc}): {FORM}") from None
    extra = parts.path not in ("", "/") or parts.query or parts.fragment or parts.username
    if not host or port is None or not 0 < port < 65536 or extra:
        raise ArgumentError("scheduler", f"malformed address {shown}: {FORM}")
    return address


def check_scheduler(address: object) -> str:
    """The checks of ``--scheduler`` that need no connection (run before any work): the
    address (:func:`check_address`) and that dask.distributed is installed."""
    check_address(address)
    if importlib.util.find_spec("distributed") is None:
        raise ArgumentError("scheduler", "needs dask.distributed: pip install "
                            "'nhcodegen[dask]' (or '.[dask]' in a checkout)")
    return str(address)


def _threads(client: object) -> int:
    try:
        counts = list(client.nthreads().values())  # type: ignore[attr-defined]
        if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in counts):
            raise TypeError(counts)
    except (TypeError, AttributeError, ValueError):
        raise ArgumentError("scheduler", "the scheduler's list of workers is malformed (not "
                            "worker -> thread count)") from None
    return sum(counts)


def wait_for_workers(client: object, address: str, after: float = NO_WORKERS_AFTER,
                     say: Callable[[str], None] | None = None) -> int:
    """The worker threads of the cluster, once it has a worker. With none, wait; after
    ``after`` seconds one line says so (on stderr by default) and the wait goes on (a
    cluster may be scaling up; Ctrl-C stops it)."""
    n = _threads(client)
    if n:
        return n
    try:
        client.wait_for_workers(1, timeout=after)  # type: ignore[attr-defined]
    except TimeoutError:
        (say or _stderr)(f"warning: --scheduler: no workers at {address} after {after:g} s; "
                         "still waiting for one (Ctrl-C stops)")
        client.wait_for_workers(1)  # type: ignore[attr-defined]
    return _threads(client) or 1


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@contextlib.contextmanager
def cluster_executor(address: str, timeout: float = 10.0,
                     no_workers_after: float = NO_WORKERS_AFTER
                     ) -> Iterator[tuple[Executor, int]]:
    """An executor on the Dask scheduler at ``address`` and its number of worker threads
    (waiting for a first worker, see :func:`wait_for_workers`). ``local`` or ``local:N``
    starts a ``LocalCluster`` of one-thread worker processes here, closed on exit."""
    check_scheduler(address)
    n = local_workers(address)
    if n is not None:
        with _local_cluster(n) as cluster:
            yield cluster
        return
    from distributed import Client

    try:
        client = Client(address, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ArgumentError("scheduler", f"cannot reach {address}: {exc}") from None
    try:
        nthreads = wait_for_workers(client, address, no_workers_after)
        yield client.get_executor(), nthreads
    finally:
        client.close()


@contextlib.contextmanager
def _local_cluster(n: int) -> Iterator[tuple[Executor, int]]:
    """A LocalCluster of ``n`` worker processes (one thread each, no dashboard) and an
    executor on it; both closed on exit. The workers import the package by its path."""
    import logging

    from distributed import Client, LocalCluster

    try:
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    except (OSError, TimeoutError, RuntimeError) as exc:  # no port, no process
        raise ArgumentError("scheduler", f"cannot start a LocalCluster of {n} workers: "
                            f"{exc}") from None
    with cluster, Client(cluster) as client:
        yield client.get_executor(), n


__all__ = ["FORM", "MAX_LOCAL_WORKERS", "NO_WORKERS_AFTER", "UNSUPPORTED_SCHEMES",
           "check_address", "check_scheduler", "cluster_executor", "local_workers",
           "wait_for_workers"]
