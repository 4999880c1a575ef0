"""One clash-free scheme of structured names (issue 24 B8, codegen/spec/names.py): saved
columns ``BLOCK.COMPONENT``, FMU variables ``NAME`` or ``BLOCK.NAME``; a coordinate or an
input is never a block name, components of one block are distinct."""

import numpy as np
import pytest

from codegen.backends.fmu import controller_variables, plant_variables
from codegen.cli import main
from codegen.errors import SpecError
from codegen.spec.names import (
    BLOCK_NAMES,
    FMU_BLOCKS,
    RESULT_BLOCKS,
    TRACKING_BLOCKS,
    structured_names,
)
from codegen.spec.reader import MODELS_DIR, load_model
from codegen.tools.simulate import RESULT_KEYS, TRACKING_KEYS, import_package, result_columns

UNICYCLE = (MODELS_DIR / "unicycle.toml").read_text()


def _spec(tmp_path, old: str, new: str):
    assert old in UNICYCLE
    path = tmp_path / "spec.toml"
    path.write_text(UNICYCLE.replace(old, new))
    return path


def test_the_block_names_are_the_code_s():
    assert RESULT_BLOCKS == RESULT_KEYS
    assert TRACKING_BLOCKS == TRACKING_KEYS
    assert BLOCK_NAMES == set(RESULT_BLOCKS) | set(TRACKING_BLOCKS) | set(FMU_BLOCKS)


@pytest.mark.parametrize("name", ["unicycle", "unicycle_offset"])
def test_no_fmu_variable_is_also_a_block_of_another(shared_package, name):
    """Under FMI's structured naming a name cannot be a variable and a block at once:
    the unicycle's heading ``theta`` stood beside ``theta.m0`` in its plant FMU."""
    pkg = import_package(shared_package(name))
    meta = pkg.metadata
    for vs in (controller_variables(meta),
               plant_variables(meta, [0.0] * pkg.N_Q, [0.0] * pkg.N_V)):
        names = [v.name for v in vs]
        assert len(set(names)) == len(names)
        blocks = {nm.split(".", 1)[0] for nm in names if "." in nm}
        assert blocks <= set(FMU_BLOCKS)
        bare = {nm for nm in names if "." not in nm}
        assert not bare & blocks, f"{name}: {sorted(bare & blocks)} are variables and blocks"


@pytest.mark.parametrize("old, new, says", [
    ('q = ["x", "y", "theta"]', 'q = ["p", "y", "theta"]',
     "coordinates.q: 'p' is a block name"),
    ('names = ["tau1", "tau2"]', 'names = ["state", "tau2"]',
     "inputs.names: 'state' is a block name"),
    ('names = ["tau1", "tau2"]', 'names = ["tau1", "theta_hat"]',
     "inputs.names: 'theta_hat' is a block name"),
    ('names = ["tau1", "tau2"]', 'names = ["tau1", "theta_true"]',
     "inputs.names: 'theta_true' is a block name"),
])
def test_a_coordinate_or_input_named_as_a_block_is_refused(tmp_path, capsys, old, new, says):
    path = _spec(tmp_path, old, new)
    with pytest.raises(SpecError) as e:
        load_model(path)
    assert says in str(e.value)
    assert main(["verify", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == (f"error: {path}: {says} of the structured names BLOCK.NAME of saved runs "
                   "and FMUs; rename it\n")


def test_parameters_are_components_and_may_take_a_block_name(tmp_path):
    """A parameter only ever stands inside a block (``p.d``, ``theta_true.d``,
    ``theta_hat.d``): unicycle_offset's unknown offset ``d`` stays valid."""
    assert "d" in [s.name for s in load_model("unicycle_offset").theta_physical]
    spec = load_model(_spec(tmp_path, "L = 1.0", "state = 1.0\nL = 1.0"))
    assert "state" in [str(k) for k, _ in spec.known]


def test_structured_names_refuse_what_could_collide():
    assert structured_names({"t": None, "q": ["x", "theta"], "V": None}) == [
        "t", "q.x", "q.theta", "V"]
    with pytest.raises(ValueError, match=r"two components are named 'theta_hat\.m'"):
        structured_names({"theta_hat": ["m", "m"]})
    with pytest.raises(ValueError, match=r"component 'a\.b' of block 'q' is not a name"):
        structured_names({"q": ["a.b"]})
    with pytest.raises(ValueError, match=r"'theta' is not a block"):
        structured_names({"theta": ["m0"]})


def test_saved_columns_follow_the_scheme_and_refuse_a_clash(shared_package):
    pkg = import_package(shared_package("unicycle"))
    res = pkg.simulate(T=0.01, disturbance=None)
    cols = [c for c, _, _ in result_columns(res, pkg.metadata)]
    assert cols[:4] == ["t", "q.x", "q.y", "q.theta"] and cols[-1] == "V"
    assert len(set(cols)) == len(cols)
    meta = dict(pkg.metadata, theta_names=["m0", "m0"])  # two base parameters, one name
    with pytest.raises(SpecError, match=r"^unicycle: columns: two components are named "
                                        r"'theta_hat\.m0'$"):
        result_columns(res, meta)
    assert np.asarray(res["theta_hat"]).shape[1] == 2
