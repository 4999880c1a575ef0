"""The spec stage: a TOML model spec in, a validated frozen :class:`ModelSpec` out.

Modules, in the order a spec passes through them:

- :mod:`~codegen.spec.reader`: finds the file (:func:`load_model`, :func:`list_models`)
  and reads it section by section (``parse_spec``);
- :mod:`~codegen.spec.families`: model families, specs generated from one description and
  loaded by a name ``FAMILY:K`` (``trailers:K``, :func:`family_text`);
- :mod:`~codegen.spec.tree`: typed access to the TOML tree, errors naming file and key;
- :mod:`~codegen.spec.names`: the one identifier check, and the gains' own symbols;
- :mod:`~codegen.spec.expr`: expression strings to sympy (:func:`parse_expr`,
  :func:`parse_matrix`), through :mod:`~codegen.spec.grammar` (the whitelist and the
  bounds) and :mod:`~codegen.spec.expr_parser` (the parser; never ``eval``);
- :mod:`~codegen.spec.controller`: the ``[controller]`` section (gains of eqs. 23-33);
- :mod:`~codegen.spec.schema`: the frozen records handed to the model stage.
"""

from codegen.spec.expr import parse_expr, parse_matrix
from codegen.spec.families import FAMILIES, family_text, trailers_text
from codegen.spec.reader import MODELS_DIR, list_models, load_model
from codegen.spec.schema import ModelSpec

__all__ = ["FAMILIES", "MODELS_DIR", "ModelSpec", "family_text", "list_models", "load_model",
           "parse_expr", "parse_matrix", "trailers_text"]
