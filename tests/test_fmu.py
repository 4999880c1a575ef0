"""The controller and the plant as FMI 2.0 co-simulation FMUs (``generate NAME --fmu``),
checked with fmpy: their validation passes, ``simulate_fmu`` returns the τ of
``Controller.step``, a co-simulation of the controller FMU with our plant (Python, or the
plant FMU) is ``simulate(sampled=True)``, bad input is refused with the states kept, the C
compiles under strict flags, and an archive is the same bytes for the same spec."""

import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import fmpy  # in the [test] extra
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from codegen.backends.fmu import guid
from codegen.build import BuildOptions
from codegen.errors import ArgumentError
from codegen.pipeline import GenerateConfig, generate
from codegen.spec.reader import MODELS_DIR
from codegen.tools.simulate import import_package

pytestmark = pytest.mark.slow  # builds and runs FMUs (a C compile each)

NM, CC = shutil.which("nm"), shutil.which("cc")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-Wmissing-prototypes"]
STATES = ["state.m0_hat", "state.I0_hat", "state.e_w1", "state.e_w2"]


@pytest.fixture(scope="module")
def fmu_pkg(derived, tmp_path_factory):
    """name -> (package directory, controller .fmu), generated once with --fmu (the plant
    FMU is next to it: NAME_plant.fmu)."""
    cache = {}

    def get(name):
        if name not in cache:
            out = tmp_path_factory.mktemp(f"fmu_{name}")
            g = generate(derived(name), GenerateConfig(out=out, build=BuildOptions(fmu=True)))
            cache[name] = (g.path, g.path / f"{name}_controller.fmu")
            assert (g.path / f"{name}_plant.fmu").is_file()
        return cache[name]

    return get


class _Slave:
    """An fmpy FMU2Slave started at t = 0, with value references by name."""

    def __init__(self, fmu, tmp, start=None):
        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(str(fmu), str(tmp)),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName="test")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        if start:
            self.set(start)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def set(self, values: dict) -> None:
        self.fmu.setReal([self.vr[k] for k in values], [float(x) for x in values.values()])

    def get(self, names) -> np.ndarray:
        return np.array(self.fmu.getReal([self.vr[k] for k in names]))

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.mark.parametrize("name", ["unicycle", "knife_edge"])
def test_fmu_validates_names_and_exports(fmu_pkg, name, tmp_path):
    path, fmu = fmu_pkg(name)
    assert validate_fmu(str(fmu)) == []
    pkg = import_package(path)
    meta = pkg.metadata
    md = read_model_description(str(fmu), validate=True)
    assert md.guid == guid(meta) and md.coSimulation.modelIdentifier == f"{name}_controller"
    by = {c: [v.name for v in md.modelVariables if v.causality == c]
          for c in ("input", "output", "parameter", "local")}
    # then, with planar symmetry, the reference and its switch (tests/test_fmu_reference.py)
    ref = ([f"x_ref.x{i + 1}" for i in range(len(meta["coordinates"]))]
           + [f"{b}.{b[:-4]}{i + 1}" for b in ("u_ref", "du_ref")
              for i in range(len(meta["velocities"]))] + ["use_reference"]
           if "step_ref" in meta["functions"] else [])
    assert by["input"] == meta["coordinates"] + meta["velocities"] + ref
    assert by["output"] == meta["inputs"]
    assert by["parameter"] == [f"p.{nm}" for nm in pkg.P_NAMES]
    layout = {b["name"]: b["names"] for b in meta["state_layout"]["x"]}
    assert by["local"] == [f"state.{n}" for s in meta["state_layout"]["controller"]
                           for n in layout[s]]
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    assert starts == {f"p.{nm}": float(x) for nm, x in zip(pkg.P_NAMES, pkg.params(),
                                                           strict=True)}
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        assert f"binaries/linux64/{name}_controller.so" in names
        assert {f"sources/{name}_controller_fmu.c", f"sources/{name}_controller.c"} <= set(names)
        xml = zf.read("modelDescription.xml").decode()
    assert f'<Regenerate command="python -m codegen generate {name} --fmu"/>' in xml
    if NM:  # only the FMI API leaves the library
        lib = f"{extract(str(fmu), str(tmp_path))}/binaries/linux64/{name}_controller.so"
        out = subprocess.run([NM, "-D", "--defined-only", lib], capture_output=True,
                             text=True, check=True).stdout
        syms = {ln.split()[-1] for ln in out.splitlines() if ln.strip()}
        assert syms and all(s.startswith("fmi2") for s in syms), syms
        assert {"fmi2Instantiate", "fmi2DoStep", "fmi2GetReal", "fmi2SetReal"} <= syms


def test_simulate_fmu_returns_controller_step(fmu_pkg):
    """Constant inputs and two parameters by name: τ and θ̂ at every communication point
    are those of the Python Controller stepping with the same inputs."""
    path, fmu = fmu_pkg("unicycle")
    pkg = import_package(path)
    q, v = [0.3, -0.2, 0.5], [0.1, 0.2]
    p = {"k_u1": 0.3, "goal_x": 0.4}
    start = dict(zip(["x", "y", "theta", "v1", "v2"], q + v, strict=True))
    start |= {f"p.{k}": x for k, x in p.items()}
    res = fmpy.simulate_fmu(str(fmu), start_time=0.0, stop_time=0.05, step_size=1e-3,
                            output_interval=1e-3, start_values=start,
                            output=["tau1", "tau2", "state.m0_hat", "state.I0_hat",
                                    "state.e_w1"])
    assert len(res) == 51
    ctl = pkg.Controller(p=p)
    for k, row in enumerate(res):
        assert row["time"] == pytest.approx(k * 1e-3, abs=1e-12)
        th = ctl.theta_hat.copy()
        ew = ctl.e_w.copy()
        tau = ctl.step(k * 1e-3, q, v, 1e-3)
        np.testing.assert_allclose([row["tau1"], row["tau2"]], tau, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose([row["state.m0_hat"], row["state.I0_hat"],
                                    row["state.e_w1"]],
                                   [*th, ew[0]], rtol=1e-12, atol=1e-15)
    assert not np.allclose(tau, pkg.Controller().step(0.05, q, v, 1e-3))  # p mattered


def test_cosimulation_with_our_plant_is_the_sampled_loop(fmu_pkg, tmp_path):
    """An RK4 plant in Python (Plant.rhs) closing the loop through the FMU, τ held per
    communication step of 1 ms: the trajectory of simulate(sampled=True)."""
    path, fmu = fmu_pkg("unicycle")
    pkg = import_package(path)
    res = pkg.simulate(T=0.2, dt=1e-3, disturbance=None, sampled=True)
    plant, h = pkg.Plant(), 1e-3
    q, v = res["q"][0].copy(), res["v"][0].copy()
    names = ["x", "y", "theta", "v1", "v2"]
    s = _Slave(fmu, tmp_path)
    for k in range(200):
        s.set(dict(zip(names, [*q, *v], strict=True)))
        tau = s.get(["tau1", "tau2"])
        s.fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        q, v = plant.rk4(q, v, tau, h)
    np.testing.assert_allclose(q, res["q"][-1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(s.get(STATES[:2]), res["theta_hat"][-1], rtol=1e-9)
    s.close()


def test_bad_input_is_refused_and_the_states_kept(fmu_pkg, tmp_path):
    _, fmu = fmu_pkg("unicycle")
    s = _Slave(fmu, tmp_path, start={"x": 0.3, "y": -0.2, "theta": 0.5, "v1": 0.1})
    s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    before = s.get([*STATES])
    assert not np.array_equal(before, [0.5, 0.5, 0.0, 0.0])  # the step moved them
    saved = s.fmu.getFMUstate()
    s.set({"theta": float("nan")})
    with pytest.raises(FMICallException):
        s.fmu.doStep(currentCommunicationPoint=1e-3, communicationStepSize=1e-3)
    with pytest.raises(FMICallException):
        s.get(["tau1"])
    assert np.array_equal(s.get([*STATES]), before)
    s.set({"theta": 0.5})
    with pytest.raises(FMICallException):  # a step size of 0
        s.fmu.doStep(currentCommunicationPoint=1e-3, communicationStepSize=0.0)
    with pytest.raises(FMICallException):  # outputs and states are not inputs
        s.set({"tau1": 1.0})
    with pytest.raises(FMICallException):
        s.set({"state.m0_hat": 1.0})
    s.fmu.doStep(currentCommunicationPoint=1e-3, communicationStepSize=1e-3)
    after = s.get(["state.m0_hat"])
    s.fmu.setFMUstate(saved)  # back to before the second step
    assert np.array_equal(s.get([*STATES]), before)
    assert after[0] != before[0]
    s.fmu.freeFMUState(saved)
    s.close()
    md = read_model_description(str(fmu))
    wrong = FMU2Slave(guid="{00000000-0000-4000-8000-000000000000}",
                      unzipDirectory=extract(str(fmu), str(tmp_path / "w")),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="w")
    with pytest.raises(Exception, match="Failed to instantiate"):
        wrong.instantiate()


def test_same_spec_same_fmu_bytes(fmu_pkg, derived, tmp_path):
    _, fmu = fmu_pkg("unicycle")
    again = generate(derived("unicycle"), GenerateConfig(out=tmp_path,
                                                         build=BuildOptions(fmu=True)))
    assert (again.path / "unicycle_controller.fmu").read_bytes() == fmu.read_bytes()
    assert ((again.path / "unicycle_plant.fmu").read_bytes()
            == (fmu.parent / "unicycle_plant.fmu").read_bytes())


def test_hostile_summary_stays_inside_its_attribute(tmp_path):
    src = tmp_path / "unicycle.toml"
    evil = 'x" --> <evil a="1"/> & \\u0007 -'
    text, n = re.subn(r'(?m)^summary = .*$', lambda _m: "summary = " + _toml(evil),
                      (MODELS_DIR / "unicycle.toml").read_text())
    assert n == 1
    src.write_text(text)
    g = generate(str(src), GenerateConfig(out=tmp_path / "out", build=BuildOptions(fmu=True)))
    with zipfile.ZipFile(g.path / "unicycle_controller.fmu") as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    assert root.tag == "fmiModelDescription" and root.find("evil") is None
    assert root.get("description").endswith(evil.replace("\u0007", "\\x07"))


def _toml(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def test_fmu_needs_a_compiler_and_says_so_first(tmp_path, monkeypatch):
    from codegen import pipeline

    def no_derive(*_a, **_k):
        raise AssertionError("derived before the options were checked")

    monkeypatch.setattr(pipeline, "derive", no_derive)
    with pytest.raises(ArgumentError, match=r"^fmu: the FMU is compiled C: it cannot be "
                                            r"built with --no-compile"):
        generate("unicycle", GenerateConfig(out=tmp_path, build=BuildOptions(compile=False,
                                                                             fmu=True)))
    with pytest.raises(ArgumentError, match=r"no C compiler 'no-such-cc' is on PATH"):
        generate("unicycle", GenerateConfig(out=tmp_path, build=BuildOptions(
            cc="no-such-cc", fmu=True)))
    assert list(tmp_path.iterdir()) == []
    res = subprocess.run([sys.executable, "-m", "codegen", "generate", "unicycle", "--fmu",
                          "--no-compile", "--out", str(tmp_path)], capture_output=True,
                         text=True)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "error: --fmu: the FMU is compiled C: it cannot be built with --no-compile "
        "(compile=False)"]


@pytest.mark.parametrize("name", ["unicycle", "knife_edge"])
def test_plant_fmu_validates_and_starts_at_the_spec_case(fmu_pkg, name, tmp_path):
    path, ctl_fmu = fmu_pkg(name)
    fmu = path / f"{name}_plant.fmu"
    assert validate_fmu(str(fmu)) == []
    pkg = import_package(path)
    meta = pkg.metadata
    md = read_model_description(str(fmu), validate=True)
    assert md.guid != read_model_description(str(ctl_fmu)).guid
    by = {c: [v.name for v in md.modelVariables if v.causality == c]
          for c in ("input", "output", "parameter")}
    assert by["input"] == meta["inputs"] + [f"d.{nm}" for nm in meta["velocities"]]
    assert by["output"] == meta["coordinates"] + meta["velocities"]
    assert by["parameter"] == ([f"theta_true.{nm}" for nm in meta["physical_names"]]
                               + [f"p.{nm}" for nm in pkg.P_NAMES if nm in meta["known"]])
    res = pkg.simulate(T=1e-3, dt=1e-3, disturbance=None)
    start = {v.name: float(v.start) for v in md.modelVariables if v.causality == "output"}
    np.testing.assert_allclose([start[nm] for nm in meta["coordinates"]], res["q"][0],
                               rtol=0, atol=1e-12)
    for f in ("controller", "plant"):  # the FMU C under strict flags
        with zipfile.ZipFile(path / f"{name}_{f}.fmu") as zf:
            zf.extractall(tmp_path / f)
        out = subprocess.run([CC, *STRICT, "-c", str(tmp_path / f / "sources" /
                                                      f"{name}_{f}_fmu.c"),
                              "-o", str(tmp_path / f"{f}.o")], capture_output=True, text=True)
        assert out.returncode == 0 and out.stderr == "", out.stderr


def test_plant_fmu_is_rk4_of_the_plant_with_d(fmu_pkg, tmp_path):
    """τ and d held: 20 communication steps of 2 ms (two RK4 substeps each, the spec's dt
    is 1 ms) equal 40 steps of Plant.rk4(q, v, τ, h, d)."""
    path, _ = fmu_pkg("unicycle")
    pkg = import_package(path)
    plant = pkg.Plant(theta=[1.5, 0.8])
    tau, d = np.array([0.3, -0.1]), np.array([0.02, -0.01])
    s = _Slave(path / "unicycle_plant.fmu", tmp_path,
               start={"x": 0.2, "y": 0.0, "theta": 0.4, "v1": 0.1, "v2": 0.0,
                      "theta_true.m0": 1.5, "theta_true.I0": 0.8})
    s.set({"tau1": tau[0], "tau2": tau[1], "d.v1": d[0], "d.v2": d[1]})
    for k in range(20):
        s.fmu.doStep(currentCommunicationPoint=k * 2e-3, communicationStepSize=2e-3)
    q, v, h = np.array([0.2, 0.0, 0.4]), np.array([0.1, 0.0]), 1e-3
    for _ in range(40):
        q, v = plant.rk4(q, v, tau, h, d)
    np.testing.assert_allclose(s.get(["x", "y", "theta", "v1", "v2"]), [*q, *v],
                               rtol=1e-12, atol=1e-15)
    with pytest.raises(FMICallException):  # q is a start value, not an input
        s.set({"x": 1.0})
    s.close()


def test_two_fmus_close_the_loop_as_simulate_sampled(fmu_pkg, tmp_path):
    """A co-simulation master in Python with the controller FMU and the plant FMU (from
    the plant's start values, 1 ms steps): simulate(sampled=True)'s trajectory."""
    path, ctl_fmu = fmu_pkg("unicycle")
    pkg = import_package(path)
    res = pkg.simulate(T=0.3, dt=1e-3, disturbance=None, sampled=True)
    meta = pkg.metadata
    qv = meta["coordinates"] + meta["velocities"]
    ctl, plant = _Slave(ctl_fmu, tmp_path / "c"), _Slave(path / "unicycle_plant.fmu",
                                                          tmp_path / "p")
    for k in range(300):
        ctl.set(dict(zip(qv, plant.get(qv), strict=True)))
        plant.set(dict(zip(meta["inputs"], ctl.get(meta["inputs"]), strict=True)))
        ctl.fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
        plant.fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
    np.testing.assert_allclose(plant.get(meta["coordinates"]), res["q"][-1], rtol=1e-9,
                               atol=1e-12)
    np.testing.assert_allclose(ctl.get(STATES[:2]), res["theta_hat"][-1], rtol=1e-9)
    ctl.close()
    plant.close()
