"""Issue 28 §3, verify: a warning when the 2 s closed-loop run takes an estimate out of the
physical region, and, where the spec gives bounds, that projection is the remedy. The
unicycle with Γ = 0.1 I: its m0 estimate overshoots below zero within the first second."""

import json

import pytest

import codegen
from codegen.cli import main
from codegen.spec.reader import MODELS_DIR

ROW = "closed loop: V (40) decreases"


def _spec(tmp_path, *edits: tuple[str, str]) -> str:
    text = (MODELS_DIR / "unicycle.toml").read_text()
    for old, new in (("Gamma = [10.0, 10.0]", "Gamma = [0.1, 0.1]"), *edits):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = tmp_path / "fast.toml"
    path.write_text(text)
    return str(path)


BOUNDS = (("m0 = { true = 1.0, estimate = 0.5 }",
           "m0 = { true = 1.0, estimate = 0.5, lower = 0.1, upper = 10.0 }"),
          ("I0 = { true = 1.0, estimate = 0.5 }",
           "I0 = { true = 1.0, estimate = 0.5, lower = 0.1, upper = 10.0 }"))


def _row(d):
    return next(c for c in d.checks if c.name == ROW)


def test_verify_warns_when_an_estimate_leaves_the_physical_region(tmp_path, capsys):
    spec = _spec(tmp_path)
    row = _row(codegen.verify(spec))
    assert row.ok  # a warning, not a failure
    assert row.warning.startswith("estimates left the physical region in this run (m0 "
                                  "estimate -0.")
    assert row.warning.endswith('; use [controller] adaptation = "projection" with lower '
                                "bounds in [parameters.unknown] to keep the estimates "
                                "physical")
    assert main(["verify", spec, "--quiet"]) == 0
    out = capsys.readouterr()
    assert f"  warning: {row.warning}" in out.out
    assert out.err == f"warning: unicycle: {ROW}: {row.warning}\n"
    assert main(["verify", spec, "--quiet", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["checks"]
    assert next(r for r in rows if r["name"] == ROW)["warning"] == row.warning


def test_with_bounds_in_the_spec_projection_is_the_remedy(tmp_path):
    row = _row(codegen.verify(_spec(tmp_path, *BOUNDS)))
    assert row.warning.endswith('; the spec gives bounds in [parameters.unknown]: '
                                '[controller] adaptation = "projection" keeps the estimates '
                                "within them")


def test_projection_with_bounds_keeps_them_physical_and_silent(tmp_path):
    spec = _spec(tmp_path, *BOUNDS, ('adaptation = "plain"', 'adaptation = "projection"'))
    d = codegen.verify(spec)
    assert d.ok and not any(c.warning for c in d.checks)


@pytest.mark.parametrize("model", ["unicycle"])
def test_the_bundled_model_has_no_warning(model):
    assert not any(c.warning for c in codegen.verify(model).checks)
