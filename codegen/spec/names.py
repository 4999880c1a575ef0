"""The one identifier check for every name a spec declares, and the gains' own namespace.

Coordinates, inputs, known and unknown parameters and the model name all pass
:func:`name_problem`. A name is short printable ASCII, cannot be written differently in
Unicode (so ``R`` and fullwidth ``Ｒ`` cannot both exist), is no Python keyword (it could not
appear in an expression) and none of the internal symbols of the derivation (``t``, ``z1``,
``u1``, ``v1``, ``e_w1``, ``x_dot``, …).

The gains of the law (``c``, ``k_u1``, ``rho_1_1``, ``Lambda_1_1``, ``Gamma_1``, ``phi``, …) are
:class:`Gain` symbols: a class of their own, so a spec symbol of the same name (the car's
steering angle ``phi``) is never the same sympy symbol. Only a *known* constant may not take
a gain's name, since both are entries of the runtime parameter vector ``p``, by name.

Examples
--------
>>> name_problem("m0") is None
True
>>> name_problem("k_u1", kind="known")
"'k_u1' is also a gain of the control law in the runtime parameters p; rename it"
>>> import sympy as sp
>>> Gain("phi", positive=True) == sp.Symbol("phi", positive=True)
False
"""

from __future__ import annotations

import keyword
import re
import unicodedata

import sympy as sp

from codegen.spec.grammar import CONSTANTS, FUNCTIONS

#: longest accepted name; model names also become file, module and C identifier prefixes
MAX_NAME_LENGTH = 64

_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
#: symbols the derivation creates (t, Z, u, v, xi, ξ̇, e_w, θ̂, τ_d)
_INTERNAL = set(FUNCTIONS) | set(CONSTANTS) | {"t", "E", "I", "oo", "nan", "zoo", "S", "N"}
_INTERNAL_PATTERN = re.compile(
    r"^(v|u|z|xi|xidot|e_w|theta_hat|tau_d)\d+$|^_|_dot$")
#: runtime parameter names of the law's gains (codegen.laws), in p beside the known constants
GAIN_NAMES = {"c", "phi", "sigma", "sliding_scale", "adapt_scale"}
_GAIN_PATTERN = re.compile(
    r"^(k_u\d+|rho_\d+_\d+|Lambda_\d+_\d+|Gamma_\d+(_\d+)?|heat_(a|b|beta)\d+|tau_limit\d+"
    r"|goal_\w+|hom_\w+)$")


class Gain(sp.Symbol):
    """A gain of the control law (23)-(33): equal only to gains, never to a spec symbol."""


def is_gain_name(name: str) -> bool:
    """Whether ``name`` is (or could be) the runtime parameter name of a gain."""
    return name in GAIN_NAMES or bool(_GAIN_PATTERN.match(name))


def name_problem(name: object, *, kind: str = "name") -> str | None:
    """Why ``name`` cannot be a spec name (None when it can).

    ``kind`` is ``"model"`` for the model name, ``"known"`` for a known constant (a runtime
    parameter beside the gains), ``"name"`` for any other declared name.
    """
    if not isinstance(name, str):
        return f"expected a name (a string), got {type(name).__name__}"
    shown = ascii(name) if len(name) <= MAX_NAME_LENGTH else ascii(name[:20]) + "..."
    if len(name) > MAX_NAME_LENGTH:
        return f"{shown} is longer than {MAX_NAME_LENGTH} characters"
    if not name.isascii():
        folded = unicodedata.normalize("NFKC", name)
        hint = (f" (it reads as {folded!r} after Unicode NFKC normalisation)"
                if folded != name and folded.isascii() else "")
        return f"{shown} is not an ASCII identifier{hint}"
    if not _IDENT.fullmatch(name):
        return f"{shown} is not a valid name (a letter, then letters, digits, _)"
    if keyword.iskeyword(name) or keyword.issoftkeyword(name) or name in ("True", "False"):
        return f"{shown} is a Python keyword"
    if kind == "model":
        if name.lower().startswith("casadi"):
            return f"{shown} starts with 'casadi', the prefix of CasADi's own C symbols"
        return None
    if kind == "known" and is_gain_name(name):
        return f"{shown} is also a gain of the control law in the runtime parameters p; rename it"
    if name in _INTERNAL or _INTERNAL_PATTERN.search(name):
        return f"{shown} is reserved by the generator"
    return None
