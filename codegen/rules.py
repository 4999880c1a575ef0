"""The rule book: the rules on the runtime parameters, declared once, as data.

Shipped verbatim into every generated package as ``_rules.py`` (it needs only numpy and
imports nothing of the generator, so the spec reader, the laws and the backends all import
it without a cycle). :data:`RULES` declares the rules of the bundled laws on their gains
(23)-(33), each with a stable id (``k_u.positive``, ``c.gt_tau_max``, ``Lambda.hurwitz``,
``Gamma.posdef``, ...): every entry finite, k_u, ρ, φ, tau_limit positive, c > tau_max,
every eigenvalue of Λ in Re > 0, Γ symmetric positive definite, the heat function's a_j,
b_j, β_j non-zero and β_j distinct (Remark 3.1), σ and the ablation scales non-negative,
the homogeneous and tracking gains positive. A plug-in law adds its own declarations and
the name prefixes of its gain families (``LawPlugin.rules``, ``LawPlugin.families``).

:func:`expand` turns declarations into :class:`Rule` rows over one vector of values: the
spec reader expands them over the TOML values, the law stage over p
(:meth:`ParameterRules.table`), and that table is the one every enforcer uses: written
into ``metadata.json`` (``"rules"``, :func:`to_json`) for the package's ``_runtime.py``,
rendered into the C library's and the FMU's checks. So every enforcer reports the same id.
Gains are found by name, never by a fixed index.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np


class Rule(NamedTuple):
    """One rule on entries of a parameter vector, as data: the Python check below and the
    C and FMU checks are made from the same table.

    ``kind``: finite, positive, nonnegative, nonzero (each entry of ``entries``); greater
    (``p[i] > bound``); posdef (the symmetric ``n`` x ``n`` matrix ``entries``, row-major,
    -1 for a zero, is positive definite); hurwitz (every eigenvalue of the ``n`` x ``n``
    matrix ``entries`` has Re > 0); distinct (the entries differ pairwise); inbounds
    (``bound <= p[i] <= upper``). The message is ``parameter KEY: PROBLEM [ID]``, ``id``
    the declared rule's (:data:`RULES`).
    """

    kind: str
    entries: tuple[int, ...]  # indices into the vector (not ``index``: tuple.index)
    key: str
    problem: str
    bound: float = 0.0
    n: int = 1
    id: str = ""
    upper: float = float("inf")


class Declared(NamedTuple):
    """One rule of the law on a family of gains, declared once (:data:`RULES`).

    ``gain`` names the family (``k_u``: every k_u_i; ``*``: every family, the id then
    spelled with ``{gain}``); ``bound`` names the spec constant a ``greater`` rule
    compares with (``tau_max``), put into ``problem`` as ``{bound}``.
    """

    id: str
    gain: str
    kind: str
    problem: str
    bound: str = ""


#: the rules of the paper law on its gains (23)-(33), in the order they are checked: the
#: spec reader and every runtime (Python, C, FMU) check these and report these ids
RULES: tuple[Declared, ...] = (
    Declared("{gain}.finite", "*", "finite", "must be finite"),
    Declared("k_u.positive", "k_u", "positive", "must be positive"),
    Declared("rho.positive", "rho", "positive", "must be positive"),
    Declared("tau_limit.positive", "tau_limit", "positive", "must be positive"),
    Declared("homogeneous.positive", "homogeneous", "positive", "must be positive"),
    Declared("c.positive", "c", "positive", "must be positive"),
    Declared("c.gt_tau_max", "c", "greater",
             "must exceed tau_max = {bound} (c = tau_max + eps)", "tau_max"),
    Declared("Lambda.hurwitz", "Lambda", "hurwitz",
             "needs all eigenvalues in the right half plane"),
    Declared("Gamma.posdef", "Gamma", "posdef", "must be symmetric positive definite"),
    Declared("heat.nonzero", "heat", "nonzero",
             "a_j, b_j and beta_j must be non-zero (Remark 3.1)"),
    Declared("heat.beta.distinct", "heat.beta", "distinct",
             "beta_j must be distinct (Remark 3.1)"),
    Declared("phi.positive", "phi", "positive", "must be positive"),
    Declared("sigma.nonnegative", "sigma", "nonnegative", "must be non-negative"),
    Declared("sliding_scale.nonnegative", "sliding_scale", "nonnegative",
             "must be non-negative"),
    Declared("adapt_scale.nonnegative", "adapt_scale", "nonnegative", "must be non-negative"),
    Declared("track.positive", "track", "positive", "must be positive"),
)
#: gain families found by a name prefix (besides the ones :class:`ParameterRules` builds
#: by their structure): the homogeneous law's ``hom_*``, the goal pose, the tracking gains
PREFIXES: dict[str, str] = {"homogeneous": "hom_", "goal": "goal_", "track": "track_"}
#: the kinds checked entry by entry (one Rule per entry, its message naming the entry)
_EACH = ("finite", "positive", "nonnegative", "greater")


class Family(NamedTuple):
    """The entries of one gain family in a vector of values: ``keys`` name them (p names,
    or TOML keys in the spec reader), ``entries`` are their indices (a matrix: its n x n
    entries row-major, -1 for a zero), ``key`` names the whole family; ``part``: a part of
    another family (β_j of the heat function), not counted again by the rules on every
    family."""

    key: str
    keys: tuple[str, ...]
    entries: tuple[int, ...]
    n: int = 1
    part: bool = False


def expand(families: Mapping[str, Family], bounds: Mapping[str, float],
           rules: Sequence[Declared] = RULES) -> tuple[Rule, ...]:
    """The :class:`Rule` rows of the declared ``rules`` over the vector the ``families``
    index (a family absent or empty has no rules); ``bounds`` the spec constants."""
    out: list[Rule] = []
    # the rules on every family: the families in the order of their entries
    every = sorted(((g, f) for g, f in families.items()
                    if not f.part and max(f.entries, default=-1) >= 0),
                   key=lambda gf: min(i for i in gf[1].entries if i >= 0))
    for d in rules:
        for gain, fam in every if d.gain == "*" else [(d.gain, families.get(d.gain))]:
            if fam is None or not fam.entries:
                continue
            rid = d.id.format(gain=gain)
            bound = float(bounds[d.bound]) if d.bound else 0.0
            problem = d.problem.format(bound=bounds[d.bound]) if d.bound else d.problem
            if d.kind in _EACH:
                # each entry once (a symmetric matrix holds its off-diagonal ones twice)
                first: dict[int, str] = {}
                for k, i in zip(fam.keys, fam.entries, strict=True):
                    if i >= 0:
                        first.setdefault(i, k)
                out.extend(Rule(d.kind, (i,), first[i], problem, bound, 1, rid)
                           for i in sorted(first))
            else:
                out.append(Rule(d.kind, fam.entries, fam.key, problem, bound, fam.n, rid))
    return tuple(out)


def physical_rules(keys: Sequence[str]) -> tuple[Rule, ...]:
    """The rules on the physical parameters θ of a plant (``Plant``, the plant FMU), named
    by ``keys`` (``theta.m0`` in Python, the FMU's variable names there): each finite and
    positive, as the spec declares every unknown parameter (a positive symbol in the
    derivation)."""
    return (*(Rule("finite", (i,), key, "must be finite", id="theta.finite")
              for i, key in enumerate(keys)),
            *(Rule("positive", (i,), key, "must be positive", id="theta.positive")
              for i, key in enumerate(keys)))


def broken(rule: Rule, x: np.ndarray) -> str | None:
    """The problem with ``x`` (the whole vector) under ``rule``, None when it holds."""
    v = x[list(rule.entries)]
    if rule.kind in ("finite", "positive", "nonnegative", "nonzero", "greater", "inbounds"):
        bad = {"finite": ~np.isfinite(v), "positive": v <= 0, "nonnegative": v < 0,
               "nonzero": v == 0, "greater": v <= rule.bound,
               "inbounds": ~((v >= rule.bound) & (v <= rule.upper))}[rule.kind]
        if not np.any(bad):
            return None
        got = v[np.argmax(bad)]
        if rule.kind == "greater":
            return f"{rule.key} = {got} {rule.problem}"
        if rule.kind == "inbounds":
            return f"{got:g} {rule.problem}"
        return rule.problem if rule.kind == "nonzero" else f"{rule.problem}, got {got}"
    if rule.kind == "distinct":
        return None if len(set(v.tolist())) == len(v) else rule.problem
    M = np.array([0.0 if k < 0 else x[k] for k in rule.entries]).reshape(rule.n, rule.n)
    if rule.kind == "posdef":
        # p holds one entry per pair (symmetric by construction); a spec's matrix may not
        bad = not np.array_equal(M, M.T) or np.any(np.linalg.eigvalsh(M) <= 0)
        return rule.problem if bad else None
    eig = np.linalg.eigvals(M)
    if np.all(eig.real > 0):
        return None
    return rule.problem + ", got " + ", ".join(f"{e:.3g}" for e in eig)


def estimate_rules(keys: Sequence[str], lower: Sequence[float | None],
                   upper: Sequence[float | None]) -> tuple[Rule, ...]:
    """The rules on the initial estimates θ̂(0), named by ``keys``: each finite and, where
    the spec gives bounds ([parameters.unknown] lower, upper; None: unbounded), inside
    them: the interval the projection keeps θ̂ in."""
    out = [Rule("finite", (i,), key, "must be finite", id="theta_hat0.finite")
           for i, key in enumerate(keys)]
    for i, (key, lo, hi) in enumerate(zip(keys, lower, upper, strict=True)):
        if lo is None and hi is None:
            continue
        lo_f, hi_f = -np.inf if lo is None else float(lo), np.inf if hi is None else float(hi)
        out.append(Rule("inbounds", (i,), key, f"is outside [lower, upper] = [{lo_f:g}, "
                        f"{hi_f:g}]", lo_f, id="theta_hat0.in_bounds", upper=hi_f))
    return tuple(out)


def check_physical(theta: np.ndarray, names: Sequence[str], model: str) -> None:
    """Raise ValueError naming the first physical parameter (``theta.NAME``) that breaks a
    rule of :func:`physical_rules`."""
    for rule in physical_rules([f"theta.{nm}" for nm in names]):
        problem = broken(rule, theta)
        if problem:
            raise ValueError(f"{model}: {rule.key}: {problem} [{rule.id}]")


class ParameterRules:
    """The gain families of one package's ``p`` (known constants first), by name: what
    :data:`RULES` is expanded over (:meth:`table`)."""

    def __init__(self, names: Sequence[str], n_known: int, n_v: int, n_theta: int,
                 prefixes: Mapping[str, str] | None = None) -> None:
        self.names = tuple(names)
        self.gains = {nm: i for i, nm in enumerate(names) if i >= n_known}
        g = self.gains
        lam = [g[f"Lambda_{i + 1}_{j + 1}"] for i in range(n_v) for j in range(n_v)]
        if "Gamma_1" in g or n_theta == 0:
            gam = [g[f"Gamma_{i + 1}"] if i == j else -1 for i in range(n_theta)
                   for j in range(n_theta)]
        else:
            gam = [g[f"Gamma_{min(i, j) + 1}_{max(i, j) + 1}"] for i in range(n_theta)
                   for j in range(n_theta)]
        heat = self.named("heat_a") + self.named("heat_b") + self.named("heat_beta")
        groups: dict[str, tuple[tuple[str, int], ...]] = {
            "k_u": self.named("k_u"), "rho": self.named("rho_", 2),
            "tau_limit": self.named("tau_limit"), "heat": heat}
        # families by prefix: the homogeneous law's hom_k, hom_a, ..., the goal pose, the
        # tracking gains, and a plug-in law's own (``prefixes``)
        for gain, stem in {**PREFIXES, **(prefixes or {})}.items():
            groups[gain] = tuple((nm, i) for nm, i in g.items() if nm.startswith(stem))
        fams: dict[str, Family] = {}
        for gain, pairs in groups.items():
            fams[gain] = Family(gain, tuple(nm for nm, _ in pairs), tuple(i for _, i in pairs))
        fams["Lambda"] = Family("Lambda", tuple(self.names[k] for k in lam), tuple(lam), n_v)
        fams["Gamma"] = Family("Gamma", tuple("" if k < 0 else self.names[k] for k in gam),
                               tuple(gam), n_theta)
        owned = {i for fam in fams.values() for i in fam.entries}
        # every other entry (c, phi, sigma, ..., the known constants) its own family
        for i, nm in enumerate(self.names):
            if i not in owned:
                fams[nm] = Family(nm, (nm,), (i,))
        beta = self.named("heat_beta")
        fams["heat.beta"] = Family("heat.beta", tuple(nm for nm, _ in beta),
                                   tuple(i for _, i in beta), part=True)
        self.families = fams

    def named(self, stem: str, parts: int = 1) -> tuple[tuple[str, int], ...]:
        """The gains STEM + n (with parts=2: STEM + n_k), e.g. k_u1, rho_1_1, heat_beta2."""
        out = []
        for nm, i in self.gains.items():
            rest = nm[len(stem):].split("_") if nm.startswith(stem) else []
            if len(rest) == parts and all(r.isdigit() for r in rest):
                out.append((nm, i))
        return tuple(out)

    def table(self, tau_max: float, extra: Sequence[Declared] = ()) -> tuple[Rule, ...]:
        """Every rule of :data:`RULES` (then a plug-in law's ``extra``) on p, in the order
        :meth:`check` applies them: each entry finite, then the signs, c > tau_max, Λ
        (eigenvalues), Γ (positive definite), the heat function's a_j, b_j, β_j of Remark
        3.1, φ, σ and the ablation scales."""
        return expand(self.families, {"tau_max": tau_max}, (*RULES, *extra))

    def check(self, p: np.ndarray, tau_max: float, model: str) -> None:
        """Raise ValueError naming the first parameter that breaks a rule of :meth:`table`
        and the rule's id: ``MODEL: parameter KEY: PROBLEM [ID]``."""
        check(self.table(tau_max), p, model)


def to_json(rules: Sequence[Rule]) -> list[dict]:
    """``rules`` as JSON rows (``metadata.json`` ``"rules"``; an infinite bound is null)."""
    return [{**r._asdict(), "entries": list(r.entries),
             "upper": None if r.upper == float("inf") else r.upper} for r in rules]


def from_json(rows: Sequence[Mapping]) -> tuple[Rule, ...]:
    """The :class:`Rule` rows back from :func:`to_json`."""
    return tuple(Rule(**{**row, "entries": tuple(row["entries"]),
                         "upper": float("inf") if row["upper"] is None else row["upper"]})
                 for row in rows)


def check(rules: Sequence[Rule], x: np.ndarray, model: str, what: str = "parameter") -> None:
    """Raise ValueError naming the first entry of ``x`` that breaks one of ``rules`` and
    the rule's id: ``MODEL: WHAT KEY: PROBLEM [ID]``."""
    for rule in rules:
        problem = broken(rule, x)
        if problem:
            raise ValueError(f"{model}: {what} {rule.key}: {problem} [{rule.id}]")
