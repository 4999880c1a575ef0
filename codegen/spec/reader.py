"""Model specs: TOML files describing a nonholonomic mechanical system (eqs. 1-2).

A spec is read with :mod:`tomllib`, every expression string is parsed by
:func:`codegen.expr.parse_expr` (an AST whitelist, never ``eval``), and the result is a
frozen :class:`ModelSpec`. Structural checks that need the derivation (rank of B1,
J S = 0, ...) happen in the later stages; this module checks keys, types, shapes, names
and numbers.
"""

from __future__ import annotations

import difflib
import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import sympy as sp

from codegen.errors import SpecError
from codegen.escape import printable_ascii
from codegen.spec.expr import parse_expr, parse_matrix
from codegen.spec.names import name_problem

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"


HEAT_KINDS = ("norm2_sin", "sin_sum", "tanh_sum")
SWITCHING = ("sign", "sat", "tanh")
ADAPTATION = ("plain", "sigma", "projection")

TOP_KEYS = {"name", "summary", "description", "coordinates", "inputs", "parameters",
            "dynamics", "constraints", "chained", "controller", "simulation"}


@dataclass(frozen=True)
class UnknownParam:
    """An unknown inertia parameter (an entry of θ before lumping, eq. 22)."""

    symbol: sp.Symbol
    true: float
    estimate: float
    lower: float | None = None
    upper: float | None = None


@dataclass(frozen=True)
class ChainedSpec:
    """Optional chained-form data: ``h1, h2`` for the construction (10), or ``T1`` (+ T2)."""

    h1: sp.Expr | None = None
    h2: sp.Expr | None = None
    T1: sp.Matrix | None = None
    T2: sp.Matrix | None = None
    chains: tuple[tuple[int, ...], ...] | None = None

    @property
    def kind(self) -> str:
        if self.T1 is not None:
            return "T1"
        if self.h1 is not None:
            return "h"
        return "none"


@dataclass(frozen=True)
class HeatSpec:
    """Heat function h(Z2, t) of Remark 3.1."""

    kind: str = "norm2_sin"
    a: tuple[float, ...] = ()
    b: tuple[float, ...] = ()
    beta: tuple[float, ...] = ()


@dataclass(frozen=True)
class ControllerSpec:
    """Gains of the adaptive sliding-mode law (23)-(33) and the options beyond the paper."""

    k_u: tuple[float, ...]
    rho: tuple[tuple[float, ...], ...]
    c: float
    tau_max: float
    Lambda: tuple[tuple[float, ...], ...]
    Gamma: tuple[tuple[float, ...], ...]
    Gamma_scalar: bool = False
    heat: HeatSpec = field(default_factory=HeatSpec)
    switching: str = "sign"
    phi: float = 0.05
    adaptation: str = "plain"
    sigma: float = 0.0


@dataclass(frozen=True)
class SimulationSpec:
    """The default simulation case (NOTES item 8 for the unicycle)."""

    q0: tuple[float, ...] | None
    Z0: tuple[float, ...] | None
    v0: tuple[float, ...] | None
    T: float = 30.0
    dt: float = 1e-3
    disturbance: float = 0.1
    hold: float = 0.01
    seed: int = 0


@dataclass(frozen=True)
class ModelSpec:
    """A validated model spec: everything symbolic is a sympy object."""

    name: str
    source: str
    sha256: str
    summary: str
    q: tuple[sp.Symbol, ...]
    angles: tuple[sp.Symbol, ...]
    qdot: tuple[sp.Symbol, ...]
    inputs: tuple[str, ...]
    unknown: tuple[UnknownParam, ...]
    known: tuple[tuple[sp.Symbol, float], ...]
    M: sp.Matrix
    C: sp.Matrix | None
    G: sp.Matrix
    B: sp.Matrix
    J: sp.Matrix | None
    S: sp.Matrix | None
    chained: ChainedSpec
    controller: ControllerSpec
    simulation: SimulationSpec

    @property
    def n(self) -> int:
        return len(self.q)

    @property
    def r(self) -> int:
        return len(self.inputs)

    @property
    def m(self) -> int:
        if self.S is not None:
            return self.S.cols
        assert self.J is not None
        return self.n - self.J.rows

    @property
    def theta_physical(self) -> tuple[sp.Symbol, ...]:
        return tuple(p.symbol for p in self.unknown)


def list_models() -> list[str]:
    """Names of the bundled models (``codegen/models/*.toml``)."""
    return sorted(p.stem for p in MODELS_DIR.glob("*.toml"))


def resolve(name_or_path: str | Path) -> Path:
    """Map a bundled model name or a path to the spec file.

    A bare word (a str with no path separator and no ``.toml``) names a bundled model when
    one exists, so a file or directory of that name in the current directory cannot shadow
    it; anything else, and a :class:`~pathlib.Path`, is a path.
    """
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
                    f"bundled: {', '.join(names)}")


def load_model(name_or_path: str | Path) -> ModelSpec:
    """Read and validate a spec, by bundled name or by path."""
    path = resolve(name_or_path)
    raw = path.read_bytes()
    source = path.name if path.parent == MODELS_DIR else str(path)
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise SpecError(source, "", "not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(source, "", f"invalid TOML: {exc}") from None
    except RecursionError as exc:
        raise SpecError(source, "", "invalid TOML: nested too deeply (RecursionError)") from exc
    return parse_spec(data, source=source, sha256=hashlib.sha256(raw).hexdigest())


class _Reader:
    """Typed access to the TOML tree with errors that name the file and the key."""

    def __init__(self, source: str, prefix: str = ""):
        self.source = source
        self.prefix = prefix

    def sub(self, table: str) -> _Reader:
        """A reader for a sub-table: its keys are reported with the table's dotted path."""
        return _Reader(self.source, f"{self.prefix}{table}.")

    def fail(self, key: str, problem: str) -> SpecError:
        # a TOML key may hold any text: shown escaped so the error stays one line
        return SpecError(self.source, printable_ascii(f"{self.prefix}{key}"), problem)

    def table(self, data: dict, key: str, *, required: bool = True) -> dict:
        val = _get(data, key)
        if val is None:
            if required:
                raise self.fail(key, "missing table")
            return {}
        if not isinstance(val, dict):
            raise self.fail(key, f"expected a table, got {type(val).__name__}")
        return val

    def names(self, data: dict, key: str, *, required: bool = True) -> list[str]:
        val = _get(data, key)
        if val is None:
            if required:
                raise self.fail(key, "missing key (a list of names)")
            return []
        if not isinstance(val, list) or not all(isinstance(v, str) for v in val):
            raise self.fail(key, "expected a list of names (strings)")
        return val

    def number(self, data: dict, key: str, default: float | None = None, *,
               positive: bool = False, nonneg: bool = False) -> float:
        val = _get(data, key)
        if val is None:
            if default is None:
                raise self.fail(key, "missing number")
            return default
        if isinstance(val, bool) or not isinstance(val, int | float):
            raise self.fail(key, f"expected a number, got {type(val).__name__}")
        val = _finite_float(val)
        if val is None:
            raise self.fail(key, "not a finite number (or too large for a float)")
        if positive and val <= 0:
            raise self.fail(key, f"must be positive, got {val}")
        if nonneg and val < 0:
            raise self.fail(key, f"must be non-negative, got {val}")
        return float(val)

    def vector(self, data: dict, key: str, length: int | None, *, required: bool = True,
               positive: bool = False) -> tuple[float, ...] | None:
        val = _get(data, key)
        if val is None:
            if required:
                raise self.fail(key, "missing list of numbers")
            return None
        if not isinstance(val, list):
            raise self.fail(key, "expected a list of numbers")
        out = []
        for i, x in enumerate(val):
            out.append(self._num(x, f"{key}[{i}]", positive))
        if length is not None and len(out) != length:
            raise self.fail(key, f"expected {length} numbers, got {len(out)}")
        return tuple(out)

    def _num(self, x: object, key: str, positive: bool) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise self.fail(key, f"expected a number, got {type(x).__name__}")
        x = _finite_float(x)
        if x is None:
            raise self.fail(key, "not a finite number (or too large for a float)")
        if positive and x <= 0:
            raise self.fail(key, f"must be positive, got {x}")
        return float(x)

    def matrix(self, data: dict, key: str, shape: tuple[int, int]) -> tuple[tuple[float, ...], ...]:
        val = _get(data, key)
        if val is None:
            raise self.fail(key, "missing matrix")
        if not isinstance(val, list) or not all(isinstance(r, list) for r in val):
            raise self.fail(key, "expected a list of rows of numbers")
        rows = tuple(tuple(self._num(x, f"{key}[{i}][{j}]", False) for j, x in enumerate(r))
                     for i, r in enumerate(val))
        if len(rows) != shape[0] or any(len(r) != shape[1] for r in rows):
            got = f"{len(rows)}x{len(rows[0]) if rows else 0}"
            raise self.fail(key, f"expected a {shape[0]}x{shape[1]} matrix, got {got}")
        return rows


def _finite_float(val: int | float) -> float | None:
    """``val`` as a finite float, or None (inf, nan, or a TOML integer of 400 digits)."""
    try:
        out = float(val)
    except OverflowError:
        return None
    return out if math.isfinite(out) else None


def _get(data: dict, dotted: str) -> object:
    cur: object = data
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return None
        cur = cur[part]
    return cur


def _diag_or_matrix(rd: _Reader, data: dict, key: str, size: int) -> tuple[tuple[float, ...], ...]:
    """Accept a matrix, a list (diagonal) or a number (times identity)."""
    val = _get(data, key)
    if isinstance(val, int | float) and not isinstance(val, bool):
        x = rd.number(data, key)
        return tuple(tuple(x if i == j else 0.0 for j in range(size)) for i in range(size))
    if isinstance(val, list) and val and not isinstance(val[0], list):
        d = rd.vector(data, key, size)
        assert d is not None
        return tuple(tuple(d[i] if i == j else 0.0 for j in range(size)) for i in range(size))
    return rd.matrix(data, key, (size, size))


def parse_spec(data: dict, *, source: str, sha256: str = "") -> ModelSpec:
    """Validate a TOML tree and build the :class:`ModelSpec`."""
    rd = _Reader(source)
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
        problem = name_problem(nm, kind="known" if key == "parameters.known" else "name")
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

    q = tuple(sp.Symbol(nm, real=True) for nm in qnames)
    qdot = tuple(sp.Symbol(f"{nm}_dot", real=True) for nm in qnames)
    angles = tuple(s for s in q if s.name in anames)
    unknown = []
    for nm, val in unknown_t.items():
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
        unknown.append(UnknownParam(sp.Symbol(nm, positive=True), true, est, lo, hi))
    known = []
    for nm, val in known_t.items():
        key = f"parameters.known.{nm}"
        if (isinstance(val, bool) or not isinstance(val, int | float)
                or _finite_float(val) is None):
            raise rd.fail(key, "expected a finite number (not too large for a float)")
        val = float(val)
        known.append((sp.Symbol(nm, positive=True) if val > 0 else sp.Symbol(nm, real=True),
                      float(val)))

    syms: dict[str, sp.Basic] = {s.name: s for s in q}
    syms.update({p.symbol.name: p.symbol for p in unknown})
    syms.update({s.name: s for s, _ in known})
    with_qdot = dict(syms)
    with_qdot.update({s.name: s for s in qdot})

    n = len(q)
    r = len(inputs)
    dyn = rd.table(data, "dynamics")
    for k in dyn:
        if k not in ("M", "kinetic_energy", "C", "G", "potential_energy", "B"):
            raise rd.fail(f"dynamics.{k}", "unknown key (M, kinetic_energy, C, G, "
                          "potential_energy, B)")
    if "M" in dyn and "kinetic_energy" in dyn:
        raise rd.fail("dynamics", "give either M or kinetic_energy, not both")
    if "M" in dyn:
        M = parse_matrix(dyn["M"], syms, source=source, key="dynamics.M", shape=(n, n))
    elif "kinetic_energy" in dyn:
        K = parse_expr(dyn["kinetic_energy"], with_qdot, source=source,
                       key="dynamics.kinetic_energy")
        M = sp.hessian(K, qdot)
        if any(s in M.free_symbols for s in qdot):
            raise rd.fail("dynamics.kinetic_energy", "is not quadratic in the velocities "
                          f"{', '.join(s.name for s in qdot)}")
        M = sp.Matrix(n, n, lambda i, j: sp.simplify(M[i, j]))
    else:
        raise rd.fail("dynamics.M", "missing: give M or kinetic_energy")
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

    chained = _parse_chained(rd, data, syms, n, m)
    controller = _parse_controller(rd, data, m, len(unknown), chained, n)
    simulation = _parse_simulation(rd, data, n, m)
    return ModelSpec(
        name=name, source=source, sha256=sha256, summary=summary, q=q, angles=angles,
        qdot=qdot, inputs=tuple(inputs), unknown=tuple(unknown), known=tuple(known), M=M, C=C,
        G=G, B=B, J=J, S=S, chained=chained, controller=controller, simulation=simulation)


def _parse_chained(rd: _Reader, data: dict, syms: dict, n: int, m: int) -> ChainedSpec:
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


def _parse_controller(rd: _Reader, data: dict, m: int, p: int, chained: ChainedSpec,
                      n: int) -> ControllerSpec:
    ct = rd.table(data, "controller")
    top = rd
    rd = rd.sub("controller")
    allowed = {"k_u", "rho", "c", "tau_max", "Lambda", "Gamma", "heat", "switching", "phi",
               "adaptation", "sigma"}
    for k in ct:
        if k not in allowed:
            raise rd.fail(k, f"unknown key ({', '.join(sorted(allowed))})")
    k_u = rd.vector(ct, "k_u", m, positive=True)
    k_u = tuple(k_u or ())
    rho_raw = ct.get("rho")
    if not isinstance(rho_raw, list):
        raise rd.fail("rho", "missing: one list of positive gains rho_{j,i} per chain")
    if rho_raw and not isinstance(rho_raw[0], list):
        rho_raw = [rho_raw]
    if len(rho_raw) != m - 1:
        raise rd.fail("rho", f"expected {m - 1} lists (one per chain), got "
                      f"{len(rho_raw)}")
    rho = []
    for j, row in enumerate(rho_raw):
        vec = rd.vector({f"rho[{j}]": row}, f"rho[{j}]", None, positive=True)
        if vec is None or not vec:
            raise rd.fail(f"rho[{j}]", "needs at least one gain")
        rho.append(vec)
    c = rd.number(ct, "c", positive=True)
    key_c = "c"
    tau_max = rd.number(ct, "tau_max", 0.0, nonneg=True)
    if c <= tau_max:
        raise rd.fail(key_c, f"c = {c} must exceed tau_max = {tau_max} (c = tau_max + eps)")
    Lam = _diag_or_matrix(rd, ct, "Lambda", m)
    eig = np.linalg.eigvals(np.array(Lam, dtype=float))
    if not np.all(eig.real > 0):
        raise rd.fail("Lambda", "needs all eigenvalues in the right half plane, got "
                      + ", ".join(f"{e:.3g}" for e in eig))
    # Γ has one entry per *base* parameter, known only after lumping: its size is checked
    # by the control-law stage; a number means that number times the identity
    gval = ct.get("Gamma")
    Gamma_scalar = isinstance(gval, int | float) and not isinstance(gval, bool)
    gsize = len(gval) if isinstance(gval, list) and gval else 1
    Gam = _diag_or_matrix(rd, ct, "Gamma", gsize) if p else ()
    if p:
        G = np.array(Gam, dtype=float)
        if not np.allclose(G, G.T) or np.any(np.linalg.eigvalsh((G + G.T) / 2) <= 0):
            raise rd.fail("Gamma", "must be symmetric positive definite")
    heat_t = ct.get("heat", {"kind": "norm2_sin"})
    if isinstance(heat_t, str):
        heat_t = {"kind": heat_t}
    if not isinstance(heat_t, dict) or heat_t.get("kind", "norm2_sin") not in HEAT_KINDS:
        raise rd.fail("heat", f"kind must be one of {', '.join(HEAT_KINDS)}")
    kind = heat_t.get("kind", "norm2_sin")
    heat = HeatSpec(kind=kind)
    if kind != "norm2_sin":
        rh = rd.sub("heat")
        a = rh.vector(heat_t, "a", n - 1) or ()
        beta = rh.vector(heat_t, "beta", n - 1) or ()
        b = rh.vector(heat_t, "b", n - 1) if kind == "tanh_sum" else ()
        if any(x == 0 for x in a) or any(x == 0 for x in beta) or any(x == 0 for x in b or ()):
            raise rd.fail("heat", "a_j, b_j and beta_j must be non-zero (Remark 3.1)")
        if len(set(beta)) != len(beta):
            raise rd.fail("heat.beta", "beta_j must be distinct (Remark 3.1)")
        heat = HeatSpec(kind=kind, a=a, b=tuple(b or ()), beta=beta)
    switching = ct.get("switching", "sign")
    if switching not in SWITCHING:
        raise rd.fail("switching", f"must be one of {', '.join(SWITCHING)}")
    phi = rd.number(ct, "phi", 0.05, positive=True)
    adaptation = ct.get("adaptation", "plain")
    if adaptation not in ADAPTATION:
        raise rd.fail("adaptation", f"must be one of {', '.join(ADAPTATION)}")
    sigma = rd.number(ct, "sigma", 0.0, nonneg=True)
    del top
    return ControllerSpec(k_u=k_u, rho=tuple(rho), c=c, tau_max=tau_max, Lambda=Lam,
                          Gamma=Gam, Gamma_scalar=Gamma_scalar, heat=heat,
                          switching=switching, phi=phi,
                          adaptation=adaptation, sigma=sigma)


def _parse_simulation(rd: _Reader, data: dict, n: int, m: int) -> SimulationSpec:
    st = rd.table(data, "simulation", required=False)
    rd = rd.sub("simulation")
    allowed = {"q0", "Z0", "v0", "T", "dt", "disturbance", "hold", "seed"}
    for k in st:
        if k not in allowed:
            raise rd.fail(k, f"unknown key ({', '.join(sorted(allowed))})")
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
