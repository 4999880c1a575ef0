"""Sweeps beyond one machine (issue 17 §3): progress, Ctrl-C, the per-run JSON of --out,
the spec's T as the default and --p. Every number is checked against pkg.simulate."""

import json
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import codegen.cli as cli
from codegen.errors import ArgumentError
from codegen.tools.simulate import import_package
from codegen.tools.sweep import SweepInterrupted, draw_cases, sweep
from codegen.tools.sweep_io import sweep_arguments

P = {"k_u1": 0.35, "Gamma_2": 4.0}  # runtime overrides of the unicycle's p


@pytest.fixture(scope="module")
def pkg_dir(shared_package):
    return shared_package("unicycle")


@pytest.fixture(scope="module")
def pkg(pkg_dir):
    return import_package(pkg_dir)


def _check_run(pkg, run, T, dt, p, rel=1e-13, **kw):
    """One per-run entry of the JSON against an independent pkg.simulate of its case."""
    r = pkg.simulate(q0=run["q0"], theta=run["theta"], T=T, dt=dt, seed=run["seed"],
                     disturbance="paper", p=p, **kw)
    assert not run["diverged"]
    assert run["final_Z_norm"] == pytest.approx(np.linalg.norm(r["Z"][-1]), rel=rel)
    assert run["max_tau"] == pytest.approx(np.abs(r["tau"]).max(), rel=rel)
    assert run["V0"] == pytest.approx(r["V"][0], rel=rel)
    assert run["V_end"] == pytest.approx(r["V"][-1], rel=rel)
    assert run["theta_hat_end"] == pytest.approx(r["theta_hat"][-1].tolist(), rel=rel)
    return r


@pytest.mark.parametrize("engine, rel, kw", [("map", 1e-13, {}),
                                             ("batched", 1e-9, {"coordinates": "z"})])
def test_out_per_run_equals_simulate_with_p(pkg_dir, pkg, tmp_path, engine, rel, kw):
    """--out through the CLI, --p applied to every run, both engines; each entry is the
    case draw_cases gives and its outcome equals pkg.simulate(..., p=P)."""
    out = tmp_path / "s.json"
    argv = ["sweep", str(pkg_dir), "--runs", "3", "--T", "2", "--seed", "5", "--workers", "2",
            "--engine", engine, "--out", str(out), "--quiet"]
    for k, v in P.items():
        argv += ["--p", f"{k}={v}"]
    assert cli.main(argv) == 0
    doc = json.loads(out.read_text())
    s = doc["settings"]
    assert (s["runs"], s["T"], s["dt"], s["seed"], s["engine"], s["p"]) == (
        3, 2.0, pkg.metadata["simulation"]["dt"], 5, engine, P)
    assert s["spec_sha256"] == pkg.metadata["spec_sha256"] and s["package"] == "unicycle"
    assert s["generator"] == pkg.metadata["generator"] and s["workers"] == 2
    assert doc["interrupted"] is False and doc["runs_finished"] == doc["runs"] == 3
    cases = draw_cases(pkg, 3, seed=5, p=P)
    assert [r["index"] for r in doc["per_run"]] == [0, 1, 2]
    for run, (q0, theta, seed) in zip(doc["per_run"], cases, strict=True):
        assert (run["q0"], run["theta"], run["seed"]) == (q0.tolist(), theta.tolist(), seed)
    z = [r["final_Z_norm"] for r in doc["per_run"]]
    assert "final_Z_norm" not in doc  # each run's |Z(T)| once, in per_run
    assert (doc["final_Z_norm_median"], doc["final_Z_norm_max"]) == (np.median(z), max(z))
    for run in doc["per_run"][:2]:
        _check_run(pkg, run, 2.0, s["dt"], P, rel=rel, **kw)
    # the overrides matter: without them the first run ends elsewhere
    plain = pkg.simulate(q0=cases[0][0], theta=cases[0][1], T=2.0, seed=cases[0][2], **kw)
    assert abs(np.linalg.norm(plain["Z"][-1]) - doc["per_run"][0]["final_Z_norm"]) > 1e-6


def test_settings_round_trip_and_the_spec_horizon(pkg_dir, pkg, tmp_path):
    """T=None is the spec's [simulation] T; the saved settings repeat the sweep exactly."""
    res = sweep(pkg_dir, 3, dt=0.01, seed=2, batch=2, q_spread=0.2, theta_spread=0.3,
                p={"k_u2": 0.8})
    assert res.meta["T"] == pkg.metadata["simulation"]["T"] == 30.0
    doc = json.loads(res.save(tmp_path / "a.json").read_text())
    again = sweep(pkg_dir, workers=1, **sweep_arguments(doc))
    assert again.to_json()["per_run"] == doc["per_run"]
    assert again.to_json()["settings"] == {**doc["settings"], "workers": 1}
    # T defaulted in pkg.simulate too: the spec's horizon
    _check_run(pkg, doc["per_run"][2], None, 0.01, {"k_u2": 0.8})


def test_progress_callable_and_results_in_run_order(pkg_dir):
    calls = []
    a = sweep(pkg_dir, 7, T=1.0, batch=2, workers=2, progress=lambda d, n: calls.append((d, n)))
    b = sweep(pkg_dir, 7, T=1.0, batch=3, workers=1)
    assert [n for _, n in calls] == [7] * 4 and calls[-1][0] == 7
    assert all(d0 < d1 for (d0, _), (d1, _) in zip(calls, calls[1:], strict=False))
    for key in ("final_Z_norm", "max_tau", "V0", "V_end", "theta_hat_end", "q0", "run_seed"):
        assert np.array_equal(getattr(a, key), getattr(b, key)), key
    assert a.index.tolist() == list(range(7))


def test_interrupt_keeps_the_finished_groups(pkg_dir):
    """KeyboardInterrupt while waiting (here from the progress callback after the first
    group): SweepInterrupted with exactly the finished runs, equal to a full sweep's."""
    def stop(done, total):
        raise KeyboardInterrupt

    with pytest.raises(SweepInterrupted) as info:
        sweep(pkg_dir, 40, T=1.0, batch=2, workers=1, progress=stop)
    part = info.value.result
    assert part.interrupted and 1 <= len(part.index) < 40
    full = sweep(pkg_dir, 40, T=1.0, batch=2, workers=1)
    for key in ("final_Z_norm", "V_end", "theta_hat_end", "q0"):
        assert np.array_equal(getattr(part, key), getattr(full, key)[part.index]), key
    doc = part.to_json()
    assert doc["interrupted"] and doc["runs_finished"] == len(part.index)
    assert doc["settings"]["runs"] == 40 and "(interrupted)" in part.summary()


def test_bad_p_is_one_line_naming_the_flag(pkg_dir, capsys):
    rc = cli.main(["sweep", str(pkg_dir), "--runs", "2", "--T", "0.1", "--p", "nope=1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert err.startswith("error: --p: unknown parameter 'nope'; known: ") and "k_u1" in err
    with pytest.raises(ArgumentError) as info:
        sweep(pkg_dir, 2, T=0.1, p={"k_u1": -1.0})
    assert info.value.name == "p" and "k_u1" in str(info.value)


def test_progress_bar_on_stderr_and_quiet(pkg_dir, capsys):
    assert cli.main(["sweep", str(pkg_dir), "--runs", "4", "--T", "0.5", "--workers", "1"]) == 0
    assert "4/4" in capsys.readouterr().err
    assert cli.main(["sweep", str(pkg_dir), "--runs", "4", "--T", "0.5", "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_sigint_stops_promptly_and_writes_the_finished_runs(pkg_dir, pkg, tmp_path):
    """SIGINT once the bar shows finished runs: exit 130 within a generous bound (the whole
    sweep takes minutes), one line on stderr, and the JSON holds the finished runs only."""
    out = tmp_path / "int.json"
    runs = 20000
    proc = subprocess.Popen([sys.executable, "-m", "codegen", "sweep", str(pkg_dir), "--runs",
                             str(runs), "--workers", "2", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    err = bytearray()
    seen = threading.Event()

    def read():
        while chunk := proc.stderr.read1(4096):
            err.extend(chunk)
            if re.search(rb"\b[1-9]\d*/%d\b" % runs, err):
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert seen.wait(120), err.decode()
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(60)
        elapsed = time.monotonic() - t0
    finally:
        proc.kill()
    reader.join(10)
    assert rc == 130 and elapsed < 20, (rc, elapsed)
    last = err.decode().strip().splitlines()[-1]
    m = re.fullmatch(rf"interrupted: (\d+) of {runs} runs finished; wrote {out}", last)
    assert m, err.decode()[-500:]
    doc = json.loads(out.read_text())
    k = int(m.group(1))
    assert doc["interrupted"] is True and doc["runs_finished"] == len(doc["per_run"]) == k
    assert 0 < k < runs and doc["settings"]["runs"] == runs
    index = [r["index"] for r in doc["per_run"]]
    assert index == sorted(set(index))
    _check_run(pkg, doc["per_run"][-1], None, None, None)
