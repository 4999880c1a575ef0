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
import math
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


def disturbance_signal(N: int, dt: float, seed: int | None = None, disturbance: Any = "paper",
                       t0: float = 0.0) -> np.ndarray:
    """The τ_d3 that ``simulate`` applies: an (N, m) array, row k held over step k.

    ``"paper"`` is uniform in [-a, a] per component, held for metadata["simulation"]["hold"]
    seconds and seeded; None gives zeros; a callable is sampled at t0 + k·dt; an (N, m)
    array is checked and returned.
    """
    sim = metadata["simulation"]
    if disturbance is None:
        return np.zeros((N, _N_W))
    if isinstance(disturbance, str):
        if disturbance != "paper":
            raise ValueError(f"{_NAME}: disturbance must be 'paper', None, an array or a "
                             "callable")
        rng = np.random.default_rng(int(sim["seed"] if seed is None else seed))
        hold, amplitude = sim["hold"], sim["disturbance"]
        n_hold = int(math.ceil(N * dt / hold)) + 1
        samples = rng.uniform(-amplitude, amplitude, size=(n_hold, _N_W))
        idx = np.floor(np.arange(N) * dt / hold + 1e-9).astype(np.intp)
        return np.take(samples, idx, axis=0)
    if callable(disturbance):
        return np.array([_vec(disturbance(t0 + k * dt), _N_W, "disturbance(t)")
                         for k in range(N)])
    arr = np.asarray(disturbance, dtype=float)
    if arr.shape != (N, _N_W):
        raise ValueError(f"{_NAME}: a disturbance array must have shape ({N}, {_N_W})")
    return arr


def _steps(T: float, dt: float, max_bytes: Any) -> int:
    """The number of steps N for (T, dt), checked against the memory budget."""
    if not (dt > 0 and T > 0 and math.isfinite(T) and math.isfinite(dt)):
        raise ValueError(f"{_NAME}: T and dt must be positive and finite")
    if dt > T:
        raise ValueError(f"{_NAME}: dt = {dt:g} is longer than T = {T:g}: no step to simulate")
    try:
        max_bytes = float(max_bytes)
    except (TypeError, ValueError):
        max_bytes = math.nan
    if not max_bytes > 0:
        raise ValueError(f"{_NAME}: max_bytes must be a positive number of bytes")
    K = metadata["chunk"]
    ratio = T / dt
    N = round(ratio) if math.isfinite(ratio) else None
    nbytes = 0
    if N is not None:
        padded = -(-N // K) * K
        # X, Y, t (padded), the padded and the drawn disturbance, the hold indices
        nbytes = 8 * ((padded + 1) * (NX + NY + 1) + padded * _N_W + N * (_N_W + 1))
    if N is None or nbytes > max_bytes:
        need = "more steps than a float holds (T / dt overflows)" if N is None else (
            f"{N} steps, about {nbytes / 2 ** 30:.4g} GiB of trajectory arrays")
        raise ValueError(f"{_NAME}: simulate(T={T:g}, dt={dt:g}) needs {need}, above "
                         f"max_bytes = {max_bytes:.0f} ({max_bytes / 2 ** 30:.4g} GiB): shorten "
                         "T, lengthen dt or raise max_bytes")
    return N


def _safe_step(sampled: bool) -> tuple[float, float] | None:
    """(safe dt, suggested dt) of metadata["step_size"] for RK4 or the sampled controller,
    or None when the generator could not estimate them."""
    st = metadata.get("step_size")
    if not st:
        return None
    kind = "sampled" if sampled else "rk4"
    return st[kind], st[f"suggested_{kind}"]


def _warn_step(dt: float, sampled: bool) -> None:
    """One warning line when dt exceeds the safe step of the spec's closed loop."""
    safe = _safe_step(sampled)
    if safe is None or dt <= safe[0]:
        return
    st = metadata["step_size"]
    what = "sampled-controller" if sampled else "RK4"
    if st.get("switching") == "sign":
        # sgn(s) has no linearisation: the boundary layer's step is a hint, not a limit
        warnings.warn(f"{_NAME}: dt = {dt:g} s exceeds the {what} step {safe[0]:g} s of the "
                      "boundary-layer linearisation (a hint for the sign law that runs; "
                      "nhcodegen verify compares the runs at the spec's dt and dt/4): compare "
                      f"with a run at dt/4, or use dt <= {safe[1]:g}", stacklevel=3)
        return
    warnings.warn(f"{_NAME}: dt = {dt:g} s exceeds the safe {what} step {safe[0]:g} s "
                  f"(fastest closed-loop rate {st['fastest_rate']:g} "
                  "1/s with the spec's gains; see nhcodegen verify): V may rise or the "
                  f"loop diverge; use dt <= {safe[1]:g}", stacklevel=3)


def _divergence(t: float, x: np.ndarray, dt: float, sampled: bool,
                names: Sequence[str]) -> str:
    """The SimulationError text: time, every state by name, dt and the suggested dt."""
    state = ", ".join(f"{nm}={val:.4g}" for nm, val in zip(names, x, strict=True))
    safe = _safe_step(sampled)
    if safe is None:
        advice = f"suggested dt = {dt / 10:.3g} (no safe step estimated)"
    elif dt > safe[0]:
        advice = f"suggested dt = {safe[1]:g} (the safe step is {safe[0]:g} s)"
    else:
        advice = (f"suggested dt = {dt / 10:.3g}: dt is within the safe step {safe[0]:g} s "
                  "of the spec's gains, so check p, theta and the initial state too")
    return (f"{_NAME}: the closed loop diverged at t = {t:.4g} s: state {state}; "
            f"dt = {dt:g} s, {advice}")


def _initial_q(q0: Any, Z0: Any, pv: np.ndarray) -> np.ndarray:
    """q(0): ``q0``, else the q of ``Z0``, else the spec's simulation case."""
    sim = metadata["simulation"]
    if q0 is None:
        if Z0 is None and sim["Z0"] is not None:
            Z0 = sim["Z0"]
        q0 = q_from_Z(Z0, p=pv) if Z0 is not None else sim["q0"]
    return _vec(q0, N_Q, "q0")


def _trajectories(t: np.ndarray, X: np.ndarray, Y: np.ndarray) -> dict[str, np.ndarray]:
    """t and the columns of X and Y by block name (a scalar output such as V 1-D)."""
    out = {"t": t}
    out.update({nm: X[:, sl] for nm, sl in X_BLOCKS.items()})
    out.update({nm: Y[:, sl.start] if nm in _SCALARS else Y[:, sl]
                for nm, sl in Y_BLOCKS.items()})
    return out


def simulate(q0: Any = None, v0: Any = None, T: Any = None, dt: Any = None, theta: Any = None,
             disturbance: Any = "paper", seed: int | None = None, p: Any = None,
             sampled: bool = False, theta_hat0: Any = None, Z0: Any = None,
             max_bytes: Any = None, goal: Any = None, coordinates: str = "q",
             plan: bool = False, reference: Any = None) -> SimResult:
    """Closed loop with fixed-step RK4, in compiled chunks (metadata['chunk'] steps).

    τ_d3 = ``disturbance``: ``"paper"`` (uniform in [-a, a] per component, held, seeded),
    None, an (N, m) array of per-step values, or a callable of t. ``sampled=True`` holds τ
    over each step like a digital controller. Defaults come from the spec's simulation case.
    The run takes N = round(T / dt) steps: dt > T is refused, and a T that is not a
    multiple of dt is rounded to N·dt with a warning naming the T simulated. A run whose
    arrays would exceed ``max_bytes`` (default ``MAX_BYTES``, 2 GiB) is refused before
    anything is allocated. ``goal`` (see :func:`goal_params`) moves the target: q0 is in
    world coordinates, Z0 (and the spec's default start, given as Z0) in the goal's frame.
    ``coordinates="z"`` integrates in chained coordinates (Z, u) where T1 inverts in closed
    form (``X_Z_BLOCKS``; faster, the same trajectory up to rounding), then recovers q, v.
    ``plan=True`` (with ``goal``) follows a plan to the goal, ``reference`` a reference:
    the sampled loop of ``_tracking_loop.py``, T default the plan's duration + 10 s.
    """
    if plan or reference is not None:  # the loop that follows a reference (issue 26)
        from ._tracking_loop import simulate_tracking

        return simulate_tracking(q0, v0, T, dt, theta, disturbance, seed, p, theta_hat0, Z0,
                                 max_bytes, goal, bool(plan), reference, coordinates)
    sim = metadata["simulation"]
    try:
        T = float(sim["T"] if T is None else T)
        dt = float(sim["dt"] if dt is None else dt)
    except (TypeError, ValueError):
        raise ValueError(f"{_NAME}: T and dt must be numbers, got T={T!r}, dt={dt!r}") from None
    seed = int(sim["seed"] if seed is None else seed)
    N = _steps(T, dt, MAX_BYTES if max_bytes is None else max_bytes)
    if abs(N * dt - T) > 1e-9 * T:
        warnings.warn(f"{_NAME}: T = {T:g} is not a multiple of dt = {dt:g}: simulating "
                      f"T = {N * dt:.12g} ({N} steps)", stacklevel=2)
    pv = params(p, **(goal_params(goal) if goal is not None else {}))
    _warn_step(dt, sampled)
    q0 = _initial_q(q0, Z0, pv)
    v0 = np.zeros(N_V) if v0 is None else _vec(v0, N_V, "v0")
    th = THETA_TRUE if theta is None else _vec(theta, N_PHYS, "theta")
    th0 = None if theta_hat0 is None else theta_hat0_vector(theta_hat0)
    W = disturbance_signal(N, dt, seed, disturbance)
    x0 = initial_state(q0, v0, theta_hat=th0)
    th = np.array(th, dtype=float)
    if coordinates == "q":
        X, Y = _run_loop("", x0, N, dt, W, th, pv, sampled, metadata["state_names"])
    elif coordinates == "z" and X_Z_BLOCKS:
        X, Y = _run_loop("_z", _to_xz(x0, pv), N, dt, W, th, pv, sampled,
                         [nm for b in metadata["state_layout"]["x_z"] for nm in b["names"]])
    else:
        raise ValueError(f"{_NAME}: coordinates must be 'q'" + (" or 'z'" if X_Z_BLOCKS else
                         " (no closed loop in chained coordinates: T1 has no closed-form "
                         "inverse)") + f", got {coordinates!r}")
    return SimResult(**_trajectories(np.arange(N + 1) * dt, X, Y), disturbance=W, theta=th,
                     p=pv, sampled=bool(sampled), model=_NAME)


def _to_xz(x: np.ndarray, pv: np.ndarray) -> np.ndarray:
    """x = [q, v, states…] → [Z, u, states…] (the loop in chained coordinates)."""
    q, v = x[X_BLOCKS["q"]], x[X_BLOCKS["v"]]
    out = np.empty(x.size)
    out[X_Z_BLOCKS["Z"]] = np.asarray(functions["Z"](q=q, p=pv)["Z"], dtype=float).ravel()
    out[X_Z_BLOCKS["u"]] = np.asarray(functions["u"](q=q, v=v, p=pv)["u"], dtype=float).ravel()
    for s in CONTROLLER_STATES:
        out[X_Z_BLOCKS[s]] = x[X_BLOCKS[s]]
    return out


def _run_loop(suffix: str, x0: np.ndarray, N: int, dt: float, W: np.ndarray, th: np.ndarray,
              pv: np.ndarray, sampled: bool, names: Sequence[str]
              ) -> tuple[np.ndarray, np.ndarray]:
    """The trajectory X = [q, v, states…] (N + 1 rows) and outputs Y of
    ``sim_chunk{suffix}`` from x0; the loop in chained coordinates (suffix ``_z``) runs
    its own state XZ and returns X from its ``xq`` output."""
    K = metadata["chunk"]
    padded = -(-N // K) * K
    Wp = np.zeros((padded, _N_W))
    Wp[:N] = W
    X = np.empty((padded + 1, x0.size))
    Y = np.empty((padded + 1, NY))
    XQ = np.empty((padded + 1, NX)) if suffix else X
    X[0] = x0
    tk = np.arange(padded + 1) * dt
    key = ("sim_chunk_sampled" if sampled else "sim_chunk") + suffix
    run = Bound(functions[key], key, theta=th, p=pv.copy(), h=np.array([dt]))

    # the buffers point straight into the trajectory arrays, chunk by chunk: no copies
    # (CasADi's column-major nx x K is numpy's row-major K x nx, and the rows are contiguous)
    def chunk(c: int) -> dict[str, np.ndarray]:
        sl = slice(c * K, (c + 1) * K)
        out = {"x": X[c * K], "t": tk[sl], "w": Wp[sl], "x_next": X[c * K + 1:(c + 1) * K + 1],
               "y": Y[sl]}
        if suffix:
            out["xq"] = XQ[sl]
        return out

    for c, valid, bad in run_chunks(run, N, chunk):
        if bad:
            i = int(np.argmax(blown_up(X[c * K + 1:c * K + 1 + valid, None])))
            raise SimulationError(_divergence(tk[c * K + i + 1], X[c * K + i + 1], dt, sampled,
                                              names))
    last = _outputs(functions["sim_step" + suffix], x=X[N], t=tk[N], w=np.zeros(_N_W),
                    theta=th, p=pv, h=0.0)
    Y[N] = last["y"].reshape(-1)
    if suffix:
        XQ[N] = last["xq"].reshape(-1)
    return XQ[:N + 1], Y[:N + 1]


__all__ = ["functions", "metadata", "compiled", "simulate", "params", "q_from_Z",
           "disturbance_signal", "goal_params", "goal_q", "SimResult", "SimulationError"]
