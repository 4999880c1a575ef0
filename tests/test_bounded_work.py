"""Bounded work, clean errors (issue 11).

A derivation has a time budget that names the stage it ran out in; sympy or tomllib giving
up (RecursionError, MemoryError, OverflowError) is one line; every argument and output path
is checked before anything is generated or simulated; bad input is one line on stderr with
exit code 2, never a traceback.

Checks that must come before the expensive work are run against a spec whose derivation
takes minutes (``slow``: a 35th power of a sum of six terms in the potential energy,
658 008 terms once sympy's ``cancel`` expands it in "reduce (7)") under ``--time-limit 1``: an error about the
argument, not about the time limit, shows that the argument was checked first.
"""

import importlib
import json
import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import codegen
import codegen.spec.expr as expr_module
from codegen.errors import (
    ArgumentError,
    ExpressionError,
    OverBudget,
    ResourceError,
    TimeLimitError,
    hard_limit,
)
from codegen.model.derive import DEFAULT_TIME_LIMIT, default_time_limit, derive
from codegen.pipeline import BuildOptions, DeriveOptions, GenerateConfig, generate
from codegen.tools.sweep import SweepResult, check_arguments, check_horizon, check_output, sweep

pytestmark = pytest.mark.slow  # CLI subprocesses and derivations up to their time limits

ROOT = Path(__file__).resolve().parents[1]
UNICYCLE = (ROOT / "codegen/models/unicycle.toml").read_text()
# (1+x**2+y**2)**50 in B was the slow spec until the rank analysis stopped expanding it
# (issue 24 B1; tests/test_memory_limit.py)
SLOW_V = 'potential_energy = "m0*(x+y+theta+R+L+1)**35"\n\n[constraints]'


def spec_file(tmp_path: Path, name: str, old: str, new: str) -> Path:
    assert old in UNICYCLE
    path = tmp_path / f"{name}.toml"
    path.write_text(UNICYCLE.replace(old, new, 1))
    return path


@pytest.fixture
def slow(tmp_path) -> Path:
    """The unicycle with V = m0 (x+y+theta+R+L+1)**35: its reduction takes minutes."""
    return spec_file(tmp_path, "slow", "[constraints]", SLOW_V)


def cli(*argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *argv], capture_output=True,
                          text=True, cwd=cwd)


def one_line_error(res: subprocess.CompletedProcess, code: int, *words: str) -> str:
    """The run exited with ``code`` and printed exactly one line on stderr naming ``words``."""
    assert "Traceback" not in res.stderr, res.stderr
    assert res.returncode == code, (res.returncode, res.stderr)
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and res.stderr.endswith("\n"), res.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


# --------------------------------------------------------------------------------------
# 1. the time budget of a derivation


@pytest.mark.parametrize("verb", ["verify", "show", "generate", "simulate", "sweep"])
def test_time_limit_ends_the_derivation_with_the_stage_and_the_input_size(verb, slow,
                                                                          tmp_path):
    out = tmp_path / "gen"
    extra = {"generate": ["--out", str(out)], "simulate": ["--gen-dir", str(out)],
             "sweep": ["--gen-dir", str(out), "--runs", "2", "--T", "1"]}.get(verb, [])
    res = cli(verb, str(slow), "--time-limit", "1", "--quiet", *extra)
    line = one_line_error(res, 2, "slow.toml", "time_limit", "1 s", "'reduce (7)'",
                          "sympy nodes", "G[0][0]", "--time-limit")
    assert line.startswith("error: ")
    assert not (out / "slow").exists()  # nothing generated


def test_derive_time_limit_argument_and_the_alarm_is_restored(slow):
    before = signal.getsignal(signal.SIGALRM)
    with pytest.raises(TimeLimitError) as info:
        derive(str(slow), time_limit=1)
    err = info.value
    assert err.stage == "reduce (7)" and err.seconds == 1 and "G[0][0]" in err.size
    assert err.exit_code == 2
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    assert signal.getsignal(signal.SIGALRM) is before
    assert DEFAULT_TIME_LIMIT == 600


def test_default_time_limit_reaches_derivations_inside_other_calls(slow, tmp_path):
    """generate() (and ensure_package) call derive without a limit: the default applies."""
    with default_time_limit(1), pytest.raises(TimeLimitError) as info:
        generate(str(slow), GenerateConfig(out=tmp_path, build=BuildOptions(compile=False)))
    assert info.value.seconds == 1 and info.value.stage == "reduce (7)"
    assert not (tmp_path / "slow").exists()


@pytest.mark.parametrize("bad", [0, -1.0, math.nan, math.inf, "10", True])
def test_time_limit_must_be_positive(bad):
    with pytest.raises(ArgumentError, match="time_limit"):
        derive("unicycle", time_limit=bad)
    with pytest.raises(ArgumentError, match="time_limit"):
        with default_time_limit(bad):
            pass


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_time_limit_flag_is_checked_first(value, slow):
    res = cli("verify", str(slow), "--time-limit", value, "--quiet")
    one_line_error(res, 2, "--time-limit", "positive")


def test_time_limit_outside_the_main_thread_is_checked_between_stages():
    """No alarm signal in a thread: the limit is checked when a stage ends."""
    got: list[BaseException] = []

    def work():
        try:
            derive("unicycle", time_limit=0.01)
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            got.append(exc)

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert len(got) == 1 and isinstance(got[0], TimeLimitError), got
    assert got[0].stage in ("load spec", "reduce (7)", "chained form (8)")


def test_hard_limits_nest():
    """The inner limit cuts its block and the outer keeps running; an outer limit that
    expires inside an inner block is the outer's."""
    with hard_limit(30) as outer:
        assert outer is not None
        with pytest.raises(OverBudget) as info:
            with hard_limit(0.2) as inner:
                time.sleep(5)
        assert info.value.token is inner
        assert signal.getitimer(signal.ITIMER_REAL)[0] > 10  # the outer one, re-armed
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    with pytest.raises(OverBudget) as info:
        with hard_limit(0.2) as outer:
            with hard_limit(30):
                time.sleep(5)
    assert info.value.token is outer
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


def test_hard_limit_is_not_armed_in_a_thread():
    tokens = []

    def work():
        with hard_limit(5) as token:
            tokens.append(token)

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert tokens == [None]


def test_expression_budget_still_interrupts_inside_a_derivation_budget(monkeypatch):
    """Spec expressions are parsed inside the derivation's limit; their own 5 s alarm
    still cuts one long sympy call."""
    def slow_atan2(a, b):
        time.sleep(5)
        return sp.atan2(a, b)

    monkeypatch.setattr(expr_module, "TIME_BUDGET", 0.2)
    monkeypatch.setitem(expr_module.FUNCTIONS, "atan2", slow_atan2)
    x, y = sp.symbols("x y")
    with hard_limit(30):
        with pytest.raises(ExpressionError, match="too expensive"):
            expr_module.parse_expr("atan2(x, y)", {"x": x, "y": y}, source="s", key="k")
        assert signal.getitimer(signal.ITIMER_REAL)[0] > 10


# --------------------------------------------------------------------------------------
# 1. RecursionError, MemoryError, OverflowError


@pytest.fixture
def nested(tmp_path) -> Path:
    """A TOML array nested 10000 deep: tomllib runs out of stack."""
    return spec_file(tmp_path, "nested", "[parameters.unknown]",
                     "deep = " + "[" * 10000 + "]" * 10000 + "\n[parameters.unknown]")


@pytest.mark.parametrize("verb", ["verify", "generate", "simulate", "sweep"])
def test_deeply_nested_toml_is_one_line(verb, nested, tmp_path):
    extra = {"generate": ["--out", str(tmp_path)], "simulate": ["--gen-dir", str(tmp_path)],
             "sweep": ["--gen-dir", str(tmp_path)]}.get(verb, [])
    res = cli(verb, str(nested), "--quiet", *extra)
    one_line_error(res, 2, "nested.toml", "RecursionError", "nested too deeply")


def test_debug_shows_the_recursion_traceback(nested, tmp_path):
    for argv in (["verify", str(nested)], ["generate", str(nested), "--out", str(tmp_path)]):
        res = cli("--debug", *argv, "--quiet")
        assert res.returncode != 0 and "Traceback" in res.stderr
        assert "RecursionError" in res.stderr


@pytest.mark.parametrize("exc", [RecursionError("maximum recursion depth exceeded"),
                                 MemoryError(), OverflowError("int too large")])
def test_resource_errors_in_a_stage_name_the_stage(exc, monkeypatch):
    derive_module = importlib.import_module("codegen.model.derive")  # codegen.derive: the function

    def boom(*args, **kw):
        raise exc

    monkeypatch.setattr(derive_module, "transform_dynamics", boom)
    with pytest.raises(ResourceError) as info:
        derive("unicycle")
    err = info.value
    assert err.stage == "transform dynamics (12)" and err.exit_code == 2
    assert type(exc).__name__ in str(err) and "unicycle.toml" in str(err)
    assert "\n" not in str(err) and "sympy nodes" in str(err)


def test_unreadable_spec_is_one_line():
    res = cli("verify", "/proc/self/mem", "--quiet")
    one_line_error(res, 2, "/proc/self/mem")


# --------------------------------------------------------------------------------------
# 2. numbers in a spec


def test_400_digit_integer_is_one_line(tmp_path):
    spec = spec_file(tmp_path, "bigint", "L = 1.0", "L = 1" + "0" * 400)
    for argv in (["verify", str(spec)], ["generate", str(spec), "--out", str(tmp_path)]):
        one_line_error(cli(*argv, "--quiet"), 2, "bigint.toml")


def test_400_digit_integer_names_its_key(tmp_path):
    """Needs codegen/spec/reader.py to refuse an integer too large for a float by key."""
    spec = spec_file(tmp_path, "bigint", "L = 1.0", "L = 1" + "0" * 400)
    one_line_error(cli("generate", str(spec), "--out", str(tmp_path), "--quiet"), 2,
                   "bigint.toml", "parameters.known.L")


def test_1e400_is_infinite_in_toml_and_refused_by_key(tmp_path):
    spec = spec_file(tmp_path, "inf", "L = 1.0", "L = 1e400")
    one_line_error(cli("generate", str(spec), "--out", str(tmp_path), "--quiet"), 2,
                   "inf.toml", "parameters.known.L", "finite")


def test_250_character_model_name_is_refused(tmp_path):
    spec = spec_file(tmp_path, "longname", 'name = "unicycle"', f'name = "{"u" * 250}"')
    one_line_error(cli("generate", str(spec), "--out", str(tmp_path), "--quiet"), 2,
                   "longname.toml", "name")
    assert list(tmp_path.iterdir()) == [spec]


# --------------------------------------------------------------------------------------
# 2. arguments and outputs, checked before the work


SWEEP_BAD = [
    (["--runs", "0"], "--runs"),
    (["--runs", "-3"], "--runs"),
    (["--dt", "0"], "--dt"),
    (["--dt", "-0.001"], "--dt"),
    (["--T", "0.0005", "--dt", "0.001"], "--dt"),  # shorter than one step
    (["--T", "-1"], "--T"),
    (["--T", "2e9", "--dt", "1"], "--T"),  # 2e9 steps
    (["--workers", "-1"], "--workers"),
    (["--workers", "0"], "--workers"),
    (["--seed", "-1"], "--seed"),
    (["--runs", "x"], "--runs"),  # argparse's own error, as one line
    (["--out", "{tmp}"], "--out"),  # an existing directory
    (["--out", "{tmp}/results.txt"], "--out"),
    (["--out", "{tmp}/no/such/dir/results.json"], "--out"),
    (["--out", "/proc/results.json"], "--out"),  # nobody can create a file there
]


@pytest.mark.parametrize("argv, flag", SWEEP_BAD, ids=lambda v: " ".join(v) if
                         isinstance(v, list) else v)
def test_sweep_arguments_are_one_line_errors_before_generating(argv, flag, slow, tmp_path):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    res = cli("sweep", str(slow), "--gen-dir", str(tmp_path / "gen"), "--time-limit", "1",
              "--quiet", *argv)
    line = one_line_error(res, 2, flag)
    assert "time_limit" not in line  # refused before the derivation started
    assert not (tmp_path / "gen").exists()


SIMULATE_BAD = [
    (["--T", "0"], "--T"),
    (["--T", "-2"], "--T"),
    (["--dt", "0"], "--dt"),
    (["--dt", "-1"], "--dt"),
    (["--T", "1", "--dt", "2"], "--dt"),
    (["--T", "2e9", "--dt", "1"], "--T"),
    (["--T", "inf"], "--T"),
    (["--out", "{tmp}"], "--out"),
    (["--out", "{tmp}/run.json"], "--out"),
    (["--out", "{tmp}/no/such/dir/run.npz"], "--out"),
    (["--out", "/proc/run.csv"], "--out"),
    (["--T", "abc"], "--T"),
    (["--p", "k_u1"], "--p"),  # not NAME=VALUE
]


@pytest.mark.parametrize("argv, flag", SIMULATE_BAD, ids=lambda v: " ".join(v) if
                         isinstance(v, list) else v)
def test_simulate_arguments_are_one_line_errors_before_generating(argv, flag, slow,
                                                                  tmp_path):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    res = cli("simulate", str(slow), "--gen-dir", str(tmp_path / "gen"), "--time-limit", "1",
              "--quiet", *argv)
    line = one_line_error(res, 2, flag)
    assert "time_limit" not in line
    assert not (tmp_path / "gen").exists()


def test_simulate_too_long_a_horizon_is_the_package_error(shared_package):
    """--T 1e7 at the spec's dt (1 ms): refused by the package's memory budget."""
    res = cli("simulate", str(shared_package("unicycle")), "--T", "1e7", "--quiet")
    one_line_error(res, 2, "T=1e+07")


def test_check_horizon():
    check_horizon(1.0, 1e-3)
    check_horizon(None, 1e-3)
    check_horizon(2.0, None)
    for T, dt, name in [(0, 1e-3, "T"), (1, 0, "dt"), (1, 2, "dt"), (math.nan, 1, "T"),
                        (1e7, 1e-3, "T"), ("1", 1e-3, "T"), (1, -math.inf, "dt")]:
        with pytest.raises(ArgumentError) as info:
            check_horizon(T, dt)
        assert info.value.name == name and isinstance(info.value, ValueError)


def test_check_output(tmp_path):
    assert check_output(tmp_path / "r.json") == tmp_path / "r.json"
    assert check_output(tmp_path / "r.csv", (".npz", ".csv")) == tmp_path / "r.csv"
    (tmp_path / "d.json").mkdir()
    for bad, words in [(tmp_path / "r.txt", "must end in .json"),
                       (tmp_path / "d.json", "is a directory"),
                       (tmp_path / "no" / "r.json", "does not exist"),
                       (Path("/proc/r.json"), "cannot create a file")]:
        with pytest.raises(codegen.SpecError, match=words) as info:
            check_output(bad)
        assert info.value.key == "--out"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.json"]  # no probe left


@pytest.mark.parametrize("kw, name", [({"runs": 0}, "runs"), ({"runs": -1}, "runs"),
                                      ({"runs": 2.0}, "runs"), ({"dt": 0.0}, "dt"),
                                      ({"T": 1e-4}, "dt"), ({"workers": 0}, "workers"),
                                      ({"batch": 0}, "batch"), ({"seed": -1}, "seed"),
                                      ({"theta_spread": -0.1}, "theta_spread")])
def test_sweep_refuses_bad_arguments_itself(kw, name, shared_package):
    args = {"runs": 2, "T": 0.5, "dt": 1e-3, **kw}
    runs = args.pop("runs")
    with pytest.raises(ArgumentError) as info:
        check_arguments(runs, **args)
    assert info.value.name == name
    with pytest.raises(ArgumentError) as info:
        sweep(shared_package("unicycle"), runs, **args)
    assert info.value.name == name


# --------------------------------------------------------------------------------------
# 2. a sweep where every run diverges


def test_summary_when_every_run_diverged():
    nan = np.full(3, np.nan)
    res = SweepResult(final_Z_norm=nan, max_tau=nan, V0=nan, V_end=nan,
                      diverged=np.ones(3, dtype=bool), seconds=0.5, runs_per_second=6.0,
                      workers=1)
    line = res.summary()
    assert "\n" not in line and "3 runs" in line and "diverged: 3 (every run)" in line
    doc = res.to_json()
    assert (doc["final_Z_norm_median"], doc["final_Z_norm_max"]) == (None, None)
    assert [r["final_Z_norm"] for r in doc["per_run"]] == [None, None, None]


@pytest.fixture(scope="module")
def wild_package(tmp_path_factory):
    """Gains a thousand times the paper's: every run blows up within a second."""
    tmp = tmp_path_factory.mktemp("wild")
    spec = tmp / "wild.toml"
    spec.write_text(UNICYCLE.replace('name = "unicycle"', 'name = "wild"')
                    .replace("k_u = [0.2, 1.0]", "k_u = [1000.0, 1000.0]")
                    .replace("Gamma = [10.0, 10.0]", "Gamma = [1e6, 1e6]"))
    return generate(str(spec), GenerateConfig(out=tmp)).path


def test_sweep_where_every_run_diverges_writes_the_results_and_exits_1(wild_package,
                                                                     tmp_path):
    out = tmp_path / "wild.json"
    res = cli("sweep", str(wild_package), "--runs", "3", "--T", "1", "--dt", "0.01",
              "--workers", "1", "--out", str(out), "--quiet")
    assert res.returncode == 1 and "Traceback" not in res.stderr, res.stderr
    lines = res.stdout.splitlines()
    assert "3 runs in" in lines[0] and "diverged: 3" in lines[0]
    assert lines[1] == f"wrote {out}"
    data = json.loads(out.read_text())
    assert data["runs"] == 3 and data["diverged"] == 3 and data["T"] == 1.0
    assert [r["final_Z_norm"] for r in data["per_run"]] == [None, None, None]


# --------------------------------------------------------------------------------------
# 3. how a target is resolved, in the help


@pytest.mark.parametrize("verb", ["simulate", "sweep"])
def test_target_rules_in_the_help(verb):
    from codegen.tools.simulate import TARGET_RULES

    res = cli(verb, "--help")
    assert res.returncode == 0
    # argparse re-wraps the paragraph (and may break at a hyphen): compare without spaces
    assert "".join(TARGET_RULES.split()) in "".join(res.stdout.split())
    assert "--time-limit" in res.stdout


def test_generate_time_limit_covers_the_control_law_stage(tmp_path):
    """B[2][0] = (1+x**2+y**2)**50: the derivation ends in seconds, the law would take many
    minutes; generate's budget covers both and names the law stage."""
    spec = spec_file(tmp_path, "slowlaw", '["L/R", "-L/R"]]', '["(1+x**2+y**2)**50", "-L/R"]]')
    d = derive(str(spec), strict=False)
    with pytest.raises(TimeLimitError, match=r"1 s time limit ran out in stage 'control law "
                       r"\(23\)-\(33\)' \(its input has"):
        generate(d, GenerateConfig(out=tmp_path / "out", derive=DeriveOptions(time_limit=1.0)))
    assert not (tmp_path / "out" / "unicycle").exists()
