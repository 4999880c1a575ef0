"""Figures of a closed-loop run (matplotlib; PNG, PDF or SVG): states, inputs, estimates,
V, path; with a plan or a reference also the tracking error and the declared [limits].

:func:`build_figures` makes the :class:`~matplotlib.figure.Figure` objects (nothing is
drawn on screen, no pyplot state), :func:`write_figures` saves them. Every axis is
labelled with its unit: time in s, a coordinate and an input in the unit its spec declares
(``[coordinates] units``, ``[inputs] units``; SI by default, see
:mod:`codegen.spec.units`), the base parameters θ in the SI units of the spec's numbers;
the chained coordinates Z mix units (z2 of the unicycle is a length, z1 an angle) and say
so. Titles name the model.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

#: file stems of the figures, in the order :func:`build_figures` makes them
FIGURE_NAMES = ("fig2_states", "fig3_torques", "fig4_estimates", "lyapunov", "path",
                "ablation")
#: a log axis shows at most this many decades below its largest value
LOG_DECADES = 12
#: the window (s) of the running RMS of ‖τ‖ in the ablation figure (τ chatters)
RMS_WINDOW = 0.1
#: line styles of the true θ, one per parameter (cycled)
TRUE_STYLES = ("--", ":", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 3)), (0, (8, 2)))
#: how the ablation runs are drawn: the paper law last, thick and dashed, so it stays
#: visible where it coincides with another curve
ABLATION_STYLES = {
    "paper law": {"color": "C0", "ls": "--", "lw": 2.0, "zorder": 4},
    "adaptation off": {"color": "C1", "ls": "-", "lw": 1.0, "zorder": 2},
    "no sliding term": {"color": "C2", "ls": ":", "lw": 1.4, "zorder": 3},
}
_OTHER_STYLES = ({"color": "C3", "ls": "-.", "lw": 1.2}, {"color": "C4", "ls": "-", "lw": 0.8})
#: the figure of a run with a plan or a reference (issue 26), besides FIGURE_NAMES
TRACKING_FIGURE = "tracking"
#: how a declared bound of ``[limits]`` is drawn
LIMIT_STYLE = (0, (4, 2, 1, 2))
#: ``write_figures`` formats and the resolution by default (dots per inch)
FORMATS = ("png", "pdf", "svg")
DPI = 110


def _figure(rows: int, height: float, width: float = 7.0) -> tuple[Figure, list[Axes]]:
    """A figure of ``rows`` stacked axes sharing t (constrained layout, no pyplot)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    return fig, list(axes)


def units(meta: dict) -> tuple[list[str], list[str]]:
    """Units of the coordinates and of the inputs: ``meta["units"]`` or the SI defaults
    (a package generated before units were recorded)."""
    from codegen.spec.units import default_units

    q_def, in_def = default_units(meta["coordinates"], meta.get("angles") or [],
                                  len(meta["inputs"]))
    got = meta.get("units") or {}
    q_u = got.get("coordinates") or list(q_def)
    in_u = got.get("inputs") or list(in_def)
    return list(q_u), list(in_u)


def set_log_axis(ax: Axes, values: list[np.ndarray]) -> None:
    """A readable log y axis for ``values``: decade ticks in scientific notation, the
    lower limit at the least positive value but no more than :data:`LOG_DECADES` decades
    below the largest (a value that fell to 1e-16 does not stretch the plot)."""
    from matplotlib.ticker import LogFormatterSciNotation, LogLocator

    ax.set_yscale("log")
    flat = np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in values])
    pos = flat[np.isfinite(flat) & (flat > 0)]
    if pos.size:
        hi = float(pos.max())
        lo = max(float(pos.min()), hi * 10.0 ** -LOG_DECADES)
        ax.set_ylim(lo / 1.5, hi * 1.5)
    ax.yaxis.set_major_locator(LogLocator(base=10.0, numticks=8))
    ax.yaxis.set_major_formatter(LogFormatterSciNotation(base=10.0))
    ax.yaxis.set_minor_locator(LogLocator(base=10.0, subs="auto", numticks=8))
    ax.yaxis.set_minor_formatter(LogFormatterSciNotation(base=10.0, labelOnlyBase=False))


def _positive(v: np.ndarray) -> np.ndarray:
    """``v`` with the values ≤ 0 masked (NaN): they have no place on a log axis."""
    v = np.asarray(v, dtype=float)
    return np.where(v > 0, v, np.nan)


def _limit_lines(ax: Axes, bound: float, label: str) -> None:
    """A declared bound |value| ≤ bound (``[limits]``) as two lines at ±bound."""
    for k, sign in enumerate((1.0, -1.0)):
        ax.axhline(sign * bound, color="0.35", lw=0.9, ls=LIMIT_STYLE,
                   label=label if k == 0 else None)


def states_figure(res: dict, meta: dict, target: np.ndarray | None = None) -> Figure:
    """q(t), one panel per unit (m, rad, ...), and the chained coordinates Z(t); a goal
    run's target q (``target``) as a dashed line per coordinate, a reference run's q_ref
    dotted, the coordinate bounds of ``[limits]`` as lines at ±bound."""
    t = np.asarray(res["t"])
    q, Z = np.asarray(res["q"]), np.asarray(res["Z"])
    q_ref = res.get("q_ref")
    bounds = ((meta.get("limits") or {}).get("coordinates")) or {}
    q_units, _ = units(meta)
    groups = list(dict.fromkeys(q_units))
    fig, axes = _figure(len(groups) + 1, 2.0 * (len(groups) + 1) + 0.6)
    for ax, unit in zip(axes, groups, strict=False):
        for i, (nm, u) in enumerate(zip(meta["coordinates"], q_units, strict=True)):
            if u != unit:
                continue
            line, = ax.plot(t, q[:, i], lw=1.2, label=nm)
            if q_ref is not None:
                ax.plot(t, np.asarray(q_ref)[:, i], lw=0.9, ls=":", color=line.get_color(),
                        label=f"{nm} reference")
            if target is not None:
                ax.axhline(float(target[i]), lw=0.9, ls="--", color=line.get_color(),
                           label=f"{nm} goal = {float(target[i]):.4g}")
            if nm in bounds:
                _limit_lines(ax, float(bounds[nm]), f"|{nm}| limit {float(bounds[nm]):g}")
        ax.set_ylabel(f"q ({unit})")
        ax.legend(loc="best", fontsize="small")
    ax = axes[-1]
    for i in range(Z.shape[1]):
        ax.plot(t, Z[:, i], lw=1.2, label=f"z{i + 1}")
    ax.set_ylabel("Z (chained; mixed units)")
    ax.legend(loc="best", fontsize="small")
    axes[0].set_title(f"{meta['name']}: coordinates q(t) and chained coordinates Z(t)")
    return fig


def inputs_figure(res: dict, meta: dict) -> Figure:
    """τ(t), one panel per input, each in its own unit (chattering of one input does not
    hide another)."""
    t, tau = np.asarray(res["t"]), np.asarray(res["tau"])
    _, in_units = units(meta)
    r = tau.shape[1]
    fig, axes = _figure(r, 1.8 * r + 0.8)
    for i, (ax, nm, u) in enumerate(zip(axes, meta["inputs"], in_units, strict=True)):
        ax.plot(t, tau[:, i], lw=0.5, color=f"C{i}", label=nm)
        ax.set_ylabel(f"{nm} ({u})")
    axes[0].set_title(f"{meta['name']}: control inputs τ(t)")
    return fig


def _true_theta(res: dict, meta: dict) -> np.ndarray | None:
    """The true base parameters: ``res["theta_base"]``, else the spec's true values when
    every base parameter is a physical one."""
    if res.get("theta_base") is not None:
        return np.asarray(res["theta_base"], dtype=float).ravel()
    if meta.get("theta_definitions") == meta.get("physical_names") and meta.get("theta_true"):
        return np.asarray(meta["theta_true"], dtype=float)
    return None


def estimates_figure(res: dict, meta: dict) -> Figure:
    """θ̂(t), one panel per base parameter, with its true value as a horizontal line (a
    line style of its own per parameter) named in the legend."""
    t, th = np.asarray(res["t"]), np.asarray(res["theta_hat"])
    names = list(meta["theta_names"])
    defs = list(meta.get("theta_definitions") or names)
    true = _true_theta(res, meta)
    k = th.shape[1]
    fig, axes = _figure(k, min(1.7 * k + 0.8, 12.0))
    for i, ax in enumerate(axes):
        nm = names[i]
        ax.plot(t, th[:, i], lw=1.4, color=f"C{i}", label=f"{nm} estimate")
        if true is not None:
            ax.axhline(true[i], color=f"C{i}", lw=1.0, ls=TRUE_STYLES[i % len(TRUE_STYLES)],
                       label=f"{nm} true = {true[i]:.4g}")
        ax.set_ylabel(f"{nm} (SI)" if defs[i] == nm else f"{nm} = {defs[i]} (SI)",
                      fontsize="small" if defs[i] != nm else None)
        ax.legend(loc="best", fontsize="small")
    axes[0].set_title(f"{meta['name']}: parameter estimates θ̂(t)"
                      + (" and true θ" if true is not None else ""))
    return fig


def lyapunov_figure(res: dict, meta: dict) -> Figure:
    """V(t) on a log axis (:func:`set_log_axis`)."""
    fig, (ax,) = _figure(1, 4.0)
    V = np.asarray(res["V"])
    ax.plot(np.asarray(res["t"]), _positive(V), lw=1.2)
    set_log_axis(ax, [V])
    ax.grid(True, which="both", alpha=0.3)
    ax.set_ylabel("V (mixed units)")
    ax.set_title(f"{meta['name']}: Lyapunov function V(t) of the closed loop (eq. 40)")
    return fig


def _goal_marker(ax: Axes, target: np.ndarray, heading: int | None, scale: float) -> None:
    """The goal pose: a marker at its position and an arrow along its heading."""
    x, y = float(target[0]), float(target[1])
    ax.plot(x, y, marker="*", ms=13, color="C3", ls="none", zorder=5, label="goal")
    if heading is not None:
        a = float(target[heading])
        ax.annotate("", xy=(x + 3 * scale * np.cos(a), y + 3 * scale * np.sin(a)),
                    xytext=(x, y), zorder=5,
                    arrowprops={"arrowstyle": "-|>", "color": "C3", "lw": 1.6})


def path_figure(res: dict, meta: dict, target: np.ndarray | None = None) -> Figure:
    """The path of the first two coordinates, with arrows along the first angle; a
    reference run's planned (reference) path dashed, a goal run's goal pose (``target``,
    q) as a marker with an arrow along its heading."""
    from matplotlib.figure import Figure

    q, t = np.asarray(res["q"]), np.asarray(res["t"])
    coords = meta["coordinates"]
    q_units, _ = units(meta)
    fig = Figure(figsize=(6, 6), layout="constrained")
    ax = fig.add_subplot()
    if res.get("q_ref") is not None:
        q_ref = np.asarray(res["q_ref"])
        ax.plot(q_ref[:, 0], q_ref[:, 1], lw=1.4, ls="--", color="0.45",
                label="planned path" if res.get("planned") else "reference path")
    ax.plot(q[:, 0], q[:, 1], lw=1, label="path")
    ax.plot(q[0, 0], q[0, 1], "go", label="start")
    ax.plot(q[-1, 0], q[-1, 1], "rs", label="end")
    angles = meta.get("angles") or []
    heading = ""
    if angles:
        k = coords.index(angles[0])
        idx = np.linspace(0, len(t) - 1, 25).astype(int)
        scale = 0.05 * max(np.ptp(q[:, 0]), np.ptp(q[:, 1]), 1e-3)
        ax.quiver(q[idx, 0], q[idx, 1], np.cos(q[idx, k]) * scale, np.sin(q[idx, k]) * scale,
                  angles="xy", scale_units="xy", scale=1, width=0.004, color="k",
                  label=f"heading {angles[0]}")
        heading = f" and heading {angles[0]}"
    if target is not None:
        head = (meta.get("planar") or {}).get("headings") or angles
        _goal_marker(ax, np.asarray(target, dtype=float),
                     coords.index(head[0]) if head else None,
                     0.05 * max(np.ptp(q[:, 0]), np.ptp(q[:, 1]), 1e-3))
    ax.set(xlabel=f"{coords[0]} ({q_units[0]})", ylabel=f"{coords[1]} ({q_units[1]})",
           title=f"{meta['name']}: path of ({coords[0]}, {coords[1]}){heading}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return fig


def _point_motion(res: dict, meta: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``[coordinates] position`` point's position, speed |ṗ| and lateral acceleration
    |ṗ × p̈| / |ṗ| (central differences of the sampled run; NaN where the point is at
    rest, below 1e-6 of its top speed)."""
    coords = meta["coordinates"]
    names = ((meta.get("planar") or {}).get("positions") or [coords[:2]])[0]
    t = np.asarray(res["t"], dtype=float)
    pos = np.asarray(res["q"], dtype=float)[:, [coords.index(n) for n in names]]
    vel = np.gradient(pos, t, axis=0)
    acc = np.gradient(vel, t, axis=0)
    speed = np.linalg.norm(vel, axis=1)
    moving = speed > 1e-6 * max(float(speed.max()), 1e-300)
    cross = np.abs(vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0])
    lateral = np.where(moving, cross / np.where(moving, speed, 1.0), np.nan)
    return pos, speed, lateral


def tracking_figure(res: dict, meta: dict) -> Figure:
    """A run with a plan or a reference: the position error of the ``[coordinates]
    position`` point (log axis), the velocities v(t), the point's speed and lateral
    acceleration, each with its declared bound of ``[limits]`` as lines."""
    t = np.asarray(res["t"])
    q_units, _ = units(meta)
    limits = meta.get("limits") or {}
    coords = meta["coordinates"]
    names = ((meta.get("planar") or {}).get("positions") or [coords[:2]])[0]
    unit = q_units[coords.index(names[0])]
    fig, axes = _figure(4, 8.5)
    err = np.asarray(res["position_error"])
    axes[0].plot(t, _positive(err), lw=1.0, color="C3", label="position error")
    set_log_axis(axes[0], [err])
    axes[0].grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel(f"|p − p_ref| ({unit})")
    v = np.asarray(res["v"])
    vel_names = meta.get("velocities") or [f"v{i + 1}" for i in range(v.shape[1])]
    bounds = limits.get("velocities") or {}
    for i, nm in enumerate(vel_names):
        axes[1].plot(t, v[:, i], lw=1.0, color=f"C{i}", label=nm)
        if nm in bounds:
            _limit_lines(axes[1], float(bounds[nm]), f"|{nm}| limit {float(bounds[nm]):g}")
    axes[1].set_ylabel("v (the spec's velocities)")
    _, speed, lateral = _point_motion(res, meta)
    axes[2].plot(t, speed, lw=1.0, color="C0", label=f"speed of ({names[0]}, {names[1]})")
    if limits.get("speed"):
        axes[2].axhline(float(limits["speed"]), color="0.35", lw=0.9, ls=LIMIT_STYLE,
                        label=f"speed limit {float(limits['speed']):g}")
    axes[2].set_ylabel(f"|ṗ| ({unit}/s)")
    axes[3].plot(t, lateral, lw=1.0, color="C1", label="lateral acceleration")
    if limits.get("lateral_acceleration"):
        axes[3].axhline(float(limits["lateral_acceleration"]), color="0.35", lw=0.9,
                        ls=LIMIT_STYLE, label="lateral acceleration limit "
                        f"{float(limits['lateral_acceleration']):g}")
    axes[3].set_ylabel(f"|ṗ × p̈|/|ṗ| ({unit}/s²)")
    for ax in axes:
        ax.legend(loc="best", fontsize="small")
    what = "plan" if res.get("planned") else "reference"
    axes[0].set_title(f"{meta['name']}: tracking of the {what}, velocities and [limits]")
    return fig


def _ablation_style(label: str, i: int) -> dict:
    return ABLATION_STYLES.get(label, _OTHER_STYLES[i % len(_OTHER_STYLES)])


def running_rms(t: np.ndarray, x: np.ndarray, window: float = RMS_WINDOW) -> np.ndarray:
    """The root mean square of ``x`` over the trailing ``window`` seconds (fewer samples
    at the start), sample by sample."""
    x = np.asarray(x, dtype=float)
    dt = float(t[1] - t[0]) if len(t) > 1 else window
    w = max(1, min(len(x), int(round(window / dt))))
    c = np.concatenate([[0.0], np.cumsum(x * x)])
    n = np.minimum(np.arange(1, len(x) + 1), w)
    idx = np.arange(1, len(x) + 1)
    return np.sqrt(np.maximum(c[idx] - c[idx - n], 0.0) / n)


def _disturbance_text(meta: dict, disturbance: bool) -> str:
    if not disturbance:
        return "disturbance off"
    sim = meta.get("simulation") or {}
    a, hold = sim.get("disturbance"), sim.get("hold")
    if a is None or hold is None:
        return "disturbance on"
    return f"disturbance on (τ_d3 uniform in ±{a:g}, held {hold:g} s)"


def ablation_figure(ablation: dict, meta: dict, disturbance: bool = True) -> Figure:
    """‖Z‖ (log axis) and the running RMS of ‖τ‖ of each run of ``ablation`` (label →
    result), each run in a colour, line style and width of its own, the paper law drawn
    last (on top)."""
    fig, axes = _figure(2, 6.0)
    _, in_units = units(meta)
    order = sorted(ablation, key=lambda lb: lb == "paper law")  # the paper law on top
    norms = {lb: np.linalg.norm(np.asarray(ablation[lb]["Z"]), axis=1) for lb in order}
    for i, label in enumerate(order):
        r, st = ablation[label], _ablation_style(label, i)
        tt = np.asarray(r["t"])
        axes[0].plot(tt, _positive(norms[label]), label=label, **st)
        axes[1].plot(tt, running_rms(tt, np.linalg.norm(np.asarray(r["tau"]), axis=1)),
                     label=label, **st)
    set_log_axis(axes[0], list(norms.values()))
    axes[0].grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("‖Z‖ (chained; mixed units)")
    tau_unit = in_units[0] if len(set(in_units)) == 1 else "mixed units"
    axes[1].set_ylabel(f"‖τ‖, RMS over {RMS_WINDOW:g} s ({tau_unit})")
    for ax in axes:
        ax.legend(loc="best", fontsize="small")
    axes[0].set_title(f"{meta['name']}: ablation, {_disturbance_text(meta, disturbance)}")
    return fig


def build_figures(res: dict, meta: dict, ablation: dict | None = None,
                  disturbance: bool = True, target: np.ndarray | None = None
                  ) -> dict[str, Figure]:
    """The figures of a run, not saved: file stem (:data:`FIGURE_NAMES`) → Figure.

    Parameters
    ----------
    res : dict
        A result of the package's ``simulate`` (``theta_base``, when present, gives the
        true θ of the estimates figure).
    meta : dict
        The package's ``metadata.json`` (names, units).
    ablation : dict, optional
        Label → result of the ablation runs (``"paper law"``, ``"adaptation off"``,
        ``"no sliding term"``); no ablation figure when None or empty.
    disturbance : bool
        Whether the runs had the disturbance τ_d3 (said in the ablation figure's title).
    target : array, optional
        A goal run's target q (the package's ``goal_q``): a line per coordinate in the
        state panels and the goal pose in the path.

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        :data:`FIGURE_NAMES`, and :data:`TRACKING_FIGURE` for a run with a plan or a
        reference (one with ``position_error``).
    """
    figs = {"fig2_states": states_figure(res, meta, target),
            "fig3_torques": inputs_figure(res, meta),
            "fig4_estimates": estimates_figure(res, meta),
            "lyapunov": lyapunov_figure(res, meta), "path": path_figure(res, meta, target)}
    if ablation:
        figs["ablation"] = ablation_figure(ablation, meta, disturbance)
    if res.get("position_error") is not None:
        figs[TRACKING_FIGURE] = tracking_figure(res, meta)
    return figs


#: what ``write_figures`` leaves out of each format's metadata, so a rerun writes the same
#: bytes (no timestamp, no software version)
_NO_STAMP = {"png": {"Software": None}, "pdf": {"CreationDate": None, "Producer": None,
                                                "Creator": None},
             "svg": {"Date": None, "Creator": None}}


def write_figures(res: dict, meta: dict, out: str | Path, ablation: dict | None = None,
                  disturbance: bool = True, target: np.ndarray | None = None,
                  fmt: str = "png", dpi: int = DPI) -> list[Path]:
    """Save the figures of :func:`build_figures` as ``OUT/STEM.FMT``.

    Parameters
    ----------
    res, meta, ablation, disturbance, target
        As for :func:`build_figures`.
    out : str or Path
        The directory (created).
    fmt : str
        One of :data:`FORMATS` (png, pdf, svg).
    dpi : int
        The resolution in dots per inch (of the PNG; of the images inside a PDF or SVG).

    Returns
    -------
    list of Path
        The files written; a rerun writes the same bytes (no timestamp or version in the
        files' metadata; SVG ids from a fixed salt).
    """
    import matplotlib

    if fmt not in FORMATS:
        raise ValueError(f"figure format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    with matplotlib.rc_context({"svg.hashsalt": "nhcodegen"}):
        for stem, fig in build_figures(res, meta, ablation, disturbance, target).items():
            path = out / f"{stem}.{fmt}"
            fig.savefig(path, dpi=dpi, format=fmt, metadata=_NO_STAMP[fmt])
            files.append(path)
    return files
