"""The licence: the tool is Apache-2.0, what it copies into generated output is MIT-0, and
LICENSE, pyproject and CITATION.cff agree with the code."""

import re
import tomllib
from pathlib import Path

import codegen
from codegen.backends.python import CONTROLLER, PLANT, RUNTIME, SHIPPED

REPO = Path(__file__).resolve().parent.parent


def _mit0_paths() -> list[str]:
    text = (REPO / "LICENSE").read_text(encoding="utf-8")
    assert "Apache License" in text and "Version 2.0" in text
    assert "MIT No Attribution" in text
    return re.findall(r"^  - (\S+)", text, flags=re.M)


def test_licence_lists_every_file_that_ships_into_generated_output(tmp_path):
    """Every static file a generated package carries (the shipped folder's modules, the
    rule book) is covered by a MIT-0 line of LICENSE, and no line is stale."""
    from codegen.backends.python import RULES

    listed = _mit0_paths()
    covered = {str(q.relative_to(REPO)) for p in listed for q in REPO.glob(p.rstrip("/"))}
    shipped = {str(p.relative_to(REPO)) for p in (RUNTIME, CONTROLLER, PLANT, RULES)}
    shipped |= {str(p.relative_to(REPO)) for p in SHIPPED.glob("_*.py")
                if p.name != "__init__.py"}
    assert shipped <= covered, shipped - covered
    assert "templates/" in listed
    for p in listed:  # no stale entry
        assert list(REPO.glob(p.rstrip("/"))), p
    # what a package really holds: every .py of it but __init__.py comes from those files
    pkg = REPO / "generated" / "unicycle"
    names = {p.name for p in pkg.glob("_*.py") if p.name != "__init__.py"}
    assert names == {Path(s).name.replace("rules.py", "_rules.py") for s in shipped}, names


def test_pyproject_and_citation_agree():
    meta = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert meta["license"] == "Apache-2.0 AND MIT-0"
    assert meta["license-files"] == ["LICENSE"]
    cff = (REPO / "CITATION.cff").read_text(encoding="utf-8")
    assert re.search(r"^version: (\S+)$", cff, flags=re.M).group(1) == codegen.__version__
    assert "Adaptive Robust Stabilization of Dynamic Nonholonomic Chained Systems" in cff
