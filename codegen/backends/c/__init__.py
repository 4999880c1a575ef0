"""The C backend: a standalone controller (``NAME_controller.c/.h``, ``main.c``), plain
C99 with libm only, from the catalogue's fused ``step``; for a spec with planar symmetry
also ``NAME_controller_step_ref``, the tracking step ``step_ref`` with the reference
X_ref, u_ref, du_ref as arguments (issue 26; there is no planner in C).

The struct fields, the ``arg[i]``/``res[i]`` bindings of the step and the start values of
``init`` are generated from the catalogue (``metadata["functions"]["step"]`` and
``metadata["state_layout"]``): one field per controller state, in the layout's order.
"""

from __future__ import annotations

import re

import casadi as ca

from codegen import __version__, rules
from codegen.backends.c.libm import use_math_macros
from codegen.backends.common import PackageInput, casadi_c, environment, header
from codegen.errors import GenerationError

#: the backend's folder under ``templates/``
TEMPLATES = "c"
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
#: the rule kinds the C checks implement (templates/c/rules.c.j2; their C codes are the
#: positions: ``NAME_CHECK_P_FINITE`` = 0, ...; ``Rule`` of the law's runtime says what
#: each means)
C_RULE_KINDS = ("finite", "positive", "nonnegative", "nonzero", "greater", "posdef",
                "hurwitz", "distinct")


#: the reference inputs of ``NAME_controller_step_ref``, in its order (the interface of
#: issue 26: X_r, w_r, ẇ_r of the tracking law, :mod:`codegen.laws.tracking`)
REFERENCE_PORTS = ("x_ref", "u_ref", "du_ref")


def controller_states(meta: dict) -> list[dict]:
    """The controller states of ``metadata``, in ``state_layout["controller"]`` order: name,
    size, the C array length (at least 1: C has no zero-length arrays), the start value
    (None when it is all zeros, set by a loop instead of a table) and the clamp bounds
    (C literals; None for a state without bounds)."""
    blocks = {b["name"]: b for b in meta["state_layout"]["x"]}
    out = []
    for name in meta["state_layout"]["controller"]:
        if not _IDENTIFIER.match(name):
            raise GenerationError("C backend", f"controller state {name!r} is no C identifier")
        b = blocks[name]
        initial = [float(v) for v in b.get("initial", [0.0] * b["size"])]
        out.append({"name": name, "size": b["size"], "c_size": max(b["size"], 1),
                    "initial": initial if any(v != 0.0 for v in initial) else None,
                    "lower": _c_bounds(b.get("lower"), "-HUGE_VAL"),
                    "upper": _c_bounds(b.get("upper"), "HUGE_VAL")})
    return out


def _c_bounds(values: list | None, none: str) -> list[str] | None:
    """C literals of a state's clamp bounds (``state_layout`` lower/upper; JSON null, no
    bound there, is ``none``: ±HUGE_VAL); None for a state without bounds."""
    if values is None:
        return None
    return [none if v is None else f"{float(v):.17g}" for v in values]


def monitored_ports(meta: dict) -> list[tuple[str, int]]:
    """(name, size) of each monitored output of the step: its ports after ``status``, as
    the catalogue declares them (:data:`codegen.numeric.catalogue.MONITORED`)."""
    outs = meta["functions"]["step"]["outputs"]
    at = [p["name"] for p in outs].index("status") + 1
    return [(p["name"], p["rows"] * p["cols"]) for p in outs[at:]]


def step_bindings(meta: dict, function: str = "step") -> tuple[list[str], list[str]]:
    """The C expression bound to each input (``arg[i]``) and output (``res[i]``) of the
    step (``function``: ``"step"`` or ``"step_ref"``, whose reference ports are the C
    parameters of their names), by the names of its catalogue entry."""
    states = meta["state_layout"]["controller"]
    ins = {"t": "&t", "q": "q", "v": "v", "p": "c->p", "dt": "&dt",
           **{s: f"c->{s}" for s in states},
           **{nm: nm for nm, _ in reference_ports(meta)}}
    # τ goes to a local buffer: the caller's is written only by an accepted step
    outs = {"tau": "tau_next", "status": "&status",
            **{f"{s}_next": f"{s}_next" for s in states},
            **{k: f"mon_{k}" if size > 1 else f"&mon_{k}" for k, size in monitored_ports(meta)}}
    step = meta["functions"][function]
    try:
        return ([ins[p["name"]] for p in step["inputs"]],
                [outs[p["name"]] for p in step["outputs"]])
    except KeyError as exc:
        raise GenerationError("C backend", f"the step has a port {exc.args[0]!r} the C "
                              "controller does not know") from None


def reference_ports(meta: dict) -> list[tuple[str, int]]:
    """(name, size) of the reference inputs of ``step_ref`` (X_r, w_r, ẇ_r of the tracking
    law: ``x_ref``, ``u_ref``, ``du_ref``), its ports after the step's; empty for a package
    without ``step_ref`` (no planar symmetry)."""
    fns = meta["functions"]
    if "step_ref" not in fns:
        return []
    at = len(fns["step"]["inputs"])
    out = []
    for p in fns["step_ref"]["inputs"][at:]:
        if not _IDENTIFIER.match(p["name"]):
            raise GenerationError("C backend", f"reference port {p['name']!r} is no C "
                                  "identifier")
        out.append((p["name"], p["rows"] * p["cols"]))
    return out


def _parameter_index(meta: dict) -> list[tuple[str, int]]:
    """(name, index) of every runtime parameter, for the header's named indices."""
    out = []
    for i, nm in enumerate(meta["p_names"]):
        if not _IDENTIFIER.match(nm):
            raise GenerationError("C backend", f"parameter {nm!r} is no C identifier")
        out.append((nm, i))
    return out


def _rule_entries(rules: list, what: str) -> dict:
    """``rules`` (:class:`codegen.rules.Rule` data) as the C tables of the templates: per
    rule its kind code, matrix size, count and offset of its entries in one flat index
    table, bound, rule id and message (``WHAT KEY: PROBLEM [ID]``, the Python runtime's;
    rendered through the ``c_string`` filter)."""
    out: list[dict] = []
    flat: list[int] = []
    for r in rules:
        if r.kind not in C_RULE_KINDS:
            raise GenerationError("C backend", f"no C check for the rule kind {r.kind!r}")
        out.append({"kind": C_RULE_KINDS.index(r.kind), "kind_name": r.kind, "n": r.n,
                    "count": len(r.entries), "at": len(flat), "bound": float(r.bound),
                    "id": r.id, "text": f"{what} {r.key}: {r.problem} [{r.id}]"})
        flat.extend(int(k) for k in r.entries)
    return {"rules": out, "rule_index": flat or [0], "rule_kinds": C_RULE_KINDS,
            "rule_n_max": max([r.n for r in rules if r.kind in ("posdef", "hurwitz")] or [1])}


def parameter_rules(inp: PackageInput) -> dict:
    """The law stage's rules on p (``LawDesign.rules``, the table the Python package checks
    by, from its metadata), as C tables: what ``NAME_controller_check`` checks."""
    return _rule_entries(list(inp.law.rules), "parameter")


def physical_rules(keys: list[str]) -> dict:
    """The rules on the plant's θ (:func:`codegen.rules.physical_rules`), its entries
    named by ``keys``, as C tables."""
    return _rule_entries(list(rules.physical_rules(keys)), "parameter")


def _goal(meta: dict) -> dict | None:
    """The goal pose's entries of p: their indices and the coordinate names (C comments)."""
    goal = meta.get("goal")
    if goal is None:
        return None
    names = meta["p_names"]
    return {"keys": goal["keys"], "index": [names.index(nm) for nm in goal["p_names"]]}


def internal_only(src: str, keep: str | tuple[str, ...]) -> str:
    """CasADi's C of one function (or several) with nothing exported: ``keep`` (the
    evaluations) and the helpers become ``static``; the external-function API (n_in, name_in, sparsity, work,
    version, …) and its sparsity tables go, so the standalone controller exports only its
    own public functions and compiles warning-free (``-Wall -Wextra -pedantic
    -Wmissing-prototypes``)."""
    keeps = (keep,) if isinstance(keep, str) else keep
    wanted = re.compile(rf"\w+ (?:{'|'.join(re.escape(k) for k in keeps)})\(")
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
            if wanted.match(head):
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


def _renamed(fn: ca.Function, c_name: str) -> ca.Function:
    """``fn`` under the C name ``c_name`` (the same graph and port names)."""
    ins = fn.sx_in()
    return ca.Function(c_name, ins, fn.call(ins), fn.name_in(), fn.name_out())


def _reference_context(meta: dict, c_ref: ca.Function | None) -> dict | None:
    """What the templates need for ``NAME_controller_step_ref`` (None without
    ``step_ref``): its C evaluation, bindings, work sizes and reference ports."""
    if c_ref is None:
        return None
    ports = reference_ports(meta)
    if [nm for nm, _ in ports] != list(REFERENCE_PORTS):
        raise GenerationError("C backend", f"step_ref's reference ports {ports} are not "
                              f"{', '.join(REFERENCE_PORTS)}")
    args, res = step_bindings(meta, "step_ref")
    return {"c_eval": c_ref.name(), "args": args, "res": res, "ports": ports,
            "sz_arg": c_ref.sz_arg(), "sz_res": c_ref.sz_res(), "sz_iw": c_ref.sz_iw(),
            "sz_w": c_ref.sz_w()}


def render(inp: PackageInput) -> dict[str, str]:
    """The controller's header and source, an example ``main.c``, a Makefile and a
    CMakeLists.txt that build the static and the shared library and the example and
    install them, and the pkg-config file and CMake package config they install."""
    spec, name, meta = inp.spec, inp.name, inp.metadata
    step = inp.catalogue.functions["step"]
    # its own copy of the step under another C name, so that it links next to
    # NAME_functions.c in one program
    c_step = _renamed(step, f"{name}_controller_eval")
    # and of step_ref (the tracking step, planar symmetry only) in the same unit
    step_ref = inp.catalogue.functions.get("step_ref")
    c_ref = None if step_ref is None else _renamed(step_ref, f"{name}_controller_eval_ref")
    own = (c_step.name(),) if c_ref is None else (c_step.name(), c_ref.name())
    x, y = meta["state_layout"]["x"], meta["state_layout"]["y"]
    p_port = next(p for p in meta["functions"]["step"]["inputs"] if p["name"] == "p")
    step_args, step_res = step_bindings(meta)
    # libm by the controller's type: its calls as NAME_SIN(x), sinf or sin (libm.py)
    casadi_step_c, math = use_math_macros(
        internal_only(casadi_c([c_step] if c_ref is None else [c_step, c_ref],
                               f"{name}_controller.c"), own),
        name, own)
    ctx = dict(
        header_c=header(spec, "//"), name=name, n=_block_size(x, "q"), m=_block_size(x, "v"),
        r=_block_size(y, "tau"), p_theta=_block_size(x, "theta_hat"),
        n_params=p_port["rows"] * p_port["cols"], p_default=inp.law.defaults,
        p_names=inp.law.parameter_names, states=controller_states(meta),
        step_args=step_args, step_res=step_res, monitored=monitored_ports(meta),
        guard=f"{name.upper()}_CONTROLLER_H",
        sz_arg=step.sz_arg(), sz_res=step.sz_res(), sz_iw=step.sz_iw(), sz_w=step.sz_w(),
        c_step=c_step.name(),
        casadi_step_c=casadi_step_c, math=math,
        goal=_goal(meta), header_make=header(spec, "#"), p_index=_parameter_index(meta),
        p_rules=parameter_rules(inp), ref=_reference_context(meta, c_ref))
    env = environment()
    return {f"{name}_controller.h": env.get_template(f"{TEMPLATES}/controller.h.j2").render(**ctx),
            f"{name}_controller.c": env.get_template(f"{TEMPLATES}/controller.c.j2").render(**ctx),
            "main.c": env.get_template(f"{TEMPLATES}/main.c.j2").render(**ctx),
            "Makefile": env.get_template(f"{TEMPLATES}/Makefile.j2").render(**ctx),
            "CMakeLists.txt": env.get_template(f"{TEMPLATES}/CMakeLists.txt.j2").render(**ctx),
            # what `make install` / `cmake --install` put beside the library (issue 28)
            f"{name}_controller.pc": env.get_template(
                f"{TEMPLATES}/controller.pc.j2").render(**ctx, version=__version__),
            f"{name}_controllerConfig.cmake": env.get_template(
                f"{TEMPLATES}/controllerConfig.cmake.j2").render(**ctx)}
