"""The one table of bad parameter sets (issue 25 §3) that runs through all five enforcers
of the rule book: the spec reader and ``verify`` (tests/test_rule_book.py), ``Controller.p``,
the C library and the controller FMU (tests/test_c_refusals.py). Each row is refused by
each with the same rule id (the declarations of ``codegen/rules.py``).

The rows are for the unicycle with ``tau_limit = [5.0, 5.0]`` (:func:`limited_text`).
"""

from __future__ import annotations

import re
from typing import NamedTuple

from codegen.spec.reader import MODELS_DIR

NAN, INF = float("nan"), float("inf")


class Bad(NamedTuple):
    """A bad parameter set: ``p`` the entries of p changed, ``toml`` the same values as
    ``[controller]`` keys of a spec (None: no spec spelling, e.g. a known constant or a
    goal), ``rule`` the id every enforcer reports, ``key`` the entry (or family) the
    runtime messages name, ``toml_key`` the key the spec reader names."""

    p: dict[str, float]
    toml: dict[str, object] | None
    rule: str
    key: str
    toml_key: str = ""


BAD = [
    Bad({"c": NAN}, {"c": NAN}, "c.finite", "c", "c"),
    Bad({"tau_limit1": NAN}, {"tau_limit": [NAN, 5.0]}, "tau_limit.finite", "tau_limit1",
        "tau_limit[0]"),
    Bad({"k_u1": INF}, {"k_u": [INF, 1.0]}, "k_u.finite", "k_u1", "k_u[0]"),
    Bad({"tau_limit1": -0.01}, {"tau_limit": [-0.01, 5.0]}, "tau_limit.positive",
        "tau_limit1", "tau_limit[0]"),
    Bad({"c": 0.1}, {"c": 0.1}, "c.gt_tau_max", "c", "c"),
    Bad({"c": -1.0}, {"c": -1.0}, "c.positive", "c", "c"),
    Bad({"k_u2": -1.0}, {"k_u": [0.2, -1.0]}, "k_u.positive", "k_u2", "k_u[1]"),
    Bad({"rho_1_1": -0.5}, {"rho": [[-0.5]]}, "rho.positive", "rho_1_1", "rho[0][0]"),
    Bad({"Gamma_2": -10.0}, {"Gamma": [10.0, -10.0]}, "Gamma.posdef", "Gamma", "Gamma"),
    Bad({"phi": -0.05}, {"phi": -0.05}, "phi.positive", "phi", "phi"),
    # eigenvalues 4 and -2 although every entry is positive
    Bad({"Lambda_1_2": 3.0, "Lambda_2_1": 3.0}, {"Lambda": [[1.0, 3.0], [3.0, 1.0]]},
        "Lambda.hurwitz", "Lambda", "Lambda"),
    Bad({"sigma": -1.0}, {"sigma": -1.0}, "sigma.nonnegative", "sigma", "sigma"),
    Bad({"sliding_scale": -1.0}, None, "sliding_scale.nonnegative", "sliding_scale"),
    Bad({"R": INF}, None, "R.finite", "R"),
    Bad({"goal_x": NAN}, None, "goal.finite", "goal_x"),
]
#: accepted by all: eigenvalues 1 ± 5i; a known constant has no rule but finiteness
GOOD = [({"Lambda_1_2": 5.0, "Lambda_2_1": -5.0}, {"Lambda": [[1.0, 5.0], [-5.0, 1.0]]}),
        ({"R": -1.0}, None), ({"c": 0.1501}, {"c": 0.1501})]


def limited_text() -> str:
    """The unicycle's spec with ``tau_limit = [5.0, 5.0]`` (entries tau_limit1, tau_limit2
    of p), still named unicycle."""
    text = (MODELS_DIR / "unicycle.toml").read_text()
    text, n = re.subn(r"(?m)^tau_max = 0\.15$", "tau_max = 0.15\ntau_limit = [5.0, 5.0]", text)
    assert n == 1
    return text
