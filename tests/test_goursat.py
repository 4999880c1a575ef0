"""The automatic chained form for m >= 3 inputs (issue 27): the extended Goursat construction."""

import re

import pytest
import sympy as sp

import codegen
from codegen.errors import PropertyError
from codegen.model.search.goursat import chain_lengths, expected_cauchy, find_multichain
from codegen.spec.variant import spec_text


def _without_chained(name: str, tmp_path):
    """The bundled spec renamed NAME_auto with its [chained] table removed."""
    text = spec_text(name)
    text = re.sub(r'(?m)^name = "([^"]*)"', r'name = "\1_auto"', text, count=1)
    head, sep, rest = text.partition("\n[chained]\n")
    assert sep, name
    _, nxt, tail = rest.partition("\n[")
    p = tmp_path / f"{name}_auto.toml"
    p.write_text(head + "\n" + nxt.lstrip("\n") + tail, encoding="utf-8")
    return codegen.load_model(p)


def _given(name: str):
    spec = codegen.load_model(name)
    return [sp.simplify(e) for e in spec.chained.T1], spec.chained.chains


def test_chain_lengths_from_the_flag():
    # rank increments δ_0 = m - 1, δ_i = rank D(i) - rank D(i-1): chains longer than i
    assert chain_lengths((3, 5, 6), 3) == (3, 2)          # fire truck
    assert chain_lengths((3, 5), 3) == (2, 2)             # parallel carts
    assert chain_lengths((3, 4), 3) == (2, 1)             # mobile manipulator
    assert chain_lengths((4,), 4) == (1, 1, 1)            # fully actuated
    assert chain_lengths((3, 4, 6), 3) is None            # increments 2, 1, 2
    assert [expected_cauchy((3, 2), i) for i in (0, 1)] == [0, 3]
    assert expected_cauchy((2, 1), 0) == 1


@pytest.mark.parametrize("name", ["mobile_manipulator", "parallel_carts"])
def test_found_automatically_equals_the_given_transform(name, tmp_path):
    spec = _without_chained(name, tmp_path)
    assert spec.chained.kind == "none"
    d = codegen.derive(spec)
    T1, chains = _given(name)
    ch = d.chained_form
    assert ch.chains == tuple(tuple(c) for c in chains)
    assert [sp.simplify(a - b) for a, b in zip(ch.X, T1, strict=True)] == [0] * len(T1)
    assert all(c.ok for c in d.checks)
    assert ch.target is not None and ch.target.exact
    assert all(v == 0 for v in ch.target.q.values())
    assert ch.method.startswith("automatic search (extended Goursat construction")


@pytest.mark.slow
def test_fire_truck_found_automatically(tmp_path):
    spec = _without_chained("fire_truck", tmp_path)
    d = codegen.derive(spec)
    T1, chains = _given("fire_truck")
    ch = d.chained_form
    assert ch.chains == ((1, 2, 3), (4, 5))
    assert [sp.simplify(a - b) for a, b in zip(ch.X, T1, strict=True)] == [0] * 6
    assert all(c.ok for c in d.checks)
    assert ch.target is not None and all(v == 0 for v in ch.target.q.values())


def test_mobile_manipulator_report():
    spec = codegen.load_model("mobile_manipulator")
    from codegen.model.reduction import reduce_dynamics

    red = reduce_dynamics(spec)
    mc = find_multichain(red.q, red.S, spec.angles, model="mm")
    assert mc.flag == (3, 4)
    assert mc.lengths == (2, 1)
    assert mc.cauchy == (1,)
    assert str(mc.h1) == "theta"
    assert [str(t) for t in mc.tops] == ["x*sin(theta) - y*cos(theta)", "phi"]
    assert mc.generator == 1 and mc.scale == 1
    from codegen.tools.report import show_geometry

    text = show_geometry(spec)
    assert "derived flag D(i+1) = D(i) + [D(i), D(i)]: ranks 3, 4" in text
    assert "L = D(0) ∩ ker dh1 (rank 2, involutive)" in text


def test_static_feedback_conditions_fail():
    # ẋ3 = x2 v1, ẋ4 = x3 v2, ẋ5 = x4 v1: the derived flag's increments are 2, 1, 2
    x = sp.symbols("x1:7", real=True)
    x1, x2, x3, x4, x5, x6 = x
    S = sp.Matrix([[1, 0, 0], [0, 1, 0], [x2, 0, 0], [0, x3, 0], [x4, 0, 0], [0, 0, 1]])
    with pytest.raises(PropertyError) as err:
        find_multichain(x, S, [], model="m.toml")
    assert str(err.value).startswith(
        "m.toml: chained form: static-feedback conditions fail: the derived flag's ranks "
        "3, 4, 6 have increasing increments, which no chained form (8) with one generator "
        "has; a dynamic extension may help")
    # the refusal shows that no T1 exists: no hint to give one in the [chained] table
    assert "[chained] table" not in str(err.value)
    assert "\n" not in str(err.value)


def test_tractor_with_steered_trailer_auto_finds_the_given_T1():
    # tests/models/tractor_steered_trailer.toml: the hand-written T1 (h1 = x, chains
    # (y, tan θ0), (θ1, x_{2,3})) is what --chained auto finds; before the sample points
    # were made regular for each h1 (tan(θ0/2) = 1 at a seeded point made L = D(0) ∩ ker dx
    # look singular) the search returned h1 = y instead
    from pathlib import Path

    spec = codegen.load_model(Path(__file__).parent / "models" / "tractor_steered_trailer.toml")
    d = codegen.derive(spec, chained="auto")
    ch = d.chained_form
    T1 = [sp.simplify(e) for e in spec.chained.T1]
    assert ch.chains == ((1, 2), (3, 4))
    assert [sp.simplify(a - b) for a, b in zip(ch.X, T1, strict=True)] == [0] * 5
    assert all(c.ok for c in d.checks)
    assert ch.target is not None and all(v == 0 for v in ch.target.q.values())
    assert ch.method.startswith("automatic search (extended Goursat construction")


def test_no_involutive_subdistribution_found():
    # a system the ansatz does not chain: the failure names L and claims no more
    x = sp.symbols("x1:6", real=True)
    x1, x2, x3, x4, x5 = x
    S = sp.Matrix([[1, 0, 0], [0, 1, 0], [x2, 0, x5], [x3, 0, 0], [0, 0, 1]])
    with pytest.raises(PropertyError) as err:
        find_multichain(x, S, [], model="m.toml")
    msg = str(err.value)
    assert msg.startswith("m.toml: chained form: no involutive corank-one subdistribution "
                          "L = D(0) ∩ ker dh1 with a completing chain found for h1 among 5 "
                          "first integrals of C(D(0))")
    assert "this does not show that none exists" in msg
