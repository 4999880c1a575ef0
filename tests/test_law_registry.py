"""Control laws as plug-ins (issue 25 §1, §2): one axis ``[controller] law = "NAME"``, the
registry behind it (entry points ``nhcodegen.laws`` plus the built-in fallback), the old
``kinematic = "homogeneous"`` spelling with its note, and the shared layer (τ limits and
the goal pose appended to every law's p)."""

from __future__ import annotations

import dataclasses
import sys
import tomllib
import types
import warnings
from pathlib import Path

import pytest

import codegen
import codegen.cli as cli
from codegen.errors import SpecError
from codegen.laws import design_law, known_laws, load_law, registry
from codegen.spec.variant import controller_variant

ROOT = Path(__file__).resolve().parents[1]


def _spec(tmp_path: Path, suffix: str, target: str = "unicycle", **opts: object) -> Path:
    path = tmp_path / f"{target}_{suffix}.toml"
    path.write_text(controller_variant(target, suffix, **opts))
    return path


def test_bundled_laws_are_declared_as_entry_points_and_built_in():
    """pyproject declares exactly the built-in table, so an installed and a plain checkout
    find the same laws, and each entry names a plug-in of that name."""
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert data["project"]["entry-points"]["nhcodegen.laws"] == registry.BUILTIN
    assert {"homogeneous", "paper"} <= set(known_laws())
    for name in ("paper", "homogeneous"):
        assert load_law(name).name == name


def test_unknown_law_is_one_line_naming_file_and_key(tmp_path, capsys):
    path = _spec(tmp_path, "nope", law="nope")
    with pytest.raises(SpecError) as exc:
        codegen.load_model(path)
    known = ", ".join(known_laws())
    assert str(exc.value) == (f"{path}: controller.law: unknown control law 'nope'; "
                              f"known: {known}")
    code = cli.main(["verify", str(path), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "controller.law" in err and f"known: {known}" in err


def test_a_law_name_that_is_not_a_string_is_refused(tmp_path):
    path = _spec(tmp_path, "num", law=3)
    with pytest.raises(SpecError, match=r"controller\.law: unknown control law 3; known: "):
        codegen.load_model(path)


def test_law_homogeneous_is_the_old_kinematic_spelling_without_the_note(tmp_path):
    new = _spec(tmp_path, "new", law="homogeneous")
    old = _spec(tmp_path, "old", kinematic="homogeneous")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new spelling gives no note
        s_new = codegen.load_model(new)
    with pytest.warns(FutureWarning) as rec:
        s_old = codegen.load_model(old)
    assert [str(w.message) for w in rec] == [
        f'{old}: [controller] kinematic = "homogeneous" is deprecated and will be removed; '
        'write law = "homogeneous"']
    for s in (s_new, s_old):
        assert (s.controller.law, s.controller.kinematic) == ("homogeneous", "homogeneous")
    assert s_new.controller.law_options == s_old.controller.law_options
    assert s_new.controller.law_options == s_new.controller.homogeneous


def test_the_spec_law_is_the_law_built_by_default(tmp_path):
    """design_law / law_stage / verify build the spec's law, not always the paper's."""
    d = codegen.derive(str(_spec(tmp_path, "hom", law="homogeneous")))
    des = design_law(d)
    assert des.kind == "homogeneous" and not des.smooth_at_target
    assert [n for n in des.parameter_names if n.startswith("hom_")] == [
        "hom_k", "hom_a", "hom_omega", "hom_eps", "hom_delta", "hom_lambda", "hom_U"]
    # the paper's law on the same derivation when asked for by name
    paper = design_law(d, "paper")
    assert paper.kind == "paper" and paper.smooth_at_target
    assert not any(n.startswith("hom_") for n in paper.parameter_names)
    assert codegen.DeriveOptions().law is None


def test_contradicting_spellings_and_foreign_tables_are_refused(tmp_path):
    path = _spec(tmp_path, "both", law="homogeneous", kinematic="paper")
    with pytest.raises(SpecError) as exc:
        codegen.load_model(path)
    assert str(exc.value) == (f'{path}: controller.kinematic: kinematic = "paper" '
                              'contradicts law = "homogeneous"; drop kinematic')
    path = _spec(tmp_path, "foreign", homogeneous={"k": 1.0})
    with pytest.raises(SpecError) as exc:
        codegen.load_model(path)
    assert str(exc.value) == (f'{path}: controller.homogeneous: gains of the homogeneous '
                              'law need law = "homogeneous"')


def test_shared_layer_appends_tau_limits_then_goal_to_every_law(tmp_path):
    """τ limits and the goal pose come from codegen.laws.shared, after the law's own p."""
    from codegen.laws.shared import tau_limits

    for law in ("paper", "homogeneous"):
        d = codegen.derive(str(_spec(tmp_path, f"lim_{law}", law=law, tau_limit=[5.0, 4.0])))
        des = design_law(d)
        names = des.parameter_names
        # then the tracking law's gains (issue 26), last: step and step_ref share p
        assert names[-8:] == ("tau_limit1", "tau_limit2", "goal_x", "goal_y", "goal_theta",
                              "track_k1", "track_a", "track_eps")
        assert des.defaults[-8:-6] == (5.0, 4.0)
        assert des.tau_limit == tuple(p.symbol for p in tau_limits(d))
        assert des.goal is not None and des.goal.parameters == des.parameters[-6:-3]


def test_a_law_can_wrap_another(tmp_path, monkeypatch):
    """A registered law whose design calls the inner law's (the tracking law of issue 26
    hands over to a stabilizer): found by name through the registry like any other."""
    inner = load_law("paper")

    def design(d, options):
        des = inner.design(d, None)
        return dataclasses.replace(des, kind="wrapped")

    mod = types.ModuleType("h5_wrapped_law")
    mod.PLUGIN = registry.LawPlugin(name="wrapped", design=design)
    monkeypatch.setitem(sys.modules, "h5_wrapped_law", mod)
    monkeypatch.setitem(registry.BUILTIN, "wrapped", "h5_wrapped_law:PLUGIN")
    d = codegen.derive(str(_spec(tmp_path, "wrapped", law="wrapped")))
    des = design_law(d)
    assert des.kind == "wrapped"
    assert des.parameter_names == design_law(d, "paper").parameter_names


def test_a_registered_target_that_is_no_plugin_is_refused(tmp_path, monkeypatch):
    mod = types.ModuleType("h5_not_a_law")
    mod.PLUGIN = object()
    monkeypatch.setitem(sys.modules, "h5_not_a_law", mod)
    monkeypatch.setitem(registry.BUILTIN, "bogus", "h5_not_a_law:PLUGIN")
    path = _spec(tmp_path, "bogus", law="bogus")
    with pytest.raises(SpecError) as exc:
        codegen.load_model(path)
    assert str(exc.value) == (f"{path}: controller.law: the law 'bogus' cannot be loaded: "
                              "the law 'bogus' registered as 'h5_not_a_law:PLUGIN' is not a "
                              "LawPlugin named 'bogus'")


def test_a_checkout_that_is_not_installed_finds_the_bundled_laws(monkeypatch):
    """No entry points at all (``python cli.py`` in a plain checkout): the built-in table."""
    monkeypatch.setattr(registry, "entry_points", lambda group: [])
    assert known_laws() == ("homogeneous", "paper", "tracking")
    assert load_law("homogeneous").read_spec is not None


def test_the_api_names_an_unknown_law_as_bad_input():
    """``DeriveOptions(law=)`` / ``design_law(kind=)`` with an unregistered name: the
    ArgumentError ``law`` (bad input, exit 2 in the CLI), not a bare ValueError."""
    from codegen.errors import ArgumentError
    from codegen.laws.registry import load_law

    with pytest.raises(ArgumentError) as e:
        load_law("nope")
    assert e.value.name == "law"
    assert str(e.value).startswith("law: unknown control law 'nope'; known: ")
    assert "homogeneous, paper" in str(e.value)
