"""The files that every generated Python package ships verbatim, under their shipped names.

:mod:`codegen.backends.python` copies ``_runtime.py``, ``_controller.py``, ``_plant.py``,
``_trajectory.py``, ``_planner.py`` (issue 26), ``_result.py`` and ``_named.py`` (issue
28; ``_result`` holds no package state, so ``codegen.load_result`` imports it from here)
into each package behind the
generated-file header, and the rule book
:mod:`codegen.rules` as ``_rules.py``. They sit together in this package so that their relative
imports (``from ._runtime import ...``) name the real sibling files, for ruff, mypy and
readers alike. Importing them here does not run them: ``_runtime`` loads the
``metadata.json`` and the functions of the generated package it sits in.
"""
