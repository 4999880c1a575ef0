"""Running generated packages: import by path, generate when stale, simulate, save."""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import io
import json
import os
import shutil
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from codegen.errors import SpecError
from codegen.tools.result_io import load_result  # noqa: F401  (re-exported: its home)

RESULT_KEYS = ("t", "q", "v", "Z", "u", "tau", "theta_hat", "e_w", "V")
#: the columns a run with a plan or a reference saves too (issue 26), when it has them:
#: the reference's q (``q_ref.NAME``), q − q_ref (``q_error.NAME``), the position error
TRACKING_KEYS = ("q_ref", "q_error", "position_error")

#: How ``simulate``/``sweep`` (:func:`ensure_package`) read their TARGET.
TARGET_RULES = (
    "TARGET is a path when it contains a path separator or ends in .toml: a directory "
    "holding metadata.json is a generated package, used as it is; a file is a model spec. "
    "A bare word is the bundled model of that name when one exists (a file or directory "
    "of that name in the current directory does not shadow it), else a path as above; "
    "a bare FAMILY:K (trailers:3) is that member of a model family (a generated spec; no "
    "file shadows it either). A "
    "spec is run from OUT/NAME (--gen-dir, default generated/), reused only when its "
    "metadata.json has the spec's sha256 and this generator's version and its compiled "
    "library's sha256 is the one its build record NAME_functions.build.json names for that "
    "spec (compared as files: nothing is loaded; or, with no C compiler on PATH, when it "
    "has no compiled library: a warning line says so); otherwise the package is "
    "regenerated first."
)


def _metadata_bytes(path: Path) -> bytes:
    try:
        return (path / "metadata.json").read_bytes()
    except FileNotFoundError:
        raise SpecError(str(path), "", "not a generated package (no metadata.json)") from None
    except OSError as exc:
        raise SpecError(str(path), "metadata.json", f"unreadable ({exc.strerror})") from None


def read_metadata(path: str | Path) -> dict:
    """``metadata.json`` of a generated package directory (SpecError naming the path)."""
    path = Path(path)
    raw = _metadata_bytes(path)
    try:
        meta = json.loads(raw.decode("utf-8"))
    except ValueError as exc:
        raise SpecError(str(path), "metadata.json", f"not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise SpecError(str(path), "metadata.json", "not a JSON object")
    return meta


def import_package(path: str | Path, expected_sha256: str | None = None) -> ModuleType:
    """Import a generated package directory by path (it may live anywhere).

    A package imported before from the same path is returned again only while its
    ``metadata.json`` on disk is byte for byte the one it was imported with; after a
    regeneration it is imported anew (the package itself makes sure that it runs the new
    library, see ``_load_functions`` in its ``_runtime.py``). With ``expected_sha256``, a package whose
    metadata names another spec sha256 is refused.
    """
    path = Path(path).resolve()
    init = path / "__init__.py"
    if not init.is_file() or not (path / "metadata.json").is_file():
        raise SpecError(str(path), "", "not a generated package (no __init__.py/metadata.json)")
    raw = _metadata_bytes(path)
    if expected_sha256 is not None:
        got = read_metadata(path).get("spec_sha256")
        if got != expected_sha256:
            raise SpecError(str(path), "metadata.json",
                            f"generated from the spec with sha256 {str(got)[:12]}..., not "
                            f"the expected {expected_sha256[:12]}...; regenerate it")
    modname = f"_nhcodegen_pkg_{path.name}_{abs(hash(str(path))) % 10**8}"
    cached = sys.modules.get(modname)
    if cached is not None and getattr(cached, _METADATA_ATTR, None) == raw:
        return cached
    spec = importlib.util.spec_from_file_location(modname, init,
                                                  submodule_search_locations=[str(path)])
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[modname] = mod
    try:
        with warnings.catch_warnings():
            if path in _SAID_SERIALIZED:  # ensure_package said so, in one line
                warnings.filterwarnings("ignore", message=r".*no compiled library",
                                        category=UserWarning)
            spec.loader.exec_module(mod)
    except BaseException as exc:
        if cached is not None:
            sys.modules[modname] = cached
        else:
            sys.modules.pop(modname, None)
        if isinstance(exc, ImportError | RuntimeError) and not isinstance(exc, SpecError):
            # a damaged package (a corrupt .casadi, a foreign library): one line
            raise PackageImportError(str(path), "", f"cannot import it: {exc}") from None
        raise
    setattr(mod, _METADATA_ATTR, raw)
    return mod


class PackageImportError(SpecError, ImportError):
    """A generated package that does not import (damaged files): one line, and still an
    ImportError for code that catches that."""


#: the metadata.json bytes a package module was imported with (see import_package)
_METADATA_ATTR = "_nhcodegen_metadata_json"


def is_package_dir(target: str | Path) -> bool:
    """A directory holding ``metadata.json``: a generated package."""
    p = Path(target)
    return p.is_dir() and (p / "metadata.json").is_file()


def is_path_target(target: str | Path) -> bool:
    """Whether TARGET is a path by :data:`TARGET_RULES` (else a bare word: a bundled name
    first). A :class:`~pathlib.Path` is always a path."""
    if isinstance(target, Path):
        return True
    text = str(target)
    return any(sep and sep in text for sep in (os.sep, os.altsep, "/")) or \
        text.endswith(".toml")


def library_sha256(pkg: str | Path, name: str) -> str | None:
    """The spec sha256 compiled into ``pkg/NAME_functions.so`` (None without a loadable
    library). In a process that loaded an earlier library from the same path the dynamic
    loader may answer for that one. This loads (runs) the library: staleness is never
    decided with it (:func:`ensure_package` compares the build record's sha256 instead)."""
    import casadi as ca

    from codegen.numeric.functions import sha256_from_info

    lib = Path(pkg) / f"{name}_functions.so"
    if not lib.is_file():
        return None
    try:
        info = ca.external(f"{name}_spec_info", str(lib))
    except RuntimeError:
        return None
    return sha256_from_info(info()["sha256"])


def cache_dir() -> Path:
    """Where the Python API generates packages when no ``out`` is given: the per-user cache
    ``$XDG_CACHE_HOME/nhcodegen`` (an absolute ``XDG_CACHE_HOME``, as the XDG base
    directory specification requires), else ``~/.cache/nhcodegen``; never the caller's
    working directory (the CLI's ``--gen-dir`` defaults to ``generated`` instead)."""
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "nhcodegen"


def ensure_package(target: str | Path, out: str | Path | None = None,
                   progress: Callable[[str], None] | None = None) -> Path:
    """The package directory for TARGET by :data:`TARGET_RULES`: an existing package as it
    is; for a spec its package in OUT/NAME, regenerated unless it is up to date (OUT None:
    :func:`cache_dir`).

    Without a C compiler (:func:`c_compiler`) a package of the same spec and generator
    that has no compiled library is up to date (a regeneration could not compile it
    either), and one without a matching library is regenerated with serialized functions
    only; either way one warning line goes to stderr, once per process and package.
    """
    from codegen.build import library_is_current
    from codegen.pipeline import GENERATED_BY, BuildOptions, GenerateConfig, generate
    from codegen.spec.families import is_family_target
    from codegen.spec.reader import MODELS_DIR, load_model

    spec_file: str | Path
    if not is_path_target(target) and (MODELS_DIR / f"{target}.toml").is_file():
        spec_file = MODELS_DIR / f"{target}.toml"
    elif not is_path_target(target) and is_family_target(target):
        spec_file = str(target)  # trailers:K, a family member (bad ones: load_model says so)
    else:
        p = Path(target)
        if is_package_dir(p):
            return p
        if p.is_dir():
            raise SpecError(str(p), "", "a directory but not a generated package (no "
                            "metadata.json)")
        if not p.exists() and is_path_target(target):
            raise SpecError(str(p), "", "no such spec file or package directory")
        # a bare word that is no bundled model and no file: load_model names the bundled ones
        spec_file = p if p.exists() else str(target)
    spec = load_model(spec_file)
    out = Path(cache_dir() if out is None else out)
    pkg = out / spec.name
    cc = c_compiler()
    if is_package_dir(pkg):
        try:
            meta = read_metadata(pkg)
        except SpecError:
            meta = {}
        if meta.get("spec_sha256") == spec.sha256 and meta.get("generator") == GENERATED_BY:
            if library_is_current(pkg / f"{spec.name}_functions.so", spec.sha256,
                                  GENERATED_BY):
                return pkg  # decided from file contents: the library is not loaded
            if cc is None and not (pkg / f"{spec.name}_functions.so").exists():
                # nothing to compile it with: regenerating would give the same package
                _warn_serialized(pkg, "using the serialized package")
                return pkg
    if cc is None:
        _warn_serialized(pkg, "generating the serialized package")
        cfg = GenerateConfig(out=out, build=BuildOptions(compile=False))
    else:
        cfg = GenerateConfig(out=out)
    return generate(spec, cfg, progress=progress).path


def c_compiler() -> str | None:
    """The C compiler a package is built with (``BuildOptions().cc`` on PATH), or None."""
    from codegen.build import BuildOptions

    return shutil.which(BuildOptions().cc)


#: packages already named by :func:`_warn_serialized` in this process (resolved paths)
_SAID_SERIALIZED: set[Path] = set()


def _warn_serialized(pkg: Path, what: str) -> None:
    """One line on stderr, once per process and package: no compiler, serialized functions.

    The package's own import warning (no compiled library) is then not repeated (see
    :func:`import_package`)."""
    key = Path(pkg).resolve()
    if key in _SAID_SERIALIZED:
        return
    _SAID_SERIALIZED.add(key)
    from codegen.build import BuildOptions

    print(f"warning: no C compiler ({BuildOptions().cc!r} not on PATH): {what} {pkg} "
          "(slower)", file=sys.stderr, flush=True)


def unphysical_estimates(theta_hat: np.ndarray, meta: dict, t: np.ndarray | None = None
                         ) -> list[str]:
    """One text per base parameter that must be positive (a mass, an inertia, ...) and
    whose estimate went below zero: its name, its least value and when."""
    out = []
    th = np.asarray(theta_hat, dtype=float).reshape(len(theta_hat), -1)
    for k, (name, pos) in enumerate(zip(meta.get("theta_names", []),
                                        meta.get("theta_positive", []), strict=False)):
        if pos and th.shape[0] and np.nanmin(th[:, k]) < 0:
            i = int(np.nanargmin(th[:, k]))
            when = f" at t = {t[i]:.4g} s" if t is not None else ""
            out.append(f"{name} estimate {th[i, k]:.4g}{when}")
    return out


PROJECTION_HINT = ('use adaptation = "projection" with lower bounds in [parameters.unknown] '
                   "to keep the estimates physical")


def projection_hint(meta: dict | None) -> str:
    """What to do about an estimate below zero: :data:`PROJECTION_HINT`, or, when the
    package already projects, that only bounds keep an estimate in (projection is on)."""
    if (meta or {}).get("adaptation") != "projection":
        return PROJECTION_HINT
    return ('adaptation = "projection" is on, but these estimates have no lower bound or one '
            "below zero: give their physical parameters lower bounds >= 0 in "
            "[parameters.unknown] (a lumped one gets its bounds from theirs)")


def summary(res: dict, meta: dict | None = None) -> str:
    """‖Z‖ start/end, max |τ|, final θ̂, V start/end; with the package ``meta``, a warning
    line when an estimate that must be positive went below zero."""
    Z = np.asarray(res["Z"])
    tau = np.asarray(res["tau"])
    lines = [
        f"|Z|: {np.linalg.norm(Z[0]):.4g} -> {np.linalg.norm(Z[-1]):.4g} "
        f"(t = {res['t'][-1]:.4g} s, {len(res['t']) - 1} steps)",
        f"Z(end) = [{', '.join(f'{z:.4g}' for z in Z[-1])}]",
        f"max |tau| = {np.abs(tau).max():.4g}; |tau| over the last 10%: "
        f"{np.abs(tau[int(0.9 * len(tau)):]).max():.4g}",
        f"theta_hat(end) = [{', '.join(f'{x:.4g}' for x in res['theta_hat'][-1])}]",
        f"V: {res['V'][0]:.4g} -> {res['V'][-1]:.4g}",
    ]
    bad = unphysical_estimates(res["theta_hat"], meta or {}, np.asarray(res["t"]))
    if bad:
        lines.append("warning: estimates left the physical region (a mass or inertia below "
                     f"zero): {'; '.join(bad)}; {projection_hint(meta)}")
    return "\n".join(lines)


#: the ``format`` entry of the metadata of a saved result (:func:`save_result`)
RESULT_FORMAT = "nhcodegen-result/1"

#: the package metadata list that names the components of a block (else its state_layout)
_COMPONENT_NAMES = {"q": "coordinates", "v": "velocities", "tau": "inputs",
                    "theta_hat": "theta_names", "q_ref": "coordinates",
                    "q_error": "coordinates"}


def _components(block: str, width: int, meta: dict) -> list[str]:
    """Names of the ``width`` components of a result block, from the package metadata."""
    names = meta.get(_COMPONENT_NAMES.get(block, ""))
    if not names:
        layout = meta.get("state_layout", {})
        names = next((b["names"] for part in ("x", "y", "x_z") for b in layout.get(part, [])
                      if b.get("name") == block), None)
    if not names or len(names) != width:
        names = [str(i + 1) for i in range(width)]
    return [str(nm) for nm in names]


def result_columns(res: dict, meta: dict | None = None) -> list[tuple[str, str, int | None]]:
    """The columns of a saved result: ``(column name, block, index)``, index None for a
    1-D block (t, V).

    A 1-D block is one column of its own name; a 2-D block one column per component,
    ``BLOCK.COMPONENT``, the component named by the package metadata: ``q.x``, ``v.v1``,
    ``tau.tau1``, ``theta_hat.m0``, ``Z.z1``, ``u.u1``, ``e_w.e_w1`` (``q.1``, ... without
    metadata).

    Parameters
    ----------
    res : dict
        A result of the generated package's ``simulate`` (the keys of ``RESULT_KEYS``).
    meta : dict, optional
        The package's ``metadata.json``.

    Returns
    -------
    list of tuple
        In the order ``RESULT_KEYS``, then those of ``TRACKING_KEYS`` the result has,
        components in their order.
    """
    from codegen.spec.names import structured_names

    cols: list[tuple[str, str, int | None]] = []
    blocks: dict[str, list[str] | None] = {}
    for k in (*RESULT_KEYS, *(k for k in TRACKING_KEYS if res.get(k) is not None)):
        a = np.asarray(res[k])
        if a.ndim == 1:
            cols.append((k, k, None))
            blocks[k] = None
        else:
            parts = _components(k, a.shape[1], meta or {})
            blocks[k] = parts
            cols += [(f"{k}.{nm}", k, i) for i, nm in enumerate(parts)]
    try:  # the one scheme of codegen.spec.names: no two columns can have one name
        structured_names(blocks)
    except ValueError as exc:
        raise SpecError(str((meta or {}).get("name", "result")), "columns", str(exc)) from None
    return cols


def _disturbance_record(disturbance: object, sim: dict) -> dict:
    """How τ_d3 was made: ``paper`` (with amplitude and hold), ``none`` or ``given``."""
    if disturbance is None or (isinstance(disturbance, str) and disturbance == "none"):
        return {"disturbance": "none"}
    if isinstance(disturbance, str) and disturbance == "paper":
        return {"disturbance": "paper", "disturbance_amplitude": sim.get("disturbance"),
                "disturbance_hold": sim.get("hold")}
    return {"disturbance": "given"}


def result_metadata(res: dict, meta: dict | None = None, *, seed: int | None = None,
                    dt: float | None = None, disturbance: object = "paper",
                    goal: dict | None = None) -> dict:
    """What :func:`save_result` records next to the arrays (JSON-serializable).

    Parameters
    ----------
    res : dict
        A result of the package's ``simulate`` (its ``p``, ``theta``, ``sampled`` and, when
        present, ``theta_base`` are recorded).
    meta : dict, optional
        The package's ``metadata.json`` (model name, spec sha256, generator, names,
        units, the default seed).
    seed, dt : optional
        What the run used; None: the spec's default seed, and dt = t[1] - t[0].
    disturbance : optional
        What ``simulate`` was given: ``"paper"``, None (no disturbance), or anything else
        (recorded as ``"given"``).
    goal : dict, optional
        The goal pose of the run.

    Returns
    -------
    dict
        ``format``, ``model``, ``spec_sha256``, ``generator``, ``T``, ``dt``, ``steps``,
        ``rows`` (samples per column, steps + 1: :func:`load_result` checks it), ``seed``, ``disturbance`` (+ ``disturbance_amplitude``, ``disturbance_hold``),
        ``sampled``, ``p`` (name → value used), ``goal``, ``theta_true`` (physical name →
        value), ``theta_base`` (base name → value, when known), ``units`` (column name →
        unit, for the columns whose unit is declared) and ``columns``.
    """
    meta = meta or {}
    sim = meta.get("simulation", {})
    t = np.asarray(res["t"], dtype=float)
    cols = result_columns(res, meta)
    units = {"t": "s"}
    declared = meta.get("units", {})
    for block, part in (("q", "coordinates"), ("tau", "inputs")):
        per = dict(zip(_components(block, np.asarray(res[block]).shape[1], meta),
                       declared.get(part, []), strict=False))
        units.update({c: per[c.split(".", 1)[1]] for c, b, _ in cols
                      if b == block and c.split(".", 1)[1] in per})

    def named(key: str, values: object) -> dict:
        names = meta.get(key) or []
        vals = [float(x) for x in np.asarray(values, dtype=float).ravel()]
        return dict(zip(names, vals, strict=False)) if len(names) == len(vals) else \
            {str(i + 1): v for i, v in enumerate(vals)}

    out = {
        "format": RESULT_FORMAT, "model": meta.get("name"),
        "spec_sha256": meta.get("spec_sha256"), "generator": meta.get("generator"),
        "T": float(t[-1]), "dt": float(dt if dt is not None else t[1] - t[0]),
        "steps": len(t) - 1, "rows": len(t), "seed": int(seed if seed is not None else sim.get("seed", 0)),
        **_disturbance_record(disturbance, sim),
        "sampled": bool(res.get("sampled", False)),
        "p": named("p_names", res["p"]) if "p" in res else {},
        "goal": {k: float(v) for k, v in goal.items()} if goal else None,
        "theta_true": named("physical_names", res["theta"]) if "theta" in res else {},
    }
    if res.get("theta_base") is not None:
        out["theta_base"] = named("theta_names", res["theta_base"])
    out["units"] = units
    out["columns"] = [c for c, _, _ in cols]
    return out


def _csv_header(rec: dict) -> list[str]:
    """The ``#`` comment lines of a CSV result: readable lines, then the full JSON."""
    dist = rec["disturbance"]
    if dist == "paper":
        dist = (f"paper (uniform in +-{rec['disturbance_amplitude']}, held "
                f"{rec['disturbance_hold']} s)")
    lines = [f"# nhcodegen simulate: model={rec['model']}, spec_sha256={rec['spec_sha256']}, "
             f"generator={rec['generator']}, T={rec['T']:g}, dt={rec['dt']:g}, "
             f"seed={rec['seed']}, disturbance={dist}, sampled={rec['sampled']}",
             "# p: " + " ".join(f"{k}={v!r}" for k, v in rec["p"].items())]
    if rec.get("goal"):
        lines.append("# goal: " + " ".join(f"{k}={v!r}" for k, v in rec["goal"].items()))
    lines.append("# units: " + " ".join(f"{k}={v}" for k, v in rec["units"].items()))
    lines.append("# meta: " + json.dumps(rec, ensure_ascii=True))
    return lines


def save_result(res: dict, path: str | Path, meta: dict | None = None, *,
                seed: int | None = None, dt: float | None = None,
                disturbance: object = "paper", goal: dict | None = None) -> Path:
    """Write a result as .npz or .csv, the components named, with the run's metadata.

    Columns (and npz arrays) are named by :func:`result_columns` (``t``, ``q.x``, ...,
    ``V``); the metadata is :func:`result_metadata`. A ``.npz`` holds one 1-D array per
    column and ``meta``, the metadata as a JSON string (loads without ``allow_pickle``).
    A ``.csv`` starts with the row of column names, then ``#`` comment lines (model,
    spec sha256, T, dt, seed, disturbance; p; the goal; units; ``# meta: {JSON}``), then
    one row per sample, every number as ``repr(float)`` (read back exactly). Readers
    that skip ``#`` lines read it: ``numpy.genfromtxt(path, delimiter=",", names=True,
    deletechars="")`` (without ``deletechars`` numpy drops the dots from the names),
    ``pandas.read_csv(path, comment="#")``.

    Parameters
    ----------
    res : dict
        A result of the package's ``simulate``.
    path : str or Path
        Ends in ``.npz`` or ``.csv``; its directory is created.
    meta : dict, optional
        The package's ``metadata.json`` (names, units, provenance).
    seed, dt, disturbance, goal : optional
        What the run used (see :func:`result_metadata`).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    SpecError
        ``path`` does not end in .npz or .csv.
    """
    path = Path(path)
    if path.suffix not in (".npz", ".csv"):
        raise SpecError(str(path), "--out", "must end in .npz or .csv")
    rec = result_metadata(res, meta, seed=seed, dt=dt, disturbance=disturbance, goal=goal)
    cols = result_columns(res, meta)
    arrays = [np.asarray(res[b], dtype=float) if i is None else
              np.asarray(res[b], dtype=float)[:, i] for _, b, i in cols]
    path.parent.mkdir(parents=True, exist_ok=True)

    def write(fh) -> None:
        if path.suffix == ".npz":
            # typed Any: numpy's stubs read a ``**`` dict as its keyword allow_pickle
            named: dict[str, Any] = {c: a for (c, _, _), a in zip(cols, arrays, strict=True)}
            np.savez(fh, meta=np.array(json.dumps(rec, ensure_ascii=True)), **named)
            return
        text = io.TextIOWrapper(fh, encoding="utf-8", newline="")
        w = csv.writer(text, lineterminator="\n")
        w.writerow([c for c, _, _ in cols])
        text.write("\n".join(_csv_header(rec)) + "\n")
        for row in np.column_stack(arrays):
            w.writerow([repr(float(x)) for x in row])
        text.detach()  # flushed; the file is closed by write_file

    write_file(path, write)
    return path


def write_file(path: Path, write: Callable) -> None:
    """``write(binary file)`` into a temporary file beside ``path``, then renamed onto it:
    a full disk or any other write error leaves no partial file (an old one stays) and is
    one line naming ``--out`` and the path (SpecError)."""
    import secrets

    tmp = None
    try:
        name = path.parent / f".{path.name}.{secrets.token_hex(4)}.tmp"
        # the mode a plain open would give (0666 less the umask), never through a symlink
        fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        tmp = name
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    except OSError as exc:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise SpecError(str(path), "--out", f"cannot write it ({exc.strerror or exc})") from None
