"""The Examples sections of the public modules run (numpydoc ``Examples`` are doctests), and
``codegen`` exports the public API the README uses."""

from __future__ import annotations

import contextlib
import doctest
import importlib
import io

import pytest

#: the public modules whose docstrings' examples must run
PUBLIC_MODULES = [
    "codegen",
    "codegen.spec.reader",
    "codegen.spec.expr",
    "codegen.model.derive",
    "codegen.pipeline",
    "codegen.tools.simulate",
    "codegen.tools.run",
    "codegen.tools.sweep",
    "codegen.verification",
]

#: what ``import codegen`` must offer (README, "Python API")
PUBLIC_API = ["load_model", "list_models", "derive", "generate", "simulate", "sweep", "verify"]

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
