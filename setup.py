"""The one packaging setting pyproject.toml cannot express: the package list.

Every package under ``codegen/`` is found here, so a new subpackage needs no edit; the
backend template folders of the top-level ``templates/`` are added as
``codegen.templates.<backend>`` ("codegen.templates" is mapped to ``templates/`` by
``[tool.setuptools.package-dir]``). ``[tool.setuptools.packages.find]`` cannot do both: it
names packages by the folder they are found in, so the mapped templates would be dropped.
Everything else is in ``pyproject.toml``.
"""

from pathlib import Path

from setuptools import find_namespace_packages, setup

HERE = Path(__file__).resolve().parent


def packages() -> list[str]:
    """``codegen`` and its subpackages (data-only folders too), then ``codegen.templates``."""
    found = find_namespace_packages(where=str(HERE), include=["codegen", "codegen.*"],
                                    exclude=["*.__pycache__", "*.__pycache__.*"])
    backends = sorted(d.name for d in (HERE / "templates").iterdir()
                      if d.is_dir() and d.name.isidentifier() and d.name != "__pycache__")
    return sorted(found) + ["codegen.templates"] + [f"codegen.templates.{b}" for b in backends]


setup(packages=packages())
