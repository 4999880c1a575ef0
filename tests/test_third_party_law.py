"""A control law from another package (examples/nh_example_law), registered through the
entry-point group ``nhcodegen.laws`` only: generated and simulated like a bundled law.

The example is "installed" the way pip leaves a package: its directory on sys.path and a
``.dist-info`` with ``entry_points.txt`` in a site directory, so the law is found by a real
``importlib.metadata`` entry-point lookup (nothing in nhcodegen names it)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import codegen
from codegen.errors import SpecError
from codegen.laws import design_law, known_laws
from codegen.numeric.functions import build_casadi
from codegen.pipeline import BuildOptions, GenerateConfig, generate
from codegen.spec.variant import controller_variant
from codegen.tools.simulate import import_package

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import handwritten as hw  # noqa: E402  (bench/: the hand-written unicycle law)

EXAMPLE = ROOT / "examples" / "nh_example_law"


@pytest.fixture
def installed(tmp_path, monkeypatch):
    """The example on sys.path with its dist-info (the entry point of its pyproject)."""
    import tomllib

    eps = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())["project"]["entry-points"]
    site = tmp_path / "site"
    info = site / "nh_example_law-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: nh-example-law\n"
                                   "Version: 0.1.0\n")
    (info / "entry_points.txt").write_text(
        "[nhcodegen.laws]\n" + "".join(f"{k} = {v}\n"
                                        for k, v in eps["nhcodegen.laws"].items()))
    monkeypatch.syspath_prepend(str(EXAMPLE))
    monkeypatch.syspath_prepend(str(site))
    yield
    sys.modules.pop("nh_example_law", None)


def _spec(tmp_path: Path, suffix: str, **opts: object) -> str:
    path = tmp_path / f"unicycle_{suffix}.toml"
    path.write_text(controller_variant("unicycle", suffix, **opts))
    return str(path)


def test_the_example_is_unknown_until_installed(tmp_path):
    assert "example" not in known_laws()
    known = ", ".join(known_laws())
    assert known.startswith("homogeneous, paper")
    with pytest.raises(SpecError, match=rf"unknown control law 'example'; known: {known}$"):
        codegen.load_model(_spec(tmp_path, "ex", law="example"))


def test_example_law_generates_and_simulates(tmp_path, installed):
    assert "example" in known_laws()
    d = codegen.derive(_spec(tmp_path, "ex", law="example", example={"k1": 0.3}))
    des = design_law(d)
    assert des.kind == "example"
    # its own gains after the known constants, then the dynamic layer's, then the shared
    assert des.parameter_names[:7] == ("R", "L", "ex_k1", "ex_k2", "ex_a", "ex_omega",
                                       "rho_1_1")
    shared = des.parameter_names[des.parameter_names.index("goal_x"):]
    assert shared[:3] == ("goal_x", "goal_y", "goal_theta")
    assert all(nm.startswith("track_") for nm in shared[3:])  # the tracking gains last
    assert des.defaults[2:6] == (0.3, 1.0, 1.0, 1.0)
    g = generate(d, GenerateConfig(out=tmp_path / "gen", build=BuildOptions(compile=False)))
    pkg = import_package(g.path)
    assert list(pkg.P_NAMES) == list(des.parameter_names)
    res = pkg.simulate(T=4.0)
    Z, V = np.asarray(res["Z"]), np.asarray(res["V"])
    assert np.all(np.isfinite(Z)) and np.all(np.isfinite(V))
    assert V[-1] < 0.8 * V[0]  # V (40) falls along the example's closed loop


def test_verify_checks_the_spec_law(tmp_path, installed):
    """verify builds the spec's law (not the paper's) and runs its closed-loop checks."""
    v = codegen.verify(_spec(tmp_path, "exv", law="example"))
    assert v.ok, [c for c in v.checks if not c.ok]
    names = [c.name for c in v.checks]
    assert names[-2:] == ["step size (fastest closed-loop time constant)",
                          "closed loop: V (40) decreases"]


def test_example_tau_agrees_with_the_hand_written_law(tmp_path, installed):
    """With a = ω = 1 the example's u_d is the paper's (23) with k_u = (ex_k1, ex_k2): τ,
    s, u_d of its controller against bench/handwritten.py (numpy, typed from the paper)."""
    d = codegen.derive(_spec(tmp_path, "ex2", law="example", example={"k1": 0.3, "k2": 0.7}))
    des = design_law(d)
    f = build_casadi(des, "ex").functions["controller"]
    names, p = list(des.parameter_names), np.array(des.defaults)
    g = hw.Gains(k1=0.3, k2=0.7, rho=p[names.index("rho_1_1")], c=p[names.index("c")],
                 R=p[names.index("R")], L=p[names.index("L")])
    rng = np.random.default_rng(5)
    for _ in range(20):
        t = rng.uniform(0, 5)
        q, v = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 2)
        th, ew = rng.uniform(0.3, 2, 2), rng.uniform(-0.5, 0.5, 2)
        got = [np.array(x).ravel() for x in f(t, q, v, th, ew, p)]
        tau, s, u_d, th_dot, _ = hw.controller(t, q, v, th, ew, g)
        np.testing.assert_allclose(got[0], tau, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(got[1], s, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(got[2], u_d, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(got[3], th_dot, rtol=1e-10, atol=1e-12)


def test_example_table_is_read_by_the_law_itself(tmp_path, installed):
    path = _spec(tmp_path, "ex3", law="example", example={"k9": 1.0})
    with pytest.raises(SpecError) as exc:
        codegen.load_model(path)
    assert str(exc.value) == f"{path}: controller.example.k9: unknown key (k1, k2, a, omega)"
    path = _spec(tmp_path, "ex4", law="example", example={"a": -1.0})
    with pytest.raises(SpecError) as exc:
        codegen.load_model(path)
    assert str(exc.value) == f"{path}: controller.example.a: must be positive, got -1.0"
    # the example's table with another law
    path = _spec(tmp_path, "ex5", example={"a": 1.0})
    with pytest.raises(SpecError) as exc:
        codegen.load_model(path)
    assert str(exc.value) == (f'{path}: controller.example: gains of the example law need '
                              'law = "example"')


@pytest.mark.slow  # compiles the C library and builds the controller FMU
def test_plug_in_gain_rules_are_enforced_by_python_c_and_fmu(tmp_path, installed):
    """The example declares ``example.positive`` on its family ``ex_*`` (``LawPlugin.rules``,
    ``families``): the package's p, the C library's check and the FMU refuse ex_k1 = -1
    with that id, as they refuse the bundled rules."""
    import ctypes
    import shutil
    import subprocess

    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    g = generate(_spec(tmp_path, "exr", law="example"),
                 GenerateConfig(out=tmp_path / "gen", build=BuildOptions(fmu=True)))
    pkg, name = import_package(g.path), "unicycle_exr"
    rows = [r for r in pkg.metadata["rules"] if r["id"] == "example.positive"]
    assert [r["key"] for r in rows] == ["ex_k1", "ex_k2", "ex_a", "ex_omega"]
    with pytest.raises(ValueError, match=r"parameter ex_k1: must be positive, got -1.0 "
                                         r"\[example.positive\]$"):
        pkg.Controller(p={"ex_k1": -1.0})
    # C: NAME_controller_check on a struct whose p holds ex_k1 = -1
    shim = tmp_path / "shim.c"
    shim.write_text(f'#include <stddef.h>\n#include "{name}_controller.h"\n'
                    f"size_t shim_size(void);\nsize_t shim_p(void);\n"
                    f"size_t shim_size(void) {{ return sizeof({name}_controller_t); }}\n"
                    f"size_t shim_p(void) {{ return offsetof({name}_controller_t, p); }}\n")
    lib = tmp_path / "libctl.so"
    cc = shutil.which("cc")
    assert cc, "a C compiler is needed"
    res = subprocess.run([cc, "-O2", "-std=c99", "-shared", "-fPIC", f"-I{g.path}", "-o",
                          str(lib), str(g.path / f"{name}_controller.c"), str(shim), "-lm"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    c = ctypes.CDLL(str(lib))
    c.shim_size.restype = c.shim_p.restype = ctypes.c_size_t
    getattr(c, f"{name}_controller_rule_id").restype = ctypes.c_char_p
    buf = ctypes.create_string_buffer(c.shim_size())
    getattr(c, f"{name}_controller_init")(buf)
    p = (ctypes.c_double * len(pkg.P_NAMES)).from_buffer(buf, c.shim_p())
    assert getattr(c, f"{name}_controller_check")(buf) == 0
    p[list(pkg.P_NAMES).index("ex_k1")] = -1.0
    rule = getattr(c, f"{name}_controller_check")(buf)
    assert getattr(c, f"{name}_controller_rule_id")(rule).decode() == "example.positive"
    # FMU: setting the tunable ex_k1 = -1 is an fmi2Error
    fmu_path = g.path / f"{name}_controller.fmu"
    md = read_model_description(str(fmu_path))
    ref = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu_path), str(tmp_path / "u")),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="ex")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    with pytest.raises(FMICallException):
        slave.setReal([ref["p.ex_k1"]], [-1.0])
    slave.terminate()
    slave.freeInstance()


def test_a_law_without_k_u_needs_no_k_u(tmp_path, installed):
    """k_u belongs to the paper's u_d (23): the example law (and the homogeneous one) read
    a [controller] without it, the paper law names it missing."""
    path = tmp_path / "unicycle_noku.toml"
    path.write_text(controller_variant("unicycle", "noku", replace=True, law="example")
                    .replace("\nk_u = ", "\n# k_u = "))
    assert "\nk_u" not in path.read_text()
    spec = codegen.load_model(str(path))
    assert spec.controller.k_u == ()
    assert not any(nm.startswith("k_u") for nm in design_law(codegen.derive(spec))
                   .parameter_names)
    paper = tmp_path / "unicycle_paper_noku.toml"
    paper.write_text(path.read_text().replace('law = "example"', 'law = "paper"'))
    with pytest.raises(SpecError) as exc:
        codegen.load_model(str(paper))
    assert str(exc.value) == f"{paper}: controller.k_u: missing list of numbers"
