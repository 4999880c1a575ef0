"""Figures of a closed-loop run (matplotlib, PNG): the paper's Figs. 2-4 and more."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    # no timestamps in the PNG, so a rerun gives the same file
    fig.savefig(path, dpi=110, metadata={"Software": None})
    fig.clf()
    return path


def write_figures(res: dict, meta: dict, out: str | Path,
                  ablation: dict | None = None) -> list[Path]:
    """Fig. 2 (chained states), Fig. 3 (torques), Fig. 4 (estimates), V(t), the path, and
    the ablation figure when ``ablation`` maps labels to results."""
    plt = _plt()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(res["t"])
    files = []
    name = meta["name"]

    def curves(key: str, labels: list[str], ylabel: str, title: str, lw: float = 1.5):
        fig, ax = plt.subplots(figsize=(7, 4))
        data = np.asarray(res[key])
        for i in range(data.shape[1]):
            ax.plot(t, data[:, i], label=labels[i], lw=lw)
        ax.set(xlabel="t (s)", ylabel=ylabel, title=f"{name}: {title}")
        ax.grid(True, alpha=0.3)
        ax.legend()
        return fig, ax

    nz = np.asarray(res["Z"]).shape[1]
    fig, _ = curves("Z", [f"z{i + 1}" for i in range(nz)], "Z", "chained states (paper Fig. 2)")
    files.append(_save(fig, out / "fig2_states.png"))
    fig, _ = curves("tau", list(meta["inputs"]), "tau", "control inputs (paper Fig. 3)", 0.6)
    files.append(_save(fig, out / "fig3_torques.png"))
    fig, ax = curves("theta_hat", [f"{nm} estimate" for nm in meta["theta_names"]],
                     "theta_hat", "parameter estimates (paper Fig. 4; dashed: true)")
    true = res.get("theta_base")
    if true is not None:
        for i, val in enumerate(np.asarray(true)):
            ax.axhline(val, ls="--", lw=0.8, color=f"C{i}")
    files.append(_save(fig, out / "fig4_estimates.png"))

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(t, np.maximum(np.asarray(res["V"]), 1e-16))
    ax.set(xlabel="t (s)", ylabel="V", title=f"{name}: Lyapunov function V (40)")
    ax.grid(True, which="both", alpha=0.3)
    files.append(_save(fig, out / "lyapunov.png"))

    fig, ax = plt.subplots(figsize=(6, 6))
    q = np.asarray(res["q"])
    ax.plot(q[:, 0], q[:, 1], lw=1)
    ax.plot(q[0, 0], q[0, 1], "go", label="start")
    ax.plot(q[-1, 0], q[-1, 1], "rs", label="end")
    angles = meta.get("angles") or []
    if angles:
        k = meta["coordinates"].index(angles[0])
        idx = np.linspace(0, len(t) - 1, 25).astype(int)
        scale = 0.05 * max(np.ptp(q[:, 0]), np.ptp(q[:, 1]), 1e-3)
        ax.quiver(q[idx, 0], q[idx, 1], np.cos(q[idx, k]) * scale, np.sin(q[idx, k]) * scale,
                  angles="xy", scale_units="xy", scale=1, width=0.004, color="k")
    ax.set(xlabel=meta["coordinates"][0], ylabel=meta["coordinates"][1],
           title=f"{name}: path and heading")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend()
    files.append(_save(fig, out / "path.png"))

    if ablation:
        fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
        for label, r in ablation.items():
            tt = np.asarray(r["t"])
            axes[0].semilogy(tt, np.linalg.norm(np.asarray(r["Z"]), axis=1), label=label)
            axes[1].plot(tt, np.linalg.norm(np.asarray(r["tau"]), axis=1), lw=0.5,
                         label=label)
        axes[0].set(ylabel="|Z|", title=f"{name}: ablation under the paper's disturbance")
        axes[1].set(xlabel="t (s)", ylabel="|tau|")
        for a in axes:
            a.grid(True, alpha=0.3)
            a.legend()
        files.append(_save(fig, out / "ablation.png"))
    plt.close("all")
    return files
