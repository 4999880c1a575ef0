"""Control laws: each builds a :class:`LawDesign` from a model derivation.

The registry is keyed by the law's kind; ``design_law`` picks the spec's (today every spec
uses the paper's law, ``"paper"``). To add a law, write a module with a function
``design(d: Derivation) -> LawDesign`` and register it in ``LAWS``.
"""

from __future__ import annotations

from collections.abc import Callable

from codegen.laws import paper
from codegen.laws.design import ControllerState, LawDesign, Let, Parameter
from codegen.model.derive import Derivation

#: law kind → its design function
LAWS: dict[str, Callable[[Derivation], LawDesign]] = {"paper": paper.design}


def design_law(d: Derivation, kind: str = "paper") -> LawDesign:
    """The control law ``kind`` for the derivation ``d``."""
    try:
        build = LAWS[kind]
    except KeyError:
        raise ValueError(f"unknown control law {kind!r}; known: {', '.join(sorted(LAWS))}"
                         ) from None
    return build(d)


__all__ = ["LAWS", "ControllerState", "LawDesign", "Let", "Parameter", "design_law"]
