"""The Examples sections of every module under codegen/ run (numpydoc ``Examples`` are
doctests), and ``codegen`` exports the public API the README uses."""

from __future__ import annotations

import contextlib
import doctest
import importlib
import io
from pathlib import Path

import pytest

import codegen

ROOT = Path(codegen.__file__).resolve().parent


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _shipped(name: str) -> bool:
    """Files copied into generated packages (every ``_NAME.py`` of
    ``codegen/backends/python/shipped``): there they import their siblings, so they cannot
    be imported in place."""
    head, _, last = name.rpartition(".")
    return head == "codegen.backends.python.shipped" and last.startswith("_")


#: every module of the generator, found on disk (a new module is collected by itself)
ALL_MODULES = sorted(_module_name(p) for p in ROOT.rglob("*.py") if "__pycache__" not in p.parts)
#: the modules whose docstrings' examples must run: all but the shipped files
PUBLIC_MODULES = [m for m in ALL_MODULES if not _shipped(m)]


def test_every_module_with_examples_is_collected():
    with_examples = {_module_name(p) for p in ROOT.rglob("*.py")
                     if ">>> " in p.read_text(encoding="utf-8")}
    assert with_examples <= set(PUBLIC_MODULES), sorted(with_examples - set(PUBLIC_MODULES))
    # the bundled examples of the spec reader, the symbolic layer, the law and the tools
    assert {"codegen", "codegen.escape", "codegen.symbolic.flint_field", "codegen.spec.units",
            "codegen.model.bounds", "codegen.numeric.catalogue"} <= with_examples
    # the shipped files are run in the generated packages' tests; they hold no examples
    assert [m for m in ALL_MODULES if _shipped(m)], "the shipped files were not found"
    assert not with_examples & {m for m in ALL_MODULES if _shipped(m)}

#: what ``import codegen`` must offer (README, "Python API")
PUBLIC_API = ["load_model", "list_models", "derive", "generate", "simulate", "sweep", "verify",
              "load_result"]

FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


@pytest.mark.parametrize("name", PUBLIC_MODULES)
def test_examples_run(name):
    module = importlib.import_module(name)
    report = io.StringIO()
    with contextlib.redirect_stdout(report):  # doctest writes its failure report there
        res = doctest.testmod(module, optionflags=FLAGS, report=True)
    # a module without examples passes (attempted == 0)
    assert res.failed == 0, (
        f"{name}: {res.failed} of {res.attempted} examples failed\n{report.getvalue()}")


def test_public_api_exported():
    import codegen

    missing = [n for n in PUBLIC_API if n not in getattr(codegen, "__all__", ())]
    assert not missing, f"codegen.__all__ lacks {missing}"
    for n in PUBLIC_API:
        assert callable(getattr(codegen, n)), n
