"""The whole symbolic pipeline of Section 2: spec → M3, C3, G3, B3, Φ, verified."""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Iterator, Sequence
from contextvars import ContextVar
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from codegen.errors import (
    ArgumentError,
    OverBudget,
    PropertyError,
    ResourceError,
    TimeLimitError,
    hard_limit,
)
from codegen.isolate import current_memory_limit, run_limited, usable
from codegen.model.chained import ChainedForm, chained_form
from codegen.model.reduction import Check, Reduced, reduce_dynamics
from codegen.model.regressor import BaseParam, Regressor, regressor
from codegen.model.skew import SkewForm, skew_form
from codegen.model.transformed import Transformed, transform_dynamics
from codegen.spec.reader import ModelSpec, load_model
from codegen.symbolic import fixed_sympy_random, sample_points
from codegen.symbolic.basic import short
from codegen.symbolic.evaluate import values_at

#: seconds a whole derivation may take unless ``time_limit`` or :func:`default_time_limit`
#: says otherwise (the bundled models take a few seconds to about a minute)
DEFAULT_TIME_LIMIT = 600.0
_TIME_LIMIT: ContextVar[float] = ContextVar("time_limit", default=DEFAULT_TIME_LIMIT)
_SIZE_CAP = 100_000  # sympy nodes counted at most when describing a stage's input


@contextlib.contextmanager
def default_time_limit(seconds: float) -> Iterator[None]:
    """Within the block, :func:`derive` calls without ``time_limit`` get ``seconds``.

    For derivations that run inside other API calls (``pipeline.generate``,
    ``simulate.ensure_package``), which do not pass a limit of their own.
    """
    _check_time_limit(seconds)
    token = _TIME_LIMIT.set(float(seconds))
    try:
        yield
    finally:
        _TIME_LIMIT.reset(token)


def current_time_limit() -> float:
    """The time limit a :func:`derive` call without ``time_limit`` gets here."""
    return _TIME_LIMIT.get()


#: the longest time limit (about 116 days): the interval timer overflows near 1e10 s
MAX_TIME_LIMIT = 1e7


def _check_time_limit(seconds: float) -> None:
    if (isinstance(seconds, bool) or not isinstance(seconds, int | float)
            or not 0 < seconds <= MAX_TIME_LIMIT):
        raise ArgumentError("time_limit", f"must be a positive number of seconds, at most "
                            f"{MAX_TIME_LIMIT:g}, got {seconds!r}")


@dataclass(frozen=True)
class Derivation:
    """Every object of Section 2 for one model, plus the verification report.

    Matrices are sympy expressions in q, v (original velocities), ξ, ξ̇, t and the
    parameter symbols; nothing needs T1⁻¹ (NOTES, facts worth knowing).
    """

    spec: ModelSpec
    reduced: Reduced
    chained_form: ChainedForm
    transformed: Transformed
    skew: SkewForm
    regressor: Regressor
    checks: tuple[Check, ...]
    timings: dict = field(default_factory=dict, compare=False)

    # convenient names of the paper
    @property
    def q(self) -> tuple[sp.Symbol, ...]: return self.reduced.q
    @property
    def v(self) -> tuple[sp.Symbol, ...]: return self.reduced.v
    @property
    def u(self) -> tuple[sp.Symbol, ...]: return self.chained_form.u
    @property
    def S(self) -> sp.Matrix: return self.reduced.S
    @property
    def M1(self) -> sp.Matrix: return self.reduced.M1
    @property
    def C1(self) -> sp.Matrix: return self.reduced.C1
    @property
    def G1(self) -> sp.Matrix: return self.reduced.G1
    @property
    def B1(self) -> sp.Matrix: return self.reduced.B1
    @property
    def X(self) -> sp.Matrix: return self.chained_form.X
    @property
    def T2(self) -> sp.Matrix: return self.chained_form.T2
    @property
    def chains(self) -> list[list[int]]: return [list(c) for c in self.chained_form.chains]
    @property
    def domain(self) -> tuple[sp.Expr, ...]: return self.chained_form.domain
    @property
    def M2(self) -> sp.Matrix: return self.transformed.M2
    @property
    def C2(self) -> sp.Matrix: return self.transformed.C2
    @property
    def M3(self) -> sp.Matrix: return self.skew.M3
    @property
    def C3(self) -> sp.Matrix: return self.skew.C3
    @property
    def G3(self) -> sp.Matrix: return self.skew.G3
    @property
    def B3(self) -> sp.Matrix: return self.skew.B3
    @property
    def N(self) -> sp.Matrix: return self.skew.N
    @property
    def Phi(self) -> sp.Matrix: return self.regressor.Phi
    @property
    def Y0(self) -> sp.Matrix: return self.regressor.Y0
    @property
    def xi(self) -> tuple[sp.Symbol, ...]: return self.regressor.xi
    @property
    def xidot(self) -> tuple[sp.Symbol, ...]: return self.regressor.xidot
    @property
    def theta(self) -> tuple[sp.Symbol, ...]: return self.regressor.theta
    @property
    def base(self) -> tuple[BaseParam, ...]: return self.regressor.base

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    def report(self) -> str:
        """The verification table: check, result, how established."""
        return report_table(self.checks)

    def to_json(self) -> dict:
        """The verification as a JSON-ready document (``verify --json``): ``model``,
        ``ok`` and ``checks``, one row per check (:func:`check_rows`)."""
        return {"model": self.spec.name, "ok": self.ok, "checks": check_rows(self.checks)}


def check_rows(checks: Sequence[Check]) -> list[dict]:
    """``checks`` as plain rows: ``name``, ``ok``, ``how`` and ``detail`` (the columns of
    :func:`report_table`), and ``warning`` where a check has one."""
    return [{"name": c.name, "ok": bool(c.ok), "how": c.how, "detail": c.detail,
             **({"warning": c.warning} if c.warning else {})} for c in checks]


def report_table(checks: Sequence[Check]) -> str:
    """The verification table of ``checks``: check, result, how established (detail)."""
    w = max([len(c.name) for c in checks] + [5])
    lines = [f"{'check':<{w}}  result  how established"]
    for c in checks:
        lines.append(f"{c.name:<{w}}  {'ok' if c.ok else 'FAILED':<6}  {c.how}"
                     + (f"  ({c.detail})" if c.detail else "")
                     + (f"  warning: {c.warning}" if c.warning else ""))
    return "\n".join(lines)


def derive(spec: ModelSpec | str, chained: str = "spec", *, strict: bool = True,
           progress: Callable[[str], None] | None = None,
           time_limit: float | None = None) -> Derivation:
    """Run stages (7), (8)/(10), (12), (14)/(21), (22) and verify every property.

    ``chained="spec"`` uses the spec's transform (or the automatic search when the spec
    has none); ``"auto"`` always searches. With ``strict`` the first failed check raises
    :class:`PropertyError` naming the property, the model and the offending expression.

    The whole derivation, loading the spec included, gets ``time_limit`` seconds (default
    :data:`DEFAULT_TIME_LIMIT`, or what :func:`default_time_limit` set); past it
    :class:`TimeLimitError` names the stage and the size of its input. The limit interrupts
    a stage in the middle in the main thread (an alarm signal); in other threads it is
    checked between stages. Sympy running out of stack or memory, or overflowing a float
    (``RecursionError``, ``MemoryError``, ``OverflowError``), is a :class:`ResourceError`
    naming the stage. Both are bad input (exit code 2), not failed properties.

    Inside :func:`codegen.isolate.memory_limit` (the CLI's ``--memory-limit``) the
    derivation runs in a child process whose address space may grow by that much; past it
    :class:`~codegen.isolate.MemoryLimitError` names the stage. Without it (the default of
    the Python API) it runs in this process, bounded in time only.

    Examples
    --------
    >>> import codegen
    >>> d = codegen.derive("unicycle")
    >>> d.X.T  # the chained coordinates T1(q) of (8)
    Matrix([[theta, x*sin(theta) - y*cos(theta), x*cos(theta) + y*sin(theta)]])
    >>> d.theta, d.M3.shape, d.M3[1, 1]  # θ = (m0, I0); M3 of (21)
    ((m0, I0), (2, 2), m0)
    >>> [c.name for c in d.checks if not c.ok]
    []
    """
    seconds = _TIME_LIMIT.get() if time_limit is None else time_limit
    _check_time_limit(seconds)
    if current_memory_limit() is not None and usable():  # this call again, in the child
        return run_limited(derive, spec, chained, strict=strict, time_limit=seconds,
                           progress=progress,
                           source=spec.source if isinstance(spec, ModelSpec) else str(spec))
    say = progress or (lambda _msg: None)
    source = spec.source if isinstance(spec, ModelSpec) else str(spec)
    now: dict = {"stage": "load spec", "input": None}
    deadline = time.monotonic() + seconds
    timings: dict[str, float] = {}

    done: list[Check] = []  # the checks of the finished stages, for a failing verify

    def stage(name, fn, *args, **kw):
        if time.monotonic() > deadline:  # the limit where the alarm cannot be used
            raise OverBudget(limit)
        now["stage"], now["input"] = name, args[-1]
        say(name)
        t0 = time.perf_counter()
        try:
            out = fn(*args, **kw)
        except PropertyError as exc:
            exc.checks = (*done, *exc.partial,
                          Check(exc.prop, False, f"stage {name}", exc.detail))
            raise
        timings[name] = time.perf_counter() - t0
        done.extend(out if isinstance(out, tuple) else getattr(out, "checks", ()))
        return out

    limit = None
    try:
        with hard_limit(seconds) as limit, fixed_sympy_random():
            if isinstance(spec, str):
                spec = load_model(spec)  # now["stage"] is "load spec"
            source = spec.source
            red = stage("reduce (7)", reduce_dynamics, spec)
            ch = stage("chained form (8)", chained_form, red, mode=chained)
            tr = stage("transform dynamics (12)", transform_dynamics, ch)
            sk = stage("skew-symmetric form (14), (21)", skew_form, tr)
            rg = stage("regressor (22)", regressor, sk)
            extra = stage("properties", _final_checks, spec, ch, sk)
    except OverBudget as exc:
        if exc.token is not limit:
            raise  # an enclosing limit's
        raise TimeLimitError(source, seconds, now["stage"], describe_size(now["input"])) from None
    except (RecursionError, MemoryError, OverflowError) as exc:
        raise ResourceError(source, now["stage"], exc, describe_size(now["input"])) from None
    checks = red.checks + ch.checks + sk.checks + rg.checks + extra
    d = Derivation(spec=spec, reduced=red, chained_form=ch, transformed=tr, skew=sk,
                   regressor=rg, checks=checks, timings=timings)
    if strict:
        for c in checks:
            if not c.ok:
                err = PropertyError(spec.source, c.name, c.detail or c.how)
                err.checks = checks
                raise err
    return d


def describe_size(obj: object) -> str:
    """How big the input of a stage is: sympy nodes of its matrices and expressions
    (counted up to a cap, so that this stays cheap on a runaway expression)."""
    if not dataclasses.is_dataclass(obj):
        return ""
    budget = _SIZE_CAP
    total, largest = 0, ("", -1)
    for f in dataclasses.fields(obj):
        val = getattr(obj, f.name)
        if isinstance(val, sp.MatrixBase):
            entries = [(f"{f.name}[{i}][{j}]", val[i, j])
                       for i in range(val.rows) for j in range(val.cols)]
        elif isinstance(val, sp.Basic):
            entries = [(f.name, val)]
        else:
            continue
        for where, e in entries:
            n = 0
            for _ in sp.preorder_traversal(e):
                n += 1
                if n >= budget:
                    break
            budget -= n
            total += n
            if n > largest[1]:
                largest = (where, n)
            if budget <= 0:
                return f"its input has over {_SIZE_CAP} sympy nodes"
    if total == 0:
        return ""
    return f"its input has {total} sympy nodes, the largest entry {largest[0]} with {largest[1]}"


def _final_checks(spec: ModelSpec, ch: ChainedForm, sk: SkewForm) -> tuple[Check, ...]:
    """M3 positive definite and B3 B3ᵀ invertible at random points of the valid domain."""
    q = ch.reduced.q
    vals = {s: v for s, v in spec.known}
    vals.update({p.symbol: p.true for p in spec.unknown})
    pts = sample_points(list(q), seed=21, domain=[d.subs(vals) for d in ch.domain])
    m = sk.M3.rows
    # the parameters as inputs, not substituted: xreplace, like lambdify's printing, walks
    # a big DAG as a tree (27 s for four trailers)
    args = list(q) + sorted(vals, key=lambda s: s.name)
    at = [{**vals, **p} for p in pts]
    B3 = sk.B3
    valM = values_at(list(sk.M3), args, at)
    valB = values_at(list(B3), args, at)
    out = []
    worst_m, worst_b = np.inf, np.inf
    bad_m = bad_b = ""
    for k, p in enumerate(pts):
        e = np.linalg.eigvalsh(valM[k].reshape(m, m))
        if e.min() < worst_m:
            worst_m = e.min()
            bad_m = ", ".join(f"{s}={p[s]:.3g}" for s in q)
        # B3 B3^T is invertible iff the rows of B3 are independent: their singular values,
        # the rows scaled to unit length first. Forming B3 B3^T squares the condition
        # number: with T2's scaling near the domain boundary (1/cos^k next to cos^k, up to
        # k = 27 for five trailers) a perfectly invertible B3 B3^T overflowed the test
        b = valB[k].reshape(m, B3.cols)
        rn = np.linalg.norm(b, axis=1)
        if np.all(rn > 0) and np.all(np.isfinite(rn)):
            b = b / rn[:, None]
        sv = np.linalg.svd(b, compute_uv=False) if np.all(np.isfinite(b)) else np.zeros(1)
        inv_c = float(sv[-1] / sv[0]) ** 2 if sv[0] > 0 else 0.0  # 1 / cond(B3 B3^T)
        if inv_c < worst_b:
            worst_b = inv_c
            bad_b = ", ".join(f"{s}={p[s]:.3g}" for s in q)
    out.append(Check("M3 positive definite", worst_m > 0, f"numeric at {len(pts)} random points",
                     "" if worst_m > 0 else f"eigenvalue {worst_m:.3g} at {bad_m}"))
    q0 = spec.simulation.q0
    if q0 is not None and ch.domain:
        at0 = {**vals, **dict(zip(q, q0, strict=True))}
        bad = [dm for dm in ch.domain if abs(complex(dm.subs(at0).evalf())) < 1e-6]
        out.append(Check("initial state inside the transform's domain", not bad,
                         "numeric at simulation.q0",
                         "" if not bad else "simulation.q0 = " + str(list(q0)) + " makes "
                         + ", ".join(f"{sp.sstr(b)} = 0" for b in bad)))
    # B3 = T2^T B1 (eqs. 12, 21): exactly singular where rank B1 < m, T2 being invertible
    # on the domain; the exact set is the one of the check "rank B1 = m"
    b1 = ch.reduced.B1_rank
    out.append(Check("B3 B3^T invertible", worst_b > 1e-12,
                     "exact (B3 = T2^T B1, T2 invertible on the domain, rank B1 = m off its "
                     f"exact set); numeric at {len(pts)} random points",
                     (f"singular at {bad_b}: B3 = {short(sk.B3)}" if worst_b <= 1e-12 else
                      f"singular where {b1.describe()} (rank B1 < m)" if b1.pieces else "")))
    return tuple(out)
