"""Backends: each renders files of the generated package from one :class:`PackageInput`.

- :mod:`codegen.backends.python`: ``__init__.py`` and the shipped runtime, ``metadata.json``
  and the CasADi C of every function (compiled into ``NAME_functions.so``);
- :mod:`codegen.backends.c`: the standalone C controller (``NAME_controller.c/.h``,
  ``main.c``), which needs only libm.

A backend is a module with ``TEMPLATES`` (its folder under ``templates/``) and
``render(inp: PackageInput) -> dict[str, str]`` (relative path → text); register it in
:data:`BACKENDS`. Spec text reaches a template only through the filters of
:func:`environment` (:mod:`codegen.escape`).
"""

from __future__ import annotations

from collections.abc import Callable

from codegen.backends import c, python
from codegen.backends.common import PackageInput, environment, header, templates_dir

#: backend name → its render function, in the order the files are written
BACKENDS: dict[str, Callable[[PackageInput], dict[str, str]]] = {
    "python": python.render, "c": c.render}


def render_all(inp: PackageInput) -> dict[str, str]:
    """The text files of every backend (their names never collide)."""
    files: dict[str, str] = {}
    for render in BACKENDS.values():
        files.update(render(inp))
    return files


__all__ = ["BACKENDS", "PackageInput", "environment", "header", "render_all", "templates_dir"]
