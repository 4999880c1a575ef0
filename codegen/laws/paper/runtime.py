"""The paper law's rules on its runtime parameters, shipped into every package as ``_law.py``.

The spec parser's rules and messages on the gains of (23)-(33): k_u, ρ, φ positive,
c > tau_max, every eigenvalue of Λ in Re > 0, Γ symmetric positive definite, the heat
function's a_j, b_j, β_j non-zero and β_j distinct (Remark 3.1), σ and the ablation scales
non-negative. The package's runtime (``_runtime.py``) calls :func:`check_parameters` on
every parameter vector; gains are found by name in ``P_NAMES``, never by a fixed index.
Needs only numpy.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class ParameterRules:
    """The index tables of the gains of one package's ``p`` (known constants first)."""

    def __init__(self, names: Sequence[str], n_known: int, n_v: int, n_theta: int) -> None:
        self.gains = {nm: i for i, nm in enumerate(names) if i >= n_known}
        # the homogeneous law's gains (hom_k, hom_a, hom_omega) are positive too
        self.positive = (self.named("k_u") + self.named("rho_", 2) + self.named("tau_limit")
                         + tuple((nm, i) for nm, i in self.gains.items()
                                 if nm.startswith("hom_")))
        self.nonneg = tuple((nm, self.gains[nm]) for nm in ("sigma", "sliding_scale",
                                                             "adapt_scale"))
        self.nonzero = self.named("heat_a") + self.named("heat_b") + self.named("heat_beta")
        self.beta = tuple(i for _, i in self.named("heat_beta"))
        self.Lambda = [[self.gains[f"Lambda_{i + 1}_{j + 1}"] for j in range(n_v)]
                       for i in range(n_v)]
        g = self.gains
        self.Gamma: list[list[int | None]]
        if "Gamma_1" in g or n_theta == 0:
            self.Gamma = [[g[f"Gamma_{i + 1}"] if i == j else None for j in range(n_theta)]
                          for i in range(n_theta)]
        else:
            self.Gamma = [[g[f"Gamma_{min(i, j) + 1}_{max(i, j) + 1}"] for j in range(n_theta)]
                          for i in range(n_theta)]

    def named(self, stem: str, parts: int = 1) -> tuple[tuple[str, int], ...]:
        """The gains STEM + n (with parts=2: STEM + n_k), e.g. k_u1, rho_1_1, heat_beta2."""
        out = []
        for nm, i in self.gains.items():
            rest = nm[len(stem):].split("_") if nm.startswith(stem) else []
            if len(rest) == parts and all(r.isdigit() for r in rest):
                out.append((nm, i))
        return tuple(out)

    def check(self, p: np.ndarray, tau_max: float, model: str) -> None:
        """Raise ValueError naming the first parameter that breaks a rule."""
        def fail(key: str, problem: str) -> ValueError:
            return ValueError(f"{model}: parameter {key}: {problem}")

        for nm, i in self.positive:
            if p[i] <= 0:
                raise fail(nm, f"must be positive, got {p[i]}")
        c = p[self.gains["c"]]
        if c <= 0:
            raise fail("c", f"must be positive, got {c}")
        if c <= tau_max:
            raise fail("c", f"c = {c} must exceed tau_max = {tau_max} (c = tau_max + eps)")
        eig = np.linalg.eigvals(p[self.Lambda])
        if not np.all(eig.real > 0):
            raise fail("Lambda", "needs all eigenvalues in the right half plane, got "
                       + ", ".join(f"{e:.3g}" for e in eig))
        if self.Gamma:
            G = np.array([[0.0 if k is None else p[k] for k in row] for row in self.Gamma])
            if np.any(np.linalg.eigvalsh(G) <= 0):
                raise fail("Gamma", "must be symmetric positive definite")
        for _, i in self.nonzero:
            if p[i] == 0:
                raise fail("heat", "a_j, b_j and beta_j must be non-zero (Remark 3.1)")
        if len(set(p[list(self.beta)].tolist())) != len(self.beta):
            raise fail("heat.beta", "beta_j must be distinct (Remark 3.1)")
        phi = p[self.gains["phi"]]
        if phi <= 0:
            raise fail("phi", f"must be positive, got {phi}")
        for nm, i in self.nonneg:
            if p[i] < 0:
                raise fail(nm, f"must be non-negative, got {p[i]}")
