"""The controller FMU's reference inputs (issue 26 §3): ``x_ref.x1``, ..., ``u_ref.u1``,
..., ``du_ref.du1``, ... and the Boolean input ``use_reference`` (start false). Off, the
FMU steps as ``Controller.step`` (whatever the reference inputs hold); on, as
``Controller(reference=...)`` with the same reference, through fmpy's FMU2Slave. A spec
without planar symmetry (knife_edge) has no reference inputs."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from codegen.backends.fmu import controller_variables
from codegen.build import BuildOptions
from codegen.pipeline import GenerateConfig, generate
from codegen.tools.simulate import import_package

pytestmark = pytest.mark.slow  # builds and runs an FMU (a C compile)

GOAL = (0.3, -0.2, 0.1)
REF_NAMES = ["x_ref.x1", "x_ref.x2", "x_ref.x3", "u_ref.u1", "u_ref.u2", "du_ref.du1",
             "du_ref.du2"]


class Moving:
    """A moving reference of the unicycle in the frame GOAL (away from rest)."""

    def reference(self, t):
        return (GOAL, [0.2 * math.sin(0.7 * t + k) - 0.4 for k in range(3)],
                [0.5 + 0.1 * math.cos(1.3 * t + k) for k in range(2)],
                [-0.13 * math.sin(1.3 * t + k) for k in range(2)])


@pytest.fixture(scope="module")
def unicycle_fmu(derived, tmp_path_factory):
    out = tmp_path_factory.mktemp("fmu_reference")
    g = generate(derived("unicycle"), GenerateConfig(out=out, build=BuildOptions(fmu=True)))
    return g.path, g.path / "unicycle_controller.fmu"


def _slave(fmu, tmp, start: dict):
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="ref")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.setReal([vr[k] for k in start], list(start.values()))
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s, vr


def test_the_reference_inputs_in_the_model_description(unicycle_fmu, shared_package):
    pkg_dir, fmu = unicycle_fmu
    assert validate_fmu(str(fmu)) == []
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    svs = root.find("ModelVariables").findall("ScalarVariable")
    names = [sv.get("name") for sv in svs]
    # appended after the variables of before: their value references stay
    assert names[-8:] == [*REF_NAMES, "use_reference"]
    plain = [v.name for v in controller_variables(import_package(shared_package(
        "knife_edge")).metadata)]
    assert not any(nm.startswith(("x_ref.", "u_ref.", "du_ref.")) for nm in plain)
    assert "use_reference" not in plain
    use = svs[-1]
    assert (use.get("causality"), use.get("variability")) == ("input", "discrete")
    assert use.find("Boolean").get("start") == "false"
    for sv in svs[-8:-1]:
        assert sv.get("causality") == "input" and sv.find("Real").get("start") == "0.0"
    # τ depends on every input, the reference and its switch included
    deps = root.find("ModelStructure/Outputs").findall("Unknown")[0].get("dependencies")
    assert [names[int(i) - 1] for i in deps.split()][-8:] == [*REF_NAMES, "use_reference"]


def test_use_reference_off_is_the_plain_step_and_on_the_tracking_step(unicycle_fmu,
                                                                      tmp_path):
    pkg_dir, fmu = unicycle_fmu
    pkg = import_package(pkg_dir)
    goal = {"p.goal_x": GOAL[0], "p.goal_y": GOAL[1], "p.goal_theta": GOAL[2]}
    s, vr = _slave(fmu, tmp_path / "x", goal)
    tau_vr = [vr["tau1"], vr["tau2"]]
    meas = [vr[k] for k in ("x", "y", "theta", "v1", "v2")]
    states = [vr[k] for k in ("state.m0_hat", "state.I0_hat", "state.e_w1", "state.e_w2")]
    assert s.getBoolean([vr["use_reference"]]) == [False]
    with pytest.raises(FMICallException):  # a Boolean is not a Real
        s.getReal([vr["use_reference"]])
    ref = Moving()
    plain, tracked = pkg.Controller(goal=GOAL), pkg.Controller(reference=ref)
    plant = pkg.Plant()
    q, v, dt = np.array([0.1, -0.05, 0.2]), np.array([0.2, 0.1]), 1e-3
    for k in range(60):
        t = k * dt
        on = k >= 30  # the first half off, the second on
        _, x, u, du = ref.reference(t)
        s.setReal(meas, [*q, *v])
        s.setReal([vr[nm] for nm in REF_NAMES], [*x, *u, *du])  # read only when on
        if k == 30:
            s.setBoolean([vr["use_reference"]], [True])
            tracked.set_state(plain.state())  # the same controller state from here
        tau_fmu = np.array(s.getReal(tau_vr))
        tau_py = (tracked if on else plain).step(t, q, v, dt)
        np.testing.assert_allclose(tau_fmu, tau_py, rtol=1e-12, atol=1e-14, err_msg=str(k))
        s.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        want = np.concatenate([(tracked if on else plain).state(nm)
                               for nm in ("theta_hat", "e_w")])
        np.testing.assert_allclose(s.getReal(states), want, rtol=1e-12, atol=1e-14)
        q, v = plant.rk4(q, v, tau_py, dt)
    # the two laws differ here: on did change the step
    other = pkg.Controller(goal=GOAL)
    other.set_state(tracked.state())
    assert np.max(np.abs(other.step(t, q, v, dt) - tracked.step(t, q, v, dt))) > 1e-3
    # a non-finite reference is refused while on, the states kept
    before = s.getReal(states)
    s.setReal([vr["x_ref.x2"]], [float("nan")])
    with pytest.raises(FMICallException):
        s.doStep(currentCommunicationPoint=60 * dt, communicationStepSize=dt)
    assert s.getReal(states) == before
    s.setBoolean([vr["use_reference"]], [False])  # off: the reference is not read
    s.doStep(currentCommunicationPoint=60 * dt, communicationStepSize=dt)
    s.terminate()
    s.freeInstance()


@pytest.mark.parametrize("old, new, says", [
    ('q = ["x", "y", "theta"]', 'q = ["x_ref", "y", "theta"]',
     "coordinates.q: 'x_ref' is a block name of the structured names BLOCK.NAME of saved "
     "runs and FMUs; rename it"),
    ('names = ["tau1", "tau2"]', 'names = ["tau1", "use_reference"]',
     "inputs.names: 'use_reference' is an input of the controller FMU; rename it"),
])
def test_a_name_of_the_reference_inputs_is_refused_in_a_spec(tmp_path, old, new, says):
    """The FMU's new names cannot clash with a coordinate or input of the spec."""
    from codegen.errors import SpecError
    from codegen.spec.reader import MODELS_DIR, load_model

    text = (MODELS_DIR / "unicycle.toml").read_text()
    assert old in text
    path = tmp_path / "spec.toml"
    path.write_text(text.replace(old, new))
    with pytest.raises(SpecError) as e:
        load_model(path)
    assert str(e.value).endswith(says), str(e.value)
