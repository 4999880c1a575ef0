"""Model specs: TOML files describing a nonholonomic mechanical system (eqs. 1-2).

A spec is read with :mod:`tomllib`, every expression string is parsed by
:func:`codegen.spec.expr.parse_expr` (an AST whitelist, never ``eval``), and the result is
a frozen :class:`~codegen.spec.schema.ModelSpec`. Structural checks that need the
derivation (rank of B1, J S = 0, ...) happen in the later stages; this module checks keys,
types, shapes, names and numbers, one section of the file after the other (the first
problem found is the one reported).
"""

from __future__ import annotations

import difflib
import hashlib
import tomllib
from pathlib import Path
from typing import NamedTuple

import sympy as sp

from codegen.errors import SpecError
from codegen.spec.controller import check_estimates, read_controller
from codegen.spec.expr import parse_expr, parse_matrix
from codegen.spec.families import family_help, family_member, family_text
from codegen.spec.limits import read_limits
from codegen.spec.names import name_problem
from codegen.spec.schema import (
    ChainedSpec,
    ControllerSpec,
    HeatSpec,
    ModelSpec,
    Planar,
    SimulationSpec,
    UnknownParam,
)
from codegen.spec.tree import TreeReader, finite_float
from codegen.spec.units import default_units, read_units
from codegen.symbolic.simplify import simp

__all__ = [
    "MODELS_DIR",
    "ChainedSpec",
    "ControllerSpec",
    "HeatSpec",
    "ModelSpec",
    "SimulationSpec",
    "UnknownParam",
    "list_models",
    "load_model",
    "parse_spec",
    "resolve",
]

#: the bundled specs, ``codegen/models/*.toml``
MODELS_DIR = Path(__file__).resolve().parent.parent / "models"

TOP_KEYS = {"name", "summary", "description", "coordinates", "inputs", "parameters",
            "dynamics", "constraints", "chained", "controller", "simulation", "limits"}


# --------------------------------------------------------------------------------------
# files


def list_models() -> list[str]:
    """Names of the bundled models (``codegen/models/*.toml``).

    Returns
    -------
    list of str
        The file stems, sorted; each one is accepted by :func:`load_model`.

    Examples
    --------
    >>> names = list_models()
    >>> "unicycle" in names
    True
    >>> names == sorted(names)
    True
    """
    return sorted(p.stem for p in MODELS_DIR.glob("*.toml"))


def resolve(name_or_path: str | Path) -> Path:
    """Map a bundled model name or a path to the spec file.

    A bare word (a str with no path separator and no ``.toml``) names a bundled model when
    one exists, so a file or directory of that name in the current directory cannot shadow
    it; anything else, and a :class:`~pathlib.Path`, is a path.

    Parameters
    ----------
    name_or_path : str or Path
        A bundled model name (``"unicycle"``) or the path of a TOML file.

    Returns
    -------
    Path
        The spec file.

    Raises
    ------
    SpecError
        No such file and no bundled model of that name (with a close match, if any); a
        family target (``trailers:K``, which has no file: see :func:`load_model`).

    Examples
    --------
    >>> resolve("unicycle").name
    'unicycle.toml'
    """
    if family_member(name_or_path) is not None:
        raise SpecError(str(name_or_path), "", "a member of a model family: generated text, "
                        "no file (load it with load_model)")
    p = Path(name_or_path)
    text = str(name_or_path)
    bare = isinstance(name_or_path, str) and "/" not in text and p.suffix != ".toml"
    if bare and (MODELS_DIR / f"{text}.toml").is_file():
        return MODELS_DIR / f"{text}.toml"
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise SpecError(str(p), "", "no such spec file")
        return p
    bundled = MODELS_DIR / f"{name_or_path}.toml"
    if bundled.is_file():
        return bundled
    names = list_models()
    close = difflib.get_close_matches(str(name_or_path), names, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise SpecError(str(name_or_path), "", f"not a spec file nor a bundled model{hint}; "
                    f"bundled: {', '.join(names)}; families: {family_help()}")


def load_model(name_or_path: str | Path) -> ModelSpec:
    """Read and validate a spec, by bundled name or by path.

    A str ``FAMILY:K`` names a member of a model family (:mod:`codegen.spec.families`,
    ``trailers:K`` for K = 0..8): its TOML text is generated, then read like a file (a file
    of that name in the current directory does not shadow it).

    Parameters
    ----------
    name_or_path : str or Path
        A bundled model name (see :func:`list_models`), a family member
        (``"trailers:3"``) or the path of a TOML spec file.

    Returns
    -------
    ModelSpec
        The validated spec; its ``source`` is the file name for a bundled model, the
        target (``trailers:3``) for a family member, the path otherwise, and ``sha256`` the
        hash of the file's bytes (of the generated text).

    Raises
    ------
    SpecError
        A missing or unreadable file, invalid TOML or UTF-8, or a bad key, type, shape,
        name or number; the message is one line ``file: key: problem``.
    ExpressionError
        An expression string outside the grammar of :mod:`codegen.spec.expr` (a
        subclass of SpecError).

    Examples
    --------
    >>> spec = load_model("unicycle")
    >>> spec.name
    'unicycle'
    >>> spec.q
    (x, y, theta)
    >>> (spec.n, spec.m, spec.r)
    (3, 2, 2)
    >>> spec.source
    'unicycle.toml'
    >>> load_model("trailers:3").n
    6
    >>> load_model("trailers:3").name
    'trailers_3'
    """
    if family_member(name_or_path) is not None:
        assert isinstance(name_or_path, str)
        # a member of a model family (codegen.spec.families): generated text, no file
        return _parse_bytes(family_text(name_or_path).encode("utf-8"), name_or_path)
    path = resolve(name_or_path)
    return _parse_bytes(path.read_bytes(),
                        path.name if path.parent == MODELS_DIR else str(path))


def _parse_bytes(raw: bytes, source: str) -> ModelSpec:
    """A spec's bytes (a file's or a family member's text) to the validated spec."""
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise SpecError(source, "", "not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(source, "", f"invalid TOML: {exc}") from None
    except RecursionError as exc:
        raise SpecError(source, "", "invalid TOML: nested too deeply (RecursionError)") from exc
    return parse_spec(data, source=source, sha256=hashlib.sha256(raw).hexdigest())


# --------------------------------------------------------------------------------------
# the spec, section by section


def parse_spec(data: dict, *, source: str, sha256: str = "") -> ModelSpec:
    """Validate a TOML tree and build the :class:`~codegen.spec.schema.ModelSpec`.

    The sections are read in the order of a spec file: name and summary, the declared
    names (coordinates, inputs, parameters), ``[dynamics]``, ``[constraints]``,
    ``[chained]``, ``[controller]``, ``[simulation]``.

    Parameters
    ----------
    data : dict
        The tree returned by :func:`tomllib.loads`.
    source : str
        The spec's name in error messages (a file name or path).
    sha256 : str, optional
        The hash of the file's bytes, recorded in the spec.

    Returns
    -------
    ModelSpec

    Raises
    ------
    SpecError
        The first bad key, type, shape, name or number found.

    Examples
    --------
    >>> parse_spec({"name": "demo"}, source="demo.toml")
    Traceback (most recent call last):
    ...
    codegen.errors.SpecError: demo.toml: coordinates.q: missing key (a list of names)
    """
    rd = TreeReader(source)
    name, summary = _read_header(rd, data)
    decl = _read_declarations(rd, data)
    q = tuple(sp.Symbol(nm, real=True) for nm in decl.q)
    qdot = tuple(sp.Symbol(f"{nm}_dot", real=True) for nm in decl.q)
    angles = tuple(s for s in q if s.name in decl.angles)
    planar = _read_planar(rd, data, q, angles)
    coordinate_units, input_units = _read_units(rd, data, decl)
    unknown = _read_unknown(rd, decl.unknown)
    known = _read_known(rd, decl.known)

    syms: dict[str, sp.Basic] = {s.name: s for s in q}
    syms.update({p.symbol.name: p.symbol for p in unknown})
    syms.update({s.name: s for s, _ in known})
    with_qdot = dict(syms)
    with_qdot.update({s.name: s for s in qdot})

    n = len(q)
    M, C, G, B = _read_dynamics(rd, data, q, qdot, syms, with_qdot, len(decl.inputs))
    J, S, m = _read_constraints(rd, data, syms, n)
    chained = _parse_chained(rd, data, syms, n, m)
    lengths = tuple(len(c) for c in chained.chains) if chained.chains else None
    controller = read_controller(rd, data, m, len(unknown), n, len(decl.inputs), lengths)
    simulation = _parse_simulation(rd, data, n, m)
    limits = read_limits(rd, data, tuple(decl.q), m, planar)
    return ModelSpec(
        name=name, source=source, sha256=sha256, summary=summary, q=q, angles=angles,
        qdot=qdot, inputs=tuple(decl.inputs), unknown=unknown, known=known, M=M, C=C,
        G=G, B=B, J=J, S=S, chained=chained, controller=controller, simulation=simulation,
        planar=planar, coordinate_units=coordinate_units, input_units=input_units,
        limits=limits)


def _read_header(rd: TreeReader, data: dict) -> tuple[str, str]:
    """Top-level keys, the model name and the summary."""
    for k in data:
        if k not in TOP_KEYS:
            close = difflib.get_close_matches(k, sorted(TOP_KEYS), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise rd.fail(k, f"unknown top-level key{hint}")
    name = data.get("name")
    if name is None:
        raise rd.fail("name", "missing (the model name: letters, digits, _)")
    problem = name_problem(name, kind="model")
    if problem:
        raise rd.fail("name", problem)
    summary = data.get("summary", "")
    if not isinstance(summary, str):
        raise rd.fail("summary", "expected a string")
    return name, summary


class _Declared(NamedTuple):
    """The names a spec declares, each checked once, and the raw parameter tables."""

    q: list[str]
    angles: list[str]
    inputs: list[str]
    unknown: dict
    known: dict


def _read_declarations(rd: TreeReader, data: dict) -> _Declared:
    """Coordinates, angles, inputs and parameter names: valid, distinct identifiers."""
    qnames = rd.names(data, "coordinates.q")
    if not qnames:
        raise rd.fail("coordinates.q", "needs at least one coordinate")
    anames = rd.names(data, "coordinates.angles", required=False)
    inputs = rd.names(data, "inputs.names")
    if not inputs:
        raise rd.fail("inputs.names", "needs at least one input")
    params = rd.table(data, "parameters", required=False)
    unknown_t = rd.table(params, "unknown", required=False) if params else {}
    known_t = rd.table(params, "known", required=False) if params else {}

    declared: dict[str, str] = {}

    def declare(nm: str, key: str) -> None:
        kind = ("known" if key == "parameters.known" else
                "bare" if key in ("coordinates.q", "inputs.names") else "name")
        problem = name_problem(nm, kind=kind)
        if problem:
            raise rd.fail(key, problem)
        if nm in declared:
            raise rd.fail(key, f"duplicate name {nm!r} (already declared in {declared[nm]})")
        declared[nm] = key

    for nm in qnames:
        declare(nm, "coordinates.q")
    for nm in anames:
        if nm not in qnames:
            raise rd.fail("coordinates.angles", f"{nm!r} is not a coordinate in coordinates.q")
    for nm in inputs:
        declare(nm, "inputs.names")
    for nm in unknown_t:
        declare(nm, "parameters.unknown")
    for nm in known_t:
        declare(nm, "parameters.known")
    return _Declared(qnames, anames, inputs, unknown_t, known_t)


_COORDINATE_KEYS = ("q", "angles", "position", "headings", "units")
_INPUT_KEYS = ("names", "units")


def _read_units(rd: TreeReader, data: dict,
                decl: _Declared) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``[coordinates] units`` and ``[inputs] units`` (labels; SI where not declared)."""
    inputs = rd.table(data, "inputs")
    for k in inputs:
        if k not in _INPUT_KEYS:
            raise rd.fail(f"inputs.{k}", f"unknown key ({', '.join(_INPUT_KEYS)})")
    q_default, in_default = default_units(decl.q, decl.angles, len(decl.inputs))
    return (read_units(rd, rd.table(data, "coordinates"), "coordinates", decl.q, q_default),
            read_units(rd, inputs, "inputs", decl.inputs, in_default))


def _read_planar(rd: TreeReader, data: dict, q: tuple[sp.Symbol, ...],
                 angles: tuple[sp.Symbol, ...]) -> Planar | None:
    """``position`` (an x, y pair of coordinates, or a list of pairs) and ``headings``: the
    planar symmetry that goal poses use (both or neither)."""
    coords = rd.table(data, "coordinates")
    for k in coords:
        if k not in _COORDINATE_KEYS:
            raise rd.fail(f"coordinates.{k}", f"unknown key ({', '.join(_COORDINATE_KEYS)})")
    pos, head = coords.get("position"), coords.get("headings")
    if pos is None and head is None:
        return None
    if pos is None or head is None:
        missing = "position" if pos is None else "headings"
        raise rd.fail(f"coordinates.{missing}", "missing: position and headings declare the "
                      "planar symmetry together")
    pairs = [pos] if pos and all(isinstance(v, str) for v in pos) else pos
    if (not isinstance(pairs, list) or not pairs
            or not all(isinstance(pr, list) and len(pr) == 2
                       and all(isinstance(v, str) for v in pr) for pr in pairs)):
        raise rd.fail("coordinates.position", 'expected a pair of coordinate names ["x", "y"] '
                      "or a list of such pairs")
    heads = rd.names(data, "coordinates.headings")
    by_name = {s.name: s for s in q}
    seen: set[str] = set()
    for nm, key in [*((v, "position") for pr in pairs for v in pr),
                    *((v, "headings") for v in heads)]:
        if nm not in by_name:
            raise rd.fail(f"coordinates.{key}", f"{nm!r} is not a coordinate in coordinates.q")
        if nm in seen:
            raise rd.fail(f"coordinates.{key}", f"{nm!r} is declared twice")
        seen.add(nm)
    if not heads:
        raise rd.fail("coordinates.headings", "needs at least one heading")
    for nm in heads:
        if by_name[nm] not in angles:
            raise rd.fail("coordinates.headings", f"{nm!r} is not in coordinates.angles")
    return Planar(positions=tuple((by_name[a], by_name[b]) for a, b in pairs),
                  headings=tuple(by_name[h] for h in heads))


def _read_unknown(rd: TreeReader, table: dict) -> tuple[UnknownParam, ...]:
    """``[parameters.unknown]``: the entries of θ (eq. 22), true value and estimate."""
    unknown = []
    for nm, val in table.items():
        key = f"parameters.unknown.{nm}"
        if not isinstance(val, dict):
            raise rd.fail(key, "expected a table { true = ..., estimate = ... }")
        for k in val:
            if k not in ("true", "estimate", "lower", "upper"):
                raise rd.fail(f"{key}.{k}", "unknown key (true, estimate, lower, upper)")
        ru = rd.sub(key)
        true = ru.number(val, "true")
        est = ru.number(val, "estimate")
        lo = ru.number(val, "lower") if "lower" in val else None
        hi = ru.number(val, "upper") if "upper" in val else None
        # the projection clamps the estimate into [lower, upper]: that must be an interval
        # holding the initial estimate
        if lo is not None and hi is not None and lo > hi:
            raise rd.fail(f"{key}.lower", f"{lo:g} is above upper = {hi:g}")
        check_estimates(rd, [f"{key}.estimate"], [est], [lo], [hi])
        unknown.append(UnknownParam(sp.Symbol(nm, positive=True), true, est, lo, hi))
    return tuple(unknown)


def _read_known(rd: TreeReader, table: dict) -> tuple[tuple[sp.Symbol, float], ...]:
    """``[parameters.known]``: named constants (positive ones get a positive symbol)."""
    known = []
    for nm, val in table.items():
        key = f"parameters.known.{nm}"
        if (isinstance(val, bool) or not isinstance(val, int | float)
                or finite_float(val) is None):
            raise rd.fail(key, "expected a finite number (not too large for a float)")
        val = float(val)
        known.append((sp.Symbol(nm, positive=True) if val > 0 else sp.Symbol(nm, real=True),
                      float(val)))
    return tuple(known)


def _read_dynamics(rd: TreeReader, data: dict, q: tuple[sp.Symbol, ...],
                   qdot: tuple[sp.Symbol, ...], syms: dict, with_qdot: dict,
                   r: int) -> tuple[sp.Matrix, sp.Matrix | None, sp.Matrix, sp.Matrix]:
    """``[dynamics]``: M, C, G and B of M(q) q̈ + C(q, q̇) q̇ + G(q) = B(q) τ + J^T λ (eq. 1)."""
    n = len(q)
    source = rd.source
    dyn = rd.table(data, "dynamics")
    for k in dyn:
        if k not in ("M", "kinetic_energy", "C", "G", "potential_energy", "B"):
            raise rd.fail(f"dynamics.{k}", "unknown key (M, kinetic_energy, C, G, "
                          "potential_energy, B)")
    M = _read_inertia(rd, dyn, qdot, syms, with_qdot)
    C = None
    if "C" in dyn:
        C = parse_matrix(dyn["C"], with_qdot, source=source, key="dynamics.C", shape=(n, n))
    if "G" in dyn and "potential_energy" in dyn:
        raise rd.fail("dynamics", "give either G or potential_energy, not both")
    if "G" in dyn:
        G = parse_matrix(dyn["G"], syms, source=source, key="dynamics.G", shape=(n, 1))
    elif "potential_energy" in dyn:
        P = parse_expr(dyn["potential_energy"], syms, source=source,
                       key="dynamics.potential_energy")
        G = sp.Matrix([sp.diff(P, s) for s in q])
    else:
        G = sp.zeros(n, 1)
    if "B" not in dyn:
        raise rd.fail("dynamics.B", "missing input matrix B (n x r)")
    B = parse_matrix(dyn["B"], syms, source=source, key="dynamics.B", shape=(n, r))
    return M, C, G, B


def _read_inertia(rd: TreeReader, dyn: dict, qdot: tuple[sp.Symbol, ...], syms: dict,
                  with_qdot: dict) -> sp.Matrix:
    """M given, or the Hessian of the kinetic energy in the velocities q̇."""
    n = len(qdot)
    if "M" in dyn and "kinetic_energy" in dyn:
        raise rd.fail("dynamics", "give either M or kinetic_energy, not both")
    if "M" in dyn:
        return parse_matrix(dyn["M"], syms, source=rd.source, key="dynamics.M", shape=(n, n))
    if "kinetic_energy" not in dyn:
        raise rd.fail("dynamics.M", "missing: give M or kinetic_energy")
    K = parse_expr(dyn["kinetic_energy"], with_qdot, source=rd.source,
                   key="dynamics.kinetic_energy")
    M = sp.hessian(K, qdot)
    if any(s in M.free_symbols for s in qdot):
        raise rd.fail("dynamics.kinetic_energy", "is not quadratic in the velocities "
                      f"{', '.join(s.name for s in qdot)}")
    return sp.Matrix(n, n, lambda i, j: simp(M[i, j]))


def _read_constraints(rd: TreeReader, data: dict, syms: dict,
                      n: int) -> tuple[sp.Matrix | None, sp.Matrix | None, int]:
    """``[constraints]``: J of J(q) q̇ = 0 (eq. 1) and/or its null-space basis S (eq. 4)."""
    source = rd.source
    cons = rd.table(data, "constraints")
    for k in cons:
        if k not in ("J", "S"):
            raise rd.fail(f"constraints.{k}", "unknown key (J, S)")
    J = S = None
    if "J" in cons:
        J = parse_matrix(cons["J"], syms, source=source, key="constraints.J", shape=(None, n))
        if J.rows >= n:
            raise rd.fail("constraints.J", f"has {J.rows} rows; needs fewer than n = {n}")
    if "S" in cons:
        S = parse_matrix(cons["S"], syms, source=source, key="constraints.S", shape=(n, None))
        if J is not None and S.cols != n - J.rows:
            raise rd.fail("constraints.S", f"has {S.cols} columns; J has {J.rows} rows, so "
                          f"S must have n - {J.rows} = {n - J.rows}")
    if J is None and S is None:
        raise rd.fail("constraints", "give J (eq. 1) or S (eq. 4)")
    m = S.cols if S is not None else n - J.rows  # type: ignore[union-attr]
    if m < 2:
        raise rd.fail("constraints", f"m = {m} velocity inputs; a chained system needs m >= 2")
    return J, S, m


def _parse_chained(rd: TreeReader, data: dict, syms: dict, n: int, m: int) -> ChainedSpec:
    """``[chained]``: h1, h2 for the construction (10), or T1 (+ T2, chains) of eq. (8)."""
    ch = rd.table(data, "chained", required=False)
    for k in ch:
        if k not in ("h1", "h2", "T1", "T2", "chains"):
            raise rd.fail(f"chained.{k}", "unknown key (h1, h2, T1, T2, chains)")
    src = rd.source
    h1 = h2 = T1 = T2 = None
    if "T1" in ch:
        T1 = parse_matrix(ch["T1"], syms, source=src, key="chained.T1", shape=(n, 1))
        if "h1" in ch or "h2" in ch:
            raise rd.fail("chained", "give either h1/h2 or T1, not both")
    elif "h1" in ch or "h2" in ch:
        if "h1" not in ch or "h2" not in ch:
            raise rd.fail("chained", "h1 and h2 go together")
        if m != 2:
            raise rd.fail("chained.h1", f"the construction (10) is for two inputs; m = {m}: "
                          "give T1 (and chains) instead")
        h1 = parse_expr(ch["h1"], syms, source=src, key="chained.h1")
        h2 = parse_expr(ch["h2"], syms, source=src, key="chained.h2")
    if "T2" in ch:
        if T1 is None:
            raise rd.fail("chained.T2", "T2 needs T1")
        T2 = parse_matrix(ch["T2"], syms, source=src, key="chained.T2", shape=(m, m))
    chains = None
    if "chains" in ch:
        val = ch["chains"]
        if T1 is None:
            raise rd.fail("chained.chains", "chains needs T1")
        if (not isinstance(val, list) or len(val) != m - 1 or
                not all(isinstance(c, list) and c and all(isinstance(i, int)
                                                          and not isinstance(i, bool)
                                                          for i in c) for c in val)):
            raise rd.fail("chained.chains", f"expected {m - 1} non-empty lists of indices "
                          "into T1 (0-based)")
        flat = [i for c in val for i in c]
        if sorted(flat) != list(range(1, n)):
            raise rd.fail("chained.chains", f"must use each of the indices 1..{n - 1} of T1 "
                          "exactly once (index 0 is x1)")
        chains = tuple(tuple(c) for c in val)
    elif T1 is not None:
        if m != 2:
            raise rd.fail("chained.chains", f"m = {m} inputs: say which entries of T1 form "
                          "each chain")
        chains = (tuple(range(1, n)),)
    return ChainedSpec(h1=h1, h2=h2, T1=T1, T2=T2, chains=chains)


_SIMULATION_KEYS = {"q0", "Z0", "v0", "T", "dt", "disturbance", "hold", "seed"}


def _parse_simulation(rd: TreeReader, data: dict, n: int, m: int) -> SimulationSpec:
    """``[simulation]``: the default case (initial state q0 or Z0, v0, horizon, step)."""
    st = rd.table(data, "simulation", required=False)
    rd = rd.sub("simulation")
    for k in st:
        if k not in _SIMULATION_KEYS:
            raise rd.fail(k, f"unknown key ({', '.join(sorted(_SIMULATION_KEYS))})")
    q0 = rd.vector(st, "q0", n, required=False)
    Z0 = rd.vector(st, "Z0", n, required=False)
    if q0 is not None and Z0 is not None:
        raise SpecError(rd.source, "simulation", "give q0 or Z0, not both")
    if q0 is None and Z0 is None:
        q0 = tuple(1.0 for _ in range(n))
    v0 = rd.vector(st, "v0", m, required=False)
    seed = st.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise rd.fail("seed", "expected a non-negative integer")
    return SimulationSpec(q0=q0, Z0=Z0, v0=v0, T=rd.number(st, "T", 30.0, positive=True),
                          dt=rd.number(st, "dt", 1e-3, positive=True),
                          disturbance=rd.number(st, "disturbance", 0.1, nonneg=True),
                          hold=rd.number(st, "hold", 0.01, positive=True), seed=seed)
