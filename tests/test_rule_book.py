"""One rule book (issue 25 §3): the rules on the gains are declared once
(``RULES`` of codegen/rules.py, shipped as ``_law.py``), each with an id, and the
spec reader, ``verify``, ``Controller.p``, the C library and the FMU all report that id. Here
the spec reader and ``verify`` on the shared table (tests/rule_book_table.py); the three
runtimes on the same table in tests/test_c_refusals.py."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from rule_book_table import BAD, GOOD, limited_text

from codegen import cli
from codegen.build import BuildOptions
from codegen.errors import SpecError
from codegen.pipeline import GenerateConfig, generate
from codegen.rules import (
    RULES,
    Declared,
    Family,
    ParameterRules,
    broken,
    estimate_rules,
    expand,
)
from codegen.spec.reader import load_model
from codegen.spec.variant import controller_variant
from codegen.tools.simulate import import_package

SPEC_ROWS = [row for row in BAD if row.toml is not None]


@pytest.fixture()
def limited(tmp_path):
    path = tmp_path / "unicycle.toml"
    path.write_text(limited_text())
    return path


def _variant(limited, tmp_path, toml: dict) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(controller_variant(str(limited), "bad", replace=True, **toml))
    return str(path)


@pytest.mark.parametrize("row", SPEC_ROWS, ids=[r.rule + ":" + r.toml_key for r in SPEC_ROWS])
def test_the_spec_reader_refuses_the_table_with_the_rule_id(limited, tmp_path, row):
    path = _variant(limited, tmp_path, row.toml)
    with pytest.raises(SpecError) as e:
        load_model(path)
    assert e.value.key == f"controller.{row.toml_key}"
    assert e.value.problem.endswith(f" [{row.rule}]"), e.value.problem
    # verify: the spec refusal, one line naming the same rule, exit 2
    code = cli.main(["verify", path, "--quiet"])
    assert code == 2


def test_verify_prints_the_rule_id(limited, tmp_path, capsys):
    path = _variant(limited, tmp_path, {"c": 0.1})
    assert cli.main(["verify", path, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == (f"error: {path}: controller.c: c = 0.1 must exceed tau_max = 0.15 "
                   "(c = tau_max + eps) [c.gt_tau_max]\n")


@pytest.mark.parametrize("toml", [t for _, t in GOOD if t is not None])
def test_the_spec_reader_accepts_the_good_sets(limited, tmp_path, toml):
    spec = load_model(_variant(limited, tmp_path, toml))
    assert spec.name == "unicycle_bad"


@pytest.mark.parametrize("toml, key, rule", [
    ({"Gamma": [[10.0, 1.0], [2.0, 10.0]]}, "Gamma", "Gamma.posdef"),  # not symmetric
    ({"heat": {"kind": "sin_sum", "a": [1.0, 0.0], "beta": [1.0, 2.0]}}, "heat",
     "heat.nonzero"),
    ({"heat": {"kind": "sin_sum", "a": [1.0, 0.5], "beta": [2.0, 2.0]}}, "heat.beta",
     "heat.beta.distinct"),
    ({"heat": {"kind": "sin_sum", "a": [1.0, math.nan], "beta": [1.0, 2.0]}},
     "heat.a[1]", "heat.finite"),
])
def test_the_spec_reader_matrix_and_heat_rules(limited, tmp_path, toml, key, rule):
    with pytest.raises(SpecError) as e:
        load_model(_variant(limited, tmp_path, toml))
    assert (e.value.key, e.value.problem[-len(rule) - 2:]) == (f"controller.{key}",
                                                               f"[{rule}]")


def test_every_id_is_declared_once_and_the_table_uses_only_declared_ids():
    ids = [d.id for d in RULES]
    assert len(ids) == len(set(ids))
    assert {"k_u.positive", "c.gt_tau_max", "Lambda.hurwitz", "Gamma.posdef",
            "{gain}.finite"} <= set(ids)
    names = ["R", "k_u1", "k_u2", "rho_1_1", "c", "Lambda_1_1", "Lambda_1_2", "Lambda_2_1",
             "Lambda_2_2", "Gamma_1", "Gamma_2", "phi", "sigma", "sliding_scale",
             "adapt_scale", "goal_x"]
    table = ParameterRules(names, 1, 2, 2).table(0.15)
    finite = [r for r in table if r.kind == "finite"]
    # every entry of p finite, once, in p's order, with the id of its family
    assert [r.key for r in finite] == names
    assert [r.id for r in finite][:5] == ["R.finite", "k_u.finite", "k_u.finite",
                                          "rho.finite", "c.finite"]
    declared = {d.id for d in RULES if d.gain != "*"}
    assert {r.id for r in table if r.kind != "finite"} == declared - {
        "tau_limit.positive", "homogeneous.positive", "heat.nonzero", "heat.beta.distinct",
        "track.positive"}
    # a family found by a prefix (the tracking gains, a plug-in law's own): its rule joins
    with_track = ParameterRules([*names, "track_k1"], 1, 2, 2).table(0.15)
    assert [r.key for r in with_track if r.id == "track.positive"] == ["track_k1"]
    plugin = ParameterRules([*names, "ex_k1"], 1, 2, 2, {"example": "ex_"}).table(
        0.15, (Declared("example.positive", "example", "positive", "must be positive"),))
    assert [r.key for r in plugin if r.id == "example.positive"] == ["ex_k1"]


def test_expand_over_spec_values_and_over_p_agree():
    """The same declarations over a spec's values (TOML keys) and over p (p names): the
    same verdicts and ids on the same numbers."""
    x = np.array([1.0, 3.0, 3.0, 1.0, 0.1])
    spec_side = expand({"Lambda": Family("Lambda", ("Lambda",) * 4, (0, 1, 2, 3), 2),
                        "c": Family("c", ("c",), (4,))}, {"tau_max": 0.15})
    p_side = ParameterRules(["c", "Lambda_1_1", "Lambda_1_2", "Lambda_2_1", "Lambda_2_2",
                             "Gamma_1", "phi", "sigma", "sliding_scale", "adapt_scale"],
                            0, 2, 1).table(0.15)
    p = np.array([0.1, 1.0, 3.0, 3.0, 1.0, 1.0, 0.05, 0.0, 1.0, 1.0])
    got_spec = [(r.id, broken(r, x)) for r in spec_side if broken(r, x)]
    got_p = [(r.id, broken(r, p)) for r in p_side if broken(r, p)]
    assert got_spec == got_p == [("c.gt_tau_max", "c = 0.1 must exceed tau_max = 0.15 "
                                  "(c = tau_max + eps)"),
                                 ("Lambda.hurwitz", "needs all eigenvalues in the right "
                                  "half plane, got 4, -2")]


def test_a_python_refusal_names_the_rule_id():
    rules = ParameterRules(["k_u1", "c", "Lambda_1_1", "phi", "sigma", "sliding_scale",
                            "adapt_scale"], 0, 1, 0)
    p = np.array([1.0, 0.5, 1.0, 0.05, 0.0, 1.0, 1.0])
    rules.check(p, 0.15, "m")
    p[0] = -2.0
    with pytest.raises(ValueError, match=re.escape(
            "m: parameter k_u1: must be positive, got -2.0 [k_u.positive]")):
        rules.check(p, 0.15, "m")


def test_estimate_rules_are_the_spec_bounds():
    rules = estimate_rules(["a", "b", "c"], [0.1, None, None], [None, 2.0, None])
    assert [(r.kind, r.key, r.id) for r in rules] == [
        ("finite", "a", "theta_hat0.finite"), ("finite", "b", "theta_hat0.finite"),
        ("finite", "c", "theta_hat0.finite"), ("inbounds", "a", "theta_hat0.in_bounds"),
        ("inbounds", "b", "theta_hat0.in_bounds")]
    x = np.array([0.1, 2.0, -1e9])  # the bounds themselves are inside
    assert [broken(r, x) for r in rules] == [None] * 5
    x[0] = 0.05
    assert broken(rules[3], x) == "0.05 is outside [lower, upper] = [0.1, inf]"
    x[1] = 2.5
    assert broken(rules[4], x) == "2.5 is outside [lower, upper] = [-inf, 2]"


def test_spec_reader_and_python_refuse_estimates_outside_the_bounds(tmp_path):
    # the projection keeps θ̂ in the bounds (here θ̂_1 = m0 in [0.2, inf))
    text = limited_text().replace("m0 = { true = 1.0, estimate = 0.5 }",
                                  "m0 = { true = 1.0, estimate = 0.5, lower = 0.2 }")
    text = text.replace('adaptation = "plain"', 'adaptation = "projection"')
    spec = tmp_path / "unicycle.toml"
    spec.write_text(text)
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("estimate = 0.5, lower = 0.2", "estimate = 0.1, lower = 0.2"))
    with pytest.raises(SpecError) as e:
        load_model(bad)
    assert (e.value.key, e.value.problem) == (
        "parameters.unknown.m0.estimate",
        "0.1 is outside [lower, upper] = [0.2, inf] [theta_hat0.in_bounds]")
    pkg = import_package(generate(str(spec), GenerateConfig(
        out=tmp_path / "out", build=BuildOptions(compile=False))).path)
    assert list(pkg.Controller().theta_hat0) == list(pkg.THETA_HAT0)
    want = re.escape("unicycle: theta_hat0[0]: 0.1 is outside [lower, upper] = [0.2, inf] "
                     "[theta_hat0.in_bounds]")
    with pytest.raises(ValueError, match=f"^{want}$"):
        pkg.Controller(theta_hat0=[0.1, 0.5])
    with pytest.raises(ValueError, match=f"^{want}$"):
        pkg.simulate(T=0.01, theta_hat0=[0.1, 0.5])
    pkg.Controller(theta_hat0=[0.2, -3.0])  # on the bound; I0 has none
