"""The C backend: a standalone controller (``NAME_controller.c/.h``, ``main.c``), plain
C99 with libm only, from the catalogue's fused ``step``.

The struct fields, the ``arg[i]``/``res[i]`` bindings of the step and the start values of
``init`` are generated from the catalogue (``metadata["functions"]["step"]`` and
``metadata["state_layout"]``): one field per controller state, in the layout's order.
"""

from __future__ import annotations

import re

import casadi as ca

from codegen.backends.common import PackageInput, casadi_c, environment, header
from codegen.errors import GenerationError

#: the backend's folder under ``templates/``
TEMPLATES = "c"
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def controller_states(meta: dict) -> list[dict]:
    """The controller states of ``metadata``, in ``state_layout["controller"]`` order: name,
    size, the C array length (at least 1: C has no zero-length arrays) and the start value
    (None when it is all zeros, set by a loop instead of a table)."""
    blocks = {b["name"]: b for b in meta["state_layout"]["x"]}
    out = []
    for name in meta["state_layout"]["controller"]:
        if not _IDENTIFIER.match(name):
            raise GenerationError("C backend", f"controller state {name!r} is no C identifier")
        b = blocks[name]
        initial = [float(v) for v in b.get("initial", [0.0] * b["size"])]
        out.append({"name": name, "size": b["size"], "c_size": max(b["size"], 1),
                    "initial": initial if any(v != 0.0 for v in initial) else None})
    return out


def step_bindings(meta: dict) -> tuple[list[str], list[str]]:
    """The C expression bound to each input (``arg[i]``) and output (``res[i]``) of the
    step, by the names of its catalogue entry."""
    states = meta["state_layout"]["controller"]
    ins = {"t": "&t", "q": "q", "v": "v", "p": "c->p", "dt": "&dt",
           **{s: f"c->{s}" for s in states}}
    outs = {"tau": "tau", "status": "&status", **{f"{s}_next": f"{s}_next" for s in states},
            "Z": "mon_Z", "u_d": "mon_u_d", "s": "mon_s", "V2": "&mon_V2",
            "saturated": "&mon_saturated"}
    step = meta["functions"]["step"]
    try:
        return ([ins[p["name"]] for p in step["inputs"]],
                [outs[p["name"]] for p in step["outputs"]])
    except KeyError as exc:
        raise GenerationError("C backend", f"the step has a port {exc.args[0]!r} the C "
                              "controller does not know") from None


def _parameter_index(meta: dict) -> list[tuple[str, int]]:
    """(name, index) of every runtime parameter, for the header's named indices."""
    out = []
    for i, nm in enumerate(meta["p_names"]):
        if not _IDENTIFIER.match(nm):
            raise GenerationError("C backend", f"parameter {nm!r} is no C identifier")
        out.append((nm, i))
    return out


def _goal(meta: dict) -> dict | None:
    """The goal pose's entries of p: their indices and the coordinate names (C comments)."""
    goal = meta.get("goal")
    if goal is None:
        return None
    names = meta["p_names"]
    return {"keys": goal["keys"], "index": [names.index(nm) for nm in goal["p_names"]]}


def internal_only(src: str, keep: str) -> str:
    """CasADi's C of one function with nothing exported: ``keep`` (the evaluation) and the
    helpers become ``static``; the external-function API (n_in, name_in, sparsity, work,
    version, …) and its sparsity tables go, so the standalone controller exports only its
    own public functions and compiles warning-free (``-Wall -Wextra -pedantic
    -Wmissing-prototypes``)."""
    out: list[str] = []
    lines = src.split("\n")
    i = 0
    while i < len(lines):
        ln = lines[i]
        if ln.startswith("CASADI_SYMBOL_EXPORT "):
            head = ln[len("CASADI_SYMBOL_EXPORT "):]
            block = [ln]
            while not (block[-1].rstrip().endswith("}") and (len(block) == 1 or
                                                             block[-1] == "}")):
                i += 1
                block.append(lines[i])
            i += 1
            if re.match(rf"\w+ {re.escape(keep)}\(", head):
                out.append("static " + head)
                out.extend(block[1:])
            continue
        if re.match(r"static const casadi_int casadi_s\d+\[", ln):
            i += 1
            continue
        if re.match(r"casadi_real casadi_\w+\(", ln):
            ln = "static " + ln
        out.append(ln)
        if re.match(r"static int casadi_f\d+\(.*\) \{$", ln):
            # CasADi's signature carries work arrays a straight-line function never uses
            out.append("  (void)iw; (void)w; (void)mem;")
        i += 1
    return "\n".join(out)


def _block_size(blocks: list[dict], name: str) -> int:
    return next((b["size"] for b in blocks if b["name"] == name), 0)


def render(inp: PackageInput) -> dict[str, str]:
    """The controller's header and source, an example ``main.c``, and a Makefile and a
    CMakeLists.txt that build the static library and the example."""
    spec, name, meta = inp.spec, inp.name, inp.metadata
    step = inp.catalogue.functions["step"]
    # its own copy of the step under another C name, so that it links next to
    # NAME_functions.c in one program
    ins = step.sx_in()
    c_step = ca.Function(f"{name}_controller_eval", ins, step.call(ins), step.name_in(),
                         step.name_out())
    x, y = meta["state_layout"]["x"], meta["state_layout"]["y"]
    p_port = next(p for p in meta["functions"]["step"]["inputs"] if p["name"] == "p")
    step_args, step_res = step_bindings(meta)
    ctx = dict(
        header_c=header(spec, "//"), name=name, n=_block_size(x, "q"), m=_block_size(x, "v"),
        r=_block_size(y, "tau"), p_theta=_block_size(x, "theta_hat"),
        n_params=p_port["rows"] * p_port["cols"], p_default=inp.law.defaults,
        p_names=inp.law.parameter_names, states=controller_states(meta),
        step_args=step_args, step_res=step_res, guard=f"{name.upper()}_CONTROLLER_H",
        sz_arg=step.sz_arg(), sz_res=step.sz_res(), sz_iw=step.sz_iw(), sz_w=step.sz_w(),
        c_step=c_step.name(),
        casadi_step_c=internal_only(casadi_c([c_step], f"{name}_controller.c"), c_step.name()),
        goal=_goal(meta), header_make=header(spec, "#"), p_index=_parameter_index(meta))
    env = environment()
    return {f"{name}_controller.h": env.get_template(f"{TEMPLATES}/controller.h.j2").render(**ctx),
            f"{name}_controller.c": env.get_template(f"{TEMPLATES}/controller.c.j2").render(**ctx),
            "main.c": env.get_template(f"{TEMPLATES}/main.c.j2").render(**ctx),
            "Makefile": env.get_template(f"{TEMPLATES}/Makefile.j2").render(**ctx),
            "CMakeLists.txt": env.get_template(f"{TEMPLATES}/CMakeLists.txt.j2").render(**ctx)}
