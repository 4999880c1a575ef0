"""Small things users trip over (issue 17, section 5): flags after the verb, --p before the
target, no lock file left, SimResult as an object, a Controller's state saved and restored."""

import copy
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from codegen.pipeline import GenerateConfig, generate
from codegen.tools.simulate import import_package

REPO = Path(__file__).resolve().parent.parent


def _cli(*args):
    return subprocess.run([sys.executable, str(REPO / "cli.py"), *args], capture_output=True,
                          text=True, timeout=300)


def test_debug_after_the_verb_and_p_before_the_target(shared_package):
    d = str(shared_package("unicycle"))
    res = _cli("simulate", "--p", "c=0.6", "--p", "k_u1=0.3", d, "--T", "0.1", "--quiet",
               "--debug")
    assert res.returncode == 0, res.stderr
    bad = _cli("simulate", d, "--T", "0.1", "--p", "nope=1", "--debug")
    assert bad.returncode != 0 and "Traceback" in bad.stderr  # --debug shows it


@pytest.mark.slow  # a CLI generation
def test_generate_leaves_no_lock_file(derived, tmp_path):
    generate(derived("unicycle"), GenerateConfig(out=tmp_path))
    generate(derived("unicycle"), GenerateConfig(out=tmp_path))  # replaces its own package
    assert sorted(p.name for p in tmp_path.iterdir()) == ["unicycle"]


def test_simresult_is_an_object(shared_package):
    pkg = import_package(shared_package("unicycle"))
    res = pkg.simulate(T=0.01)
    assert hasattr(res, "q") and not hasattr(res, "nothing")
    with pytest.raises(AttributeError):
        _ = res.nothing
    other = copy.deepcopy(res)
    assert other is not res and np.array_equal(other.q, res.q)
    assert type(other) is type(res) and np.array_equal(pickle.loads(pickle.dumps(res)).tau,
                                                       res.tau)
    text = repr(res)
    assert text.startswith("SimResult(unicycle, 11 samples, t = 0.01 s; keys: t, q, v")


def test_controller_state_saved_and_restored(shared_package):
    pkg = import_package(shared_package("unicycle"))
    a, b = pkg.Controller(), pkg.Controller()
    rng = np.random.default_rng(0)
    steps = [(k * 1e-3, rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 2)) for k in range(40)]
    for t, q, v in steps[:20]:
        a.step(t, q, v, 1e-3)
    saved = a.state()
    assert set(saved) == {"theta_hat", "e_w"}
    b.set_state(saved)
    for t, q, v in steps[20:]:
        assert np.array_equal(a.step(t, q, v, 1e-3), b.step(t, q, v, 1e-3))
    with pytest.raises(ValueError, match="no controller state 'x'"):
        b.set_state({"x": [1.0]})
    with pytest.raises(ValueError, match="theta_hat must have 2 entries"):
        b.set_state({"theta_hat": [1.0]})


@pytest.mark.slow  # a CLI generation in a subprocess
def test_regenerate_line_works_outside_the_repository(tmp_path):
    spec = tmp_path / "specs" / "myrobot.toml"
    spec.parent.mkdir()
    spec.write_text((REPO / "codegen" / "models" / "unicycle.toml").read_text()
                    .replace('name = "unicycle"', 'name = "myrobot"'))
    out = tmp_path / "out"
    generate(str(spec), GenerateConfig(out=out))
    line = (out / "myrobot" / "__init__.py").read_text().splitlines()[2]
    assert line == f"# Regenerate with: python -m codegen generate {spec}"
    cmd = line.split(": ", 1)[1].split()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    res = subprocess.run([sys.executable, *cmd[1:], "--out", str(elsewhere), "--no-compile",
                          "--quiet"], cwd=elsewhere, capture_output=True, text=True,
                         timeout=300, env={**__import__("os").environ,
                                           "PYTHONPATH": str(REPO)})
    assert res.returncode == 0, res.stderr
    assert (elsewhere / "myrobot" / "metadata.json").is_file()
