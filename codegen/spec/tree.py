"""Typed access to a parsed TOML tree, with errors that name the file and the dotted key.

The section readers of :mod:`codegen.spec.reader` ask a :class:`TreeReader` for a table, a
list of names, a number, a vector or a matrix; anything of the wrong type, shape or sign is
a :class:`~codegen.errors.SpecError` ``file: section.key: problem`` on one line.
"""

from __future__ import annotations

import math

from codegen.errors import SpecError
from codegen.escape import printable_ascii

__all__ = ["TreeReader", "diag_or_matrix", "finite_float", "lookup"]


class TreeReader:
    """Typed access to the TOML tree with errors that name the file and the key."""

    def __init__(self, source: str, prefix: str = ""):
        self.source = source
        self.prefix = prefix

    def sub(self, table: str) -> TreeReader:
        """A reader for a sub-table: its keys are reported with the table's dotted path."""
        return TreeReader(self.source, f"{self.prefix}{table}.")

    def fail(self, key: str, problem: str) -> SpecError:
        """The error for ``key`` (relative to this reader's table); the caller raises it."""
        # a TOML key may hold any text: shown escaped so the error stays one line
        return SpecError(self.source, printable_ascii(f"{self.prefix}{key}"), problem)

    def table(self, data: dict, key: str, *, required: bool = True) -> dict:
        """The sub-table at ``key`` (``{}`` when absent and not required)."""
        val = lookup(data, key)
        if val is None:
            if required:
                raise self.fail(key, "missing table")
            return {}
        if not isinstance(val, dict):
            raise self.fail(key, f"expected a table, got {type(val).__name__}")
        return val

    def names(self, data: dict, key: str, *, required: bool = True) -> list[str]:
        """A list of strings (not yet checked as identifiers)."""
        val = lookup(data, key)
        if val is None:
            if required:
                raise self.fail(key, "missing key (a list of names)")
            return []
        if not isinstance(val, list) or not all(isinstance(v, str) for v in val):
            raise self.fail(key, "expected a list of names (strings)")
        return val

    def number(self, data: dict, key: str, default: float | None = None, *,
               positive: bool = False, nonneg: bool = False) -> float:
        """A finite float; ``default`` when absent (required when ``default`` is None)."""
        val = lookup(data, key)
        if val is None:
            if default is None:
                raise self.fail(key, "missing number")
            return default
        if isinstance(val, bool) or not isinstance(val, int | float):
            raise self.fail(key, f"expected a number, got {type(val).__name__}")
        val = finite_float(val)
        if val is None:
            raise self.fail(key, "not a finite number (or too large for a float)")
        if positive and val <= 0:
            raise self.fail(key, f"must be positive, got {val}")
        if nonneg and val < 0:
            raise self.fail(key, f"must be non-negative, got {val}")
        return float(val)

    def vector(self, data: dict, key: str, length: int | None, *, required: bool = True,
               positive: bool = False) -> tuple[float, ...] | None:
        """A list of finite floats of ``length`` entries (any length when None)."""
        val = lookup(data, key)
        if val is None:
            if required:
                raise self.fail(key, "missing list of numbers")
            return None
        if not isinstance(val, list):
            raise self.fail(key, "expected a list of numbers")
        out = []
        for i, x in enumerate(val):
            out.append(self._num(x, f"{key}[{i}]", positive))
        if length is not None and len(out) != length:
            raise self.fail(key, f"expected {length} numbers, got {len(out)}")
        return tuple(out)

    def _num(self, x: object, key: str, positive: bool) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise self.fail(key, f"expected a number, got {type(x).__name__}")
        x = finite_float(x)
        if x is None:
            raise self.fail(key, "not a finite number (or too large for a float)")
        if positive and x <= 0:
            raise self.fail(key, f"must be positive, got {x}")
        return float(x)

    def matrix(self, data: dict, key: str, shape: tuple[int, int]) -> tuple[tuple[float, ...], ...]:
        """A ``shape`` matrix of finite floats, given as a list of rows."""
        val = lookup(data, key)
        if val is None:
            raise self.fail(key, "missing matrix")
        if not isinstance(val, list) or not all(isinstance(r, list) for r in val):
            raise self.fail(key, "expected a list of rows of numbers")
        rows = tuple(tuple(self._num(x, f"{key}[{i}][{j}]", False) for j, x in enumerate(r))
                     for i, r in enumerate(val))
        if len(rows) != shape[0] or any(len(r) != shape[1] for r in rows):
            got = f"{len(rows)}x{len(rows[0]) if rows else 0}"
            raise self.fail(key, f"expected a {shape[0]}x{shape[1]} matrix, got {got}")
        return rows


def finite_float(val: int | float) -> float | None:
    """``val`` as a finite float, or None (inf, nan, or a TOML integer of 400 digits)."""
    try:
        out = float(val)
    except OverflowError:
        return None
    return out if math.isfinite(out) else None


def lookup(data: dict, dotted: str) -> object:
    """The value at a dotted key (``"coordinates.q"``), or None when any part is missing."""
    cur: object = data
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return None
        cur = cur[part]
    return cur


def diag_or_matrix(rd: TreeReader, data: dict, key: str,
                   size: int) -> tuple[tuple[float, ...], ...]:
    """Accept a matrix, a list (diagonal) or a number (times identity)."""
    val = lookup(data, key)
    if isinstance(val, int | float) and not isinstance(val, bool):
        x = rd.number(data, key)
        return tuple(tuple(x if i == j else 0.0 for j in range(size)) for i in range(size))
    if isinstance(val, list) and val and not isinstance(val[0], list):
        d = rd.vector(data, key, size)
        assert d is not None
        return tuple(tuple(d[i] if i == j else 0.0 for j in range(size)) for i in range(size))
    return rd.matrix(data, key, (size, size))
