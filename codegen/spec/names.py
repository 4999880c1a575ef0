"""The one identifier check for every name a spec declares, and the gains' own namespace.

Coordinates, inputs, known and unknown parameters and the model name all pass
:func:`name_problem`. A name is short printable ASCII, cannot be written differently in
Unicode (so ``R`` and fullwidth ``Ｒ`` cannot both exist), is no Python keyword (it could not
appear in an expression) and none of the internal symbols of the derivation (``t``, ``z1``,
``u1``, ``v1``, ``e_w1``, ``x_dot``, …).

Structured names (one scheme for every output): a saved run's columns are ``t``, ``V`` and
``BLOCK.COMPONENT`` (``q.x``, ``theta_hat.m0``); an FMU's variables are the coordinates
and inputs by their names (``x``, ``tau1``), the velocities ``v1``, … and
``BLOCK.NAME`` (``p.c``, ``state.m0_hat``, ``d.v1``, ``theta_true.m0``). BLOCK is one of
:data:`BLOCK_NAMES`, fixed by the generator; a component is a name without a dot. So two
full names can only be equal when block and component are: a coordinate or an input (the
names that stand alone) may not be a block name (kind ``"bare"``), and the components of
one block are distinct (:func:`structured_names`). Parameters are always components
(``p.d``, ``theta_true.d``), so a parameter ``d`` is fine.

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
>>> name_problem("state", kind="bare")
"'state' is a block name of the structured names BLOCK.NAME of saved runs and FMUs; rename it"
>>> structured_names({"t": None, "q": ["x", "theta"], "theta_hat": ["m0"]})
['t', 'q.x', 'q.theta', 'theta_hat.m0']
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
    r"|goal_\w+|hom_\w+|track_\w+)$")


#: blocks of a saved run (``simulate --out``): ``t`` and ``V`` stand alone, the others
#: have a column ``BLOCK.COMPONENT`` per component (codegen.tools.simulate.RESULT_KEYS)
RESULT_BLOCKS = ("t", "q", "v", "Z", "u", "tau", "theta_hat", "e_w", "V")
#: ... and those of a run with a plan or a reference (codegen.tools.simulate.TRACKING_KEYS)
TRACKING_BLOCKS = ("q_ref", "q_error", "position_error")
#: blocks of the FMUs' variables: runtime parameters ``p.NAME``, controller states
#: ``state.NAME``, the plant's disturbance ``d.NAME`` and true parameters ``theta_true.NAME``,
#: the controller's reference inputs ``x_ref.x1``, ``u_ref.u1``, ``du_ref.du1`` (issue 26)
FMU_BLOCKS = ("p", "state", "d", "theta_true", "x_ref", "u_ref", "du_ref")
#: the controller FMU's inputs of their own (no block): its switch of the reference
FMU_SWITCHES = ("use_reference",)
#: every block name of a structured name: no coordinate or input may take one
BLOCK_NAMES = frozenset(RESULT_BLOCKS + TRACKING_BLOCKS + FMU_BLOCKS)


def structured_names(blocks: dict[str, list[str] | None]) -> list[str]:
    """The full names of ``blocks`` (block → its components, None: the block stands
    alone), in order: ``BLOCK`` or ``BLOCK.COMPONENT``. Raises ValueError when a block is
    not in :data:`BLOCK_NAMES`, a component is not a name without a dot, or two full
    names are equal."""
    out: list[str] = []
    for block, parts in blocks.items():
        if block not in BLOCK_NAMES:
            raise ValueError(f"{block!r} is not a block of the structured names")
        if parts is None:
            out.append(block)
            continue
        for part in parts:
            if not isinstance(part, str) or not _IDENT.fullmatch(part):
                raise ValueError(f"component {part!r} of block {block!r} is not a name")
        out += [f"{block}.{part}" for part in parts]
    seen: set[str] = set()
    for full in out:
        if full in seen:
            raise ValueError(f"two components are named {full!r}")
        seen.add(full)
    return out


class Gain(sp.Symbol):
    """A gain of the control law (23)-(33): equal only to gains, never to a spec symbol."""


def is_gain_name(name: str) -> bool:
    """Whether ``name`` is (or could be) the runtime parameter name of a gain."""
    return name in GAIN_NAMES or bool(_GAIN_PATTERN.match(name))


def name_problem(name: object, *, kind: str = "name") -> str | None:
    """Why ``name`` cannot be a spec name (None when it can).

    ``kind`` is ``"model"`` for the model name, ``"known"`` for a known constant (a runtime
    parameter beside the gains), ``"bare"`` for a coordinate or an input (names that stand
    alone beside the structured names ``BLOCK.NAME``, so not a block name), ``"name"`` for
    any other declared name.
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
    if kind == "bare" and name in BLOCK_NAMES:
        return (f"{shown} is a block name of the structured names BLOCK.NAME of saved runs "
                "and FMUs; rename it")
    if kind == "bare" and name in FMU_SWITCHES:
        return f"{shown} is an input of the controller FMU; rename it"
    return None
