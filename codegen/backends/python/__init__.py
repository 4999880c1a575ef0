"""The Python backend: an importable package that needs only numpy and casadi.

Files: ``__init__.py`` (rendered from ``templates/python``: the per-model part, the
header and the docstring); ``_runtime.py`` (the runtime: the same code in every package,
driven by the package's catalogue), ``_controller.py`` (the controller loop) and
``_plant.py`` (the plant for the user's integrator), copied verbatim from
:mod:`codegen.backends.python.shipped`, where they sit under their shipped names;
``_rules.py`` (the rule book :mod:`codegen.rules`, whose table on p is in the metadata);
``metadata.json``
(:mod:`~codegen.backends.metadata`), and the CasADi C of every function of the catalogue
in two translation units, compiled into ``NAME_functions.so`` by :mod:`codegen.build`.
"""

from __future__ import annotations

import json
from pathlib import Path

from codegen.backends.common import PackageInput, casadi_c, environment, header
from codegen.errors import GenerationError

#: the backend's folder under ``templates/``
TEMPLATES = "python"
#: the closed-loop functions, about half of the C: compiled as a second translation unit
SIMULATION_FUNCTIONS = ("sim_chunk", "sim_chunk_sampled", "sim_step", "sim_step_sampled",
                        "sim_chunk_z", "sim_chunk_sampled_z", "sim_step_z",
                        "sim_step_sampled_z", "sim_step_batch_z")
#: the folder of the files every package ships verbatim, under their shipped names
SHIPPED = Path(__file__).with_name("shipped")
#: the runtime module, copied into every package as ``_runtime.py``
RUNTIME = SHIPPED / "_runtime.py"
#: the controller loop, copied into every package as ``_controller.py``
CONTROLLER = SHIPPED / "_controller.py"
#: the plant for the user's own integrator, copied into every package as ``_plant.py``
PLANT = SHIPPED / "_plant.py"
#: every module of :data:`SHIPPED` is copied into every package verbatim, under its name:
#: the runtime, the closed-loop simulation (``_simulate.py``), the controller loop, the
#: plant, the planner and its trajectories, the loop that follows a plan or a reference,
#: the references (circle, figure8, samples, CSV), the result type and the parameters by
#: name
SHIPPED_MODULES = tuple(sorted(p.name for p in SHIPPED.glob("_*.py")
                               if p.name != "__init__.py"))
#: the rule book (needs only numpy), copied into every package as ``_rules.py``
RULES = Path(__file__).resolve().parents[2] / "rules.py"


def runtime_source() -> str:
    """The text of ``_runtime.py``: :data:`RUNTIME`, verbatim."""
    return RUNTIME.read_text(encoding="utf-8")


def behind_header(spec_header: list[str], source: str) -> str:
    """A static module as it ships: the generated-file header, then the module verbatim."""
    return "\n".join(spec_header) + "\n" + source


def c_sources(name: str, function_names: list[str]) -> dict[str, list[str]]:
    """The C files of the package and the functions in each: the closed-loop simulation
    (the RK4 steps and their loops) and the rest, compiled in parallel into one library."""
    sim = [k for k in function_names if k in SIMULATION_FUNCTIONS]
    rest = [k for k in function_names if k not in SIMULATION_FUNCTIONS]
    return {f"{name}_functions.c": rest, f"{name}_simulation.c": sim}


def render(inp: PackageInput) -> dict[str, str]:
    """``metadata.json``, the CasADi C, ``__init__.py``, ``_runtime.py`` and the other
    shipped modules (each static module behind the generated-file header)."""
    spec, name = inp.spec, inp.name
    fns = inp.catalogue.functions
    order = sorted(fns)
    files = {"metadata.json": json.dumps(inp.metadata, indent=2, sort_keys=True) + "\n"}
    for src, keys in c_sources(name, order).items():
        body = casadi_c([fns[k] for k in keys], src)
        files[src] = "\n".join(header(spec, "//")) + "\n" + body
    ctx = dict(header_py=header(spec, "#"), name=name, summary=spec.summary)
    files["__init__.py"] = environment().get_template(
        f"{TEMPLATES}/package_init.py.j2").render(**ctx)
    if "sim_step_batch_z" in fns:  # the batched loop for sweeps (codegen.tools.batched)
        from codegen.backends.c.batched import batched_c

        try:
            files[f"{name}_batch.c"] = batched_c(fns["sim_step_batch_z"], name,
                                                 header(spec, "//"))
        except GenerationError:  # a construct the lane rewrite does not know: no batch
            pass
    for mod in SHIPPED_MODULES:
        files[mod] = behind_header(header(spec, "#"), (SHIPPED / mod).read_text(encoding="utf-8"))
    files["_rules.py"] = behind_header(header(spec, "#"), RULES.read_text(encoding="utf-8"))
    return files
