"""The generated package's runtime is one real module (codegen/backends/python/shipped/_runtime.py):
ruff-clean, type-checked, copied verbatim into every package, and driven by the catalogue;
the C binding is generated from the same catalogue."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import codegen.rules as rule_book
from codegen.backends.c import controller_states, step_bindings
from codegen.backends.python import CONTROLLER, PLANT, RUNTIME, SHIPPED, SHIPPED_MODULES
from codegen.errors import GenerationError
from codegen.tools.simulate import import_package


@pytest.fixture(scope="module")
def unicycle_dir(shared_package):
    return shared_package("unicycle")


@pytest.fixture(scope="module")
def pkg(unicycle_dir):
    return import_package(unicycle_dir)

#: the rule book, shipped as ``_rules.py``
RULES_PY = Path(rule_book.__file__)


def test_runtime_is_ruff_clean():
    res = subprocess.run([sys.executable, "-m", "ruff", "check", str(RUNTIME), str(CONTROLLER),
                          str(PLANT), str(RULES_PY)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.slow  # mypy in a subprocess, without a cache
def test_runtime_type_checks(tmp_path):
    # copies as they ship (``pkg/_runtime.py``, ``pkg/_rules.py``): mypy would otherwise
    # check the codegen packages above them too
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for mod in SHIPPED_MODULES:  # every shipped module, as it ships
        shutil.copy(SHIPPED / mod, pkg / mod)
    shutil.copy(RULES_PY, pkg / "_rules.py")
    res = subprocess.run([sys.executable, "-m", "mypy", "--ignore-missing-imports",
                          "--no-incremental", "pkg"],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr


def _without_header(text: str) -> str:
    lines = text.split("\n")
    assert lines[0].startswith("# GENERATED FILE - DO NOT EDIT."), lines[0]
    assert lines[1].startswith("# from model spec unicycle.toml (sha256 "), lines[1]
    assert lines[2].startswith("# Regenerate with:"), lines[2]
    assert lines[3].startswith("# SPDX-License-Identifier: MIT-0 "), lines[3]
    return "\n".join(lines[4:])


def test_package_runtime_is_the_runtime_module_verbatim(unicycle_dir):
    """Each shipped static module is the generated-file header, then the module itself."""
    text = (unicycle_dir / "_runtime.py").read_text(encoding="utf-8")
    assert _without_header(text) == RUNTIME.read_text(encoding="utf-8")
    book = (unicycle_dir / "_rules.py").read_text(encoding="utf-8")
    assert _without_header(book) == RULES_PY.read_text(encoding="utf-8")
    for rel, src in ((m, SHIPPED / m) for m in SHIPPED_MODULES):
        text = (unicycle_dir / rel).read_text(encoding="utf-8")
        assert _without_header(text) == src.read_text(encoding="utf-8"), rel


def test_init_renders_only_the_per_model_part(unicycle_dir):
    src = (unicycle_dir / "__init__.py").read_text()
    assert "def " not in src and "class " not in src
    assert "from ._runtime import *" in src


def test_sizes_and_result_follow_the_state_layout(pkg):
    lay = pkg.metadata["state_layout"]
    x = {b["name"]: b for b in lay["x"]}
    y = {b["name"]: b for b in lay["y"]}
    assert (pkg.N_Q, pkg.N_V, pkg.N_THETA, pkg.N_TAU) == (
        x["q"]["size"], x["v"]["size"], x["theta_hat"]["size"], y["tau"]["size"])
    res = pkg.simulate(T=0.01, dt=1e-3, disturbance=None)
    assert list(res)[:1 + len(x) + len(y)] == ["t", *x, *y]
    for name, b in (*x.items(), *y.items()):
        want = (11,) if name == "V" else (11, b["size"])
        assert res[name].shape == want, name
    # x(0) is built block by block from the blocks' start values
    for s in lay["controller"]:
        assert np.array_equal(res[s][0], x[s]["initial"]), s


def test_simulate_and_sweep_share_the_package_driver(pkg):
    rt = pkg._runtime
    assert rt.BLOW_UP == 1e8
    xs = np.zeros((2, 3, 4))
    xs[1, 2, 0] = np.nan
    assert rt.blown_up(xs).tolist() == [False, True]
    assert rt.blown_up(xs[1][:, None]).tolist() == [False, False, True]
    xs[0, 0, 3] = -2e8
    assert rt.blown_up(xs).tolist() == [True, True]


def test_controller_binds_the_step_by_catalogue_names(pkg):
    c = pkg.Controller()
    assert [st for st in pkg.metadata["state_layout"]["controller"]] == ["theta_hat", "e_w"]
    c.step(0.0, [0.3, -0.2, 0.5], [0.1, 0.2], 1e-3)
    for s in ("theta_hat", "e_w"):
        assert np.array_equal(c.state(s), getattr(c, s))


def _meta(states):
    """A metadata stub with the given controller states (name, size, initial)."""
    x = [{"name": "q", "size": 3, "offset": 0}, {"name": "v", "size": 2, "offset": 3}]
    for name, size, initial in states:
        x.append({"name": name, "size": size, "initial": initial})
    names = [s[0] for s in states]
    return {"state_layout": {"x": x, "controller": names},
            "functions": {"step": {
                "inputs": [{"name": n} for n in ("t", "q", "v", *names, "p", "dt")],
                "outputs": [{"name": n} for n in ("tau", *[f"{s}_next" for s in names],
                                                   "status")]}}}


def test_c_binding_follows_the_catalogue():
    meta = _meta([("theta_hat", 0, []), ("e_w", 2, [0.0, 0.0]), ("z", 1, [0.25])])
    args, res = step_bindings(meta)
    assert args == ["&t", "q", "v", "c->theta_hat", "c->e_w", "c->z", "c->p", "&dt"]
    # τ goes to a local first: the caller's τ is written only by an accepted step
    assert res == ["tau_next", "theta_hat_next", "e_w_next", "z_next", "&status"]
    states = controller_states(meta)
    assert [(s["name"], s["c_size"], s["initial"]) for s in states] == [
        ("theta_hat", 1, None), ("e_w", 2, None), ("z", 1, [0.25])]
    meta["functions"]["step"]["inputs"].append({"name": "mystery"})
    with pytest.raises(GenerationError, match="mystery"):
        step_bindings(meta)
    with pytest.raises(GenerationError, match="no C identifier"):
        controller_states(_meta([("bad name", 1, [0.0])]))
