"""Units of a spec's coordinates and inputs (``[coordinates] units``, ``[inputs] units``).

Units are labels only: nothing is converted or checked for consistency. They reach the
generated ``metadata.json`` (through :func:`json.dumps`, so escaped), the saved results of
``simulate --out`` and the axis labels of the figures. A spec is untrusted input, so a unit
is a short string of a small character set, and its key must be a declared name.
Undeclared units are SI: ``rad`` for a coordinate listed in ``angles``, ``m`` for any other
coordinate, ``N·m`` (a torque) for an input.

Examples
--------
>>> from codegen.spec.tree import TreeReader
>>> rd = TreeReader("demo.toml")
>>> read_units(rd, {"units": {"F": "N"}}, "inputs", ["F", "T"], ("N·m", "N·m"))
('N', 'N·m')
>>> read_units(rd, {"units": {"z": "m"}}, "coordinates", ["x", "theta"], ("m", "rad"))
Traceback (most recent call last):
...
codegen.errors.SpecError: demo.toml: coordinates.units.z: not a coordinate (x, theta)
"""

from __future__ import annotations

import string
from collections.abc import Sequence
from typing import Any

from codegen.escape import printable_ascii
from codegen.spec.tree import TreeReader

__all__ = ["ANGLE_UNIT", "INPUT_UNIT", "LENGTH_UNIT", "MAX_UNIT_LENGTH", "UNIT_CHARACTERS",
           "default_units", "read_units", "velocity_units"]

MAX_UNIT_LENGTH = 16  #: characters in one unit string
#: what a unit may contain: ASCII letters and digits, space, a few signs, micro, ohm, ², ³
UNIT_CHARACTERS = frozenset(string.ascii_letters + string.digits + " */^·°%()-." + "µμΩ²³")
ANGLE_UNIT = "rad"  #: default unit of a coordinate listed in ``angles``
LENGTH_UNIT = "m"  #: default unit of any other coordinate
INPUT_UNIT = "N·m"  #: default unit of an input (a torque)

_KIND = {"coordinates": "coordinate", "inputs": "input"}


def default_units(coordinates: Sequence[str], angles: Sequence[str],
                  n_inputs: int) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The SI defaults: units of the coordinates and of the inputs.

    Parameters
    ----------
    coordinates : sequence of str
        The names of q.
    angles : sequence of str
        Which of them are angles.
    n_inputs : int
        The number of inputs τ.

    Returns
    -------
    tuple of (tuple of str, tuple of str)
        ``rad`` for an angle, ``m`` for another coordinate; ``N·m`` for every input.

    Examples
    --------
    >>> default_units(["x", "y", "theta"], ["theta"], 2)
    (('m', 'm', 'rad'), ('N·m', 'N·m'))
    """
    coords = tuple(ANGLE_UNIT if nm in angles else LENGTH_UNIT for nm in coordinates)
    return coords, (INPUT_UNIT,) * n_inputs


def _unit_problem(value: object) -> str | None:
    """Why ``value`` is no acceptable unit string (None when it is one)."""
    what = (f"expected a unit: a string of 1 to {MAX_UNIT_LENGTH} letters, digits, spaces "
            "or * / ^ · ° % ( ) - .")
    if not isinstance(value, str):
        return f"{what}, got {type(value).__name__}"
    if not value.strip() or len(value) > MAX_UNIT_LENGTH:
        return f"{what}, got {len(value)} characters" if value.strip() else f"{what}, got ''"
    bad = sorted({ch for ch in value if ch not in UNIT_CHARACTERS})
    if bad:
        shown = ", ".join(f"'{printable_ascii(c)}'" for c in bad)
        return f"{what}; not allowed: {shown}"
    return None


def read_units(rd: TreeReader, table: dict, section: str, names: Sequence[str],
               defaults: Sequence[str]) -> tuple[str, ...]:
    """``SECTION.units``: an inline table name → unit; undeclared names keep the default.

    Parameters
    ----------
    rd : TreeReader
        The reader of the spec (errors name its file).
    table : dict
        The section's table (``[coordinates]`` or ``[inputs]``).
    section : str
        ``"coordinates"`` or ``"inputs"``: the prefix of the keys in errors.
    names : sequence of str
        The names declared in the section, in order.
    defaults : sequence of str
        The unit of each name when the spec gives none.

    Returns
    -------
    tuple of str
        One unit per name, in the order of ``names``.

    Raises
    ------
    SpecError
        ``units`` not a table, a key that is not a declared name of the section, or a
        value that is not a short string of :data:`UNIT_CHARACTERS` (one line naming the
        file and the key).
    """
    val = table.get("units")
    if val is None:
        return tuple(defaults)
    if not isinstance(val, dict):
        raise rd.fail(f"{section}.units", "expected a table { name = \"unit\", ... }, got "
                      f"{type(val).__name__}")
    for key, unit in val.items():
        if key not in names:
            raise rd.fail(f"{section}.units.{key}",
                          f"not a{'n' if section == 'inputs' else ''} {_KIND[section]} "
                          f"({', '.join(names)})")
        problem = _unit_problem(unit)
        if problem:
            raise rd.fail(f"{section}.units.{key}", problem)
    return tuple(val.get(nm, d) for nm, d in zip(names, defaults, strict=True))


def velocity_units(S: Any, q: Sequence[Any], angles: Sequence[Any],
                   coordinate_units: Sequence[str]) -> list[str | None]:
    """The unit of each velocity v_i of q̇ = S(q) v (6), read off S: a row j whose entry
    S[j, i] is nonzero and dimensionless (a number, or a function of the angles only) gives
    ``unit(q_j)/s``; None where no such row exists or two such rows disagree (an S that
    carries a known constant, say a wheel radius, in every entry of the column).

    Examples
    --------
    >>> import sympy as sp
    >>> x, y, th = sp.symbols("x y theta")
    >>> S = sp.Matrix([[sp.cos(th), 0], [sp.sin(th), 0], [0, 1]])
    >>> velocity_units(S, [x, y, th], [th], ["m", "m", "rad"])
    ['m/s', 'rad/s']
    >>> R = sp.Symbol("R")
    >>> velocity_units(sp.Matrix([[R * sp.cos(th)], [R * sp.sin(th)], [0]]), [x, y, th],
    ...                [th], ["m", "m", "rad"])
    [None]
    """
    free_ok = set(angles)
    out: list[str | None] = []
    for i in range(S.shape[1]):
        found = {f"{coordinate_units[j]}/s" for j in range(len(q))
                 if S[j, i] != 0 and S[j, i].free_symbols <= free_ok}
        out.append(found.pop() if len(found) == 1 else None)
    return out
