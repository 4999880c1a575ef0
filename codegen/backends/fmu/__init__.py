"""The FMU backend: the controller, and the plant, as FMI 2.0 co-simulation FMUs.

``render(inp)`` gives the texts of two FMUs, by folder: ``controller/`` holds
``NAME_controller_fmu.c`` (the FMI 2.0 functions around ``NAME_controller_step`` of the
standalone C, :mod:`codegen.backends.c`) and its ``modelDescription.xml``; ``plant/`` holds
``NAME_plant_fmu.c`` (the reduced dynamics (6)-(7) through the CasADi C of the catalogue's
``plant``, integrated by RK4) and its ``modelDescription.xml``.
:func:`codegen.build.fmu.build_fmu` compiles and zips each (:func:`artefacts`: an opt-in
backend of :data:`codegen.backends.BACKENDS`, ``generate --fmu``).

Each FMU's variables are one list (:func:`controller_variables`, :func:`plant_variables`)
that both of its templates iterate. The controller: the measured q and v are inputs (the
spec's coordinates and velocities), τ the outputs (the spec's inputs), every runtime
parameter a tunable parameter ``p.NAME`` (a namespace, as a gain may share its name with a
coordinate: ``phi`` in knife_edge), the controller states locals ``state.NAME`` by their
layout names (``state.m0_hat``). τ is the law at the current communication point (direct
feedthrough) and ``fmi2DoStep(t, h)`` advances the states as ``Controller.step(t, q, v,
h)`` does. With ``step_ref`` (planar symmetry) the controller also has the reference
inputs ``x_ref.x1``, ``u_ref.u1``, ``du_ref.du1``, ... and the Boolean input
``use_reference`` (start false): true, τ and ``fmi2DoStep`` are ``NAME_controller_step_ref``'s
(appended after the other variables, whose value references stay). The plant: τ and the disturbance ``d.NAME`` (τ_d1 per velocity) are inputs, q
and v outputs with the spec's initial state as start values, θ ``theta_true.NAME`` and the
known constants ``p.NAME`` tunable parameters. The names follow the one scheme of
:mod:`codegen.spec.names` (a coordinate or input is never a block name: ``theta`` beside
``theta_true.m0``, never beside ``theta.m0``).
"""

from __future__ import annotations

import hashlib
import re
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from codegen.backends.c import internal_only, parameter_rules, physical_rules
from codegen.backends.common import GENERATED_BY, PackageInput, casadi_c, environment, header
from codegen.build.compile import BuildOptions
from codegen.build.fmu import build_fmu, check_compiler, fmu_platform
from codegen.errors import ArgumentError, GenerationError

#: the backend's folder under ``templates/``
TEMPLATES = "fmu"
#: every part of a variable name: an identifier (spec names passed the spec's check)
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


@dataclass(frozen=True)
class Variable:
    """One FMI scalar variable: name, value reference, causality, variability, initial
    (None: the FMI default), start value (None: computed), description, the C lvalue that
    holds it in the instance ``s``, its unit and its FMI type (``Real`` or ``Boolean``)."""

    name: str
    vr: int
    causality: str
    variability: str
    initial: str | None
    start: float | None
    description: str
    c_ref: str
    unit: str | None = None
    type: str = "Real"

    @property
    def kind(self) -> str:
        return self.causality


class _Vars(list):
    def add(self, name, causality, start, description, c_ref, unit=None, *,
            variability="continuous", initial=None, fmi_type="Real"):
        self.append(Variable(name, len(self), causality, variability, initial, start,
                             description, c_ref, unit, fmi_type))


def _units(meta: dict, group: str, names: list[str]) -> list[str | None]:
    units = (meta.get("velocity_units") if group == "velocities" else
             (meta.get("units") or {}).get(group))
    return list(units) if units and len(units) == len(names) else [None] * len(names)


def controller_variables(meta: dict) -> list[Variable]:
    """The controller FMU's variables in value-reference order: inputs q, v; outputs τ;
    parameters ``p.NAME``; locals ``state.NAME``."""
    out = _Vars()
    q, v, tau = meta["coordinates"], meta["velocities"], meta["inputs"]
    for i, (nm, u) in enumerate(zip(q, _units(meta, "coordinates", q), strict=True)):
        out.add(nm, "input", 0.0, f"measured coordinate {nm} of q", f"s->q[{i}]", u)
    for i, (nm, u) in enumerate(zip(v, _units(meta, "velocities", v), strict=True)):
        out.add(nm, "input", 0.0, f"measured velocity {nm} of v (qdot = S(q) v)", f"s->v[{i}]",
                u)
    for i, (nm, u) in enumerate(zip(tau, _units(meta, "inputs", tau), strict=True)):
        out.add(nm, "output", None, f"control input {nm}: the law (31) at the current "
                "communication point", f"s->tau[{i}]", u, initial="calculated")
    for i, (nm, val) in enumerate(zip(meta["p_names"], meta["p_default"], strict=True)):
        out.add(f"p.{nm}", "parameter", float(val), f"runtime parameter {nm} of p",
                f"s->c.p[{i}]", variability="tunable")
    blocks = {b["name"]: b for b in meta["state_layout"]["x"]}
    for st in meta["state_layout"]["controller"]:
        b = blocks[st]
        start = b.get("initial", [0.0] * b["size"])
        for i, nm in enumerate(b["names"]):
            what = (f"estimate of {meta['theta_names'][i]}" if st == "theta_hat"
                    and i < len(meta["theta_names"]) else f"controller state {st}[{i}]")
            out.add(f"state.{nm}", "local", float(start[i]),
                    f"{what} (advanced by fmi2DoStep)", f"s->c.{st}[{i}]", initial="exact")
    _reference_variables(out, meta)
    _check_names(out)
    return out


#: the reference inputs of the controller FMU: (block, component letter, what), in the
#: order of ``step_ref``'s ports x_ref, u_ref, du_ref (X_r, w_r, ẇ_r of the tracking law)
REFERENCE_INPUTS = (("x_ref", "x", "chained coordinate X_{i} of the reference"),
                    ("u_ref", "u", "chained input u_{i} of the reference"),
                    ("du_ref", "du", "time derivative of the chained input u_{i} of the "
                     "reference"))


def reference_sizes(meta: dict) -> dict[str, int] | None:
    """The sizes of ``step_ref``'s reference ports by name (None without ``step_ref``: a
    spec without planar symmetry)."""
    fns = meta["functions"]
    if "step_ref" not in fns:
        return None
    ports = fns["step_ref"]["inputs"][len(fns["step"]["inputs"]):]
    sizes = {p["name"]: p["rows"] * p["cols"] for p in ports}
    if list(sizes) != [b for b, _, _ in REFERENCE_INPUTS]:
        raise GenerationError("FMU backend", f"step_ref's reference ports {list(sizes)} are "
                              "not x_ref, u_ref, du_ref")
    return sizes


def _reference_variables(out: _Vars, meta: dict) -> None:
    """With ``step_ref``: after every other variable (the value references of the others
    stay), the reference inputs ``x_ref.x1``, ..., ``u_ref.u1``, ..., ``du_ref.du1``, ...
    (start 0) and the Boolean input ``use_reference`` (start false: the plain step)."""
    sizes = reference_sizes(meta)
    if sizes is None:
        return
    for block, letter, what in REFERENCE_INPUTS:
        for i in range(sizes[block]):
            out.add(f"{block}.{letter}{i + 1}", "input", 0.0,
                    what.format(i=i + 1) + " (used when use_reference is true)",
                    f"s->{block}[{i}]")
    out.add("use_reference", "input", 0.0, "true: tau and fmi2DoStep use the reference "
            "inputs (NAME_controller_step_ref, the frame's pose in p.goal_*); false: the "
            "spec's law (NAME_controller_step)".replace("NAME", meta["name"]),
            "s->use_reference", variability="discrete", fmi_type="Boolean")


def plant_variables(meta: dict, q0: list[float], v0: list[float]) -> list[Variable]:
    """The plant FMU's variables in value-reference order: inputs τ and ``d.NAME``;
    outputs q, v (start values ``q0``, ``v0``); parameters ``theta_true.NAME`` and the known
    constants ``p.NAME``."""
    out = _Vars()
    q, v, tau = meta["coordinates"], meta["velocities"], meta["inputs"]
    for i, (nm, u) in enumerate(zip(tau, _units(meta, "inputs", tau), strict=True)):
        out.add(nm, "input", 0.0, f"input {nm}, held over the communication step",
                f"s->tau[{i}]", u)
    for i, nm in enumerate(v):
        out.add(f"d.{nm}", "input", 0.0, f"disturbance tau_d1 along {nm} (M1 vdot = B1 tau "
                "- C1 v - G1 - d)", f"s->d[{i}]")
    for i, (nm, u) in enumerate(zip(q, _units(meta, "coordinates", q), strict=True)):
        out.add(nm, "output", float(q0[i]), f"coordinate {nm} of q", f"s->q[{i}]", u,
                initial="exact")
    for i, (nm, u) in enumerate(zip(v, _units(meta, "velocities", v), strict=True)):
        out.add(nm, "output", float(v0[i]), f"velocity {nm} of v (qdot = S(q) v)",
                f"s->v[{i}]", u, initial="exact")
    for i, (nm, val) in enumerate(zip(meta["physical_names"], meta["theta_true"],
                                      strict=True)):
        out.add(f"theta_true.{nm}", "parameter", float(val), f"physical parameter {nm}",
                f"s->theta[{i}]", variability="tunable")
    for i, nm in enumerate(meta["p_names"]):  # the known constants, in p's order
        if nm not in meta["known"]:
            continue
        out.add(f"p.{nm}", "parameter", float(meta["p_default"][i]), f"known constant {nm}",
                f"s->p[{i}]", variability="tunable")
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


def guid(meta: dict, kind: str = "controller") -> str:
    """An FMU's GUID: fixed by the spec's sha256, the generator and the kind
    (``"controller"`` or ``"plant"``), so the same spec gives the same FMU."""
    text = f"{meta['spec_sha256']} {GENERATED_BY} fmi2-cs" + ("" if kind == "controller"
                                                              else f" {kind}")
    digest = hashlib.sha256(text.encode()).digest()
    return "{" + str(uuid.UUID(bytes=digest[:16], version=4)) + "}"


#: the header line that names the command regenerating a file
REGEN = "Regenerate with: "


def _header(inp: PackageInput, comment: str) -> list[str]:
    lines = header(inp.spec, comment)
    i = next(k for k, ln in enumerate(lines) if REGEN in ln)
    lines[i] += " --fmu"  # the command that makes this file
    return lines


def _context(inp: PackageInput, kind: str, vs: list[Variable], sources: list[str]) -> dict:
    meta, name = inp.metadata, inp.name
    sim = meta["simulation"]
    outputs = [v for v in vs if v.causality == "output"]
    feedthrough = kind == "controller"  # τ depends on q, v; the plant's q, v on nothing
    deps = [v.vr + 1 for v in vs if v.causality == "input"] if feedthrough else []
    xml = [ln.strip() for ln in _header(inp, "")]  # the XML names the command in an attribute
    return dict(
        name=name, NAME=name.upper(), model=f"{name}_{kind}", kind=kind, variables=vs,
        outputs=outputs, dependencies=" ".join(map(str, deps)),
        initial_unknowns=[v for v in outputs if v.initial == "calculated"],
        guid=guid(meta, kind), generator=GENERATED_BY, summary=inp.spec.summary or "",
        units=sorted({v.unit for v in vs if v.unit}), sources=sources,
        stop_time=repr(float(sim["T"])), step_size=repr(float(sim["dt"])),
        header_c=_header(inp, "//"), header_xml=[ln for ln in xml if REGEN not in ln],
        regenerate=next(ln.split(REGEN, 1)[1] for ln in xml if REGEN in ln),
        n_q=len(meta["coordinates"]), n_v=len(meta["velocities"]), n_tau=len(meta["inputs"]),
        reals=[v for v in vs if v.type == "Real"],
        booleans=[v for v in vs if v.type == "Boolean"],
        ref=reference_sizes(meta) if kind == "controller" else None)


def initial_state(inp: PackageInput) -> tuple[list[float], list[float]]:
    """The spec's initial q and v (q from ``[simulation] Z0`` by Newton on the catalogue's
    ``Z`` and ``Z_jacobian`` at the default p, as the package's ``q_from_Z`` does)."""
    meta = inp.metadata
    sim = meta["simulation"]
    n = len(meta["coordinates"])
    v0 = [float(x) for x in (sim.get("v0") or [0.0] * len(meta["velocities"]))]
    if sim.get("q0") is not None:
        return [float(x) for x in sim["q0"]], v0
    fz, fj = inp.catalogue.functions["Z"], inp.catalogue.functions["Z_jacobian"]
    p, z0, q = np.asarray(meta["p_default"], float), np.asarray(sim["Z0"], float), np.zeros(n)
    for _ in range(100):
        r = np.asarray(fz(q, p)).ravel() - z0
        if np.linalg.norm(r) < 1e-12:
            return q.tolist(), v0
        q = q - np.linalg.solve(np.asarray(fj(q, p)), r)
    raise GenerationError("FMU backend", f"no q with Z(q) = {sim['Z0']} for the plant's "
                          "start values")


def _plant_c(inp: PackageInput) -> dict:
    """The CasADi C of the catalogue's ``plant`` (static) and its argument bindings."""
    name = inp.name
    plant = inp.catalogue.functions["plant"]
    ins = plant.sx_in()
    fn = ca.Function(f"{name}_plant_eval", ins, plant.call(ins), plant.name_in(),
                     plant.name_out())
    port = {"q": "q", "v": "v", "tau": "s->tau", "d": "s->d", "theta": "s->theta",
            "p": "s->p", "qdot": "qdot", "vdot": "vdot"}
    try:
        args = [port[n] for n in plant.name_in()]
        res = [port[n] for n in plant.name_out()]
    except KeyError as exc:
        raise GenerationError("FMU backend", f"the plant has a port {exc.args[0]!r} the FMU "
                              "does not know") from None
    return dict(c_plant=fn.name(), casadi_plant_c=internal_only(
        casadi_c([fn], f"{name}_plant_fmu.c"), fn.name()), plant_args=args, plant_res=res,
        sz_arg=fn.sz_arg(), sz_res=fn.sz_res(), sz_iw=fn.sz_iw(), sz_w=fn.sz_w())


def render(inp: PackageInput) -> dict[str, str]:
    """The texts of both FMUs: ``controller/…`` and ``plant/…`` (C and modelDescription)."""
    meta, name = inp.metadata, inp.name
    env = environment()
    xml = env.get_template(f"{TEMPLATES}/modelDescription.xml.j2")
    cv = controller_variables(meta)
    ctx = _context(inp, "controller", cv, [f"{name}_controller_fmu.c", f"{name}_controller.c"])
    out = {f"controller/{name}_controller_fmu.c":
           env.get_template(f"{TEMPLATES}/controller_fmu.c.j2").render(**ctx),
           "controller/modelDescription.xml": xml.render(**ctx)}
    q0, v0 = initial_state(inp)
    pv = plant_variables(meta, q0, v0)
    ctx = _context(inp, "plant", pv, [f"{name}_plant_fmu.c"])
    ctx.update(_plant_c(inp), q0=q0, v0=v0, p_default=[float(x) for x in meta["p_default"]],
               theta_default=[float(x) for x in meta["theta_true"]],
               n_p=len(meta["p_default"]), n_theta=len(meta["theta_true"]),
               theta_rules=physical_rules([v.name for v in pv
                                                if v.c_ref.startswith("s->theta[")]),
               p_rules=parameter_rules(inp))
    out[f"plant/{name}_plant_fmu.c"] = env.get_template(
        f"{TEMPLATES}/plant_fmu.c.j2").render(**ctx)
    out["plant/modelDescription.xml"] = xml.render(**ctx)
    return out


def check(build: BuildOptions) -> None:
    """The FMU is compiled C: refused before any work when compiling is off or there is
    no compiler."""
    if not build.compile:
        raise ArgumentError("fmu", "the FMU is compiled C: it cannot be built with "
                            "--no-compile (compile=False)")
    check_compiler(build)
    fmu_platform()


def sources(inp: PackageInput, files: Mapping[str, str]) -> dict[str, dict[str, str]]:
    """The files of each FMU by its model identifier: the controller FMU (the standalone
    C controller of ``files``, the package's texts, and this backend's wrapper) and the
    plant FMU (its C only), each with its ``modelDescription.xml``."""
    name = inp.name
    texts = render(inp)
    out: dict[str, dict[str, str]] = {}
    for kind in ("controller", "plant"):
        own = {rel.split("/", 1)[1]: text for rel, text in texts.items()
               if rel.startswith(f"{kind}/")}
        if kind == "controller":
            own.update({f: files[f] for f in (f"{name}_controller.c", f"{name}_controller.h")})
        out[f"{name}_{kind}"] = own
    return out


def artefacts(inp: PackageInput, files: Mapping[str, str]
              ) -> Callable[[BuildOptions, Path], None]:
    """The FMUs' texts now (so a template error comes before the install), and the step
    that compiles and zips ``NAME_controller.fmu`` and ``NAME_plant.fmu`` into the
    package's folder."""
    texts = sources(inp, files)

    def build(cfg: BuildOptions, folder: Path) -> None:
        for model, srcs in texts.items():
            build_fmu(cfg, model, srcs, folder / f"{model}.fmu")

    return build


__all__ = ["TEMPLATES", "Variable", "artefacts", "check", "controller_variables", "guid",
           "initial_state", "plant_variables", "render", "sources"]
