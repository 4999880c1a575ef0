"""Sweeps on a Dask cluster (codegen/tools/distributed.py): a LocalCluster of 2 worker
processes gives the thread pool's results bit for bit, from the API and the CLI (these
need dask.distributed). Without it: the address checks, the wait for a first worker and
the check of what comes back (issue 24 B7), with stand-ins for the client and executor."""

import contextlib
import importlib.util
import re
import subprocess
import sys
from concurrent.futures import Executor, Future
from pathlib import Path

import numpy as np
import pytest

from codegen.cli import main
from codegen.errors import ArgumentError
from codegen.tools import distributed as dist_tools
from codegen.tools.sweep import sweep

pytestmark = pytest.mark.slow  # starts a local Dask cluster

try:
    import distributed
except ImportError:
    distributed = None
REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def cluster():
    assert distributed is not None, ("the LocalCluster tests need dask.distributed: "
                                     "pip install '.[dask]' (the README test command does)")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as c:
        yield c


@pytest.mark.parametrize("engine", ["map", "batched"])
def test_local_cluster_equals_the_thread_pool(shared_package, cluster, engine):
    d = shared_package("unicycle")
    with distributed.Client(cluster) as client:
        r = sweep(d, 24, T=2.0, executor=client.get_executor(), workers=2, engine=engine)
    a = sweep(d, 24, T=2.0, workers=2, engine=engine)
    for key in ("final_Z_norm", "max_tau", "V0", "V_end", "diverged"):
        assert np.array_equal(getattr(a, key), getattr(r, key), equal_nan=True), key
    assert r.meta["executor"] == "ClientExecutor"


def test_cli_scheduler(shared_package, cluster):
    d = shared_package("unicycle")
    res = subprocess.run([sys.executable, str(REPO / "cli.py"), "sweep", str(d), "--runs", "8",
                          "--T", "1", "--scheduler", cluster.scheduler_address],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "8 runs in" in res.stdout
    bad = subprocess.run([sys.executable, str(REPO / "cli.py"), "sweep", str(d), "--runs", "2",
                          "--T", "0.1", "--scheduler", "tcp://127.0.0.1:9"],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.startswith("error: --scheduler: cannot reach")
    assert len(bad.stderr.strip().splitlines()) == 1


# ---------------------------------------------------------------------------------------
# addresses, the wait for workers, what comes back (no dask needed)
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("address, says", [
    ("notaurl", "error: --scheduler: malformed address 'notaurl': expected tcp://HOST:PORT, local or local:N"),
    ("tcp://[::1", "error: --scheduler: malformed address 'tcp://[::1' (Invalid IPv6 URL): "
                   "expected tcp://HOST:PORT, local or local:N"),
    ("tcp://host", "error: --scheduler: malformed address 'tcp://host': expected "
                   "tcp://HOST:PORT, local or local:N"),
    ("http://host:1", "error: --scheduler: malformed address 'http://host:1': unknown scheme "
                      "'http'; expected tcp://HOST:PORT, local or local:N"),
    ("inproc://10.0.0.1/1/2", "error: --scheduler: 'inproc://10.0.0.1/1/2': the Dask scheme "
                              "inproc:// is not supported here; expected tcp://HOST:PORT, local or local:N"),
    ("tls://host:8786", "error: --scheduler: 'tls://host:8786': the Dask scheme tls:// is not "
                        "supported here; expected tcp://HOST:PORT, local or local:N"),
    ("ucx://host:8786", "error: --scheduler: 'ucx://host:8786': the Dask scheme ucx:// is not "
                        "supported here; expected tcp://HOST:PORT, local or local:N"),
])
def test_a_bad_address_is_one_line_before_any_work(address, says, tmp_path, capsys):
    gen = tmp_path / "gen"
    code = main(["sweep", "unicycle", "--runs", "2", "--gen-dir", str(gen), "--quiet",
                 "--scheduler", address])
    err = capsys.readouterr().err
    assert code == 2 and err == says + "\n"
    assert not gen.exists()  # nothing was generated


def test_a_good_address_passes(monkeypatch):
    assert dist_tools.check_address("tcp://127.0.0.1:8786") == "tcp://127.0.0.1:8786"
    assert dist_tools.check_address("tcp://[::1]:8786") == "tcp://[::1]:8786"
    with pytest.raises(ArgumentError, match="Port out of range"):
        dist_tools.check_address("tcp://h:70000")
    # without dask.distributed: said before any work too
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "distributed" else real(name, *a))
    with pytest.raises(ArgumentError, match=r"^scheduler: needs dask.distributed: pip "):
        dist_tools.check_scheduler("tcp://127.0.0.1:8786")


class FakeClient:
    """A client whose first worker joins on the second wait."""

    def __init__(self, workers: dict):
        self.workers, self.waits = dict(workers), []

    def nthreads(self):
        return dict(self.workers)

    def wait_for_workers(self, n, timeout=None):
        self.waits.append(timeout)
        if timeout is not None:
            raise TimeoutError(f"no worker within {timeout} s")
        self.workers = {"tcp://w:1": 2}


def test_no_workers_is_said_after_the_stated_time_and_the_wait_goes_on():
    said = []
    c = FakeClient({})
    assert dist_tools.wait_for_workers(c, "tcp://s:1", 0.5, said.append) == 2
    assert c.waits == [0.5, None]
    assert said == ["warning: --scheduler: no workers at tcp://s:1 after 0.5 s; still "
                    "waiting for one (Ctrl-C stops)"]
    assert dist_tools.NO_WORKERS_AFTER == 30.0  # the time the docs state
    c = FakeClient({"tcp://w:1": 3, "tcp://w:2": 1})
    assert dist_tools.wait_for_workers(c, "tcp://s:1", 0.5, said.append) == 4
    assert c.waits == [] and len(said) == 1
    with pytest.raises(ArgumentError, match="list of workers is malformed"):
        dist_tools.wait_for_workers(FakeClient({"w": "2"}), "tcp://s:1", 0.5, said.append)


class Answering(Executor):
    """An executor whose every task 'comes back' as ``answer``, as a rogue worker's would."""

    def __init__(self, answer):
        self.answer = answer

    def submit(self, fn, /, *args, **kwargs):
        f = Future()
        f.set_result(self.answer(len(args[1])) if callable(self.answer) else self.answer)
        return f


@pytest.mark.parametrize("answer, what", [
    ([[0.0] * 8], "a list"),
    (lambda n: np.zeros((n, 3)), "an array of dtype float64 and shape (2, 3)"),
    (lambda n: np.zeros((n, 8), dtype=object), "an array of dtype object and shape (2, 8)"),
    (lambda n: np.zeros((n, 8)).view(np.recarray), "a recarray"),
    (None, "a NoneType"),
])
def test_a_malformed_answer_is_one_line(shared_package, answer, what):
    d = shared_package("unicycle")  # 2 base parameters: 6 + 2 columns
    with pytest.raises(ArgumentError) as e:
        sweep(d, 2, T=0.1, executor=Answering(answer), workers=1, batch=2)
    assert str(e.value) == (f"executor: group 0 came back as {what}, not a float64 array of "
                            "shape (2, 8): the executor's workers do not run this sweep's "
                            "code")


def test_cli_names_the_scheduler_for_a_malformed_answer(shared_package, monkeypatch, capsys):
    @contextlib.contextmanager
    def fake_cluster(address):
        yield Answering([1, 2, 3]), 1

    monkeypatch.setattr(dist_tools, "check_scheduler", lambda address: address)
    monkeypatch.setattr(dist_tools, "cluster_executor", fake_cluster)
    code = main(["sweep", str(shared_package("unicycle")), "--runs", "2", "--T", "0.1",
                 "--quiet", "--scheduler", "tcp://127.0.0.1:1"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    # two groups of one run (1 % of the runs, at least 1): either may be the first back
    assert re.match(r"error: --scheduler: group [01] came back as a list, not a float64 ", err)
