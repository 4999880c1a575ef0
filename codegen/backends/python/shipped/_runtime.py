"""The runtime of a generated controller package: the same file in every package.

nhcodegen copies this module verbatim into each package as ``_runtime.py``; the package's
``__init__.py`` (the per-model part, rendered from ``templates/python``) re-exports its
public names. Everything model-specific comes from the ``metadata.json`` next to this
file: the names, the defaults and the function catalogue (``"functions"``: every compiled
function's named inputs and outputs; ``"state_layout"``: the named blocks of the
closed-loop state x and output y, and the controller states). No index is written here:
the sizes, the controller's buffers and the slices of a simulation all follow the
catalogue, so a law with other controller states runs unchanged.

Needs only numpy and casadi. Importing this file outside a generated package fails: it
loads the package it sits in (its own directory, from ``__file__``).
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from . import _rules  # the rule book, the file beside this one
from ._result import SimResult  # the result type, shared with codegen.load_result

_HERE = Path(__file__).resolve().parent

with open(_HERE / "metadata.json", encoding="utf-8") as _fh:
    metadata: dict[str, Any] = json.load(_fh)

#: the newest metadata.json layout this runtime reads (the generator's SCHEMA_VERSION)
SCHEMA_VERSION = 1
_SCHEMA = metadata.get("schema_version", 0)  # absent (0): written before the version
if type(_SCHEMA) is not int or _SCHEMA > SCHEMA_VERSION:
    raise ImportError(f"{metadata.get('name', _HERE.name)}: metadata.json has schema_version "
                      f"{_SCHEMA!r}; this runtime reads integer versions up to "
                      f"{SCHEMA_VERSION}; regenerate the package")

_NAME: str = metadata["name"]
#: the catalogue: every compiled function's named inputs and outputs
CATALOGUE: dict[str, dict[str, list[dict[str, Any]]]] = metadata["functions"]
_FUNCTION_NAMES = tuple(sorted(CATALOGUE))
#: the controller states, blocks of x after q and v (``step`` takes X, returns X_next)
CONTROLLER_STATES: tuple[str, ...] = tuple(metadata["state_layout"]["controller"])


def block_slices(blocks: Sequence[Mapping[str, Any]]) -> dict[str, slice]:
    """The slice of each named block of a layout (``metadata["state_layout"]["x"]``, ...)."""
    return {b["name"]: slice(b["offset"], b["offset"] + b["size"]) for b in blocks}


def port(function: str, name: str, outputs: bool = False) -> dict[str, Any]:
    """The catalogue entry (name, rows, cols) of one input (or output) of a function."""
    for entry in CATALOGUE[function]["outputs" if outputs else "inputs"]:
        if entry["name"] == name:
            return entry
    raise KeyError(f"{_NAME}: {function} has no {'output' if outputs else 'input'} {name!r}")


#: the slices of the closed-loop state x and output y by block name
X_BLOCKS = block_slices(metadata["state_layout"]["x"])
#: ... of x = [Z, u, controller states…] of the loop in chained coordinates (empty: none)
X_Z_BLOCKS = block_slices(metadata["state_layout"].get("x_z", []))
Y_BLOCKS = block_slices(metadata["state_layout"]["y"])
#: the default start value of each controller state
INITIAL = {b["name"]: np.array(b["initial"], dtype=float)
           for b in metadata["state_layout"]["x"] if "initial" in b}
NX = sum(sl.stop - sl.start for sl in X_BLOCKS.values())
NY = sum(sl.stop - sl.start for sl in Y_BLOCKS.values())
#: y blocks with a single entry named like the block (V): a 1-D column of ``SimResult``
_SCALARS = frozenset(b["name"] for b in metadata["state_layout"]["y"]
                     if b["names"] == [b["name"]])


def _size(sl: slice | None) -> int:
    return 0 if sl is None else sl.stop - sl.start


def _built_from(fns: Mapping[str, Any]) -> str:
    """The spec sha256 that a set of functions was generated from (their ``spec_info``)."""
    raw = np.asarray(fns["spec_info"]()["sha256"], dtype=float).reshape(-1)
    return bytes(int(x) for x in raw).hex()


def _load_library(path: str | Path) -> dict[str, Any]:
    importer = ca.Importer(str(path), "dll")
    return {k: ca.external(f"{_NAME}_{k}", importer) for k in _FUNCTION_NAMES}


def _load_private_copy(lib: Path) -> dict[str, Any]:
    """``lib`` loaded from a copy under a unique file name, then unlinked: the dynamic
    loader hands back a library it already loaded from the same path (a package
    regenerated in this process) instead of reading the new file."""
    import tempfile  # only here: it takes longer to import than the rest of the package

    for where in (_HERE, None):  # next to the package; the temp dir if that is read-only
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{_NAME}_functions-", suffix=".so", dir=where)
        except OSError:
            continue
        try:
            with os.fdopen(fd, "wb") as dst, open(lib, "rb") as src:
                dst.write(src.read())
            return _load_library(tmp)
        finally:
            os.unlink(tmp)
    raise RuntimeError("no writable directory for a private copy")


def _load_serialized(key: str) -> Any:
    """``casadi/KEY.casadi``; a damaged or missing one is an ImportError naming it."""
    path = _HERE / "casadi" / f"{key}.casadi"
    try:
        return ca.Function.load(str(path))
    except RuntimeError as exc:
        why = " ".join(str(exc).split())[:200]
        raise ImportError(f"{_NAME}: casadi/{path.name} cannot be loaded (damaged or not "
                          f"written by this generator: {why}); regenerate the package") from None


def _load_functions() -> tuple[dict[str, Any], bool]:
    sha = metadata["spec_sha256"]
    lib = _HERE / f"{_NAME}_functions.so"
    if lib.is_file():
        try:
            fns = _load_library(lib)
            got = _built_from(fns)
            if got != sha:  # an earlier library of this path, still loaded in this process?
                fns = _load_private_copy(lib)
                got = _built_from(fns)
            if got == sha:
                return fns, True
            warnings.warn(f"{_NAME}: {lib.name} was built from another spec (sha256 "
                          f"{got[:12]}..., metadata.json: {sha[:12]}...); using the "
                          "serialized CasADi functions", stacklevel=2)
        except RuntimeError as exc:  # e.g. a library built for another machine
            warnings.warn(f"{_NAME}: cannot load {lib.name} ({exc}); using the serialized "
                          "CasADi functions", stacklevel=2)
    else:
        warnings.warn(f"{_NAME}: no compiled library {lib.name}; using the serialized "
                      "CasADi functions (slower). Regenerate with a C compiler to compile.",
                      stacklevel=2)
    fns = {k: _load_serialized(k) for k in _FUNCTION_NAMES}
    got = _built_from(fns)
    if got != sha:
        raise ImportError(f"{_NAME}: {_HERE} is inconsistent: its functions were built from "
                          f"spec sha256 {got[:12]}..., metadata.json says {sha[:12]}...; "
                          "regenerate the package")
    return fns, False


functions, compiled = _load_functions()

N_Q = _size(X_BLOCKS["q"])
N_V = _size(X_BLOCKS["v"])
N_TAU = _size(Y_BLOCKS["tau"])
N_THETA = _size(X_BLOCKS.get("theta_hat"))
N_PHYS = int(port("sim_chunk", "theta")["rows"])
N_P = int(port("step", "p")["rows"])
#: rows of the disturbance τ_d3 (one per velocity)
_N_W = int(port("sim_chunk", "w")["rows"])
P_NAMES = tuple(metadata["p_names"])
P_DEFAULT = np.array(metadata["p_default"], dtype=float)
THETA_HAT0 = np.array(metadata["theta_hat0"], dtype=float)
THETA_TRUE = np.array(metadata["theta_true"], dtype=float)
#: the spec's known bound of |tau_d3| (c must exceed it), compiled into ``spec_info``
TAU_MAX = float(functions["spec_info"]()["tau_max"])
#: ``simulate`` refuses runs whose trajectory arrays would take more bytes (``max_bytes=``)
MAX_BYTES = 2 * 1024 ** 3
#: a closed-loop state beyond ±BLOW_UP (or NaN, inf) is a divergence
BLOW_UP = 1e8

#: codes of the compiled step's ``status`` (the C ``NAME_controller_step`` returns the
#: same; 1 there is a failed evaluation)
STEP_OK, STEP_BAD_INPUT, STEP_BAD_DT, STEP_NOT_FINITE = 0, 2, 3, 4


#: goal poses: the keys of a goal and their entries of p (None: no planar symmetry declared)
GOAL: dict[str, list[str]] | None = metadata.get("goal")


class SimulationError(RuntimeError):
    """The closed loop diverged: NaN, inf or blow-up."""


#: the rules on p: the law stage's table (``metadata.json`` "rules"), which the C library
#: and the FMU check too
_RULES = _rules.from_json(metadata["rules"])
_TH_BLOCK: dict = next((b for b in metadata["state_layout"]["x"]
                        if b["name"] == "theta_hat"), {})
#: θ̂(0) inside the spec's [lower, upper] (where given), as the spec reader checks it
_ESTIMATE_RULES = _rules.estimate_rules([f"theta_hat0[{i}]" for i in range(N_THETA)],
                                      _TH_BLOCK.get("lower") or [None] * N_THETA,
                                      _TH_BLOCK.get("upper") or [None] * N_THETA)


def params(p: Any = None, **overrides: Any) -> np.ndarray:
    """The runtime parameter vector p: defaults, then a dict/array ``p``, then keywords.

    Checked like the spec (see the package docstring): a ValueError names the parameter.
    """
    out = P_DEFAULT.copy()
    if p is not None:
        if isinstance(p, dict):
            overrides = {**p, **overrides}
        else:
            arr = np.asarray(p, dtype=float).reshape(-1)
            if arr.shape != (N_P,):
                raise ValueError(f"{_NAME}: p must have {N_P} entries {P_NAMES}, got {arr.size}")
            out = arr.copy()
    for key, val in overrides.items():
        if key not in P_NAMES:
            raise ValueError(f"{_NAME}: unknown parameter {key!r}; known: {', '.join(P_NAMES)}")
        if isinstance(val, (str, bytes, bool)):
            raise ValueError(f"{_NAME}: parameter {key}: expected a number, got "
                             f"{type(val).__name__}")
        out[P_NAMES.index(key)] = float(val)
    # the law's rule book, finiteness first: "NAME: parameter KEY: PROBLEM [RULE ID]"
    _rules.check(_RULES, out, _NAME)
    return out


def goal_params(goal: Any) -> dict[str, float]:
    """The entries of p for a goal pose: a dict by coordinate name (``GOAL["keys"]``, e.g.
    x, y, theta; a missing key is 0) or a sequence (x, y, heading)."""
    if GOAL is None:
        raise ValueError(f"{_NAME}: goal poses need the spec's planar symmetry ([coordinates] "
                         "position and headings); this spec declares none")
    keys = GOAL["keys"]
    if isinstance(goal, Mapping):
        unknown = [k for k in goal if k not in keys]
        if unknown:
            raise ValueError(f"{_NAME}: goal has no key {unknown[0]!r}; its keys are "
                             f"{', '.join(keys)}")
        if any(isinstance(v, (str, bytes, bool)) for v in goal.values()):
            raise ValueError(f"{_NAME}: goal values must be numbers, got {dict(goal)!r}")
        vals = _vec([goal.get(k, 0.0) for k in keys], len(keys), "goal")
    else:
        if isinstance(goal, (str, bytes)):
            raise ValueError(f"{_NAME}: goal must be a dict or (x, y, heading), got {goal!r}")
        vals = _vec(goal, len(keys), f"goal ({', '.join(keys)})")
    return {nm: float(v) for nm, v in zip(GOAL["p_names"], vals, strict=True)}


def goal_q(goal: Any = None, p: Any = None) -> np.ndarray:
    """The target pose of ``goal`` in world coordinates: the spec's chained origin moved by
    the goal's rigid motion (for the unicycle, (x, y, theta) of the goal itself); without
    ``goal``, the goal held in ``p``."""
    if GOAL is None:
        goal_params(goal)  # the one-line refusal
    pv = params(p, **({} if goal is None else goal_params(goal)))
    return np.asarray(functions["goal_q"](p=pv)["q"], dtype=float).reshape(-1)


def theta_hat0_vector(x: Any) -> np.ndarray:
    """θ̂(0) checked: N_THETA finite entries, each inside its [lower, upper] of the spec
    (the rule ``theta_hat0.in_bounds``)."""
    arr = _vec(x, N_THETA, "theta_hat0")
    for rule in _ESTIMATE_RULES:
        problem = _rules.broken(rule, arr)
        if problem:
            raise ValueError(f"{_NAME}: {rule.key}: {problem} [{rule.id}]")
    return arr


def _vec(x: Any, size: int, what: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float).reshape(-1)
    if arr.shape != (size,):
        raise ValueError(f"{_NAME}: {what} must have {size} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{_NAME}: {what} must be finite, got {arr}")
    return arr


def _view(a: np.ndarray) -> Any:
    """A memoryview of ``a``. Typed Any: numpy's stubs give ndarray no ``__buffer__`` before
    Python 3.12, and typeshed's memoryview takes no floats or arrays on assignment (the
    buffer protocol does)."""
    return memoryview(a)  # type: ignore[arg-type,unused-ignore]


class Bound:
    """A CasADi function's buffer with arrays bound to its inputs and outputs by the names
    of the catalogue entry ``key`` (a function's ``map`` has the same names). Keeps every
    bound array alive: the buffer holds raw pointers only, so each array is checked to be
    a contiguous float64 array of the port's size."""

    __slots__ = ("arrays", "buf", "run", "_index", "_nnz")

    def __init__(self, f: Any, key: str, **arrays: np.ndarray) -> None:
        self.buf, self.run = f.buffer()
        ports = CATALOGUE[key]
        self._index = {p["name"]: (False, i) for i, p in enumerate(ports["inputs"])}
        self._index.update({p["name"]: (True, i) for i, p in enumerate(ports["outputs"])})
        self._nnz = {(False, i): f.nnz_in(i) for i in range(f.n_in())}
        self._nnz.update({(True, i): f.nnz_out(i) for i in range(f.n_out())})
        self.arrays: dict[str, np.ndarray] = {}
        self.bind(**arrays)

    def bind(self, **arrays: np.ndarray) -> None:
        """Point the named inputs and outputs at these arrays."""
        for name, a in arrays.items():
            where = self._index.get(name)
            if where is None:
                raise KeyError(f"{_NAME}: no port {name!r} (known: {', '.join(self._index)})")
            if (a.dtype != np.float64 or not a.flags.c_contiguous
                    or a.size != self._nnz[where]):
                raise ValueError(f"{_NAME}: port {name!r} needs {self._nnz[where]} contiguous "
                                 f"float64 numbers, got {a.dtype} {a.shape}")
            if where[0]:
                self.buf.set_res(where[1], _view(a))
            else:
                self.buf.set_arg(where[1], _view(a))
            self.arrays[name] = a


def blown_up(xs: np.ndarray) -> np.ndarray:
    """Which runs of closed-loop states ``xs`` (shape (..., steps, nx)) left
    [-BLOW_UP, BLOW_UP] at some step: a 0-d array for one run (steps, nx), (R,) for R runs;
    ``blown_up(xs[:, None])`` tells the steps of one run. NaN fails both comparisons, so a
    NaN or inf counts too."""
    return ~((xs.max(axis=(-2, -1)) <= BLOW_UP) & (xs.min(axis=(-2, -1)) >= -BLOW_UP))


def run_chunks(bound: Bound, N: int, prepare: Callable[[int], Mapping[str, np.ndarray]]
               ) -> Iterator[tuple[int, int, np.ndarray]]:
    """The chunked closed loop: N steps of ``sim_chunk`` (or its map over runs, ``bound``),
    metadata["chunk"] steps per compiled call.

    Before chunk c, ``prepare(c)`` fills its inputs and gives the arrays to bind anew (by
    port name; empty to keep the bound ones). After it, yields ``(c, valid, bad)``: the
    steps of the chunk within N (the last chunk is padded) and :func:`blown_up` of those
    rows of ``x_next`` (0-d for one run, (R,) for R runs).
    """
    K = metadata["chunk"]
    for c in range(-(-N // K)):
        bound.bind(**prepare(c))
        bound.run()
        valid = min(K, N - c * K)
        yield c, valid, blown_up(bound.arrays["x_next"][..., :valid, :])


def initial_state(q0: np.ndarray, v0: np.ndarray, **states: np.ndarray | None) -> np.ndarray:
    """The closed-loop state x(0) block by block: q0, v0, then each controller state from
    ``states`` (by name) or its default start value."""
    x = np.empty(NX)
    x[X_BLOCKS["q"]] = q0
    x[X_BLOCKS["v"]] = v0
    for s in CONTROLLER_STATES:
        given = states.get(s)
        x[X_BLOCKS[s]] = INITIAL[s] if given is None else given
    return x


def _outputs(f: Any, **inputs: Any) -> dict[str, np.ndarray]:
    """The outputs of a compiled function by name, its inputs given by name."""
    return {k: np.array(v) for k, v in f(**inputs).items()}


def q_from_Z(Z0: Any, q_guess: Any = None, p: Any = None, tol: float = 1e-12) -> np.ndarray:
    """Solve Z(q) = Z0 for q by Newton's method (the transform is a local diffeomorphism)."""
    pv = params(p)
    Zf = functions["Z"]
    Jf = functions["Z_jacobian"]
    z_out = CATALOGUE["Z"]["outputs"][0]["name"]
    j_out = CATALOGUE["Z_jacobian"]["outputs"][0]["name"]
    q = np.zeros(N_Q) if q_guess is None else _vec(q_guess, N_Q, "q_guess")
    Z0 = _vec(Z0, N_Q, "Z0")
    for _ in range(100):
        r = _outputs(Zf, q=q, p=pv)[z_out].reshape(-1) - Z0
        if np.linalg.norm(r) < tol:
            return q
        q = q - np.linalg.solve(_outputs(Jf, q=q, p=pv)[j_out], r)
    raise ValueError(f"{_NAME}: could not find q with Z(q) = {Z0}")


__all__ = ["functions", "metadata", "compiled", "params", "q_from_Z",
           "goal_params", "goal_q", "SimResult", "SimulationError"]
