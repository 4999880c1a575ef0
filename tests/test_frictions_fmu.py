"""Issue 28 §3, FMUs: the velocity inputs (controller) and outputs (plant) carry units,
read off S (q̇ = S v, (6)): a row of S that is dimensionless gives unit(q_j)/s."""

import sympy as sp
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from codegen.backends.fmu import controller_variables, plant_variables
from codegen.build import BuildOptions
from codegen.pipeline import GenerateConfig, generate
from codegen.spec.units import velocity_units


def test_velocity_units_are_read_off_S():
    x, y, th, phi, L = sp.symbols("x y theta phi L")
    S = sp.Matrix([[sp.cos(th), 0], [sp.sin(th), 0], [sp.tan(phi) / L, 0], [0, 1]])
    assert velocity_units(S, [x, y, th, phi], [th, phi], ["m", "m", "rad", "rad"]) == [
        "m/s", "rad/s"]
    # every entry of the column carries a constant: no unit rather than a wrong one
    assert velocity_units(sp.Matrix([[L], [L]]), [x, y], [], ["m", "m"]) == [None]
    # two dimensionless rows that disagree: none either
    assert velocity_units(sp.Matrix([[1], [1]]), [x, th], [th], ["m", "rad"]) == [None]


def test_the_metadata_and_the_variables_carry_them(shared_package):
    import json

    meta = json.loads((shared_package("unicycle") / "metadata.json").read_text())
    assert meta["velocities"] == ["v1", "v2"] and meta["velocity_units"] == ["m/s", "rad/s"]
    ctl = {v.name: v for v in controller_variables(meta)}
    assert (ctl["v1"].causality, ctl["v1"].unit, ctl["v2"].unit) == ("input", "m/s", "rad/s")
    plant = {v.name: v for v in plant_variables(meta, [0.0] * 3, [0.0] * 2)}
    assert (plant["v1"].causality, plant["v1"].unit, plant["v2"].unit) == (
        "output", "m/s", "rad/s")


def test_the_fmus_declare_the_velocity_units(derived, tmp_path):
    g = generate(derived("unicycle"), GenerateConfig(out=tmp_path,
                                                     build=BuildOptions(fmu=True)))
    for kind, causality in (("controller", "input"), ("plant", "output")):
        fmu = g.path / f"unicycle_{kind}.fmu"
        assert validate_fmu(str(fmu)) == []
        md = read_model_description(str(fmu))
        units = {v.name: (v.causality, v.declaredType, v.unit) for v in md.modelVariables
                 if v.name in ("v1", "v2")}
        assert units == {"v1": (causality, None, "m/s"), "v2": (causality, None, "rad/s")}
        assert {"m/s", "rad/s"} <= {u.name for u in md.unitDefinitions}
