"""``[limits]``: the bounds a planned motion keeps (issue 26), read into :class:`Limits`.

Keys (each a positive, finite number):

- a velocity name (``v1``, ``v2``, …, the columns of S): |v_i| ≤ bound;
- a coordinate that is neither a position nor a heading (a steering angle ``phi``, a
  joint): |q_i| ≤ bound;
- a heading other than the first (``theta1``, ``theta2``, … of a trailer system): the
  relative (hitch) angle to the heading before it, |θ_{i−1} − θ_i| ≤ bound;
- ``speed``: the speed |ṗ| of every point of ``[coordinates] position`` (default 1.0 m/s);
- ``lateral_acceleration``: the acceleration across the path of every such point,
  |ṗ × p̈| / |ṗ| (default μ g = 0.5 · 9.81 = 4.905 m/s², dry wheels on a floor).

The positions and the first heading are the pose itself: a rigid motion moves them, so no
bound on them is kept (refused). ``[controller] tau_limit`` stays the torque limit; these
bounds shape the planned motion only. Without the table every default applies.
"""

from __future__ import annotations

from codegen.spec.schema import (
    DEFAULT_LATERAL_ACCELERATION,
    DEFAULT_SPEED,
    Limits,
    Planar,
)
from codegen.spec.tree import TreeReader


def read_limits(rd: TreeReader, data: dict, q: tuple[str, ...], m: int,
                planar: Planar | None) -> Limits:
    """``[limits]`` of a spec tree: one-line SpecError ``file: limits.KEY: problem`` for an
    unknown key, a bound on a pose coordinate, or a value that is not positive and finite."""
    table = rd.table(data, "limits", required=False)
    sub = rd.sub("limits")
    positions = {s.name for pr in planar.positions for s in pr} if planar else set()
    headings = [s.name for s in planar.headings] if planar else []
    velocities = [f"v{i + 1}" for i in range(m)]
    coords: list[tuple[str, float]] = []
    relative: list[tuple[str, str, float]] = []
    vel: list[tuple[str, float]] = []
    known = ["speed", "lateral_acceleration", *velocities,
             *[c for c in q if c not in positions and c not in headings[:1]]]
    for key in table:
        if key not in known:
            why = ("a position or the first heading is the pose itself: not bounded"
                   if key in positions or key in headings[:1] else
                   f"unknown key (known: {', '.join(known)})")
            raise sub.fail(key, why)
        bound = sub.number(table, key, positive=True)
        if key in velocities:
            vel.append((key, bound))
        elif key in headings:
            relative.append((key, headings[headings.index(key) - 1], bound))
        elif key in q:
            coords.append((key, bound))
    return Limits(coordinates=tuple(coords), relative=tuple(relative), velocities=tuple(vel),
                  speed=sub.number(table, "speed", DEFAULT_SPEED, positive=True),
                  lateral_acceleration=sub.number(table, "lateral_acceleration",
                                                  DEFAULT_LATERAL_ACCELERATION, positive=True))


__all__ = ["DEFAULT_LATERAL_ACCELERATION", "DEFAULT_SPEED", "Limits", "read_limits"]
