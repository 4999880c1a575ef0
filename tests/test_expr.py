"""Tests of ``codegen.spec.expr``: safe parsing of (untrusted) spec expression strings."""

from __future__ import annotations

import ast
import builtins
import contextlib
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import pytest
import sympy as sp
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import codegen.spec.expr as expr_module
from codegen.errors import ExpressionError, SpecError
from codegen.spec.expr import (
    CONSTANTS,
    FUNCTIONS,
    MAX_DEPTH,
    MAX_LENGTH,
    MAX_NODES,
    parse_expr,
    parse_matrix,
)

x, y, theta, L, R, m0 = sp.symbols("x y theta L R m0")
NAMES: dict[str, sp.Basic] = {"x": x, "y": y, "theta": theta, "L": L, "R": R, "m0": m0}
PREFIX = "spec.toml: dynamics.M: "


def short_id(value: object) -> str | None:
    """Readable test ids for long generated inputs."""
    if isinstance(value, str) and len(value) > 40:
        return f"{value[:30]}...[{len(value)} chars]"
    return None


def parse(text: object, names: dict[str, sp.Basic] | None = None) -> sp.Expr:
    return parse_expr(text, NAMES if names is None else names, source="spec.toml", key="dynamics.M")  # type: ignore[arg-type]


def refused(text: object, names: dict[str, sp.Basic] | None = None) -> str:
    """Parse ``text`` expecting an ExpressionError; return its (one-line) message."""
    with pytest.raises(ExpressionError) as info:
        parse(text, names)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(PREFIX), message
    assert isinstance(info.value, SpecError)
    return message[len(PREFIX) :]


# warm sympy up so that the first timed example does not pay for lazy imports
parse("sin(x)**2 + sqrt(2)*atan2(y, x)/3 - abs(log(theta)) + sign(exp(-x)) + cos(pi/5)")


# --------------------------------------------------------------------------------------
# accepted expressions


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("x + y", x + y),
        ("m0*L**2/3", m0 * L**2 / 3),
        ("R/2*cos(theta)", R * sp.cos(theta) / 2),
        ("(R/2)*(cos(theta) - sin(theta))", R / 2 * (sp.cos(theta) - sp.sin(theta))),
        ("-x", -x),
        ("+x", x),
        ("- - x", x),
        ("-x**2", -(x**2)),
        ("(-x)**2", x**2),
        ("x**-2", x**-2),
        ("x**(1/2)", sp.sqrt(x)),
        ("x**0.5", sp.sqrt(x)),
        ("x**(-3/2)", x ** sp.Rational(-3, 2)),
        ("x**+2", x**2),
        ("x**(-1)/(-2)", -1 / (2 * x)),
        ("2*pi*R", 2 * sp.pi * R),
        ("sqrt(x**2 + y**2)", sp.sqrt(x**2 + y**2)),
        ("atan2(y, x)", sp.atan2(y, x)),
        ("abs(x) + Abs(y)", sp.Abs(x) + sp.Abs(y)),
        ("sign(x)*exp(-x/L)", sp.sign(x) * sp.exp(-x / L)),
        (
            "log(x) - tan(y) + tanh(x) + sinh(y) + cosh(x)",
            sp.log(x) - sp.tan(y) + sp.tanh(x) + sp.sinh(y) + sp.cosh(x),
        ),
        ("asin(x/L) + acos(y/L) + atan(x)", sp.asin(x / L) + sp.acos(y / L) + sp.atan(x)),
        ("(x + 1)**100", (x + 1) ** 100),
        ("x - y - theta", x - y - theta),
        ("x / y / theta", x / y / theta),
        ("x/y*theta", x * theta / y),
        ("x - (y - theta)", x - y + theta),
        ("cos(pi/3)", sp.Rational(1, 2)),
        ("2**100", sp.Integer(2) ** 100),
        ("0x1F + 0b11 + 0o7 + 1_000", sp.Integer(31 + 3 + 7 + 1000)),
        ("  x  ", x),
        ("(x\n + y)", x + y),
        ("x  # a trailing comment", x),
        ("m0*(L*cos(theta))**2 + m0*(L*sin(theta))**2", m0 * L**2),
        ("((((x))))", x),
    ],
)
def test_typical_expressions(text: str, expected: sp.Expr) -> None:
    got = parse(text)
    assert isinstance(got, sp.Expr)
    assert got == expected or sp.simplify(got - expected) == 0


def test_chains_are_exact_and_structural() -> None:
    assert parse("x + y - theta + L") == x + y - theta + L
    assert parse("x * y / theta * L") == x * y / theta * L
    assert parse("1 - 2 + 3 - 4") == -2
    assert parse("2 / 4 / 8") == sp.Rational(1, 16)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("0.1", sp.Rational(1, 10)),
        ("1.5e-3", sp.Rational(3, 2000)),
        ("2.50", sp.Rational(5, 2)),
        (".5", sp.Rational(1, 2)),
        ("5.", sp.Integer(5)),
        ("6.02214076e23", sp.Integer(602214076) * 10**15),
        ("1_000.25", sp.Rational(4001, 4)),
        ("0.1 + 0.2", sp.Rational(3, 10)),
        ("0.1*x", x / 10),
        ("0.30000000000000000000000000001", sp.Rational(30000000000000000000000000001, 10**29)),
        ("1e-400", sp.Rational(1, 10**400)),
        ("1.000000000000000000000000000000000000", sp.Integer(1)),
    ],
)
def test_float_literals_are_exact_rationals(text: str, expected: sp.Expr) -> None:
    got = parse(text)
    assert got == expected
    assert not got.has(sp.Float)


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (3, sp.Integer(3)),
        (-7, sp.Integer(-7)),
        (0, sp.Integer(0)),
        (0.1, sp.Rational(1, 10)),
        (-2.5, sp.Rational(-5, 2)),
        (1e-300, sp.Rational(1, 10**300)),
        (6.02214076e23, sp.Integer(602214076) * 10**15),
        (Fraction(1, 3), sp.Rational(1, 3)),
        (10**29, sp.Integer(10**29)),
    ],
)
def test_plain_numbers(value: object, expected: sp.Expr) -> None:
    assert parse(value) == expected


@pytest.mark.parametrize(
    ("value", "problem"),
    [
        (True, "expected an expression, got a boolean"),
        (False, "expected an expression, got a boolean"),
        (float("nan"), "nan is not a finite number"),
        (float("inf"), "inf is not a finite number"),
        (float("-inf"), "-inf is not a finite number"),
        (10**30, "integer with more than 30 digits"),
        (None, "got nothing (None)"),
        ([], "got a list"),
        (["x"], "got a list"),
        ({"a": 1}, "got a table (dict)"),
        (b"x", "got a value of type bytes"),
        (object(), "got a value of type object"),
        (1j, "expected a real number"),
        ("", "empty expression"),
        ("   \n\t ", "empty expression"),
    ],
)
def test_bad_values(value: object, problem: str) -> None:
    assert problem in refused(value)


def test_declared_name_shadows_constant_and_unicode_names() -> None:
    p = sp.Symbol("p")
    assert parse("pi", {"pi": p}) == p
    assert parse("pi") == sp.pi
    th = sp.Symbol("θ")
    assert parse("2*θ", {"θ": th}) == 2 * th
    # the Python tokenizer NFKC-normalises identifiers; declared names are matched the same way
    assert parse("ﬁ + 1", {"ﬁ": x}) == x + 1


def test_names_may_map_to_expressions_and_numbers() -> None:
    names = {"g": sp.Rational(981, 100), "w": x + y, "zero": sp.Integer(0)}
    assert parse("g*w", names) == sp.Rational(981, 100) * (x + y)
    assert "division by zero" in refused("1/zero", names)


# --------------------------------------------------------------------------------------
# refused constructs


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("x.__class__", "attribute access is not allowed in 'x.__class__'"),
        ("x.real", "attribute access is not allowed in 'x.real'"),
        ("sin(x).__class__", "attribute access is not allowed in 'sin(x).__class__'"),
        (
            "__import__('os').system('ls')",
            "attribute access is not allowed in \"__import__('os').system\"",
        ),
        (
            "__import__('os')",
            "call of unknown function '__import__' is not allowed in \"__import__('os')\"",
        ),
        ("eval('1')", "call of unknown function 'eval'"),
        ("exec('x = 1')", "call of unknown function 'exec'"),
        ("open('/etc/passwd')", "call of unknown function 'open'"),
        ("getattr(x, 'y')", "call of unknown function 'getattr'"),
        ("x(1)", "'x' is a name, not a function"),
        (
            "sinn(x)",
            "call of unknown function 'sinn' is not allowed in 'sinn(x)' (did you mean 'sin'?)",
        ),
        ("sin(x)(y)", "calling the result of an expression is not allowed in 'sin(x)(y)'"),
        ("(lambda: 1)()", "a lambda is not allowed in 'lambda: 1'"),
        ("x[0]", "indexing is not allowed in 'x[0]'"),
        ("lambda: 1", "a lambda is not allowed in 'lambda: 1'"),
        ("[i for i in x]", "a list comprehension is not allowed"),
        ("(i for i in x)", "a generator expression is not allowed"),
        ("{i: 1 for i in x}", "a dict comprehension is not allowed"),
        ("{i for i in x}", "a set comprehension is not allowed"),
        ("'abc'", "a string literal is not allowed in \"'abc'\""),
        ("b'abc'", "a bytes literal is not allowed in \"b'abc'\""),
        ("1j", "a complex literal is not allowed in '1j'"),
        ("x + 2j", "a complex literal is not allowed in '2j'"),
        ("x < y", "a comparison is not allowed in 'x < y'"),
        ("x == y", "a comparison is not allowed"),
        ("x and y", "boolean operator 'and' is not allowed in 'x and y'"),
        ("x or y", "boolean operator 'or' is not allowed"),
        ("not x", "operator 'not' is not allowed in 'not x'"),
        ("~x", "operator '~' is not allowed in '~x'"),
        ("f'{x}'", "an f-string is not allowed in \"f'{x}'\""),
        ("(y := 1)", "an assignment expression (:=) is not allowed in 'y := 1'"),
        ("x if y else 1", "a conditional expression is not allowed"),
        ("x, y", "a tuple is not allowed in 'x, y'"),
        ("[x]", "a list is not allowed in '[x]'"),
        ("{x}", "a set is not allowed in '{x}'"),
        ("{x: 1}", "a dict is not allowed"),
        ("None", "None is not allowed in 'None'"),
        ("True + x", "True is not allowed in 'True'"),
        ("...", "Ellipsis is not allowed"),
        ("x^2", "operator '^' is not allowed in 'x^2' (use ** for powers)"),
        ("x % 2", "operator '%' is not allowed in 'x % 2'"),
        ("x // 2", "operator '//' is not allowed"),
        ("x @ y", "operator '@' is not allowed"),
        ("x << 1", "operator '<<' is not allowed"),
        ("x | y", "operator '|' is not allowed"),
        ("x & y", "operator '&' is not allowed"),
        ("sin(x, y)", "sin() takes 1 argument, got 2 in 'sin(x, y)'"),
        ("atan2(x)", "atan2() takes 2 arguments, got 1 in 'atan2(x)'"),
        ("sqrt()", "sqrt() takes 1 argument, got 0"),
        ("sin(x=1)", "keyword arguments are not allowed in 'sin(x=1)'"),
        ("sin(**x)", "keyword arguments are not allowed"),
        ("sin(*x)", "star arguments are not allowed in 'sin(*x)'"),
        ("await x", "await is not allowed"),
        ("x**y", "exponent must be a number literal (like 2, -1, 0.5 or 1/2) in 'x**y'"),
        ("x**(2*3)", "exponent must be a number literal"),
        ("x**'2'", "exponent must be a number literal"),
        ("x**(__import__('os'))", "exponent must be a number literal"),
        ("2**3**2", "exponent must be a number literal (like 2, -1, 0.5 or 1/2) in '2**3**2'"),
        ("x.y + z[0]", "attribute access is not allowed in 'x.y'"),
    ],
)
def test_refused_constructs(text: str, problem: str) -> None:
    assert problem in refused(text)


def test_unknown_name_suggests_close_match() -> None:
    assert refused("thta") == (
        "unknown name 'thta' (did you mean 'theta'?); declared: L, R, m0, theta, x, y"
    )
    assert refused("2*qq + x") == "unknown name 'qq'; declared: L, R, m0, theta, x, y"
    assert "unknown name 'sin' ('sin' is a function; call it like sin(...))" in refused("sin")
    assert refused("pii", {}) == "unknown name 'pii' (did you mean 'pi'?); declared: (none)"


def test_unknown_name_lists_only_the_first_names() -> None:
    names = {f"q{i:02d}": sp.Symbol(f"q{i:02d}") for i in range(25)}
    message = refused("zz", names)
    assert message.endswith(
        "declared: " + ", ".join(f"q{i:02d}" for i in range(20)) + ", ... (5 more)"
    )


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("x +", "syntax error in 'x +': invalid syntax"),
        ("(x", "syntax error in '(x'"),
        ("x\n+ y", "(line breaks are only allowed inside parentheses)"),
        ("x\0", "syntax error"),
        ("x²", "syntax error"),
        ("1 2", "syntax error"),
        ("0777", "syntax error"),
        ("*x", "syntax error"),
        ("x = 1", "syntax error"),
        ("import os", "syntax error"),
        ("x\ud800", "cannot parse 'x\\ud800'"),
        ("x + \udfff", "cannot parse"),
    ],
)
def test_syntax_errors(text: str, problem: str) -> None:
    assert problem in refused(text)


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("1/0", "division by zero in '1/0'"),
        ("x/(x - x)", "division by zero in 'x/(x - x)'"),
        ("x/0.0", "division by zero in 'x/0.0'"),
        ("0**-1", "division by zero (0 to a negative power) in '0**-1'"),
        ("(x - x)**(-1/2)", "division by zero (0 to a negative power)"),
        ("x**(1/0)", "division by zero in '1/0'"),
        ("log(0)", "'log(0)' is infinite or undefined (evaluates to zoo)"),
        ("1/log(0)", "'log(0)' is infinite or undefined"),
        ("tan(pi/2)", "'tan(pi/2)' is infinite or undefined (evaluates to zoo)"),
        ("x*tan(pi/2)", "is infinite or undefined"),
        ("atan2(0, 0)", "'atan2(0, 0)' is infinite or undefined (evaluates to nan)"),
    ],
)
def test_undefined_values_are_refused(text: str, problem: str) -> None:
    assert problem in refused(text)


# --------------------------------------------------------------------------------------
# bounds


def _calls(fn):
    """fn() and the number of Python and C function calls it made: a measure of work
    that, unlike a wall-clock time, does not depend on the machine's load."""
    n = 0

    def count(frame, event, arg):
        nonlocal n
        if event in ("call", "c_call"):
            n += 1

    sys.setprofile(count)
    try:
        out = fn()
    finally:
        sys.setprofile(None)
    return out, n


#: a refusal is a walk over the syntax tree (at most ~45 000 calls here, ~135 000 for the
#: sign of a sum with sin(pi/120), which sympy evaluates once); a single sp.simplify of
#: sin(x)**2 + cos(x)**2 is ~560 000, parsing and simplifying a refused text far more
REFUSAL_CALLS = 300_000


def _quickly_refused(text: str, problem: str) -> None:
    message, calls = _calls(lambda: refused(text))
    assert calls < REFUSAL_CALLS, f"{calls} function calls before the refusal"
    assert problem in message, message


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("10**10**10", "exponent must be a number literal"),
        ("9**9**9**9", "exponent must be a number literal"),
        ("x**101", "exponent is too large (|exponent| <= 100)"),
        ("x**(-1000/3)", "exponent is too large"),
        ("x**1e10", "exponent is too large"),
        ("(9**99)**99", "numbers would get too large (over 12000 bits) in '(9**99)**99'"),
        ("(((10**10)**10)**10)**10", "numbers would get too large"),
        ("(((x+1)**100)**100)**100", "numbers would get too large"),
        ("sqrt((9**99)**3)", "numbers would get too large (over 512 bits)"),
        ("1" * 31, "integer literal with more than 30 digits"),
        ("x + " + "9" * 3000, "integer literal with more than 30 digits"),
        ("0x" + "f" * 3000, "integer literal with more than 30 digits"),
        ("0." + "1" * 31, "has more than 30 significant digits"),
        ("1e400", "number literal '1e400' is not a finite number"),
        ("1e-401", "is too small (decimal exponent below -400)"),
        ("1e-99999999999", "is too small"),
        ("(" * 5000 + "x" + ")" * 5000, "expression is too long (10001 characters, at most 4000)"),
        ("x" * (MAX_LENGTH + 1), "expression is too long"),
        ("(" * 1999 + "x" + ")" * 1999, "syntax error"),
        ("-" * 3999 + "x", "nested too deeply"),
        ("-" * 100 + "x", "nested too deeply (more than 60 levels)"),
        ("sin(" * 61 + "x" + ")" * 61, "nested too deeply"),
        ("x" + "**2" * 30, "exponent must be a number literal"),
        ("x" + "**2" * 100, "nested too deeply"),
        ("+".join(["x"] * 1100), f"expression is too large (more than {MAX_NODES} syntax nodes)"),
        ("*".join(["x"] * 1100), "expression is too large"),
    ],
    ids=short_id,
)
def test_bounds_are_checked_before_any_work(text: str, problem: str) -> None:
    _quickly_refused(text, problem)


def test_long_chains_are_one_level_and_fast() -> None:
    names = {f"x{i}": sp.Symbol(f"x{i}") for i in range(700)}
    text = "+".join(f"x{i}" for i in range(700))
    assert len(text) <= MAX_LENGTH
    got, calls = _calls(lambda: parse(text, names))
    assert calls < 500_000, calls  # linear in the chain (~120 000 calls)
    assert got == sp.Add(*names.values())
    assert parse("-".join(["x"] * 900)) == -898 * x
    assert parse("*".join(["x"] * 900)) == x**900
    depth_ok = "(" * (MAX_DEPTH - 1) + "x" + ")" * (MAX_DEPTH - 1)
    assert parse(depth_ok) == x
    assert parse("sin(" * (MAX_DEPTH - 1) + "x" + ")" * (MAX_DEPTH - 1)).has(sp.sin)


def test_numbers_just_inside_the_bounds() -> None:
    assert parse("9" * 30) == sp.Integer("9" * 30)
    assert parse("((10**10)**10)**10") == sp.Integer(10) ** 1000
    assert parse("x**100 * x**-100") == 1
    assert parse("(x + 1)**100") == (x + 1) ** 100  # not expanded


@pytest.mark.parametrize(
    "text",
    [
        # sums of radicals whose sign sympy decides with minimal polynomials (4+ s with 11 of them)
        "sign(sqrt(2)+sqrt(3)+sqrt(5)+sqrt(7)-sqrt(17+2*sqrt(6)+2*sqrt(10)+2*sqrt(14)+2*sqrt(15)+2*sqrt(21)+2*sqrt(35)))",
        "abs(x*(sqrt(2)+sqrt(3)+sqrt(5)-sqrt(10+2*sqrt(6)+2*sqrt(10)+2*sqrt(15))))",
        # trigonometric values that sympy expands into many nested radicals
        "sign(sin(pi/120)*cos(pi/120)*2 - sin(pi/60))",
        "cos(pi/120)",
    ],
    ids=short_id,
)
def test_too_many_irrational_constants(text: str) -> None:
    _quickly_refused(text, "too many irrational constants")


def test_irrational_constants_are_counted_once() -> None:
    text = " + ".join(f"sqrt(2)*x**{i} + cos(pi/5)*y**{i}" for i in range(12))
    assert parse(text).has(sp.sqrt(2), sp.sqrt(5))
    assert "too many irrational constants (7;" in refused(
        " + ".join(f"sqrt({p})*x" for p in (2, 3, 5, 7, 11, 13, 17))
    )


@pytest.mark.parametrize(
    "text",
    [
        "sign(sqrt(2)+sqrt(3)-sqrt(5+2*sqrt(6)))",
        "abs(x*((2**(1/3)+3**(1/3))**3 - 5 - 3*12**(1/3) - 3*18**(1/3)))",
        "sqrt(x*y*(sqrt(2)+sqrt(3)-sqrt(5+2*sqrt(6))))",
        "atan2(x, sqrt(3+2*sqrt(2))-1-sqrt(2))",
        "sign(sin(pi/7)**2 + cos(pi/7)**2 - 1)",
        "L*cos(pi/8) + sqrt(3)/2*R",
    ],
    ids=short_id,
)
def test_hard_constants_are_settled_by_the_static_bounds(text: str,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """Parsed or refused by a bound, never left to the (machine-dependent) time budget."""
    monkeypatch.setattr(expr_module, "TIME_BUDGET", 2.0)
    try:
        parse(text)
    except ExpressionError as exc:
        assert "too expensive" not in str(exc), str(exc)


def test_time_budget(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(expr_module, "TIME_BUDGET", -1.0)
    assert "is too expensive to evaluate" in refused("x + y")


def test_time_budget_interrupts_one_long_sympy_call(monkeypatch: pytest.MonkeyPatch) -> None:
    """A single sympy call that runs long (atan2(acos(pi), acos(pi)) takes a minute) is cut
    off by the alarm; the cooperative check between nodes would only see it afterwards."""
    finished: list[int] = []

    def slow_atan2(a: sp.Basic, b: sp.Basic) -> sp.Basic:
        time.sleep(3.0)
        finished.append(1)
        return sp.atan2(a, b)

    monkeypatch.setattr(expr_module, "TIME_BUDGET", 0.2)
    monkeypatch.setitem(expr_module.FUNCTIONS, "atan2", slow_atan2)
    assert "is too expensive to evaluate (over 0.2 s)" in refused("atan2(x, y)")
    assert finished == []
    # the alarm is gone afterwards
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    monkeypatch.setitem(expr_module.FUNCTIONS, "atan2", sp.atan2)
    assert parse("atan2(x, y)") == sp.atan2(x, y)


# --------------------------------------------------------------------------------------
# matrices


def test_matrix() -> None:
    m = parse_matrix([["m0", 0], [0, "m0*L**2/3"]], NAMES, source="s.toml", key="M", shape=(2, 2))
    assert m == sp.Matrix([[m0, 0], [0, m0 * L**2 / 3]])
    assert parse_matrix((("x", "y"),), NAMES, source="s", key="M").shape == (1, 2)


def test_flat_list_is_a_column() -> None:
    v = parse_matrix(["x", "cos(theta)", 0.5], NAMES, source="s", key="q0", shape=(3, 1))
    assert v == sp.Matrix([x, sp.cos(theta), sp.Rational(1, 2)])
    assert v.shape == (3, 1)


@pytest.mark.parametrize(
    ("rows", "shape", "message"),
    [
        ([["x", "y"], ["x"]], None, "s.toml: M: ragged rows: row 0 has 2 entries but row 1 has 1"),
        ([], None, "s.toml: M: empty matrix"),
        ([[]], None, "s.toml: M: empty matrix (row 0 has no entries)"),
        ("x", None, "s.toml: M: expected a list of rows, got a value of type str"),
        (None, None, "s.toml: M: expected a list of rows, got nothing (None)"),
        ({"a": 1}, None, "s.toml: M: expected a list of rows, got a table (dict)"),
        ([["x"], "y"], None, "s.toml: M: mixes rows (lists) and single entries"),
        (["x", ["y"]], None, "s.toml: M: mixes rows (lists) and single entries"),
        ([["x", "y"]] * 3, (3, 3), "s.toml: M: expected a 3x3 matrix, got 3x2"),
        ([["x", "y"]] * 3, (2, None), "s.toml: M: expected a 2x? matrix, got 3x2"),
        (["x", "y"], (None, 2), "s.toml: M: expected a ?x2 matrix, got 2x1"),
        (
            [["x", "y"], ["x", "thta"]],
            None,
            "s.toml: M[1][1]: unknown name 'thta' (did you mean 'theta'?)",
        ),
        (
            [["x", "y"], ["x", [1]]],
            None,
            "s.toml: M[1][1]: expected an expression (a string or a number), got a list",
        ),
        (["x", "1/0"], None, "s.toml: M[1]: division by zero in '1/0'"),
        (
            [["0"] * 101] * 100,
            None,
            "s.toml: M: matrix is too large (100x101, at most 10000 entries)",
        ),
    ],
    ids=short_id,
)
def test_matrix_errors(
    rows: object, shape: tuple[int | None, int | None] | None, message: str
) -> None:
    with pytest.raises(ExpressionError) as info:
        parse_matrix(rows, NAMES, source="s.toml", key="M", shape=shape)
    assert str(info.value).startswith(message), str(info.value)


def test_matrix_shape_with_none_accepts_any_size() -> None:
    m = parse_matrix([["x", "y"]] * 3, NAMES, source="s", key="M", shape=(None, 2))
    assert m.shape == (3, 2)
    assert parse_matrix([["x"]], NAMES, source="s", key="M", shape=(None, None)).shape == (1, 1)


# --------------------------------------------------------------------------------------
# no code execution


class _CodeExecuted(BaseException):
    """Raised by the traps; a BaseException so that no ``except Exception`` swallows it."""


_DANGEROUS_MODULES = set(
    "os sys subprocess shutil socket builtins importlib ctypes pty posix".split()
)


@contextlib.contextmanager
def no_code_execution(hits: list[str]) -> Iterator[None]:
    """Trap eval/exec/compile(to code)/open/__import__ of dangerous modules/os.system."""
    real_import = builtins.__import__
    real_compile = builtins.compile

    def trap(what: str):
        def trapped(*args: object, **kwargs: object) -> None:
            hits.append(what)
            raise _CodeExecuted(what)

        return trapped

    def guarded_import(name: str, *args: object, **kwargs: object):
        if name.split(".")[0] in _DANGEROUS_MODULES:
            hits.append(f"import {name}")
            raise _CodeExecuted(name)
        return real_import(name, *args, **kwargs)

    def guarded_compile(
        source: object,
        filename: object,
        mode: object,
        flags: int = 0,
        *args: object,
        **kwargs: object,
    ):
        if flags & ast.PyCF_ONLY_AST:  # ast.parse: builds a tree, runs nothing
            return real_compile(source, filename, mode, flags, *args, **kwargs)  # type: ignore[call-overload]
        hits.append("compile")
        raise _CodeExecuted("compile")

    patches = [
        (builtins, "eval", trap("eval")),
        (builtins, "exec", trap("exec")),
        (builtins, "open", trap("open")),
        (builtins, "__import__", guarded_import),
        (builtins, "compile", guarded_compile),
        (os, "system", trap("os.system")),
        (os, "popen", trap("os.popen")),
        (subprocess, "Popen", trap("subprocess.Popen")),
    ]
    saved = [(obj, name, getattr(obj, name)) for obj, name, _ in patches]
    try:
        for obj, name, value in patches:
            setattr(obj, name, value)
        yield
    finally:
        for obj, name, value in saved:
            setattr(obj, name, value)


def parse_safely(text: str) -> None:
    """Parse under the traps: only a result or an ExpressionError may come out."""
    hits: list[str] = []
    try:
        with no_code_execution(hits):
            result = parse(text)
        assert isinstance(result, sp.Expr)
    except ExpressionError as exc:
        assert "\n" not in str(exc)
    except _CodeExecuted:
        pass
    assert hits == [], f"{text!r} executed code: {hits}"


def test_traps_work() -> None:
    """The traps catch what a naive parser would do, and leave the real parser alone."""
    for naive in (lambda: eval("1"), lambda: sp.sympify("x + 1"), lambda: __import__("os")):
        hits: list[str] = []
        with pytest.raises(_CodeExecuted), no_code_execution(hits):
            naive()
        assert hits
    hits = []
    with no_code_execution(hits):
        ast.parse("x + 1", mode="eval")
        parse("sin(x)**2 + sqrt(2)*atan2(y, x) - 0.5")
    assert hits == []


def test_injections_leave_no_trace(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    for text in (
        f"__import__('os').system('touch {marker}')",
        f"open('{marker}', 'w')",
        f"exec(\"open('{marker}', 'w')\")",
    ):
        refused(text)
    assert not marker.exists()


INJECTIONS = [
    "__import__('os').system('touch /tmp/pwned')",
    "eval('1+1')",
    "exec('import os')",
    "open('/etc/passwd').read()",
    "x.__class__.__mro__[1].__subclasses__()",
    "().__class__.__bases__[0].__subclasses__()",
    "(lambda: __import__('os'))()",
    "[c for c in ().__class__.__base__.__subclasses__()]",
    "globals()['__builtins__']",
    "sin.__globals__",
    "sin(x).func.__init__.__globals__['__builtins__']['eval']('1')",
    "Symbol('x')",
    "sympify('x')",
    'f\'{__import__("os").system("ls")}\'',
    "breakpoint()",
    "getattr(__builtins__, 'eval')('1')",
    "(y := __import__('os'))",
    "compile('1', '', 'eval')",
    "x if __import__('os') else y",
    "print('hi')",
    "sin(*[__import__('os')])",
    "sin(x=__import__('os'))",
]


@pytest.mark.parametrize("text", INJECTIONS, ids=short_id)
def test_injections_are_refused_without_running_code(text: str) -> None:
    parse_safely(text)
    refused(text)


def test_the_module_never_evaluates_python() -> None:
    """No eval/exec/compile/__import__, no sympify/S()/sympy's parse_expr in codegen/spec/
    (expr.py, the parser expr_parser.py, grammar.py and the spec reader's modules)."""
    spec_dir = Path(expr_module.__file__).parent
    modules = sorted(spec_dir.glob("*.py"))
    assert {"expr.py", "expr_parser.py", "grammar.py"} <= {m.name for m in modules}
    bare = {"eval", "exec", "compile", "__import__", "sympify", "S", "lambdify"}
    attributes = {"eval", "exec", "sympify", "S", "parse_expr", "lambdify", "parse"}
    for module in modules:
        tree = ast.parse(module.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                func = node.func
                if isinstance(func, ast.Name):
                    assert func.id not in bare, (module.name, ast.unparse(node))
                elif isinstance(func, ast.Attribute) and func.attr in attributes:
                    # the only allowed one: ast.parse (builds a tree, runs nothing)
                    assert ast.unparse(func) == "ast.parse", (module.name, ast.unparse(node))


# --------------------------------------------------------------------------------------
# property-based fuzzing

TOKENS = [
    "x", "y", "theta", "L", "pi", "thta", "q", "0", "1", "2", "10", "0.5", "1e3", "1e400", "9" * 31,
    "+", "-", "*", "/", "**", "(", ")", "(", ")", ",", " ", "sin", "cos", "sqrt", "atan2", "log",
    "abs", "sign", "exp", ".", "__class__", "__import__", "'os'", "[", "]", "lambda", ":", "j",
    "=", ":=", "if", "else", "<", "and", "not", "eval", "exec", "open", "\n", "_", "#", "@", "%",
    "f'", "{", "}", "\\", "\"", "'", "\ud800", "\x00", "\u2028", "**-", "1/0", "0**-1", "log(0)", "tan(pi/2)", "...", "*", "**2",
]  # fmt: skip

grammarish = st.lists(st.sampled_from(TOKENS), max_size=40).map("".join)
injection_mix = st.tuples(st.sampled_from(INJECTIONS), grammarish, grammarish).map(
    lambda t: t[1] + t[0] + t[2]
)


# every code point, lone surrogates included (a Python caller can pass those)
any_code_point = st.characters(exclude_categories=())


@contextlib.contextmanager
def fuzz_budget(seconds: float = 0.3) -> Iterator[None]:
    """A time budget well below hypothesis' 1 s deadline, so that a costly input is a
    refusal rather than a flaky deadline failure."""
    old = expr_module.TIME_BUDGET
    expr_module.TIME_BUDGET = seconds
    try:
        yield
    finally:
        expr_module.TIME_BUDGET = old


@settings(deadline=1000, max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.text(max_size=80), st.text(any_code_point, max_size=20)))
def test_fuzz_random_text(text: str) -> None:
    with fuzz_budget():
        parse_safely(text)


@settings(deadline=1000, max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(grammarish, injection_mix))
def test_fuzz_grammarish_text(text: str) -> None:
    with fuzz_budget():
        parse_safely(text)


# ---- random trees of the allowed grammar --------------------------------------------

SYMBOLS = {"x": x, "y": y, "theta": theta, "L": L, "pi": sp.pi}
SYMPY_FUNCS = {
    "sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "exp": sp.exp, "log": sp.log, "sqrt": sp.sqrt,
    "abs": sp.Abs, "Abs": sp.Abs, "atan": sp.atan, "atan2": sp.atan2, "tanh": sp.tanh,
    "sinh": sp.sinh, "cosh": sp.cosh, "asin": sp.asin, "acos": sp.acos, "sign": sp.sign,
}  # fmt: skip
ONE_ARG = sorted(set(SYMPY_FUNCS) - {"atan2"})
EXPONENTS = [
    ("2", sp.Integer(2)), ("3", sp.Integer(3)), ("0", sp.Integer(0)), ("-1", sp.Integer(-1)),
    ("-2", sp.Integer(-2)), ("1/2", sp.Rational(1, 2)), ("-1/2", sp.Rational(-1, 2)),
    ("0.5", sp.Rational(1, 2)), ("3/2", sp.Rational(3, 2)), ("(-2)/(-3)", sp.Rational(2, 3)),
    ("1.25", sp.Rational(5, 4)),
]  # fmt: skip


@st.composite
def float_literals(draw: st.DrawFn) -> tuple[str, sp.Rational]:
    whole = draw(st.integers(0, 10**6))
    frac = draw(st.text("0123456789", min_size=1, max_size=6))
    exp = draw(st.integers(-8, 8))
    value = sp.Rational(int(f"{whole}{frac}"), 10 ** len(frac)) * sp.Rational(10) ** exp
    return f"{whole}.{frac}e{exp}", value


leaves = st.one_of(
    st.integers(0, 10**12).map(lambda n: ("num", str(n), sp.Integer(n))),
    float_literals().map(lambda t: ("num", t[0], t[1])),
    st.sampled_from(sorted(SYMBOLS)).map(lambda n: ("name", n)),
    st.sampled_from(["x", "y", "theta"]).map(lambda n: ("name", n)),
)


def _extend(kids: st.SearchStrategy) -> st.SearchStrategy:
    return st.one_of(
        st.tuples(st.just("bin"), st.sampled_from("+-*/"), kids, kids),
        st.tuples(st.just("neg"), kids),
        st.tuples(st.just("pow"), kids, st.sampled_from(EXPONENTS)),
        st.tuples(st.just("call"), st.sampled_from(ONE_ARG), kids),
        st.tuples(st.just("atan2"), kids, kids),
    )


trees = st.recursive(leaves, _extend, max_leaves=10)


def render(tree: tuple) -> str:
    """Fully parenthesised text of a tree."""
    kind = tree[0]
    if kind in ("num", "name"):
        return tree[1]
    if kind == "bin":
        return f"({render(tree[2])}){tree[1]}({render(tree[3])})"
    if kind == "neg":
        return f"-({render(tree[1])})"
    if kind == "pow":
        return f"({render(tree[1])})**({tree[2][0]})"
    if kind == "call":
        return f"{tree[1]}({render(tree[2])})"
    return f"atan2({render(tree[1])}, {render(tree[2])})"


class Undefined(Exception):
    """The tree divides by zero or produces zoo/nan/oo somewhere."""


def evaluate(tree: tuple) -> sp.Expr:
    """The tree built directly with sympy operators (pairwise, like Python would)."""
    kind = tree[0]
    if kind == "num":
        value = tree[2]
    elif kind == "name":
        value = SYMBOLS[tree[1]]
    elif kind == "bin":
        a, b = evaluate(tree[2]), evaluate(tree[3])
        if tree[1] == "/" and b == 0:
            raise Undefined
        value = {"+": a + b, "-": a - b, "*": a * b}[tree[1]] if tree[1] != "/" else a / b
    elif kind == "neg":
        value = -evaluate(tree[1])
    elif kind == "pow":
        base = evaluate(tree[1])
        if base == 0 and tree[2][1] < 0:
            raise Undefined
        value = base ** tree[2][1]
    elif kind == "call":
        value = SYMPY_FUNCS[tree[1]](evaluate(tree[2]))
    else:
        value = sp.atan2(evaluate(tree[1]), evaluate(tree[2]))
    if value.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
        raise Undefined
    return value


RESOURCE_REFUSALS = (
    "too many irrational constants",
    "numbers would get too large",
    "too expensive",
)


def _same(got: sp.Expr, want: sp.Expr) -> bool:
    if got == want:
        return True
    diff = got - want
    if diff == 0 or sp.expand(diff) == 0:
        return True
    rng = random.Random(0)
    for _ in range(3):  # equal as functions: compare at random points
        point = {s: sp.Rational(rng.randint(1, 97), rng.randint(1, 13)) for s in diff.free_symbols}
        a, b = got.xreplace(point).evalf(30), want.xreplace(point).evalf(30)
        if not (a - b).is_zero and abs(complex(a - b)) > 1e-20 * (1 + abs(complex(b))):
            return False
    return True


def _oracle(tree: tuple) -> sp.Expr | None:
    try:
        return evaluate(tree)
    except Undefined:
        return None


@settings(deadline=1000, max_examples=250, suppress_health_check=[HealthCheck.too_slow])
@given(trees, st.booleans())
# found by CI: sympy's atan2 of two equal complex constants runs for about a minute
@example(("call", "tan", ("atan2", ("call", "acos", ("name", "pi")),
                          ("call", "acos", ("name", "pi")))), False)
def test_fuzz_random_trees(tree: tuple, minimal_parens: bool) -> None:
    text = render(tree)
    if minimal_parens:
        text = ast.unparse(ast.parse(text, mode="eval"))
    # the parser first, under a budget below the deadline: the oracle repeats its sympy
    # calls (cached then), and is not asked about inputs refused for their cost
    with fuzz_budget():
        try:
            got = parse(text)
        except ExpressionError as exc:
            message = str(exc)
            if any(r in message for r in RESOURCE_REFUSALS):
                return
            assert _oracle(tree) is None, (text, message)
            return
    want = _oracle(tree)
    assert want is not None, f"{text!r} should have been refused, got {got}"
    assert _same(got, want), (text, got, want)


def test_functions_and_constants_tables() -> None:
    assert set(FUNCTIONS) == set(SYMPY_FUNCS)
    assert all(FUNCTIONS[name] is SYMPY_FUNCS[name] for name in FUNCTIONS)
    assert CONSTANTS == {"pi": sp.pi}
    # every function is reachable through the grammar with the right arity
    for name in FUNCTIONS:
        args = "x, y" if name == "atan2" else "x"
        assert isinstance(parse(f"{name}({args})"), sp.Expr)
