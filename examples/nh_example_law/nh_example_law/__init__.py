"""The law ``example``: the paper's u_d (23) with the gains ``ex_*`` of ``[controller.example]``.

u_d1 = −k1 z_1 + a ‖Z2‖² sin(ω t); u_d,j+1 = −(ρ z_{j,nj−1} + L_h1 z_{j,nj}) u_d1
− k2 z_{j,nj} + (Λ e_w)_{j+1}. The rest of the controller is nhcodegen's dynamic layer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import sympy as sp

from codegen.laws.design import LawDesign
from codegen.laws.dynamic import Kinematic, KinematicInput, KinematicPart, dynamic_law
from codegen.laws.dynamic_program import design_from
from codegen.laws.registry import LawPlugin
from codegen.rules import Declared
from codegen.spec.names import Gain

#: TOML key of [controller.example] → (default, runtime parameter name)
KEYS = {"k1": (0.2, "ex_k1"), "k2": (1.0, "ex_k2"), "a": (1.0, "ex_a"),
        "omega": (1.0, "ex_omega")}


@dataclass(frozen=True)
class ExampleOptions:
    """The gains of ``[controller.example]`` (every one positive)."""

    k1: float = 0.2
    k2: float = 1.0
    a: float = 1.0
    omega: float = 1.0


def read_spec(rd: Any, ct: dict) -> ExampleOptions:
    """``[controller.example]``: the law's own table (an absent key takes its default)."""
    t = ct.get("example", {})
    if not isinstance(t, dict):
        raise rd.fail("example", "expected a table of gains")
    rx = rd.sub("example")
    for k in t:
        if k not in KEYS:
            raise rx.fail(k, f"unknown key ({', '.join(KEYS)})")
    return ExampleOptions(**{k: rx.number(t, k, default, positive=True)
                             for k, (default, _) in KEYS.items()})


def kinematic(options: ExampleOptions) -> Kinematic:
    """The kinematic law with these gains, for the dynamic layer."""

    def leading(_d: Any, _zf: Any, add: Any) -> dict[str, Any]:
        return {k: add(Gain(name, positive=True), getattr(options, k))
                for k, (_, name) in KEYS.items()}

    def ud(inp: KinematicInput) -> KinematicPart:
        g, zs, sk = inp.gains.kinematic, inp.zs, inp.zform
        m = len(inp.derivation.v)
        heat = g["a"] * sum((z**2 for z in zs[1:]), sp.Integer(0)) * sp.sin(g["omega"] * inp.t)
        Lam, ew = inp.gains.Lambda, sp.Matrix(inp.e_w)
        u = sp.zeros(m, 1)
        u[0] = -g["k1"] * zs[0] + heat
        for j, ch in enumerate(sk.z_index):
            rj = inp.rho_by_chain[j]
            prev = rj[-1] * zs[ch[-2]] if len(ch) >= 2 else 0
            u[j + 1] = (-(prev + sk.Lh1_end[j]) * u[0] - g["k2"] * zs[ch[-1]]
                        + (Lam[j + 1, :] * ew)[0])
        return KinematicPart(ud=u, heat=heat)

    return Kinematic(name="example", ud=ud, leading=leading)


def design(d: Any, options: ExampleOptions | None = None) -> LawDesign:
    """The law for the derivation ``d`` (``options`` None: every default)."""
    law = dynamic_law(d, kinematic(options or ExampleOptions()))
    return design_from(law, "example")


PLUGIN = LawPlugin(name="example", design=design, read_spec=read_spec,
                   # the rule book's rules on the law's gains ex_*: Python, C and the FMU
                   # refuse ex_k1 <= 0 with the id example.positive
                   families=(("example", "ex_"),),
                   rules=(Declared("example.positive", "example", "positive",
                                   "must be positive"),),
                   gains=tuple(name for _, name in KEYS.values()),
                   summary="the paper's u_d with its own gains (an example plug-in)",
                   kinematic=lambda options: kinematic(options or ExampleOptions()))
