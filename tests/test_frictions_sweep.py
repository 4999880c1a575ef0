"""Issue 28 §3, sweeps and Dask: ``--scheduler local[:N]`` starts a LocalCluster, a bad
``local:`` address is one line before any work, the progress advances in steps of at most
1 % of the runs, and the JSON summary does not repeat every run's |Z(T)|."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from codegen.cli import main
from codegen.tools.distributed import check_address, local_workers
from codegen.tools.sweep import sweep

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("address, says", [
    ("local:0", "error: --scheduler: malformed address 'local:0': local:N needs N workers, "
                "1 to 256; expected tcp://HOST:PORT, local or local:N"),
    ("local:two", "error: --scheduler: malformed address 'local:two': local:N needs N "
                  "workers, 1 to 256; expected tcp://HOST:PORT, local or local:N"),
    ("localhost:8786", "error: --scheduler: malformed address 'localhost:8786': expected "
                       "tcp://HOST:PORT, local or local:N"),
])
def test_a_bad_local_address_is_one_line_before_any_work(address, says, tmp_path, capsys):
    gen = tmp_path / "gen"
    code = main(["sweep", "unicycle", "--runs", "2", "--gen-dir", str(gen), "--quiet",
                 "--scheduler", address])
    assert (code, capsys.readouterr().err) == (2, says + "\n")
    assert not gen.exists()  # nothing was generated


def test_local_addresses_are_accepted():
    assert check_address("local") == "local" and check_address("local:3") == "local:3"
    assert local_workers("local:3") == 3 and local_workers("tcp://h:1") is None
    assert local_workers("local") >= 1


@pytest.mark.slow  # starts a LocalCluster of worker processes
def test_scheduler_local_runs_the_sweep_on_a_local_cluster(shared_package, tmp_path):
    d = shared_package("unicycle")
    out = tmp_path / "s.json"
    res = subprocess.run([sys.executable, str(REPO / "cli.py"), "sweep", str(d), "--runs",
                          "4", "--T", "0.5", "--scheduler", "local:1", "--quiet", "--out",
                          str(out)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr and "4 runs in" in res.stdout
    doc = json.loads(out.read_text())
    assert doc["settings"]["executor"] == "ClientExecutor" and doc["workers"] == 1
    ref = sweep(d, 4, T=0.5, workers=1)
    assert [r["final_Z_norm"] for r in doc["per_run"]] == ref.final_Z_norm.tolist()


def test_progress_advances_in_steps_of_at_most_one_percent(shared_package):
    seen: list[int] = []
    res = sweep(shared_package("unicycle"), 300, T=0.05, workers=2,
                progress=lambda done, total: seen.append(done))
    assert seen[-1] == 300 and len(res.diverged) == 300
    steps = np.diff([0] + sorted(seen))
    assert steps.max() <= 3 and res.meta["batch"] == 3  # 1 % of 300 runs


def test_the_json_summary_does_not_repeat_every_final_Z_norm(shared_package):
    res = sweep(shared_package("unicycle"), 5, T=0.2, workers=1)
    doc = res.to_json()
    assert "final_Z_norm" not in doc
    z = res.final_Z_norm
    assert (doc["final_Z_norm_median"], doc["final_Z_norm_max"]) == (np.median(z), z.max())
    assert [r["final_Z_norm"] for r in doc["per_run"]] == z.tolist()
