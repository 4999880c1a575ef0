"""The tracking law ``tracking``: a reference (X_r, w_r, ẇ_r) given at run time is tracked
by a chained-form feedback, handed over to the spec's own kinematic law when the
reference comes to rest (:mod:`codegen.laws.tracking.law`).

Every package of a spec with planar symmetry holds it as its second fused step
``step_ref`` (same p as ``step``: the ``track_*`` entries are shared,
:mod:`codegen.laws.tracking.gains`). This module imports only the registry, so the shared
entries of p can import the gains without the symbolic stages.
"""

from __future__ import annotations

from typing import Any

from codegen.laws.registry import LawPlugin


def design(d: Any, options: Any = None) -> Any:
    """The tracking law's :class:`~codegen.laws.design.LawDesign` for the derivation ``d``."""
    from codegen.laws.tracking.law import design as _design

    return _design(d, options)


#: the registry entry (entry point ``tracking`` of ``nhcodegen.laws``)
PLUGIN = LawPlugin(name="tracking", design=design,
                   gains=("track_k1", "track_a", "track_eps"),
                   summary="tracking of a chained-form reference, handed over to the "
                           "spec's kinematic law at rest")

__all__ = ["PLUGIN", "design"]
