"""``metadata.json`` of a generated package: names, layouts, defaults, provenance.

The contract between the generator and every backend (the Python runtime, the C binding
and the FMU read it), so it lives beside the backends, not inside one of them.
"""

from __future__ import annotations

from pathlib import Path

from codegen.backends.common import GENERATED_BY
from codegen.laws.design import LawDesign
from codegen.model.derive import Derivation
from codegen.model.regressor import base_value, must_be_positive
from codegen.numeric.catalogue import Catalogue
from codegen.numeric.plan_functions import domain_at_origin
from codegen.rules import to_json
from codegen.spec.units import velocity_units

#: the version of the metadata.json layout, raised when a key is renamed or changes its
#: meaning; the shipped runtime refuses a package whose version is newer than its own
#: ``SCHEMA_VERSION`` (tests/test_guards.py keeps the two equal)
SCHEMA_VERSION = 1


def metadata(d: Derivation, law: LawDesign, cat: Catalogue, chunk: int,
             step_size: dict | None) -> dict:
    """The ``metadata`` dict of the generated package (JSON-serializable).

    ``functions`` and ``state_layout`` are the function catalogue (every function's named
    inputs and outputs with their sizes; the blocks of x and y), from which the runtime,
    the C binding and the tools take every index. ``step_size`` holds the safe and
    suggested dt of :mod:`codegen.numeric.stepsize` (None when the closed loop could not
    be linearised).
    """
    spec = d.spec
    sim = spec.simulation
    return {
        "schema_version": SCHEMA_VERSION,
        "name": spec.name,
        "summary": spec.summary,
        "coordinates": [s.name for s in d.q],
        "angles": [s.name for s in spec.angles],
        "velocities": [s.name for s in d.v],
        # labels too, read off S (None where S does not tell): the FMUs' velocity units
        "velocity_units": velocity_units(d.S, d.q, spec.angles, spec.units["coordinates"]),
        "inputs": list(spec.inputs),
        # labels only (figures, saved results): parallel to coordinates and inputs
        "units": spec.units,
        "n": len(d.q), "m": len(d.v), "r": spec.r,
        "chains": d.chains,
        "Z": [str(e) for e in law.bound("Z")],
        "domain": [str(e) for e in d.domain],
        "theta_names": [s.name for s in d.theta],
        "theta_definitions": [str(b.definition) for b in d.base],
        "physical_names": [p.symbol.name for p in spec.unknown],
        "theta_true": [p.true for p in spec.unknown],
        "theta_hat0": [base_value(b, spec, "estimate") for b in d.base],
        # base parameters that are positive for every physical value (masses, inertias,
        # Ic + m d^2): an estimate below zero has left the physical region
        "theta_positive": [must_be_positive(b, spec) for b in d.base],
        "known": {s.name: v for s, v in spec.known},
        "law": law.kind,
        "kinematic": spec.controller.kinematic,
        "p_names": list(law.parameter_names),
        # the rule book's table on p (codegen.rules): what Python, C and the FMU check
        "rules": to_json(law.rules),
        "p_default": list(law.defaults),
        # goal poses (codegen.laws.goal): the keys of a goal and their entries of p
        "goal": None if law.goal is None else {
            "keys": list(law.goal.keys), "p_names": [g.name for g in law.goal.parameters]},
        # the planner (issue 26): [limits], the planar motion, the domain's scale at q*
        "limits": spec.limits.as_metadata(),
        "planar": None if spec.planar is None else {
            "positions": [[a.name, b.name] for a, b in spec.planar.positions],
            "headings": [h.name for h in spec.planar.headings]},
        "domain_origin": domain_at_origin(law),
        "switching": law.switching,
        "adaptation": spec.controller.adaptation,
        "heat": spec.controller.heat.kind,
        "simulation": {
            "q0": list(sim.q0) if sim.q0 else None,
            "Z0": list(sim.Z0) if sim.Z0 else None,
            "v0": list(sim.v0) if sim.v0 else None,
            "T": sim.T, "dt": sim.dt, "disturbance": sim.disturbance, "hold": sim.hold,
            "seed": sim.seed,
        },
        "step_size": step_size,
        "state_names": cat.layout.x.names,
        "state_layout": cat.layout.as_metadata(),
        "functions": cat.as_metadata(),
        "chunk": chunk,
        "spec_source": Path(spec.source).name,
        "spec_sha256": spec.sha256,
        "generator": GENERATED_BY,
    }
