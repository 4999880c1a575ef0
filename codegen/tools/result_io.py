"""Reading back a run that :func:`codegen.tools.simulate.save_result` wrote (.npz or
.csv), refusing a damaged file in one line: metadata naming a column the file lacks, a row
count other than the metadata's ``rows`` (a CSV cut at a line boundary), npz columns of
unequal length, text that is no number. The run comes back as the type a generated
package's ``simulate`` returns: ``SimResult``, from the file every package ships as
``_result.py``."""

from __future__ import annotations

import csv
import json
import zipfile
from pathlib import Path

import numpy as np

from codegen.backends.python.shipped._result import SimResult
from codegen.errors import SpecError, one_line


def _blocks(columns: list[str], data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Named columns back to the result's blocks (``q.x``, ``q.y`` → ``q`` of 2 columns)."""
    out: dict[str, np.ndarray] = {}
    for block in dict.fromkeys(c.split(".", 1)[0] for c in columns):
        parts = [c for c in columns if c.split(".", 1)[0] == block]
        out[block] = data[block] if parts == [block] else \
            np.column_stack([data[c] for c in parts])
    return out


def load_result(path: str | Path) -> SimResult:
    """Read back what :func:`save_result` wrote.

    Parameters
    ----------
    path : str or Path
        A ``.npz`` or ``.csv`` written by :func:`save_result`.

    Returns
    -------
    SimResult
        The type a package's ``simulate`` returns (a dict whose keys are attributes too):
        the blocks of the result (``t``, ``q`` of shape (N + 1, n), ..., ``V``) as float
        arrays, and ``meta``, the dict of :func:`result_metadata`.

    Examples
    --------
    >>> import tempfile, pathlib, codegen
    >>> from codegen.tools.simulate import ensure_package, import_package, save_result
    >>> out = pathlib.Path(tempfile.mkdtemp())
    >>> pkg = import_package(ensure_package("unicycle", out=out))
    >>> saved = save_result(pkg.simulate(T=0.01), out / "run.npz", pkg.metadata)
    >>> run = codegen.load_result(saved)
    >>> type(run).__name__, run.model, run.q.shape
    ('SimResult', 'unicycle', (11, 3))
    """
    path = Path(path)
    try:
        if path.suffix == ".npz":
            return _result(_load_npz(path))
        with open(path, encoding="utf-8", newline="") as fh:
            lines = fh.read().splitlines()
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # not a result file
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else one_line(str(exc))
        raise SpecError(str(path), "", f"cannot read it ({why})") from None
    # the comment lines first: csv.reader could take a quote in them for a quoted field
    meta_line = next((ln for ln in lines if ln.startswith("# meta: ")), None)
    rows = [r for r in csv.reader(ln for ln in lines if not ln.startswith("#")) if r]
    if meta_line is None or not rows:
        raise SpecError(str(path), "", "not a result written by save_result (no '# meta:' line)")
    rec = _meta_record(path, meta_line[len("# meta: "):])
    _check_columns(path, rec, rows[0])
    if any(len(r) != len(rows[0]) for r in rows[1:]):
        i = next(k for k, r in enumerate(rows[1:]) if len(r) != len(rows[0]))
        raise SpecError(str(path), f"row {i + 1}", f"has {len(rows[i + 1])} fields, the header "
                        f"{len(rows[0])}: the file is damaged")
    try:
        body = np.array(rows[1:], dtype=float).reshape(len(rows) - 1, len(rows[0]))
    except ValueError as exc:
        raise SpecError(str(path), "", f"a value is not a number ({exc})") from None
    _check_rows(path, rec, len(body))
    data = {c: body[:, j] for j, c in enumerate(rows[0])}
    return _result({**_blocks(rows[0], data), "meta": rec})


def _result(blocks: dict) -> SimResult:
    """The blocks read back as the package's result type, named by the metadata's model."""
    meta = blocks.get("meta")
    model = meta.get("model") if isinstance(meta, dict) else None
    return SimResult(blocks, model=model if isinstance(model, str) else "")


def _meta_record(path: Path, text: str) -> dict:
    try:
        rec = json.loads(text)
    except ValueError as exc:
        raise SpecError(str(path), "meta", f"not valid JSON ({exc})") from None
    if not isinstance(rec, dict) or not isinstance(rec.get("columns"), list) \
            or not rec["columns"] or not all(isinstance(c, str) for c in rec["columns"]):
        raise SpecError(str(path), "meta", "not the metadata of save_result (no list of "
                        "column names)")
    return rec


def _check_columns(path: Path, rec: dict, have: list[str], ordered: bool = True) -> None:
    """The columns the metadata names are the file's (in its order, for a CSV)."""
    missing = [c for c in rec["columns"] if c not in have]
    if missing:
        raise SpecError(str(path), "meta.columns", f"names {len(missing)} column(s) the file "
                        f"does not have: {', '.join(missing[:5])}")
    if ordered and list(have) != rec["columns"]:
        raise SpecError(str(path), "meta.columns", "differ from the file's columns "
                        f"({', '.join(have[:5])}, ...)")


def _check_rows(path: Path, rec: dict, n: int) -> None:
    """A file cut short (at a line boundary, say) has fewer rows than its metadata says."""
    want = rec.get("rows", rec["steps"] + 1 if isinstance(rec.get("steps"), int) else None)
    if want is not None and n != want:
        raise SpecError(str(path), "meta.rows", f"says {want} rows, the file has {n}: it is "
                        "cut short or damaged")


def _load_npz(path: Path) -> dict:
    with np.load(path) as z:
        if "meta" not in z.files:  # written before the columns were named
            return {k: z[k] for k in z.files}
        rec = _meta_record(path, str(z["meta"][()]))
        _check_columns(path, rec, [c for c in z.files if c != "meta"], ordered=False)
        data = {c: z[c] for c in rec["columns"]}
    first = rec["columns"][0]
    n = len(data[first]) if data[first].ndim == 1 else -1
    for c, a in data.items():
        if a.ndim != 1 or len(a) != n:
            raise SpecError(str(path), c, f"has shape {a.shape}, column {first!r} "
                            f"{data[first].shape}: the columns must be 1-D of one length")
    _check_rows(path, rec, n)
    return {**_blocks(rec["columns"], data), "meta": rec}
