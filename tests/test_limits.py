"""The ``[limits]`` spec table (codegen/spec/limits.py): bounds of planned motions."""

from __future__ import annotations

import tomllib

import pytest

from codegen.errors import SpecError
from codegen.spec.reader import MODELS_DIR, load_model, parse_spec
from codegen.spec.schema import DEFAULT_LATERAL_ACCELERATION, DEFAULT_SPEED, Limits


def _spec(name: str, extra: str):
    text = (MODELS_DIR / f"{name}.toml").read_text() + extra
    return parse_spec(tomllib.loads(text), source=f"{name}.toml")


def test_defaults_without_the_table():
    lim = load_model("car").limits
    assert lim == Limits()
    assert (lim.speed, lim.lateral_acceleration) == (1.0, 0.5 * 9.81)
    assert (DEFAULT_SPEED, DEFAULT_LATERAL_ACCELERATION) == (1.0, 4.905)
    assert lim.as_metadata() == {"coordinates": {}, "relative": [], "velocities": {},
                                 "speed": 1.0, "lateral_acceleration": 4.905}


def test_bounds_by_kind():
    lim = _spec("car", "\n[limits]\nv1 = 1.5\nphi = 0.6\nlateral_acceleration = 3\n").limits
    assert lim.velocities == (("v1", 1.5),)
    assert lim.coordinates == (("phi", 0.6),)
    assert lim.lateral_acceleration == 3.0 and lim.speed == 1.0
    tr = _spec("unicycle_trailer", "\n[limits]\ntheta1 = 1.2\nspeed = 0.5\n").limits
    assert tr.relative == (("theta1", "theta0", 1.2),)  # the hitch angle θ0 − θ1
    assert tr.speed == 0.5


@pytest.mark.parametrize(("extra", "message"), [
    ("wheel = 1.0", "car.toml: limits.wheel: unknown key (known: speed, lateral_acceleration, "
                    "v1, v2, phi)"),
    ("x = 1.0", "car.toml: limits.x: a position or the first heading is the pose itself: "
                "not bounded"),
    ("theta = 1.0", "car.toml: limits.theta: a position or the first heading is the pose "
                    "itself: not bounded"),
    ("phi = 0", "car.toml: limits.phi: must be positive, got 0.0"),
    ("v1 = -1", "car.toml: limits.v1: must be positive, got -1.0"),
    ("speed = inf", "car.toml: limits.speed: not a finite number (or too large for a float)"),
    ("lateral_acceleration = nan",
     "car.toml: limits.lateral_acceleration: not a finite number (or too large for a float)"),
    ('phi = "0.6"', "car.toml: limits.phi: expected a number, got str"),
])
def test_bad_limits_are_one_line_errors(extra, message):
    with pytest.raises(SpecError) as exc:
        _spec("car", f"\n[limits]\n{extra}\n")
    assert str(exc.value) == message


def test_limits_must_be_a_table():
    with pytest.raises(SpecError) as exc:
        parse_spec({**tomllib.loads((MODELS_DIR / "car.toml").read_text()), "limits": 3},
                   source="car.toml")
    assert str(exc.value) == "car.toml: limits: expected a table, got int"
