"""The ``[controller]`` section of a spec: gains of the adaptive sliding law (23)-(33).

Read after the model sections, so the sizes are known: m velocity inputs (k_u, Λ), m - 1
chains (ρ), n coordinates (the heat function's n - 1 terms) and p unknown parameters (Γ,
whose size is only checked once the parameters are lumped, by the control-law stage).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

from codegen.laws.registry import LawPlugin, known_laws, load_law, unknown_law_problem
from codegen.rules import RULES, Family, broken, estimate_rules, expand
from codegen.spec.schema import (
    ADAPTATION,
    HEAT_KINDS,
    KINEMATIC,
    SWITCHING,
    ControllerSpec,
    HeatSpec,
    HomogeneousSpec,
)
from codegen.spec.tree import TreeReader, diag_or_matrix, finite_float

__all__ = ["check_estimates", "read_controller", "rho_count_problem"]



_CONTROLLER_KEYS = {"k_u", "rho", "c", "tau_max", "Lambda", "Gamma", "heat", "switching", "phi",
                    "adaptation", "sigma", "tau_limit", "kinematic", "homogeneous", "law"}
#: keys of [controller] that are the own table of a bundled law (allowed with that law only)
_LAW_TABLES = {"homogeneous"}


def read_controller(rd: TreeReader, data: dict, m: int, p: int, n: int, r: int,
                    lengths: tuple[int, ...] | None = None) -> ControllerSpec:
    """``[controller]``: the gains of the law (23)-(33) and the options beyond the paper.

    ``p`` is the number of unknown parameters (no Γ without them), ``n`` the number of
    coordinates (the heat function has n - 1 terms), ``r`` the number of inputs τ,
    ``lengths`` the number of entries n_j − 1 of each chain in T1 when the spec gives them.
    """
    ct = rd.table(data, "controller")
    rd = rd.sub("controller")
    own = ct.get("law")  # the chosen law's own table [controller.NAME]
    for k in ct:
        if k not in _CONTROLLER_KEYS and k != own:
            if k in known_laws():
                raise rd.fail(k, f'gains of the {k} law need law = "{k}"')
            raise rd.fail(k, f"unknown key ({', '.join(sorted(_CONTROLLER_KEYS))})")
    _check_finite(rd, ct)
    law, plugin = _read_law_name(rd, ct)
    # k_u belongs to the paper's u_d (23): required by a law that declares it
    k_u = tuple(rd.vector(ct, "k_u", m, required="k_u" in plugin.requires) or ())
    rho = _read_rho(rd, ct, m, lengths)
    c = rd.number(ct, "c")
    tau_max = rd.number(ct, "tau_max", 0.0, nonneg=True)
    Lam = diag_or_matrix(rd, ct, "Lambda", m)
    Gam, Gamma_scalar = _read_gamma(rd, ct, p)
    heat = _read_heat(rd, ct, n)
    switching = ct.get("switching", "sign")
    if switching not in SWITCHING:
        raise rd.fail("switching", f"must be one of {', '.join(SWITCHING)}")
    phi = rd.number(ct, "phi", 0.05)
    adaptation = ct.get("adaptation", "plain")
    if adaptation not in ADAPTATION:
        raise rd.fail("adaptation", f"must be one of {', '.join(ADAPTATION)}")
    sigma = rd.number(ct, "sigma", 0.0)
    tau_limit = tuple(rd.vector(ct, "tau_limit", r, required=False) or ())
    law_options = plugin.options(rd, ct)
    # the homogeneous law's gains (for the rule book and metadata's "kinematic")
    kinematic = "homogeneous" if law == "homogeneous" else "paper"
    hom = law_options if isinstance(law_options, HomogeneousSpec) else HomogeneousSpec()
    _check_rules(rd, {"k_u": k_u, "rho": rho, "tau_limit": tau_limit, "c": c, "phi": phi,
                      "sigma": sigma, "Lambda": Lam, "Gamma": Gam, "heat": heat,
                      "homogeneous": hom}, tau_max)
    return ControllerSpec(k_u=k_u, rho=rho, c=c, tau_max=tau_max, Lambda=Lam,
                          Gamma=Gam, Gamma_scalar=Gamma_scalar, heat=heat,
                          switching=switching, phi=phi,
                          adaptation=adaptation, sigma=sigma, tau_limit=tau_limit,
                          kinematic=kinematic, homogeneous=hom, law=law,
                          law_options=law_options)


def _read_law_name(rd: TreeReader, ct: dict) -> tuple[str, LawPlugin]:
    """``law``: the name of a registered control law (:mod:`codegen.laws.registry`; only
    a registered law is loaded, nothing of the spec is imported) and its plug-in, which
    reads its own table (``[controller.NAME]``). The older ``kinematic = "homogeneous"``
    still means ``law = "homogeneous"``, with a one-line note (FutureWarning)."""
    kinematic = ct.get("kinematic")
    if kinematic is not None and kinematic not in KINEMATIC:
        raise rd.fail("kinematic", f"must be one of {', '.join(KINEMATIC)}")
    if kinematic == "homogeneous":
        warnings.warn(f'{rd.source}: [controller] kinematic = "homogeneous" is deprecated '
                      'and will be removed; write law = "homogeneous"', FutureWarning,
                      stacklevel=2)
    law = ct.get("law", "homogeneous" if kinematic == "homogeneous" else "paper")
    known = known_laws()
    if not isinstance(law, str) or law not in known:
        raise rd.fail("law", unknown_law_problem(law))
    if kinematic is not None and "law" in ct and ct["law"] != kinematic:
        raise rd.fail("kinematic", f'kinematic = "{kinematic}" contradicts law = "{law}"; '
                      'drop kinematic')
    for other in known:
        if other != law and other in ct and (other in _LAW_TABLES
                                             or other not in _CONTROLLER_KEYS):
            raise rd.fail(other, f'gains of the {other} law need law = "{other}"')
    try:
        plugin = load_law(law)
    except (ImportError, AttributeError, ValueError) as exc:
        raise rd.fail("law", f"the law {law!r} cannot be loaded: {exc}") from None
    return law, plugin


def _read_rho(rd: TreeReader, ct: dict, m: int, lengths: tuple[int, ...] | None
              ) -> tuple[tuple[float, ...], ...]:
    """ρ_{j,i}: one list of positive gains per chain (a flat list for a single chain), each
    of n_j − 2 entries when the chain lengths (entries of chain j in T1) are known."""
    rho_raw = ct.get("rho")
    if not isinstance(rho_raw, list):
        raise rd.fail("rho", "missing: one list of positive gains rho_{j,i} per chain")
    if (rho_raw and not isinstance(rho_raw[0], list)) or (not rho_raw and m == 2):
        rho_raw = [rho_raw]
    if len(rho_raw) != m - 1:
        raise rd.fail("rho", f"expected {m - 1} lists (one per chain), got "
                      f"{len(rho_raw)}")
    rho = []
    for j, row in enumerate(rho_raw):
        # a chain of length one (n_j = 2: only its top coordinate) has no gain: []
        vec = rd.vector({f"rho[{j}]": row}, f"rho[{j}]", None)
        assert vec is not None
        if lengths is not None and len(vec) != max(lengths[j] - 1, 0):
            raise rd.fail(f"rho[{j}]", rho_count_problem(j, lengths[j] + 1, len(vec)))
        rho.append(vec)
    return tuple(rho)


def rho_count_problem(j: int, nj: int, got: int) -> str:
    """The message for a wrong number of gains ρ_{j+1,i}: chain j+1 has n_j − 2 of them."""
    need = max(nj - 2, 0)
    if need == 0:
        return (f"chain {j + 1} has n_{j + 1} = {nj} (only its top coordinate): needs no "
                f"gains, write rho[{j}] = [], got {got}")
    return (f"chain {j + 1} has n_{j + 1} = {nj}: needs n_j - 2 = {need} gains "
            f"rho_{{{j + 1},1..{need}}}, got {got}")


def _read_gamma(rd: TreeReader, ct: dict, p: int) -> tuple[tuple[tuple[float, ...], ...], bool]:
    """Γ of the adaptation law and whether it was given as one number (times identity)."""
    # Γ has one entry per *base* parameter, known only after lumping: its size is checked
    # by the control-law stage; a number means that number times the identity
    gval = ct.get("Gamma")
    Gamma_scalar = isinstance(gval, int | float) and not isinstance(gval, bool)
    gsize = len(gval) if isinstance(gval, list) and gval else 1
    Gam = diag_or_matrix(rd, ct, "Gamma", gsize) if p else ()
    return Gam, Gamma_scalar


def _read_heat(rd: TreeReader, ct: dict, n: int) -> HeatSpec:
    """The heat function h(Z2, t) of Remark 3.1: a kind name or a table with its a, b, β."""
    heat_t = ct.get("heat", {"kind": "norm2_sin"})
    if isinstance(heat_t, str):
        heat_t = {"kind": heat_t}
    if not isinstance(heat_t, dict) or heat_t.get("kind", "norm2_sin") not in HEAT_KINDS:
        raise rd.fail("heat", f"kind must be one of {', '.join(HEAT_KINDS)}")
    kind = heat_t.get("kind", "norm2_sin")
    if kind == "norm2_sin":
        return HeatSpec(kind=kind)
    rh = rd.sub("heat")
    a = rh.vector(heat_t, "a", n - 1) or ()
    beta = rh.vector(heat_t, "beta", n - 1) or ()
    b = rh.vector(heat_t, "b", n - 1) if kind == "tanh_sum" else ()
    return HeatSpec(kind=kind, a=a, b=tuple(b or ()), beta=beta)


#: TOML key → field of HomogeneousSpec (``lambda`` is a Python keyword)
_HOM_KEYS = {"k": "k", "a": "a", "omega": "omega", "eps": "eps", "delta": "delta",
             "lambda": "lam", "U": "U"}


def read_homogeneous(rd: TreeReader, ct: dict) -> HomogeneousSpec:
    """``[controller.homogeneous]``: gains of the homogeneous kinematic law (positive; an
    absent key takes the measured default for the chain lengths)."""
    t = ct.get("homogeneous", {})
    if not isinstance(t, dict):
        raise rd.fail("homogeneous", "expected a table of gains")
    rh = rd.sub("homogeneous")
    for k in t:
        if k not in _HOM_KEYS:
            raise rh.fail(k, f"unknown key ({', '.join(_HOM_KEYS)})")
    # positive: a rule of the rule book, checked by read_controller
    return HomogeneousSpec(**{field: rh.number(t, key) if key in t else None
                              for key, field in _HOM_KEYS.items()})


#: the keys of ``[controller]`` that hold gains (the rule book's families); tau_max is a
#: constant of the spec, not a gain
_GAIN_KEYS = ("k_u", "rho", "c", "Lambda", "Gamma", "heat", "phi", "sigma", "tau_limit",
              "homogeneous")


def _numbers(val: object, key: str) -> list[tuple[str, float]]:
    """Every number in the TOML value ``val`` at ``key``, with its key (``k_u[1]``,
    ``heat.a[0]``): an integer too large for a float is ±inf."""
    if isinstance(val, dict):
        return [x for k, v in val.items() for x in _numbers(v, f"{key}.{k}")]
    if isinstance(val, list):
        return [x for i, v in enumerate(val) for x in _numbers(v, f"{key}[{i}]")]
    if isinstance(val, float):
        return [(key, val)]
    if isinstance(val, int) and not isinstance(val, bool):
        got = finite_float(val)
        return [(key, float("inf") if val > 0 else float("-inf")) if got is None else (key, got)]
    return []  # not a number: the reader of the key says what it expected


def _check_finite(rd: TreeReader, ct: dict) -> None:
    """The rule book's finiteness rules (``k_u.finite``, ...) on the raw TOML numbers of
    the gains, before they are read."""
    fams: dict[str, Family] = {}
    values: list[float] = []
    for gain in _GAIN_KEYS:
        found = _numbers(ct.get(gain), gain)
        fams[gain] = Family(gain, tuple(k for k, _ in found),
                            tuple(range(len(values), len(values) + len(found))))
        values.extend(v for _, v in found)
    _refuse(rd, expand(fams, {}, [d for d in RULES if d.kind == "finite"]), values)


def _check_rules(rd: TreeReader, got: dict, tau_max: float) -> None:
    """The rule book's rules (:data:`codegen.rules.RULES`, the ones every
    generated package checks p by) on the gains read from ``[controller]``: the first
    broken one is refused naming its TOML key and the rule's id."""
    values: list[float] = []
    fams: dict[str, Family] = {}  # Family rows of the rule book

    def add(gain: str, keys: Sequence[str], vals: Sequence[float], n: int = 1,
            key: str | None = None, part: bool = False) -> None:
        at = len(values)
        values.extend(float(v) for v in vals)
        fams[gain] = Family(key or gain, tuple(keys), tuple(range(at, len(values))), n, part)

    add("k_u", [f"k_u[{i}]" for i in range(len(got["k_u"]))], got["k_u"])
    add("rho", [f"rho[{j}][{i}]" for j, row in enumerate(got["rho"]) for i in range(len(row))],
        [x for row in got["rho"] for x in row])
    add("tau_limit", [f"tau_limit[{i}]" for i in range(len(got["tau_limit"]))],
        got["tau_limit"])
    hom = [(k, getattr(got["homogeneous"], f)) for k, f in _HOM_KEYS.items()]
    add("homogeneous", [f"homogeneous.{k}" for k, v in hom if v is not None],
        [v for _, v in hom if v is not None])
    for gain in ("c", "phi", "sigma"):
        add(gain, [gain], [got[gain]])
    for gain in ("Lambda", "Gamma"):
        mat = got[gain]
        add(gain, [gain] * len(mat) ** 2, [x for row in mat for x in row], len(mat))
    heat = got["heat"]
    add("heat", ["heat"] * (len(heat.a) + len(heat.b) + len(heat.beta)),
        [*heat.a, *heat.b, *heat.beta])
    add("heat.beta", ["heat.beta"] * len(heat.beta), heat.beta, part=True)
    _refuse(rd, expand(fams, {"tau_max": tau_max},
                       [d for d in RULES if d.kind != "finite"]), values)


def check_estimates(rd: TreeReader, keys: Sequence[str], values: Sequence[float],
                    lower: Sequence[float | None], upper: Sequence[float | None]) -> None:
    """The rule book's rules on initial estimates θ̂(0) (``theta_hat0.in_bounds``: inside
    [lower, upper] where the spec gives them), as the generated packages check them."""
    _refuse(rd, estimate_rules(keys, lower, upper), values)


def _refuse(rd: TreeReader, rules: Sequence, values: Sequence[float]) -> None:
    """Raise the spec error of the first rule ``values`` break: ``KEY: PROBLEM [ID]``."""
    x = np.array(values, dtype=float)
    for rule in rules:
        problem = broken(rule, x)
        if problem:
            raise rd.fail(rule.key, f"{problem} [{rule.id}]")
