"""The CLI's closed loops with a plan or a reference (issue 26): ``simulate NAME --goal
x=2,y=-1,theta=0.5 --plan``, ``--track circle:r=2,v=0.5``, ``--track figure8:a=2,v=0.5``,
``--track FILE.csv``; ``--q0`` (the start pose by coordinate name).

Every argument is checked here before any work (generation, simulation): one line naming
the flag, the entry and the problem (:class:`~codegen.errors.SpecError`, exit 2). The
references themselves are the generated package's (``circle``, ``figure8``, ``from_csv``
of its ``_reference.py``: their interpolation and their refusals are that module's).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from codegen.errors import SpecError

#: the built-in references of ``--track KIND:KEY=VALUE,...`` and the keys each needs
BUILT_IN = {"circle": ("r", "v"), "figure8": ("a", "v")}
#: the largest |value| of a ``--track`` or ``--q0`` entry (the loop's blow-up is 1e8)
VALUE_MAX = 1e6
#: the steady tracking error of a reference run: the largest position error over the last
#: STEADY_WINDOW s of the run (the last half of a shorter run)
STEADY_WINDOW = 10.0


@dataclass(frozen=True)
class Track:
    """A parsed ``--track``: a built-in ``kind`` with its keyword values, or a CSV file."""

    kind: str
    values: dict[str, float] = field(default_factory=dict)
    path: Path | None = None


def _number(flag: str, key: str, text: str) -> float:
    """A finite number of at most VALUE_MAX in magnitude."""
    try:
        val = float(text)
    except ValueError:
        raise SpecError(flag, key, f"{text!r} is not a number") from None
    if not math.isfinite(val):
        raise SpecError(flag, key, f"{text!r} is not a finite number")
    if abs(val) > VALUE_MAX:
        raise SpecError(flag, key, f"{text!r} is too large: at most {VALUE_MAX:g} in magnitude")
    return val


def parse_assignments(flag: str, text: str, example: str) -> dict[str, float]:
    """``a=1,b=2`` → {"a": 1.0, "b": 2.0}: each key once, each value a finite number."""
    out: dict[str, float] = {}
    for item in text.split(","):
        key, eq, val = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise SpecError(flag, item, f"expected NAME=VALUE[,NAME=VALUE...], e.g. {example}")
        if key in out:
            raise SpecError(flag, key, "given twice")
        out[key] = _number(flag, key, val.strip())
    return out


def parse_track(text: str | None) -> Track | None:
    """``circle:r=2,v=0.5``, ``figure8:a=2,v=0.5`` (each key of :data:`BUILT_IN` once, r, a
    and v > 0) or a readable ``FILE.csv``; None without ``--track``."""
    if text is None:
        return None
    kind, colon, rest = text.partition(":")
    if kind in BUILT_IN:
        keys = BUILT_IN[kind]
        example = f"{kind}:{keys[0]}=2,v=0.5"
        if not colon or not rest.strip():
            raise SpecError("--track", kind, f"needs {' and '.join(keys)}, e.g. {example}")
        values = parse_assignments("--track", rest, example)
        for key, val in values.items():
            if key not in keys:
                raise SpecError("--track", key, f"not a key of {kind}; keys: {', '.join(keys)}")
            if val <= 0:
                raise SpecError("--track", key, f"must be positive, got {val:g}")
        missing = [k for k in keys if k not in values]
        if missing:
            raise SpecError("--track", kind, f"needs {' and '.join(missing)}, e.g. {example}")
        return Track(kind, values)
    path = Path(text)
    if path.suffix != ".csv":
        raise SpecError("--track", text, "expected circle:r=R,v=V, figure8:a=A,v=V or a file "
                        "FILE.csv (columns t and the coordinates)")
    if not path.is_file():
        raise SpecError("--track", text, "no such file")
    if not os.access(path, os.R_OK):
        raise SpecError("--track", text, "cannot be read")
    return Track("csv", path=path)


def parse_q0(text: str | None) -> dict[str, float] | None:
    """``--q0 x=0,y=0,theta=0`` → the start by coordinate name (checked against the package
    later: :func:`q0_vector`)."""
    if text is None:
        return None
    return parse_assignments("--q0", text, "x=0,y=0,theta=0")


def q0_vector(q0: dict[str, float] | None, pkg: Any) -> np.ndarray | None:
    """The start q of ``--q0`` (a coordinate not named is 0), each name a coordinate."""
    if q0 is None:
        return None
    names = list(pkg.metadata["coordinates"])
    for key in q0:
        if key not in names:
            raise SpecError("--q0", key, f"not a coordinate of {pkg.metadata['name']}; "
                            f"coordinates: {', '.join(names)}")
    return np.array([q0.get(nm, 0.0) for nm in names])


def check_combination(goal: dict | None, plan: bool, track: Track | None) -> None:
    """``--plan`` needs ``--goal``; ``--track`` goes without both."""
    if plan and goal is None:
        raise SpecError("--plan", "", "needs --goal (the pose to plan to)")
    if track is not None and goal is not None:
        raise SpecError("--track", track.kind, "a reference run has no --goal (it ends where "
                        "the reference does); give one or the other")


def make_reference(track: Track, pkg: Any) -> Any:
    """The package's reference object for ``track`` (its ``circle``, ``figure8`` or
    ``from_csv``); a package without them, or a refusal of theirs, is one line."""
    name = pkg.metadata["name"]
    fn = getattr(pkg, "from_csv" if track.kind == "csv" else track.kind, None)
    if pkg.metadata.get("goal") is None:
        raise SpecError("--track", name, "the spec declares no planar symmetry ([coordinates] "
                        "position and headings): no references")
    if fn is None:
        raise SpecError("--track", name, "this package has no built-in references "
                        "(circle, figure8, from_csv); regenerate it")
    try:
        return fn(str(track.path)) if track.path is not None else fn(**track.values)
    except ValueError as exc:  # the package's message names the file or the reference
        raise SpecError("--track", "", str(exc)) from None


def steady_error(res: dict) -> float:
    """The largest position error over the last :data:`STEADY_WINDOW` s (the last half of
    a shorter run)."""
    t = np.asarray(res["t"])
    start = t[-1] - min(STEADY_WINDOW, t[-1] / 2)
    return float(np.max(np.asarray(res["position_error"])[t >= start]))


def tracking_summary(res: dict, pkg: Any, goal: dict | None) -> str:
    """The summary line of a run with a plan (the final ‖q − goal_q‖) or a reference (the
    steady tracking error), with max |τ|."""
    tau = float(np.abs(np.asarray(res["tau"])).max())
    ref = res.get("plan")
    if goal is not None and ref is not None:
        err = float(np.linalg.norm(np.asarray(res["q"])[-1] - pkg.goal_q(goal)))
        segs = len(getattr(ref, "segments", ()))
        return (f"plan: {segs} segment(s), duration {float(ref.duration):.4g} s; final "
                f"|q - goal_q| = {err:.4g} at t = {res['t'][-1]:.4g} s; max |tau| = {tau:.4g}")
    t = np.asarray(res["t"])
    window = min(STEADY_WINDOW, float(t[-1]) / 2)
    return (f"tracking: steady error of the position point (max over the last {window:.4g} "
            f"s) = {steady_error(res):.4g}; max |tau| = {tau:.4g}")


__all__ = ["BUILT_IN", "Track", "check_combination", "make_reference", "parse_q0",
           "parse_track", "q0_vector", "steady_error", "tracking_summary"]
