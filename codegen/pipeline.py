"""The pipeline: spec → derivation → law → CasADi functions → backends → installed package.

Layout of ``OUT/NAME/``: ``__init__.py`` (functions, metadata, Controller, simulate),
``metadata.json``, ``NAME_functions.c`` and ``NAME_simulation.c`` (CasADi C of every
function) and their shared library ``NAME_functions.so`` with its build record
``NAME_functions.build.json`` (the library's sha256), ``casadi/*.casadi`` (serialized
fallbacks), ``NAME_controller.c/.h`` and ``main.c`` (standalone C, no CasADi needed).
Same spec, same generator version → same bytes.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from codegen.backends import PackageInput, render_all, selected
from codegen.backends.common import GENERATED_BY
from codegen.backends.metadata import metadata
from codegen.backends.python import c_sources
from codegen.build import (
    BuildOptions,
    check_target,
    compile_library,
    install,
    write_build_record,
)
from codegen.errors import (
    OverBudget,
    ResourceError,
    TimeLimitError,
    hard_limit,
)
from codegen.laws import LawDesign, design_law
from codegen.laws.registry import known_laws
from codegen.model.derive import Derivation, current_time_limit, derive, describe_size
from codegen.numeric.closed_loop import chunked
from codegen.numeric.functions import CasadiModel, build_casadi
from codegen.spec.reader import ModelSpec, load_model
from codegen.symbolic import fixed_sympy_random

CHUNK = 1000


@dataclass(frozen=True)
class DeriveOptions:
    """Options of the symbolic stages: the chained form (the spec's transform, or
    ``"auto"``: always search), the control law (a name registered in ``nhcodegen.laws``,
    :mod:`codegen.laws.registry`; None: the spec's ``[controller] law``) and the time both
    may take together (None: derive's default, 600 s)."""

    chained: str = "spec"
    law: str | None = None
    time_limit: float | None = None


@dataclass(frozen=True)
class RuntimeOptions:
    """Options baked into the package's runtime: steps per compiled closed-loop chunk."""

    chunk: int = CHUNK


@dataclass(frozen=True)
class GenerateConfig:
    """Options of :func:`generate` by level: derivation, build (compiler and flags,
    :class:`~codegen.build.BuildOptions`) and runtime; the CLI maps its flags onto these."""

    out: Path = Path("generated")
    derive: DeriveOptions = field(default_factory=DeriveOptions)
    build: BuildOptions = field(default_factory=BuildOptions)
    runtime: RuntimeOptions = field(default_factory=RuntimeOptions)


@dataclass(frozen=True)
class Generated:
    """Where the package went, and the time per stage."""

    path: Path
    compiled: bool
    timings: dict = field(default_factory=dict)


def package_input(d: Derivation, law: LawDesign, cm: CasadiModel, chunk: int = CHUNK
                  ) -> PackageInput:
    """The catalogue (with the chunked loops of ``chunk`` steps) and the metadata."""
    from codegen.numeric.stepsize import estimate_step_size

    name = d.spec.name
    loops = {
        "sim_chunk": chunked(cm.sim_step, f"{name}_sim_chunk", chunk),
        "sim_chunk_sampled": chunked(cm.sim_step_sampled, f"{name}_sim_chunk_sampled", chunk)}
    for key in ("sim_step_z", "sim_step_sampled_z"):
        if key in cm.functions:  # the lean loop in chained coordinates
            ck = key.replace("sim_step", "sim_chunk")
            loops[ck] = chunked(cm.functions[key], f"{name}_{ck}", chunk)
    cat = cm.catalogue(loops)
    try:
        step_size = estimate_step_size(d, law, cm).as_metadata()
    except (ValueError, RuntimeError, ArithmeticError):
        step_size = None
    return PackageInput(derivation=d, law=law, model=cm, catalogue=cat,
                        metadata=metadata(d, law, cat, chunk, step_size))


def generate(spec: ModelSpec | Derivation | str | Path, cfg: GenerateConfig | None = None, *,
             progress: Callable[[str], None] | None = None) -> Generated:
    """Spec → compiled package in ``cfg.out / NAME``, atomically (temp dir + rename, locked).

    ``spec`` may also be a finished :class:`Derivation` (then ``cfg.derive.chained`` is not used).
    On any failure the existing package is left as it was and no partial directory stays.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import codegen
    >>> out = Path(tempfile.mkdtemp())
    >>> g = codegen.generate("unicycle", codegen.GenerateConfig(
    ...     out=out, build=codegen.BuildOptions(compile=False)))
    >>> g.path == out / "unicycle", g.compiled
    (True, False)
    >>> sorted(p.name for p in g.path.glob("*.json"))
    ['metadata.json']
    """
    cfg = cfg or GenerateConfig()
    say = progress or (lambda _m: None)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    d = spec if isinstance(spec, Derivation) else None
    if isinstance(spec, Derivation):
        spec = spec.spec
    elif isinstance(spec, str | Path):
        spec = load_model(spec)
    target = Path(cfg.out) / spec.name
    check_target(target)  # before the work; again under the lock
    backends = selected(cfg.build.opt_in)
    for b in backends:
        if b.check is not None:
            b.check(cfg.build)
    opts = cfg.derive
    seconds = current_time_limit() if opts.time_limit is None else opts.time_limit
    t_end = time.monotonic() + seconds
    if d is None:
        d = derive(spec, chained=opts.chained, progress=say, time_limit=seconds)
    timings["derive"] = time.perf_counter() - t0
    say("control law (23)-(33)")
    t1 = time.perf_counter()
    law, cm = law_stage(d, seconds, max(t_end - time.monotonic(), 1e-3), opts.law)
    timings["law"] = time.perf_counter() - t1
    say("C code")
    t2 = time.perf_counter()
    inp = package_input(d, law, cm, cfg.runtime.chunk)
    files, fns = render_all(inp, backends), dict(inp.catalogue.functions)
    builds = {b.name: b.artefacts(inp, files) for b in backends if b.artefacts is not None}
    timings["codegen"] = time.perf_counter() - t2
    compiled: list[bool] = []

    def fill(tmp: Path) -> None:
        (tmp / "casadi").mkdir()
        for key, f in fns.items():
            f.save(str(tmp / "casadi" / f"{key}.casadi"))
        if cfg.build.compile:
            say("compiling")
            t3 = time.perf_counter()
            lib = tmp / f"{spec.name}_functions.so"
            err = compile_library(cfg.build, [tmp / f for f in c_sources(spec.name, sorted(fns))],
                                  lib)
            timings["compile"] = time.perf_counter() - t3
            if err:
                warnings.warn(f"{spec.name}: {err}; the package falls back to the "
                              "serialized CasADi functions (slower)", stacklevel=4)
            else:  # staleness is decided from this record, never by loading the library
                write_build_record(cfg.build, lib, spec.sha256, GENERATED_BY)
            compiled.append(not err)
        for key, build in builds.items():  # the opt-in backends' compiled files
            say(key.upper())
            t4 = time.perf_counter()
            build(cfg.build, tmp)
            timings[key] = time.perf_counter() - t4

    install(target, files, fill)
    timings["total"] = time.perf_counter() - t0
    return Generated(path=target, compiled=any(compiled), timings=timings)


def reference_design(d: Derivation, law: LawDesign) -> LawDesign | None:
    """The tracking law around ``law``'s kinematic law, for the package's ``step_ref``:
    only for a spec with planar symmetry (the goal frame) and a law built on the dynamic
    layer (a :class:`~codegen.laws.registry.LawPlugin` with a ``kinematic`` hook)."""
    from codegen.laws.dynamic_program import design_from
    from codegen.laws.registry import load_law
    from codegen.laws.tracking.law import control_law as tracking_law

    plugin = load_law(law.kind) if law.kind in known_laws() else None
    if law.goal is None or plugin is None or plugin.kinematic is None:
        return None
    opts = d.spec.controller.law_options if law.kind == d.spec.controller.law else None
    return design_from(tracking_law(d, plugin.kinematic(opts)), "tracking")


def law_stage(d: Derivation, seconds: float, remaining: float, kind: str | None = None
              ) -> tuple[LawDesign, CasadiModel]:
    """The law ``kind`` (None: the spec's) and its CasADi functions, within what is left
    of the budget."""
    stage = "control law (23)-(33)"
    limit = None
    try:
        with hard_limit(remaining) as limit, fixed_sympy_random():
            law = design_law(d, kind)
            return law, build_casadi(law, d.spec.name, reference_design(d, law))
    except OverBudget as exc:
        if exc.token is not limit:
            raise
        raise TimeLimitError(d.spec.source, seconds, stage, describe_size(d.skew)) from None
    except (RecursionError, MemoryError, OverflowError) as exc:
        raise ResourceError(d.spec.source, stage, exc, describe_size(d.skew)) from None


__all__ = ["CHUNK", "GENERATED_BY", "BuildOptions", "DeriveOptions", "GenerateConfig",
           "RuntimeOptions", "Generated", "generate", "law_stage",
           "package_input"]
