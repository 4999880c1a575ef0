"""The package functions the planner needs (issue 26): T1, its Jacobian, v = T2 u, the
domain values and one Newton step of T1⁻¹, all in the goal frame held in p.

Everything is evaluated at q' = g⁻¹ q, the q the law sees (:mod:`codegen.laws.goal`);
without planar symmetry q' = q. The shipped planner (``_planner.py``) only calls them.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import sympy as sp

from codegen.laws.design import LawDesign
from codegen.numeric.translate import frame_q, translator

#: Newton steps of ``X_newton_path``: from the previous sample of a plan (the planner
#: checks the residual and refines a sample that needs more)
PATH_STEPS = 6


def plan_functions(des: LawDesign, q: ca.SX, P: ca.SX, prefix: str,
                   function: Callable[..., ca.Function]) -> dict[str, ca.Function]:
    """``X`` (q, p) → X = T1(q') (eq. 8); ``X_jacobian`` → dX/dq; ``v_of_u`` (q, u, p) → v =
    T2(q') u (the inverse of ``u``); ``domain`` (q, p) → the values of the transform's domain
    set (each ≠ 0 on it, metadata "domain"); ``X_newton`` (q, x, p) → one Newton step
    q − (dX/dq)⁻¹ (X(q) − x) and the residual ‖X(q) − x‖∞ before it; ``X_newton_path``
    (q, x, p) → PATH_STEPS such steps (the planner's continuation per sample); ``plan_rates``
    (q, u, du, p) → v, v̇, q̇ = S v and q̈ along a motion with chained inputs u, u̇."""
    d = des.derivation
    make = function  # codegen.numeric.functions._function (CSE'd, named ports)
    n, m = len(d.q), len(d.v)
    tr = translator(des, frame_q(des, q, P), ca.SX.sym("_v", m), P)
    X = tr.matrix(d.X)
    J = ca.jacobian(X, q)
    u, du, x = ca.SX.sym("u", m), ca.SX.sym("du", m), ca.SX.sym("x", n)
    v = ca.mtimes(tr.matrix(d.T2), u)
    dom = ca.vertcat(*[tr(e) for e in d.domain]) if d.domain else ca.SX(0, 1)
    r = X - x
    step = q - ca.solve(J, r)
    res = ca.mmax(ca.fabs(r))
    fstep = ca.Function("step", [q, x, P], [step])
    qk = q
    for _ in range(PATH_STEPS):  # unrolled: one call per sample of a planned segment
        qk = fstep(qk, x, P)
    # q̇ = S(q) v in world coordinates (S(g q) = dg S(q): the same v in every frame)
    trw = translator(des, q, ca.SX.sym("_v", m), P)
    qdot = ca.mtimes(trw.matrix(d.S), v)
    dv = ca.mtimes(ca.jacobian(v, q), qdot) + ca.mtimes(ca.jacobian(v, u), du)
    qddot = ca.mtimes(ca.jacobian(qdot, q), qdot) + ca.mtimes(ca.jacobian(qdot, u), du)
    return {
        "X": make(f"{prefix}_X", [q, P], [X], ["q", "p"], ["X"]),
        "X_jacobian": make(f"{prefix}_X_jacobian", [q, P], [J], ["q", "p"], ["dXdq"]),
        "v_of_u": make(f"{prefix}_v_of_u", [q, u, P], [v], ["q", "u", "p"], ["v"]),
        "domain": make(f"{prefix}_domain", [q, P], [dom], ["q", "p"], ["domain"]),
        "X_newton": make(f"{prefix}_X_newton", [q, x, P], [step, res], ["q", "x", "p"],
                         ["q_next", "residual"]),
        "X_newton_path": make(f"{prefix}_X_newton_path", [q, x, P], [qk], ["q", "x", "p"],
                              ["q_next"]),
        "plan_rates": make(f"{prefix}_plan_rates", [q, u, du, P], [v, dv, qdot, qddot],
                           ["q", "u", "du", "p"], ["v", "dv", "qdot", "qddot"]),
    }


def domain_at_origin(des: LawDesign) -> list[float]:
    """|domain value| at the chained origin q* with the goal 0 (the planner's margin is a
    fraction of it); 1.0 where it does not evaluate to a finite number."""
    d = des.derivation
    goal = des.goal
    # q* (goal 0): q → g q* first, then every parameter (the goal's too) → its default
    at = {s: sp.Integer(0) for s in d.q} if goal is None else dict(
        zip(d.q, goal.world, strict=True))
    defaults = {par.symbol: par.default for par in des.parameters}
    out = []
    for e in d.domain:
        try:
            val = abs(complex(sp.sympify(e).xreplace(at).xreplace(defaults).evalf()))
        except (TypeError, ValueError):
            val = float("nan")
        out.append(val if val == val and 0 < val < float("inf") else 1.0)
    return out


__all__ = ["domain_at_origin", "plan_functions"]
