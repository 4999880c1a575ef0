"""Issue 28 §3, the command line and the Python API: ``verify --json``, ``models --json``,
``Plant(theta=dict)`` checked against the physical region, the compiled ``Plant.rk4``,
one result type for ``simulate()`` and ``codegen.load_result``, parameters by name, and
``codegen.simulate`` generating into the per-user cache, never ``./generated``."""

import copy
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import codegen
from codegen.cli import main
from codegen.errors import PropertyError
from codegen.model.reduction import Check
from codegen.tools.simulate import cache_dir, import_package, save_result

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def pkg(shared_package):
    return import_package(shared_package("unicycle"))


# ---------------------------------------------------------------------------------------
# the command line


def test_models_json_lists_every_bundled_model_and_family(capsys):
    assert main(["models", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [m["name"] for m in doc["models"]] == codegen.list_models()
    uni = next(m for m in doc["models"] if m["name"] == "unicycle")
    s = codegen.load_model("unicycle")
    assert (uni["n"], uni["m"], uni["unknown"], uni["summary"]) == (
        s.n, s.m, [p.symbol.name for p in s.unknown], s.summary)
    assert doc["families"][0]["name"] == "trailers:K" and doc["families"][0]["n"] == "K+3"


def test_verify_json_rows_are_the_checks(capsys):
    assert main(["verify", "unicycle", "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    d = codegen.verify("unicycle")
    assert doc["model"] == "unicycle" and doc["ok"] is True
    assert doc["checks"] == [{"name": c.name, "ok": c.ok, "how": c.how, "detail": c.detail}
                             for c in d.checks]


def test_verify_json_on_a_failed_stage_prints_the_rows_and_one_error_line(monkeypatch,
                                                                          capsys):
    def failing(*a, **k):
        exc = PropertyError("unicycle", "controllable", "rank 2 < 3")
        exc.checks = (Check("holonomic constraints", True, "symbolic", "ok"),
                      Check("controllable", False, "rank", "rank 2 < 3"))
        raise exc

    monkeypatch.setattr("codegen.verification.verify", failing)
    assert main(["verify", "unicycle", "--json", "--quiet"]) == 1
    out = capsys.readouterr()
    doc = json.loads(out.out)
    assert doc == {"model": "unicycle", "ok": False, "error": "unicycle: controllable: rank "
                   "2 < 3", "checks": [
                       {"name": "holonomic constraints", "ok": True, "how": "symbolic",
                        "detail": "ok"},
                       {"name": "controllable", "ok": False, "how": "rank",
                        "detail": "rank 2 < 3"}]}
    assert out.err == "error: unicycle: controllable: rank 2 < 3\n"


# ---------------------------------------------------------------------------------------
# the generated package


def test_plant_theta_by_name_and_the_physical_region(pkg):
    names = pkg.PHYSICAL_NAMES
    assert names == tuple(pkg.metadata["physical_names"]) == ("m0", "I0")
    plant = pkg.Plant(theta={"m0": 5.0})
    assert plant.theta.tolist() == [5.0, pkg.THETA_TRUE[1]]
    assert plant.theta_named == {"m0": 5.0, "I0": float(pkg.THETA_TRUE[1])}
    assert repr(plant) == f"Plant(unicycle, theta={{m0=5, I0={pkg.THETA_TRUE[1]:g}}})"
    with pytest.raises(ValueError) as e:
        pkg.Plant(theta={"m0": -1.0})
    assert str(e.value) == "unicycle: theta.m0: must be positive, got -1.0 [theta.positive]"
    with pytest.raises(ValueError, match=r"^unicycle: unknown physical parameter 'mass'; "
                                         r"known: m0, I0$"):
        pkg.Plant(theta={"mass": 1.0})
    with pytest.raises(ValueError, match=r"^unicycle: theta.I0: expected a number, got str$"):
        pkg.Plant(theta={"I0": "1"})
    plant.theta = {"I0": 2.0}  # assigned by name too; the rest back to the true values
    assert plant.theta_named == {"m0": float(pkg.THETA_TRUE[0]), "I0": 2.0}
    same = pkg.Plant(theta=[5.0, 0.5])
    q, v, tau = np.array([0.1, 0.2, 0.3]), np.array([0.4, -0.1]), np.array([0.2, 0.1])
    assert np.array_equal(pkg.Plant(theta={"m0": 5.0, "I0": 0.5}).rhs(q, v, tau)[1],
                          same.rhs(q, v, tau)[1])


def test_rk4_is_one_compiled_step_equal_to_four_rhs(pkg):
    assert "plant_rk4" in pkg.functions
    plant = pkg.Plant(theta=[3.0, 0.7])
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, v = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 2)
        tau, d, h = rng.uniform(-1, 1, 2), rng.uniform(-0.1, 0.1, 2), 0.01

        def f(qq, vv, tau=tau, d=d):
            return plant.rhs(qq, vv, tau, d)

        k1 = f(q, v)
        k2 = f(q + h / 2 * k1[0], v + h / 2 * k1[1])
        k3 = f(q + h / 2 * k2[0], v + h / 2 * k2[1])
        k4 = f(q + h * k3[0], v + h * k3[1])
        want = [x + h / 6 * (a + 2 * b + 2 * c + e)
                for x, a, b, c, e in zip((q, v), k1, k2, k3, k4, strict=True)]
        got = plant.rk4(q, v, tau, h, d)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, rtol=1e-14, atol=1e-15)
    with pytest.raises(ValueError, match=r"^unicycle: rk4 needs a finite step h, got nan$"):
        plant.rk4(q, v, tau, float("nan"))


def test_named_params_beside_the_array(pkg):
    named = pkg.named_params(k_u1=0.5)
    assert list(named) == list(pkg.P_NAMES) and named["k_u1"] == 0.5
    assert list(named.values()) == pkg.params(k_u1=0.5).tolist()
    assert isinstance(pkg.params(), np.ndarray)  # params() stays the array
    assert pkg.named_theta() == dict(zip(pkg.PHYSICAL_NAMES, pkg.THETA_TRUE.tolist(),
                                         strict=True))
    assert pkg.Plant(p={"R": 0.2}).p_named["R"] == 0.2
    ctl = pkg.Controller(p={"k_u1": 0.3})
    assert ctl.p_named == dict(zip(pkg.P_NAMES, ctl.p.tolist(), strict=True))
    assert ctl.p_named["k_u1"] == 0.3 and isinstance(ctl.p, np.ndarray)


def test_named_reprs(pkg):
    ctl = pkg.Controller(goal={"x": 1.5})
    assert repr(ctl) == "Controller(unicycle, theta_hat={m0=0.5, I0=0.5}, goal={x=1.5, y=0, " \
                        "theta=0})"
    assert repr(pkg.Plant()) == "Plant(unicycle, theta={m0=1, I0=1})"


def test_the_package_docstrings_are_numpydoc(pkg):
    for f in (pkg.named_params, pkg.named_theta, pkg.Plant, pkg.Plant.rhs, pkg.Plant.rk4):
        doc = f.__doc__ or ""
        assert "Parameters\n" in doc and ("Returns\n" in doc or f is pkg.Plant), f


def test_load_result_returns_the_type_simulate_returns(pkg, tmp_path):
    res = pkg.simulate(T=0.01, disturbance=None)
    for suffix in (".npz", ".csv"):
        back = codegen.load_result(save_result(res, tmp_path / f"r{suffix}", pkg.metadata))
        assert type(back).__name__ == type(res).__name__ == "SimResult"
        assert type(back).__module__ == "codegen.backends.python.shipped._result"
        assert type(res).__module__ == f"{pkg.__name__}._result"
        assert back.model == res.model == "unicycle"
        assert repr(back).startswith("SimResult(unicycle, 11 samples, t = 0.01 s; keys: t, q")
        np.testing.assert_array_equal(back.q, res.q)
        assert back.meta["model"] == "unicycle"
        assert pickle.loads(pickle.dumps(back)).model == "unicycle"
        assert copy.deepcopy(back).model == "unicycle"
    # one class: the package's _result.py is the shipped file behind its header
    shipped = (REPO / "codegen/backends/python/shipped/_result.py").read_text()
    assert Path(sys.modules[type(res).__module__].__file__).read_text().endswith(shipped)


def test_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "nhcodegen"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")  # not absolute: ignored
    assert cache_dir() == Path.home() / ".cache" / "nhcodegen"


def test_simulate_from_python_does_not_create_generated_in_the_cwd(tmp_path):
    cwd, cache = tmp_path / "work", tmp_path / "cache"
    cwd.mkdir()
    code = ("import codegen; r = codegen.simulate('unicycle', T=0.01, disturbance=None); "
            "print(r.q.shape)")
    env = {**os.environ, "XDG_CACHE_HOME": str(cache)}
    res = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "(11, 3)"
    assert list(cwd.iterdir()) == []  # no ./generated
    assert (cache / "nhcodegen" / "unicycle" / "metadata.json").is_file()
