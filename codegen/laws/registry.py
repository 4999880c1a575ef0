"""The registry of control laws: a law is a :class:`LawPlugin` found by its name.

Laws are registered through the entry-point group ``nhcodegen.laws`` (each entry point
``NAME = "module:attribute"`` names a :class:`LawPlugin` whose ``name`` is NAME), so a law
can live in another installed package; the bundled laws are declared there too, and
:data:`BUILTIN` holds them again so that a checkout that is not installed (``python
cli.py``) finds them. A spec names a law (``[controller] law = "NAME"``); only a registered
name is ever loaded, nothing of the spec is imported.

This module imports nothing of the pipeline, so the spec reader can check a law's name
(and let the law read its own table) without importing the symbolic stages.

Examples
--------
>>> "paper" in known_laws() and "homogeneous" in known_laws()
True
>>> load_law("paper").name
'paper'
>>> unknown_law_problem("nope").startswith("unknown control law 'nope'; known: ")
True
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any

from codegen.errors import ArgumentError
from codegen.rules import Declared, ParameterRules, Rule

if TYPE_CHECKING:
    from codegen.laws.design import LawDesign
    from codegen.laws.dynamic import Kinematic
    from codegen.model.derive import Derivation
    from codegen.spec.tree import TreeReader

#: the entry-point group of control laws
GROUP = "nhcodegen.laws"
#: the bundled laws (also declared in pyproject's entry points): name → "module:attribute"
BUILTIN = {"paper": "codegen.laws.paper:PLUGIN",
           "homogeneous": "codegen.laws.homogeneous:PLUGIN",
           "tracking": "codegen.laws.tracking:PLUGIN"}


@dataclass(frozen=True)
class LawPlugin:
    """One control law.

    - ``name``: the key of ``[controller] law`` and of ``DeriveOptions(law=)``;
    - ``read_spec(rd, controller_table)``: the law's own options from its spec table
      (``[controller.NAME]`` by convention; raises through ``rd.fail`` on bad input), or
      None when the law has no table of its own;
    - ``design(d, options)``: the :class:`~codegen.laws.design.LawDesign` for the
      derivation ``d``, ``options`` being what ``read_spec`` returned (kept in
      ``d.spec.controller.law_options``). A wrapping law calls the inner law's ``design``
      with the inner law's options (:func:`load_law`);
    - ``gains``: the runtime parameter names (or name stems such as ``hom_``) the law
      adds to p, for display; the design refuses a known constant that takes one;
    - ``families``: (family, name prefix) of the law's own gain families in p, e.g.
      ``("example", "ex_")``, and ``rules``: the law's rule-book declarations on them
      (:class:`codegen.rules.Declared`, e.g. ``example.positive``); the law stage expands
      them with the bundled rules into the one table that the Python package, the C
      library and the FMU check (``LawDesign.rules``);
    - ``requires``: the ``[controller]`` keys the law needs beyond the dynamic layer's
      (the paper law: ``k_u``); another law may leave them out;
    - ``kinematic(options)``: the law's :class:`~codegen.laws.dynamic.Kinematic` for the
      dynamic layer (None: the law is not built on it), so that another law can wrap it:
      the tracking law hands over to it (:mod:`codegen.laws.tracking`).
    """

    name: str
    design: Callable[[Derivation, Any], LawDesign]
    read_spec: Callable[[TreeReader, dict], Any] | None = None
    gains: tuple[str, ...] = ()
    summary: str = ""
    families: tuple[tuple[str, str], ...] = ()
    rules: tuple[Declared, ...] = ()
    requires: tuple[str, ...] = ()
    kinematic: Callable[[Any], Kinematic] | None = None

    def options(self, rd: TreeReader, table: dict) -> Any:
        """The options of this law from the ``[controller]`` table (None without a reader)."""
        return None if self.read_spec is None else self.read_spec(rd, table)


def _registered() -> dict[str, str]:
    """name → "module:attribute": the built-in laws, then every entry point of
    :data:`GROUP` (an installed package may override a built-in name with its own entry)."""
    found = dict(BUILTIN)
    for ep in entry_points(group=GROUP):
        found[ep.name] = ep.value
    return found


def known_laws() -> tuple[str, ...]:
    """The names of every registered law, sorted."""
    return tuple(sorted(_registered()))


def unknown_law_problem(name: object) -> str:
    """The one-line message for a law name that is not registered."""
    return f"unknown control law {name!r}; known: {', '.join(known_laws())}"


def load_law(name: str) -> LawPlugin:
    """The registered law ``name``; :class:`~codegen.errors.ArgumentError` ``law``
    (:func:`unknown_law_problem`, bad input) when none is.

    Only the registered target is imported (the built-in one, or the entry point's)."""
    target = _registered().get(name) if isinstance(name, str) else None
    if target is None:
        raise ArgumentError("law", unknown_law_problem(name))
    module, _, attr = target.partition(":")
    obj: object = importlib.import_module(module)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    if not isinstance(obj, LawPlugin) or obj.name != name:
        raise ValueError(f"the law {name!r} registered as {target!r} is not a LawPlugin "
                         f"named {name!r}")
    return obj


def design_law(d: Derivation, kind: str | None = None) -> LawDesign:
    """The control law ``kind`` (None: the spec's ``[controller] law``) for ``d``.

    The options are the spec's when ``kind`` is the spec's law, else None (the law's
    defaults)."""
    ct = d.spec.controller
    name = ct.law if kind is None else kind
    plugin = load_law(name)
    des = plugin.design(d, ct.law_options if name == ct.law else None)
    return dataclasses.replace(des, rules=rule_table(des, plugin))


def rule_table(des: LawDesign, plugin: LawPlugin) -> tuple[Rule, ...]:
    """The rule book's table on the p of ``des``: the bundled declarations and the
    plug-in's own over the families found by name (:class:`codegen.rules.ParameterRules`)."""
    d = des.derivation
    book = ParameterRules(des.parameter_names, len(d.spec.known), len(d.v), len(d.theta),
                          dict(plugin.families))
    return book.table(d.spec.controller.tau_max, plugin.rules)


__all__ = ["BUILTIN", "GROUP", "LawPlugin", "design_law", "known_laws", "load_law", "rule_table",
           "unknown_law_problem"]
