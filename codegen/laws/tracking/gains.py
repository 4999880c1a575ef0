"""The tracking law's entries of p and its runtime inputs (a low module: the shared entries
of p, :mod:`codegen.laws.shared`, append these for every spec with planar symmetry).

- ``track_k1`` (1/s): the gain of the first chained input, u_t1 = w_r1 − k1 e_1;
- ``track_a`` (per unit of x1 travel): the pole of every chain's error, (λ + a)^L;
- ``track_eps``: the handover radius ε, b = 1 when ‖(X_r, w_r)‖ ≤ ε/2, 0 when ≥ ε.
"""

from __future__ import annotations

import sympy as sp

from codegen.laws.design import Parameter
from codegen.spec.names import Gain

#: name → default of the tracking law's entries of p, in the order of p
DEFAULTS = {"track_k1": 1.0, "track_a": 4.0, "track_eps": 0.1}


def track_symbols() -> tuple[sp.Symbol, sp.Symbol, sp.Symbol]:
    """The gain symbols k1, a, ε (positive; equal only to gains)."""
    k1, a, eps = (Gain(nm, positive=True) for nm in DEFAULTS)
    return k1, a, eps


def track_parameters() -> tuple[Parameter, ...]:
    """The entries ``track_k1``, ``track_a``, ``track_eps`` of p with their defaults."""
    return tuple(Parameter(s.name, s, DEFAULTS[s.name]) for s in track_symbols())


def reference_symbols(n: int, m: int) -> tuple[tuple[str, tuple[sp.Symbol, ...]], ...]:
    """The runtime inputs ``x_ref`` (X_r, n), ``u_ref`` (w_r, m), ``du_ref`` (ẇ_r, m)."""
    return (("x_ref", tuple(Gain(f"x_ref{i + 1}", real=True) for i in range(n))),
            ("u_ref", tuple(Gain(f"u_ref{i + 1}", real=True) for i in range(m))),
            ("du_ref", tuple(Gain(f"du_ref{i + 1}", real=True) for i in range(m))))


__all__ = ["DEFAULTS", "reference_symbols", "track_parameters", "track_symbols"]
