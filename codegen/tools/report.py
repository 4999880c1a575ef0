"""Human-readable views of models and derivations (the CLI's `models` and `show`)."""

from __future__ import annotations

import sympy as sp

from codegen.laws.dynamic import z_coordinates as law_zs
from codegen.model.chained_coords import in_chained_coordinates, invert_T1
from codegen.model.derive import Derivation
from codegen.spec.reader import ModelSpec, list_models, load_model

SHOWABLE = ("S", "T1", "T2", "Psi", "Z", "M1", "C1", "G1", "B1", "M3", "C3", "G3", "B3", "Phi",
            "Y0", "theta", "u_d", "tau", "domain")


def models_json() -> dict:
    """The bundled models and model families (``models --json``): ``models``, one entry
    per model (name, n, m, chained, unknown, summary), and ``families``, one per family
    (``trailers:K``) with its sizes as formulas in K and the range of K (no member is
    loaded)."""
    from codegen.spec.families import FAMILIES

    models = []
    for name in list_models():
        s = load_model(name)
        if s.chained.chains:
            ch = "+".join(str(len(c) + 1) for c in s.chained.chains)
        else:
            ch = "h1,h2" if s.chained.kind == "h" else "auto"
        models.append({"name": name, "n": s.n, "m": s.m, "chained": ch,
                       "unknown": [p.symbol.name for p in s.unknown], "summary": s.summary})
    families = [{"name": f"{fam}:K", "K": [lo, hi], "n": "K+3", "m": "2", "chained": "h1,h2",
                 "unknown": ["m0", "I0", "m_i", "I_i"], "summary": what}
                for fam, (lo, hi, _, what) in FAMILIES.items()]
    return {"models": models, "families": families}


def models_table() -> str:
    """One line per bundled model: n, m, chains, unknown parameters, summary; then one line
    per model family (``trailers:K``), its sizes as formulas in K (no member is loaded)."""
    doc = models_json()
    rows = [("name", "n", "m", "chained", "unknown", "summary")]
    for r in doc["models"]:
        rows.append((r["name"], str(r["n"]), str(r["m"]), r["chained"],
                     ",".join(r["unknown"]), r["summary"]))
    for r in doc["families"]:
        lo, hi = r["K"]
        rows.append((r["name"], r["n"], r["m"], r["chained"], ",".join(r["unknown"]),
                     f"K = {lo}..{hi}: {r['summary']}"))
    w = [max(len(r[i]) for r in rows) for i in range(5)]
    return "\n".join("  ".join(r[i].ljust(w[i]) for i in range(5)) + "  " + r[5] for r in rows)


def _objects(d: Derivation, keys: list[str] | tuple[str, ...] = SHOWABLE) -> dict:
    """The showable objects among ``keys``; the law (23)-(33) is built only for u_d and
    tau, so that a gain the law refuses (a Γ of the wrong size) does not hide the model's
    objects, the base parameters (``--what theta``) first."""
    objs = {
        "S": d.S, "T1": d.X, "T2": d.T2, "M1": d.M1, "C1": d.C1,
        "G1": d.G1, "B1": d.B1, "M3": d.M3, "C3": d.C3, "G3": d.G3, "B3": d.B3, "Phi": d.Phi,
        "Y0": d.Y0,
        "theta": [sp.Eq(b.symbol, b.definition, evaluate=False) for b in d.base],
        "domain": sp.Matrix(list(d.domain)) if d.domain else sp.Matrix([sp.Symbol("everywhere")]),
    }
    if any(k in ("Psi", "Z") for k in keys):  # the transform (14) needs no gains
        from codegen.laws.dynamic import z_form

        zf = z_form(d)
        objs.update({"Psi": zf.Psi, "Z": zf.Z})
    if any(k in ("u_d", "tau") for k in keys):
        objs.update(_law_objects(d))
    return objs


def _law_objects(d: Derivation) -> dict:
    """u_d and τ of the spec's law: the dynamic layer's pieces (31) for a law built on it,
    else the expressions its program binds to the outputs ``u_d`` and ``tau``."""
    from codegen.laws import design_law
    from codegen.laws.dynamic import ControlLaw

    des = design_law(d)
    law = des.detail
    if not isinstance(law, ControlLaw):
        return {k: des.bound(k) for k in ("u_d", "tau") if k in des.outputs}
    tau = sp.Symbol("B3^+") * (sp.Symbol("Phi") * sp.Symbol("theta_hat")
                               + sp.Symbol("Y0") - sp.Symbol("sliding"))
    return {"u_d": law.ud,
            "tau": [sp.Eq(sp.Symbol("tau"), tau, evaluate=False), ("B3^+", law.Bplus),
                    ("sliding", law.sliding)]}


def show(d: Derivation, what: list[str] | None = None, latex: bool = False,
         chained_coords: bool = False) -> str:
    """Pretty-print (or LaTeX) the chosen objects of the derivation.

    With ``chained_coords`` the dynamics matrices are printed in Z and u (as the paper's
    eqs. 57-58) when T1 inverts in closed form.
    """
    from codegen.errors import SpecError

    keys = what or list(SHOWABLE)
    for k in keys:
        if k not in SHOWABLE:
            raise SpecError("--what", k, f"unknown object; choose from {', '.join(SHOWABLE)}")
    in_z = chained_coords and any(k in ("M3", "C3", "G3", "B3", "Phi", "Y0") for k in keys)
    objs = _objects(d, tuple(keys) + (("Z",) if in_z else ()))
    sub = invert_T1(d, objs["Z"], law_zs(d)) if in_z else None
    if sub is not None:
        for k in ("M3", "C3", "G3", "B3", "Phi", "Y0"):
            if k in keys:
                objs[k] = in_chained_coordinates(d, objs[k], sub)
    fmt = sp.latex if latex else (lambda e: sp.pretty(e, use_unicode=True, wrap_line=False))
    out = [f"# {d.spec.name}: q = ({', '.join(map(str, d.q))}), v = "
           f"({', '.join(map(str, d.v))}), u = ({', '.join(map(str, d.u))})"]
    norm = d.chained_form.normalisation
    if norm is not None:
        out.append(f"# chained form: {d.chained_form.method}\n# "
                   + norm.text(len(d.q), _values(d.spec)))
    for k in keys:
        val = objs[k]
        if isinstance(val, list):
            out.append(f"{k}:")
            for item in val:
                if isinstance(item, tuple):
                    out.append(f"  {item[0]} =\n{fmt(item[1])}")
                else:
                    out.append(fmt(item))
        else:
            out.append(f"{k} =\n{fmt(val)}")
    return "\n\n".join(out)


def _values(spec: ModelSpec) -> dict:
    """Known parameters and the unknown ones' true values (for numbers in messages)."""
    vals = {sym: v for sym, v in spec.known}
    vals.update({p.symbol: p.true for p in spec.unknown})
    return vals


def _generator_line(g: int, scale: sp.Expr) -> str:
    """The generator named as in the report's first line: s1 = column g + 1 of S."""
    f1 = "f1 = s1 (dh1·s1 = 1)" if scale == 1 else f"f1 = s1/({sp.sstr(scale)})"
    return f"generator: s1 = column {g + 1} of S; {f1}"


def show_geometry(spec: ModelSpec) -> str:
    """Lie brackets, distribution ranks, involutivity; the spec's transform when it gives
    one (h1, h2 or T1), and what the automatic search (``--chained auto``) finds, with the
    normalisation of its h1, h2 and its effect on Z."""
    from codegen.errors import CodegenError
    from codegen.model.chained import construct_from_h, generator_of
    from codegen.model.distributions import accessibility, analyze
    from codegen.model.reduction import reduce_dynamics
    from codegen.model.search import find_chained_hints

    red = reduce_dynamics(spec)
    n = len(red.q)
    lines = [f"# {spec.name}: geometry of qdot = S(q) v"]
    try:
        acc = accessibility(red.q, red.S, spec.angles)
        lines.append(acc.text())
    except ValueError as exc:
        acc = None
        lines.append(f"accessibility: not computed ({exc})")
    if red.S.cols > 2 and (acc is None or acc.ok):
        from codegen.model.search.goursat import find_multichain

        lines.append(f"m = {red.S.cols}: the extended Goursat construction (--chained auto)")
        try:
            lines.append(find_multichain(red.q, red.S, spec.angles, model=spec.source).text())
        except CodegenError as exc:
            lines.append(f"it fails: {exc}")
        return "\n".join(lines)
    if red.S.cols != 2:
        lines.append(f"m = {red.S.cols}: the constructive method is for two inputs")
        return "\n".join(lines)
    ch = spec.chained
    if acc is not None and not acc.ok:
        lines.append(analyze(red.q, red.S).text())
        return "\n".join(lines)
    shown = None   # the generator whose report is printed
    if ch.kind == "h":
        try:
            g, scale = generator_of(red, ch.h1)
            _, method, _ = construct_from_h(red, ch.h1, ch.h2)
            lines.append(analyze(red.q, red.S, generator=g).text())
            lines.append(f"the spec's transform ([chained] h1, h2):\nh1 = {ch.h1}\n"
                         f"h2 = {ch.h2}\n{_generator_line(g, scale)}\nmethod: {method}")
        except CodegenError as exc:
            lines.append(analyze(red.q, red.S).text())
            lines.append(f"the spec's h1, h2 fail: {exc}")
            g = 0
        shown = g
    elif ch.kind == "T1" and ch.T1 is not None:  # kind "T1" means T1 is given
        lines.append("the spec's transform ([chained] T1): T1 = " + sp.sstr(list(ch.T1)))
    try:
        hints = find_chained_hints(red.q, red.S, spec.angles, model=spec.source)
        if shown != hints.generator:
            lines.append(hints.report.text())
        head = ("the automatic search (used: the spec gives no transform)"
                if ch.kind == "none" else "the automatic search (--chained auto)")
        lines.append(f"{head}:\nh1 = {hints.h1}\nh2 = {hints.h2}\n"
                     f"{_generator_line(hints.generator, hints.scale)}\nvalid where: "
                     + (", ".join(f"{sp.sstr(e)} != 0" for e in hints.domain) or "everywhere")
                     + f"\nmethod: {hints.method}")
        if hints.normalisation is not None:
            lines.append(hints.normalisation.text(n, _values(spec)))
    except CodegenError as exc:
        if shown is None:
            lines.append(analyze(red.q, red.S).text())
        lines.append(f"no transform from the automatic search: {exc}")
    return "\n".join(lines)
