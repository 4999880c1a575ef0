"""Goal poses: the controller runs in the frame of a goal pose given at run time.

A spec that declares its planar symmetry (``[coordinates] position``, ``headings``; see
:class:`~codegen.spec.schema.Planar`) gets three runtime parameters ``goal_<x>``,
``goal_<y>``, ``goal_<heading>`` (default 0). The law's program then sees q in the goal
frame, q' = g⁻¹ q: every position pair rotated by −α about the goal point and moved to
it, every heading minus α, the other coordinates unchanged. The chained origin Z = 0 is
then the goal: the spec's chained-origin pose q* moved by the goal's rigid motion.

That is only right when the plant is invariant under the motion, so the check is part of
the design: S(g q) = dg S(q) and M1, C1, G1, B1 unchanged (exact, in symbols for the goal),
and T1 vanishes at the frame's origin. With goal 0 the frame is q itself, bit for bit
(x·1 + y·0 = x in floating point), so the default outputs do not change.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen.errors import SpecError
from codegen.laws.design import Parameter
from codegen.model.derive import Derivation
from codegen.model.reduction import Check
from codegen.spec.names import Gain
from codegen.symbolic import zero_test

#: the check's name in the verification report
CHECK = "planar symmetry: the plant is invariant under goal frames"


@dataclass(frozen=True)
class GoalFrame:
    """The goal's runtime parameters and the q the law sees.

    - ``keys``: the coordinate names of a goal pose (first position pair, first heading);
    - ``parameters``: ``goal_<key>`` entries of p, default 0;
    - ``frame``: q' = g⁻¹ q in q and the goal symbols, one entry per coordinate;
    - ``world``: the target g q* in world coordinates, in the goal symbols;
    - ``unframe``: g q', the world q of a q' of the goal frame (the symbols of q standing
      for q'): the inverse of ``frame``.
    """

    keys: tuple[str, str, str]
    parameters: tuple[Parameter, ...]
    frame: tuple[sp.Expr, ...]
    world: tuple[sp.Expr, ...]
    checks: tuple[Check, ...]
    unframe: tuple[sp.Expr, ...] = ()


def goal_symbols(keys: tuple[str, ...]) -> tuple[sp.Symbol, ...]:
    """The gain symbols ``goal_<key>`` (their own namespace, like every gain)."""
    return tuple(Gain(f"goal_{k}", real=True) for k in keys)


def _motion(d: Derivation, a: sp.Expr, gx: sp.Expr, gy: sp.Expr) -> dict:
    """q ↦ g q: positions rotated by a and moved by (gx, gy), headings plus a."""
    pl = d.spec.planar
    assert pl is not None
    c, s = sp.cos(a), sp.sin(a)
    sub: dict = {}
    for x, y in pl.positions:
        sub[x] = c * x - s * y + gx
        sub[y] = s * x + c * y + gy
    sub.update({h: h + a for h in pl.headings})
    return sub


def _differential(d: Derivation, a: sp.Expr) -> sp.Matrix:
    """dg: the rotation on each position pair, the identity elsewhere."""
    pl = d.spec.planar
    assert pl is not None
    n = len(d.q)
    D = sp.eye(n)
    idx = {s: i for i, s in enumerate(d.q)}
    for x, y in pl.positions:
        i, j = idx[x], idx[y]
        D[i, i], D[i, j], D[j, i], D[j, j] = sp.cos(a), -sp.sin(a), sp.sin(a), sp.cos(a)
    return D


def invariance(d: Derivation) -> Check:
    """S(g q) = dg S(q); M1, C1, G1, B1 at g q equal their values at q (exact)."""
    a = sp.Symbol("_goal_a", real=True)
    gx, gy = sp.Symbol("_goal_x", real=True), sp.Symbol("_goal_y", real=True)
    sub = _motion(d, a, gx, gy)

    def moved(A: sp.Matrix) -> sp.Matrix:
        return A.xreplace(sub).applyfunc(lambda e: sp.expand_trig(e) if e.has(a) else e)

    D = _differential(d, a)
    hows = []
    for label, diff in (("S", moved(d.S) - D * d.S), ("M1", moved(d.M1) - d.M1),
                        ("C1", moved(d.C1) - d.C1), ("G1", moved(d.G1) - d.G1),
                        ("B1", moved(d.B1) - d.B1)):
        st = zero_test(diff)
        if not st.ok:
            return Check(CHECK, False, st.how, f"{label} changes under a planar motion: "
                         f"{st.offending}")
        hows.append(st.how)
    return Check(CHECK, True, hows[0] if len(set(hows)) == 1 else "; ".join(sorted(set(hows))),
                 "S, M1, C1, G1, B1")


def origin_positions(d: Derivation) -> dict[sp.Symbol, sp.Expr]:
    """The positions of the chained origin X = 0 with every heading and other coordinate 0.

    For the unicycle all 0; for a trailer system whose flat output is the last trailer's
    axle, the tractor stands the hitch lengths ahead. Raises SpecError when X = 0 has no
    such solution (linear in the positions, unique).
    """
    pl = d.spec.planar
    assert pl is not None
    pos = [s for pr in pl.positions for s in pr]
    rest = {s: 0 for s in d.q if s not in pos}
    eqs = [sp.expand(e.xreplace(rest)) for e in d.X]
    try:
        A, b = sp.linear_eq_to_matrix(eqs, pos)
    except (sp.PolynomialError, ValueError):
        A = None
    if A is None or A.rank() < len(pos):
        raise SpecError(d.spec.source, "coordinates.position", "the chained coordinates X "
                        "have no unique zero in the positions with every heading and other "
                        "coordinate 0: no goal pose can be the chained origin")
    sol = A.gauss_jordan_solve(b)[0] if A.rows != A.cols else A.LUsolve(b)
    if (A * sol - b).applyfunc(sp.expand) != sp.zeros(A.rows, 1):
        raise SpecError(d.spec.source, "coordinates.position", "X = 0 cannot hold with every "
                        "heading and other coordinate 0: no goal pose is the chained origin")
    return {s: sp.expand(sol[i])
            for i, s in enumerate(pos)}


def goal_frame(d: Derivation) -> GoalFrame | None:
    """The goal frame of ``d``'s spec, or None when it declares no planar symmetry.

    The goal (x_g, y_g, α) is the rigid motion g that turns by α and moves the origin of
    the plane to (x_g, y_g); the controller's target is g q*, with q* the chained origin
    (:func:`origin_positions`): for the unicycle the pose (x_g, y_g, α) itself, for a
    trailer system the pose whose last axle stands at (x_g, y_g). Goal 0 is q*, as without
    a goal. Raises SpecError (key ``coordinates.position``) when the plant is not invariant
    or no pose with the headings 0 is the chained origin.
    """
    spec = d.spec
    pl = spec.planar
    if pl is None:
        return None
    (x0, y0), h0 = pl.positions[0], pl.headings[0]
    keys = (x0.name, y0.name, h0.name)
    gx, gy, a = goal_symbols(keys)
    inv = invariance(d)
    if not inv.ok:
        raise SpecError(spec.source, "coordinates.position", f"declared planar symmetry does "
                        f"not hold: {inv.detail}")
    star = origin_positions(d)
    c, s = sp.cos(a), sp.sin(a)
    frame_of: dict[sp.Symbol, sp.Expr] = {h: h - a for h in pl.headings}
    world_of: dict[sp.Symbol, sp.Expr] = {h: a for h in pl.headings}
    for x, y in pl.positions:
        dx, dy = x - gx, y - gy
        frame_of[x] = c * dx + s * dy  # q' = g⁻¹ q: R(-α)(p - p_g)
        frame_of[y] = -s * dx + c * dy
        world_of[x] = gx + c * star[x] - s * star[y]  # g q*
        world_of[y] = gy + s * star[x] + c * star[y]
    frame = tuple(frame_of.get(q, q) for q in d.q)
    world = tuple(world_of.get(q, sp.Integer(0)) for q in d.q)
    moved = _motion(d, a, gx, gy)
    unframe = tuple(moved.get(q, q) for q in d.q)
    origin = d.X.xreplace({q: star.get(q, 0) for q in d.q})
    st = zero_test(origin)
    params = tuple(Parameter(g.name, g, 0.0) for g in (gx, gy, a))
    checks = (inv, Check("goal pose is the chained origin: X = 0 there", st.ok, st.how,
                         st.offending))
    return GoalFrame(keys=keys, parameters=params, frame=frame, world=world, checks=checks,
                     unframe=unframe)


__all__ = ["CHECK", "GoalFrame", "goal_frame", "goal_symbols", "invariance",
           "origin_positions"]
