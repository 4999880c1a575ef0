"""Running generated packages: import by path, generate when stale, simulate, save."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

from codegen.errors import SpecError

RESULT_KEYS = ("t", "q", "v", "Z", "u", "tau", "theta_hat", "e_w", "V")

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
    "library reports the same sha256; otherwise the package is regenerated first."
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
        spec.loader.exec_module(mod)
    except BaseException:
        if cached is not None:
            sys.modules[modname] = cached
        else:
            sys.modules.pop(modname, None)
        raise
    setattr(mod, _METADATA_ATTR, raw)
    return mod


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
    loader may answer for that one: the answer then differs and the caller regenerates."""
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


def ensure_package(target: str | Path, out: str | Path = "generated",
                   progress: Callable[[str], None] | None = None) -> Path:
    """The package directory for TARGET by :data:`TARGET_RULES`: an existing package as it
    is; for a spec its package in OUT/NAME, regenerated unless it is up to date."""
    from codegen.pipeline import GENERATED_BY, GenerateConfig, generate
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
    pkg = Path(out) / spec.name
    if is_package_dir(pkg):
        try:
            meta = read_metadata(pkg)
        except SpecError:
            meta = {}
        if (meta.get("spec_sha256") == spec.sha256 and meta.get("generator") == GENERATED_BY
                and library_sha256(pkg, spec.name) == spec.sha256):
            return pkg
    return generate(spec, GenerateConfig(out=Path(out)), progress=progress).path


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
                     f"zero): {'; '.join(bad)}; {PROJECTION_HINT}")
    return "\n".join(lines)


def save_result(res: dict, path: str | Path) -> Path:
    """Write a result as .npz (all arrays) or .csv (one row per sample)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".npz":
        np.savez(path, **{k: np.asarray(res[k]) for k in RESULT_KEYS})
        return path
    if path.suffix == ".csv":
        cols, data = [], []
        for k in RESULT_KEYS:
            a = np.asarray(res[k])
            a = a.reshape(len(a), -1)
            if a.shape[1] == 1:
                cols.append(k)
            else:
                cols += [f"{k}{i + 1}" for i in range(a.shape[1])]
            data.append(a)
        table = np.hstack(data)
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for row in table:
                w.writerow([repr(float(x)) for x in row])
        return path
    raise SpecError(str(path), "--out", "must end in .npz or .csv")


def load_result(path: str | Path) -> dict:
    """Read back what :func:`save_result` wrote."""
    path = Path(path)
    if path.suffix == ".npz":
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    with open(path) as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], np.array(rows[1:], dtype=float)
    out: dict = {}
    for k in RESULT_KEYS:
        idx = [i for i, c in enumerate(head) if c == k or (c.startswith(k) and
                                                             c[len(k):].isdigit())]
        out[k] = body[:, idx[0]] if len(idx) == 1 and head[idx[0]] == k else body[:, idx]
    return out
