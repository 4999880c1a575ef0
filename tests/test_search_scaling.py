"""Issue 12, parts 3 and 5: the automatic transform keeps the effective gains (its h1, h2
are normalised to natural units, and the scaling is reported), and the messages about
controllability, the generator and long expressions tell the truth.

Test models: tests/models/rolling_disk.toml (S carries the radius R; the search's h2 was
the natural one scaled by 1/R) and tests/models/still_state.toml (a coordinate that
never moves: not controllable, even though the spec gives h1, h2)."""

from __future__ import annotations

from pathlib import Path

import pytest
import sympy as sp

import cli
import codegen
from codegen.errors import PropertyError
from codegen.model.distributions import _short, accessibility, analyze
from codegen.model.search import find_chained_hints
from codegen.tools.report import show, show_geometry

MODELS = Path(__file__).parent / "models"
DISK = MODELS / "rolling_disk.toml"
STILL = MODELS / "still_state.toml"

x, y, th, ph, w = sp.symbols("x y theta phi w", real=True)
R = sp.Symbol("R", positive=True)
DISK_S = sp.Matrix([[R * sp.cos(th), 0], [R * sp.sin(th), 0], [0, 1], [1, 0]])
NATURAL_H2 = x * sp.cos(th) + y * sp.sin(th) - R * ph


def _same(a: sp.Expr, b: sp.Expr) -> bool:
    return sp.expand(a - b) == 0


# ---------------------------------------------------------------------------------------
# part 3: the automatic transform must not change the effective gains
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("q", [(x, y, th, ph), (ph, th, x, y)])
def test_search_h2_is_in_natural_units(q):
    """Unnormalised, h2 = phi - (x cos + y sin)/R: the natural length scaled by 1/R."""
    S = DISK_S if q[0] == x else DISK_S.extract([3, 2, 0, 1], [0, 1])
    h = find_chained_hints(q, S, (th, ph))
    assert h.h1 == th
    assert _same(h.h2, NATURAL_H2) or _same(h.h2, -NATURAL_H2), h.h2
    # no coefficient of h2 carries 1/R
    assert all(not c.has(R) or sp.fraction(c)[1] == 1
               for c in sp.Poly(h.h2, x, y, ph).coeffs()), h.h2
    norm = h.normalisation
    assert norm is not None and not norm.trivial
    # the recorded factor maps the raw search result onto the normalised one
    assert _same(norm.c2 * norm.raw_h2, h.h2)
    assert _same(norm.c1 * norm.raw_h1, h.h1)


def test_already_natural_hints_are_not_rescaled():
    q = (x, y, th)
    S = sp.Matrix([[sp.cos(th), 0], [sp.sin(th), 0], [0, 1]])
    h = find_chained_hints(q, S, (th,))
    assert h.normalisation is not None and h.normalisation.trivial
    assert _same(h.h2, x * sp.sin(th) - y * sp.cos(th))


def test_auto_transform_has_the_spec_z_scale():
    """Each chained coordinate of --chained auto equals the spec's up to sign: Z, and so
    the effect of the spec's gains, has the same scale (it was 1/R = 10 times larger)."""
    spec = codegen.load_model(DISK)
    d_spec = codegen.derive(spec)
    d_auto = codegen.derive(spec, chained="auto")
    assert d_auto.chained_form.method.startswith("automatic search")
    assert d_spec.X.rows == d_auto.X.rows == 4
    for a, b in zip(d_auto.X, d_spec.X, strict=True):
        ratio = sp.cancel(sp.expand(a) / sp.expand(b))
        assert ratio in (1, -1), (a, b, ratio)
    values = {s: v for s, v in spec.known}
    z_auto = [abs(float(z.subs(values).subs({x: 0.3, y: 0.2, th: 0.3, ph: 0.5})))
              for z in d_auto.X]
    z_spec = [abs(float(z.subs(values).subs({x: 0.3, y: 0.2, th: 0.3, ph: 0.5})))
              for z in d_spec.X]
    assert z_auto == pytest.approx(z_spec, rel=1e-12)


def test_show_reports_the_scaling_and_its_effect_on_z():
    spec = codegen.load_model(DISK)
    text = show_geometry(spec)
    line = next(ln for ln in text.splitlines() if ln.startswith("normalisation"))
    assert "h2 = (-R = -0.1)*(phi - x*cos(theta)/R - y*sin(theta)/R)" in line
    assert "x_12 × -R = -0.1" in line and "x_14 × -R = -0.1" in line and "Z" in line
    d = codegen.derive(spec, chained="auto")
    out = show(d, what=["T1"])
    assert "x_13 × -R = -0.1" in out
    # the spec's own transform needs no such line
    assert "normalisation" not in show(codegen.derive(spec), what=["T1"])


# ---------------------------------------------------------------------------------------
# part 5: messages that tell the truth
# ---------------------------------------------------------------------------------------


def test_zero_row_is_not_controllable_with_the_rank():
    S = sp.Matrix([[sp.cos(th), 0], [sp.sin(th), 0], [0, 1], [0, 0]])
    acc = accessibility((x, y, th, w), S, (th,))
    assert (acc.rank, acc.n, acc.still) == (3, 4, (w,))
    with pytest.raises(PropertyError) as exc:
        find_chained_hints((x, y, th, w), S, (th,), model="m")
    msg = exc.value.detail
    assert msg.startswith("not controllable")
    assert "rank 3 < n = 4" in msg and "w never moves" in msg
    assert "no transform to chained form exists" in msg
    # the hint is not advised (only named as useless)
    assert msg.count("give h1/h2") == msg.count("of no use to give h1/h2") == 1


def test_hints_are_refused_before_use_when_not_controllable(capsys):
    spec = codegen.load_model(STILL)
    assert spec.chained.kind == "h"
    with pytest.raises(PropertyError) as exc:
        codegen.derive(spec)
    err = exc.value
    assert err.prop == "controllable"
    assert "rank 3 < n = 4" in err.detail and "w never moves" in err.detail
    assert "feedback" not in err.detail  # not the symptom of using the hints
    rc = cli.main(["verify", str(STILL), "--quiet"])
    cap = capsys.readouterr()
    assert rc == 1
    table = cap.out + cap.err
    assert "controllable" in table and "FAILED" in table


GROWTH_235 = '''
name = "growth_235"
summary = "controllable (rank 5) but growth 2, 3, 5: no single chain (8)"
[coordinates]
q = ["x1", "x2", "x3", "x4", "x5"]
[inputs]
names = ["f1", "f2"]
[parameters.unknown]
m = { true = 1.0, estimate = 0.5 }
[dynamics]
M = [["m", 0, 0, 0, 0], [0, "m", 0, 0, 0], [0, 0, "m", 0, 0], [0, 0, 0, "m", 0],
     [0, 0, 0, 0, "m"]]
B = [[1, 0], [0, 1], ["x2", 0], ["x3", 0], ["x2**2", 0]]
[constraints]
S = [[1, 0], [0, 1], ["x2", 0], ["x3", 0], ["x2**2", 0]]
[chained]
h1 = "x1"
h2 = "x5"
[controller]
k_u = [1.0, 1.0]
rho = [[1.0, 1.0, 1.0]]
c = 0.5
Lambda = 1.0
Gamma = 10.0
'''


def test_growth_is_checked_when_hints_are_given(tmp_path):
    """Controllable (rank 5) but the Lie flag grows 2, 3, 5: no single chain exists, so
    the spec's h1, h2 are refused with the growth before they are used."""
    p = tmp_path / "growth.toml"
    p.write_text(GROWTH_235)
    spec = codegen.load_model(p)
    acc = accessibility(spec.q, sp.Matrix(spec.S), ())
    assert acc.ok and acc.growth == (2, 3, 5)
    with pytest.raises(PropertyError) as exc:
        codegen.derive(spec)
    err = exc.value
    assert err.prop == "chained form"
    assert "the growth of the distributions is 2, 3, 5 (needs 2, 3, 4, 5)" in err.detail
    assert "whatever h1/h2 or T1 is given" in err.detail


def test_controllability_is_a_verify_row():
    d = codegen.derive("unicycle")
    names = [c.name for c in d.chained_form.checks]
    assert names[0] == "controllable (accessibility rank = n)"
    assert d.chained_form.checks[0].ok
    assert "rank 3 = n" in d.chained_form.checks[0].detail


def test_geometry_shows_the_spec_hints_and_names_the_generator_one_way(tmp_path):
    # a valid h2 that the search would not choose (2 theta added)
    text = DISK.read_text().replace('h2 = "x*cos(theta) + y*sin(theta) - R*phi"',
                                    'h2 = "x*cos(theta) + y*sin(theta) - R*phi + 2*theta"')
    p = tmp_path / "disk_h2.toml"
    p.write_text(text)
    spec = codegen.load_model(p)
    out = show_geometry(spec)
    lines = out.splitlines()
    i = lines.index("the spec's transform ([chained] h1, h2):")
    assert lines[i + 1] == f"h1 = {spec.chained.h1}"
    assert lines[i + 2] == f"h2 = {spec.chained.h2}" and "2*theta" in lines[i + 2]
    j = lines.index("the automatic search (--chained auto):")
    assert "2*theta" not in lines[j + 2]
    # one naming: s1 is the generator (column k of S) on every line that names it
    assert "scaled by 1/(" not in out and "generator: s2" not in out
    gen_lines = [ln for ln in lines if ln.startswith("generator")]
    assert gen_lines and all("s1 = column 2 of S" in ln for ln in gen_lines), gen_lines


def test_long_expressions_are_abbreviated_whole():
    big = sp.Add(*[sp.Symbol(f"a{k}") * sp.cos(k * th) for k in range(1, 40)])
    s = _short(sp.Matrix([[big, x, sp.sin(th)]]))
    assert s == "[<sum of 39 terms>, x, sin(theta)]"
    assert len(_short(big)) < 40 and _short(big) == "<sum of 39 terms>"
    assert _short(sp.Matrix([[x, y]])) == "[x, y]"


def test_geometry_failures_are_not_cut_mid_expression():
    # a non-involutive Δ1 with long brackets: the failure lines keep whole entries
    S = sp.Matrix([[1, 0], [0, 1], [y, 0],
                   [sp.Add(*[x**k * y**(k % 3) / (k + 1) for k in range(1, 25)]), 0]])
    rep = analyze((x, y, th, w), S)
    assert rep.failures
    for f in rep.failures:
        assert " ...)" not in f
        assert f.count("[") == f.count("]") and f.count("(") == f.count(")"), f
