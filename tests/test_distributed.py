"""Sweeps on a Dask cluster (codegen/tools/distributed.py): a LocalCluster of 2 worker
processes gives the thread pool's results bit for bit, from the API and the CLI."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from codegen.tools.sweep import sweep

distributed = pytest.importorskip("distributed")
REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def cluster():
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
