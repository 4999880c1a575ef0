"""The FMU backend: the standalone C controller as an FMI 2.0 co-simulation FMU.

``render(inp)`` gives the two texts the FMU adds to the standalone C controller
(:mod:`codegen.backends.c`): ``NAME_fmu.c``, the FMI 2.0 functions around
``NAME_controller_step``, and ``modelDescription.xml``. :func:`codegen.build.fmu.build_fmu`
compiles and zips them into ``NAME_controller.fmu``.

The variables come from the package metadata, in one list (:func:`variables`) that both
templates iterate: the measured q and v are inputs (named after the spec's coordinates and
velocities), τ the outputs (the spec's inputs), every runtime parameter of ``p`` a tunable
parameter ``p.NAME`` (``p.k_u1``, ``p.goal_x``: a namespace, as a gain may share its name
with a coordinate, ``phi`` in knife_edge), and the controller states local variables
``state.NAME`` by their layout names (``state.m0_hat``, ``state.e_w1``). τ is the law
at the current communication point: an output depends on the inputs directly, and
``fmi2DoStep(t, h)`` advances the states by one Euler step of ``h`` exactly as
``Controller.step(t, q, v, h)`` does.
"""

from __future__ import annotations

import hashlib
import re
import uuid
from dataclasses import dataclass

from codegen.backends.common import GENERATED_BY, PackageInput, environment, header
from codegen.errors import GenerationError

#: the backend's folder under ``templates/``
TEMPLATES = "fmu"
#: every part of a variable name: an identifier (spec names passed the spec's check)
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


@dataclass(frozen=True)
class Variable:
    """One FMI scalar variable: its name, value reference, causality, variability, start
    value (None: computed), description, and the C lvalue that holds it in the instance
    ``s`` of ``NAME_fmu.c``."""

    name: str
    vr: int
    causality: str
    variability: str
    start: float | None
    description: str
    c_ref: str
    kind: str  # "input", "output", "parameter", "local": what fmi2SetReal may do
    unit: str | None = None


def _units(meta: dict, group: str, names: list[str]) -> list[str | None]:
    units = (meta.get("units") or {}).get(group)
    return list(units) if units and len(units) == len(names) else [None] * len(names)


def variables(meta: dict) -> list[Variable]:
    """The FMU's variables in value-reference order: inputs q, v; outputs τ; parameters p;
    locals (each controller state element by its layout name: ``state.m0_hat``...)."""
    out: list[Variable] = []

    def add(name, causality, variability, start, description, c_ref, kind, unit=None):
        out.append(Variable(name, len(out), causality, variability, start, description,
                            c_ref, kind, unit))

    q, v, tau = meta["coordinates"], meta["velocities"], meta["inputs"]
    for i, (nm, u) in enumerate(zip(q, _units(meta, "coordinates", q), strict=True)):
        add(nm, "input", "continuous", 0.0, f"measured coordinate {nm} of q",
            f"s->q[{i}]", "input", u)
    for i, nm in enumerate(v):
        add(nm, "input", "continuous", 0.0, f"measured velocity {nm} of v (qdot = S(q) v)",
            f"s->v[{i}]", "input")
    for i, (nm, u) in enumerate(zip(tau, _units(meta, "inputs", tau), strict=True)):
        add(nm, "output", "continuous", None, f"control input {nm}: the law (31) at the "
            "current communication point", f"s->tau[{i}]", "output", u)
    for i, (nm, val) in enumerate(zip(meta["p_names"], meta["p_default"], strict=True)):
        add(f"p.{nm}", "parameter", "tunable", float(val), f"runtime parameter {nm} of p",
            f"s->c.p[{i}]", "parameter")
    blocks = {b["name"]: b for b in meta["state_layout"]["x"]}
    for st in meta["state_layout"]["controller"]:
        b = blocks[st]
        start = b.get("initial", [0.0] * b["size"])
        for i, nm in enumerate(b["names"]):
            what = (f"estimate of {meta['theta_names'][i]}" if st == "theta_hat"
                    and i < len(meta["theta_names"]) else f"controller state {st}[{i}]")
            add(f"state.{nm}", "local", "continuous", float(start[i]),
                f"{what} (advanced by fmi2DoStep)", f"s->c.{st}[{i}]", "local")
    _check_names(out)
    return out


def _check_names(vs: list[Variable]) -> None:
    seen: dict[str, Variable] = {}
    for v in vs:
        if not all(_IDENTIFIER.match(part) for part in v.name.split(".")):
            raise GenerationError("FMU backend", f"variable {v.name!r} is no identifier")
        if v.name in seen:
            raise GenerationError("FMU backend", f"two variables are named {v.name!r} (a "
                                  f"{seen[v.name].kind} and a {v.kind}); rename one in the "
                                  "spec")
        seen[v.name] = v


def guid(meta: dict) -> str:
    """The FMU's GUID: fixed by the spec's sha256 and the generator (same spec, same FMU)."""
    digest = hashlib.sha256(f"{meta['spec_sha256']} {GENERATED_BY} fmi2-cs".encode()).digest()
    return "{" + str(uuid.UUID(bytes=digest[:16], version=4)) + "}"


def _header(inp: PackageInput, comment: str) -> list[str]:
    lines = header(inp.spec, comment)
    return [*lines[:-1], lines[-1] + " --fmu"]  # the command that makes this file


def render(inp: PackageInput) -> dict[str, str]:
    """``NAME_fmu.c`` and ``modelDescription.xml`` of the controller FMU."""
    meta, name = inp.metadata, inp.name
    vs = variables(meta)
    sim = meta["simulation"]
    units = sorted({v.unit for v in vs if v.unit})
    ctx = dict(
        name=name, NAME=name.upper(), model=f"{name}_controller", variables=vs,
        inputs=[v for v in vs if v.kind == "input"],
        outputs=[v for v in vs if v.kind == "output"], guid=guid(meta),
        generator=GENERATED_BY, summary=inp.spec.summary or "", units=units,
        stop_time=repr(float(sim["T"])), step_size=repr(float(sim["dt"])),
        header_c=_header(inp, "//"), header_xml=[ln.strip() for ln in _header(inp, "")],
        regenerate=_header(inp, "")[-1].split("Regenerate with: ", 1)[1],
        n_q=len(meta["coordinates"]), n_v=len(meta["velocities"]), n_tau=len(meta["inputs"]))
    env = environment()
    return {f"{name}_fmu.c": env.get_template(f"{TEMPLATES}/fmu.c.j2").render(**ctx),
            "modelDescription.xml":
                env.get_template(f"{TEMPLATES}/modelDescription.xml.j2").render(**ctx)}


__all__ = ["TEMPLATES", "Variable", "guid", "render", "variables"]
