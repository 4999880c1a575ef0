"""The Python backend: an importable package that needs only numpy and casadi.

Files: ``__init__.py`` (rendered from ``templates/python``: the per-model part),
``metadata.json`` (:mod:`~codegen.backends.python.metadata`), and the CasADi C of every
function of the catalogue in two translation units, compiled into ``NAME_functions.so``
by :mod:`codegen.build`.
"""

from __future__ import annotations

import json

from codegen.backends.common import PackageInput, casadi_c, environment, header

#: the backend's folder under ``templates/``
TEMPLATES = "python"
#: the closed-loop functions, about half of the C: compiled as a second translation unit
SIMULATION_FUNCTIONS = ("sim_chunk", "sim_chunk_sampled", "sim_step", "sim_step_sampled")


def c_sources(name: str, function_names: list[str]) -> dict[str, list[str]]:
    """The C files of the package and the functions in each: the closed-loop simulation
    (the RK4 steps and their loops) and the rest, compiled in parallel into one library."""
    sim = [k for k in function_names if k in SIMULATION_FUNCTIONS]
    rest = [k for k in function_names if k not in SIMULATION_FUNCTIONS]
    return {f"{name}_functions.c": rest, f"{name}_simulation.c": sim}


def render(inp: PackageInput) -> dict[str, str]:
    """``metadata.json``, the CasADi C and ``__init__.py``."""
    spec, name, cm = inp.spec, inp.name, inp.model
    fns = inp.catalogue.functions
    order = sorted(fns)
    files = {"metadata.json": json.dumps(inp.metadata, indent=2, sort_keys=True) + "\n"}
    for src, keys in c_sources(name, order).items():
        body = casadi_c([fns[k] for k in keys], src)
        files[src] = "\n".join(header(spec, "//")) + "\n" + body
    ctx = dict(header_py=header(spec, "#"), name=name, function_names=order, n=cm.n, m=cm.m,
               r=cm.r, p_theta=cm.p_theta, n_phys=cm.n_phys, n_params=cm.n_params,
               summary=spec.summary)
    files["__init__.py"] = environment().get_template(
        f"{TEMPLATES}/package_init.py.j2").render(**ctx)
    return files
