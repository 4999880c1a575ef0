"""The house (issue 25 §4): the module graph of codegen/ has no import loop (function-body
imports included), the metadata contract sits outside the Python backend, the FMU is an
opt-in backend of the registry, every C build goes through one compile path, and the
files shipped into packages sit in their own folder."""

import ast
import shutil
from pathlib import Path

import pytest

import codegen
from codegen import backends
from codegen.backends.python import CONTROLLER, PLANT, RUNTIME, SHIPPED, SHIPPED_MODULES
from codegen.build.compile import (
    BATCH_CFLAGS,
    FMU_CFLAGS,
    NATIVE,
    BuildOptions,
    cc_command,
    run_compiler,
)
from codegen.errors import ArgumentError

ROOT = Path(codegen.__file__).resolve().parent


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(ROOT.rglob("*.py")):
        if p.is_symlink():  # not a module of its own (a file moved elsewhere)
            continue
        parts = list(p.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """Nodes under ``if TYPE_CHECKING:``: read by type checkers only, never imported."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) \
                and node.test.id == "TYPE_CHECKING":
            skip |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return skip


def import_graph() -> dict[str, set[str]]:
    """module → the codegen modules it imports anywhere (top level and function bodies).
    ``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to
    ``pkg``; a submodule's implicit import of its parent package is not an edge."""
    mods = _modules()

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        skip = _type_checking_nodes(tree)
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[:len(package.split(".")) - node.level + 1]
                    src = ".".join(base + ([node.module] if node.module else []))
                else:
                    src = node.module or ""
                targets = [f"{src}.{a.name}" if f"{src}.{a.name}" in mods else src
                           for a in node.names]
            for t in targets:
                if t.split(".")[0] == "codegen":
                    r = resolve(t)
                    if r is not None and r != mod:
                        graph[mod].add(r)
    return graph


def loops(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[frozenset[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_module_graph_has_no_import_loop():
    assert [sorted(c) for c in loops(import_graph())] == []


def test_the_loop_finder_sees_a_loop_through_a_function_body(tmp_path, monkeypatch):
    """The graph reads function-body imports (the kind that hid the loops): a two-module
    package whose second module imports the first inside a function is one loop."""
    pkg = tmp_path / "codegen"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from codegen.b import g\n")
    (pkg / "b.py").write_text("def g():\n    from codegen import a\n    return a\n")
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from codegen.a import g\n")
    monkeypatch.setattr(f"{__name__}.ROOT", pkg)
    graph = import_graph()
    assert graph["codegen.b"] == {"codegen.a"} and graph["codegen.c"] == set()
    assert loops(graph) == [frozenset({"codegen.a", "codegen.b"})]


def test_the_loops_named_in_the_issue_are_gone():
    graph = import_graph()
    for a, b in [("codegen.numeric.closed_loop", "codegen.numeric.functions"),
                 ("codegen.numeric.chained_loop", "codegen.numeric.functions"),
                 ("codegen.symbolic.tan_half", "codegen.symbolic.simplify"),
                 ("codegen.tools.batched", "codegen.tools.sweep"),
                 ("codegen.tools.sweep_io", "codegen.tools.sweep"),
                 ("codegen.laws.design", "codegen.laws.goal")]:
        assert b not in graph[a], (a, b)


def test_the_metadata_contract_is_outside_the_python_backend():
    from codegen.backends import metadata
    from codegen.pipeline import package_input

    assert not (ROOT / "backends" / "python" / "metadata.py").exists()
    assert package_input.__globals__["metadata"] is metadata.metadata
    graph = import_graph()
    for mod in ("codegen.backends.c", "codegen.backends.fmu", "codegen.backends.metadata"):
        assert not {m for m in graph[mod] if m.startswith("codegen.backends.python")}, mod


def test_the_fmu_is_an_opt_in_backend():
    assert [(b.name, b.default) for b in backends.BACKENDS.values()] == [
        ("python", True), ("c", True), ("fmu", False)]
    assert [b.name for b in backends.selected()] == ["python", "c"]
    assert [b.name for b in backends.selected(BuildOptions(fmu=True).opt_in)] == [
        "python", "c", "fmu"]
    assert BuildOptions().opt_in == ()
    with pytest.raises(ArgumentError) as exc:
        backends.selected(["python"])
    assert str(exc.value) == "backend: unknown opt-in backend 'python' (known: fmu)"
    with pytest.raises(ArgumentError, match="--no-compile"):
        backends.BACKENDS["fmu"].check(BuildOptions(compile=False, fmu=True))


def test_the_pipeline_knows_no_backend_by_name():
    tree = ast.parse((ROOT / "pipeline.py").read_text(encoding="utf-8"))
    words = [n.id for n in ast.walk(tree) if isinstance(n, ast.Name)]
    words += [n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)]
    words += [a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
              for a in n.names]
    words += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert not [w for w in words if "fmu" in w.lower()]
    assert not hasattr(codegen.pipeline, "render")  # dead: the same as render_all


def test_every_c_build_goes_through_the_one_compile_path():
    """Only codegen/build/compile.py starts a compiler (subprocess); the flags of the
    batched loop and the FMU are defined there, with today's values."""
    starters = sorted(str(p.relative_to(ROOT)) for p in _modules().values()
                      if "subprocess" in p.read_text(encoding="utf-8"))
    assert starters == ["build/compile.py"]
    assert FMU_CFLAGS == ("-O2", "-fPIC", "-std=c99", "-fvisibility=hidden", "-shared")
    assert BATCH_CFLAGS == ("-std=c99", "-O3", "-ffp-contract=off", "-fPIC", "-shared",
                            "--param=vect-max-version-for-alias-checks=200",
                            "--param=vect-max-version-for-alignment-checks=200")
    assert NATIVE == "-march=native"
    assert cc_command("cc", ("-O3", "-fPIC"), ["a.c"], "a.o", object_only=True) == [
        "cc", "-O3", "-fPIC", "-c", "-o", "a.o", "a.c"]
    assert cc_command("cc", ("-shared",), ["a.o", "b.o"], "lib.so") == [
        "cc", "-shared", "-o", "lib.so", "a.o", "b.o", "-lm"]


def test_run_compiler_reports_the_command_and_the_message(tmp_path):
    assert shutil.which("cc") is not None  # the project's builds need one
    (tmp_path / "ok.c").write_text("double f(double x) { return x; }\n")
    (tmp_path / "bad.c").write_text("double f(double x) { return nope; }\n")
    ok = cc_command("cc", (), ["ok.c"], "ok.o", object_only=True)
    assert run_compiler(ok, tmp_path) is None and (tmp_path / "ok.o").is_file()
    err = run_compiler(cc_command("cc", (), ["bad.c"], "bad.o", object_only=True), tmp_path)
    assert err.startswith("cc -c -o bad.o bad.c failed: ") and "nope" in err


def test_the_shipped_files_sit_in_their_own_folder():
    assert SHIPPED == ROOT / "backends" / "python" / "shipped"
    assert (SHIPPED / "__init__.py").is_file()
    assert (RUNTIME.name, CONTROLLER.name, PLANT.name) == (
        "_runtime.py", "_controller.py", "_plant.py")
    assert {RUNTIME.parent, CONTROLLER.parent, PLANT.parent} == {SHIPPED}
    for old in ("runtime.py", "controller.py", "plant.py"):
        assert not (ROOT / "backends" / "python" / old).exists(), old
    # every relative import of a shipped file names a sibling under its shipped name
    for path in (SHIPPED / m for m in SHIPPED_MODULES):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level:
                names = [node.module] if node.module else [a.name for a in node.names]
                for n in names:
                    assert n == "_rules" or (SHIPPED / f"{n}.py").is_file(), (path.name, n)
