"""What every law gets for free: the goal frame and the τ limits, appended to its p.

A law's design lists its own runtime parameters and checks; :func:`with_shared` appends
the entries of p that belong to no one law, in a fixed order (the law's entries keep
their indices): ``tau_limit<i>`` from ``[controller] tau_limit`` (τ clipped with
anti-windup, :attr:`~codegen.laws.design.LawDesign.tau_limit`), then the goal pose
``goal_<key>`` of a spec with planar symmetry (:mod:`codegen.laws.goal`), whose checks
join the law's, and for such a spec the tracking law's ``track_k1``, ``track_a``,
``track_eps`` (:mod:`codegen.laws.tracking.gains`). It also refuses a p with two entries of one name (a known constant that
takes the name of a plug-in law's gain).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen.errors import SpecError
from codegen.laws.design import Parameter
from codegen.laws.goal import GoalFrame, goal_frame
from codegen.laws.tracking.gains import track_parameters
from codegen.model.derive import Derivation
from codegen.model.reduction import Check
from codegen.spec.names import Gain


@dataclass(frozen=True)
class Shared:
    """A law's p and checks with the shared entries appended, and what they are."""

    parameters: tuple[Parameter, ...]
    checks: tuple[Check, ...]
    goal: GoalFrame | None
    tau_limit: tuple[sp.Symbol, ...]


def tau_limits(d: Derivation) -> tuple[Parameter, ...]:
    """The entries ``tau_limit<i>`` of p from ``[controller] tau_limit`` (none without)."""
    return tuple(Parameter(f"tau_limit{i + 1}", Gain(f"tau_limit{i + 1}", positive=True), v)
                 for i, v in enumerate(d.spec.controller.tau_limit))


def with_shared(d: Derivation, params: tuple[Parameter, ...], checks: tuple[Check, ...],
                law: str | None = None) -> Shared:
    """``params`` + τ limits + goal parameters, ``checks`` + the goal frame's checks, for
    the law named ``law`` (None: the spec's; named in the error of a duplicate entry)."""
    goal = goal_frame(d)
    limits = tau_limits(d)
    params += limits  # appended: the indices of the law's entries of p stay
    if goal is not None:
        params += goal.parameters
        checks += goal.checks
        # the tracking law's gains (codegen.laws.tracking), last: the package's step and
        # step_ref take one p, and every earlier index stays
        params += track_parameters()
    seen: set[str] = set()
    for par in params:
        if par.name in seen:
            raise SpecError(d.spec.source, "controller.law", f"the runtime parameters p "
                            f"have two entries {par.name!r} (a known constant named like a "
                            f"gain of the law {law or d.spec.controller.law!r}); rename it")
        seen.add(par.name)
    return Shared(parameters=params, checks=checks, goal=goal,
                  tau_limit=tuple(par.symbol for par in limits))


__all__ = ["Shared", "tau_limits", "with_shared"]
