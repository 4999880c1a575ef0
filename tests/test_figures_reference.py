"""Figures of goal runs and of runs with a plan or a reference (issue 26; issue 28 §3):
the goal pose as a marker with its heading, goal lines in the state panels, the planned
path, the tracking error over time, the declared [limits] as lines; --format and --dpi."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from matplotlib.text import Annotation

from codegen.cli import main
from codegen.tools.figures import (
    FIGURE_NAMES,
    TRACKING_FIGURE,
    build_figures,
    path_figure,
    states_figure,
    write_figures,
)
from codegen.tools.simulate import import_package

GOAL = (2.0, -1.0, 0.5)


@pytest.fixture(scope="module")
def pkg(shared_package):
    return import_package(shared_package("unicycle"))


@pytest.fixture(scope="module")
def planned(pkg):
    return pkg.simulate(q0=np.zeros(3), goal=GOAL, plan=True, T=1.0)


def _line(ax, label):
    found = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(found) == 1, [ln.get_label() for ln in ax.get_lines()]
    return found[0]


def test_a_goal_run_draws_the_goal_pose_and_the_goal_lines(pkg):
    res = pkg.simulate(goal=GOAL, T=0.2)  # a goal run without a plan
    target = pkg.goal_q(GOAL)
    figs = build_figures(res, pkg.metadata, target=target)
    assert list(figs) == [n for n in FIGURE_NAMES if n != "ablation"]
    m_ax, rad_ax = figs["fig2_states"].axes[:2]
    for ax, nm, val in ((m_ax, "x", 2.0), (m_ax, "y", -1.0), (rad_ax, "theta", 0.5)):
        line = _line(ax, f"{nm} goal = {val:.4g}")
        assert list(line.get_ydata()) == [val, val] and line.get_linestyle() == "--"
    ax = figs["path"].axes[0]
    star = _line(ax, "goal")
    assert (star.get_xdata()[0], star.get_ydata()[0]) == (2.0, -1.0)
    arrows = [c for c in ax.get_children() if isinstance(c, Annotation)]
    assert len(arrows) == 1
    (x0, y0), (x1, y1) = arrows[0].xyann, arrows[0].xy
    assert (x0, y0) == (2.0, -1.0)
    assert math.atan2(y1 - y0, x1 - x0) == pytest.approx(0.5, abs=1e-12)


def test_a_run_without_a_goal_has_no_goal_marks(pkg):
    figs = build_figures(pkg.simulate(T=0.2), pkg.metadata)
    labels = [ln.get_label() for f in figs.values() for a in f.axes for ln in a.get_lines()]
    assert not any("goal" in lb or "reference" in lb for lb in labels)
    assert TRACKING_FIGURE not in figs


def test_a_planned_run_draws_the_plan_and_the_tracking_error(pkg, planned):
    figs = build_figures(planned, pkg.metadata, target=pkg.goal_q(GOAL))
    assert list(figs)[-1] == TRACKING_FIGURE
    assert figs[TRACKING_FIGURE].axes[0].get_title() == (
        "unicycle: tracking of the plan, velocities and [limits]")
    path = _line(figs["path"].axes[0], "planned path")
    np.testing.assert_array_equal(path.get_xdata(), planned["q_ref"][:, 0])
    np.testing.assert_array_equal(path.get_ydata(), planned["q_ref"][:, 1])
    ref_x = _line(figs["fig2_states"].axes[0], "x reference")
    np.testing.assert_array_equal(ref_x.get_ydata(), planned["q_ref"][:, 0])
    err_ax, v_ax, speed_ax, lat_ax = figs[TRACKING_FIGURE].axes
    err = _line(err_ax, "position error")
    np.testing.assert_array_equal(np.nan_to_num(err.get_ydata()),
                                  np.where(planned["position_error"] > 0,
                                           planned["position_error"], 0.0))
    assert err_ax.get_yscale() == "log" and err_ax.get_ylabel() == "|p − p_ref| (m)"
    # the default limits of the unicycle: 1 m/s and μ g = 4.905 m/s²
    assert list(_line(speed_ax, "speed limit 1").get_ydata()) == [1.0, 1.0]
    assert list(_line(lat_ax, "lateral acceleration limit 4.905").get_ydata()) == [4.905] * 2
    speed = _line(speed_ax, "speed of (x, y)").get_ydata()
    t, q = planned["t"], planned["q"]
    k = len(t) // 2  # a central difference, by hand
    assert speed[k] == pytest.approx(np.hypot(*(q[k + 1, :2] - q[k - 1, :2])) /
                                     (t[k + 1] - t[k - 1]), rel=1e-12)


def test_a_reference_run_draws_the_reference_path(pkg):
    res = pkg.simulate(reference=pkg.circle(2.0, 0.5), T=0.2)
    assert res["planned"] is False
    figs = build_figures(res, pkg.metadata)
    path = _line(figs["path"].axes[0], "reference path")
    np.testing.assert_array_equal(path.get_ydata(), res["q_ref"][:, 1])
    assert figs[TRACKING_FIGURE].axes[0].get_title() == (
        "unicycle: tracking of the reference, velocities and [limits]")


def test_declared_bounds_are_lines_in_the_panels_they_bound(pkg, planned):
    meta = copy.deepcopy(pkg.metadata)
    meta["limits"]["coordinates"] = {"theta": 0.75}
    meta["limits"]["velocities"] = {"v2": 2.5}
    rad_ax = states_figure(planned, meta).axes[1]
    line = _line(rad_ax, "|theta| limit 0.75")
    assert list(line.get_ydata()) == [0.75, 0.75]
    lows = [ln for ln in rad_ax.get_lines() if list(ln.get_ydata()) == [-0.75, -0.75]]
    assert len(lows) == 1
    v_ax = build_figures(planned, meta)[TRACKING_FIGURE].axes[1]
    assert list(_line(v_ax, "|v2| limit 2.5").get_ydata()) == [2.5, 2.5]
    assert path_figure(planned, meta).axes[0].get_legend() is not None


@pytest.mark.parametrize("fmt, magic", [("png", b"\x89PNG"), ("pdf", b"%PDF"),
                                        ("svg", b"<?xml")])
def test_formats_write_the_same_bytes_twice(pkg, planned, tmp_path, fmt, magic):
    a = write_figures(planned, pkg.metadata, tmp_path / "a", fmt=fmt, dpi=40)
    b = write_figures(planned, pkg.metadata, tmp_path / "b", fmt=fmt, dpi=40)
    assert [p.name for p in a] == [f"{n}.{fmt}" for n in
                                   ("fig2_states", "fig3_torques", "fig4_estimates",
                                    "lyapunov", "path", TRACKING_FIGURE)]
    for x, y in zip(a, b, strict=True):
        assert x.read_bytes() == y.read_bytes() and x.read_bytes().startswith(magic)


def test_dpi_sets_the_png_size(pkg, tmp_path):
    import matplotlib.image as mpimg

    res = pkg.simulate(T=0.05)
    small = write_figures(res, pkg.metadata, tmp_path / "s", dpi=40)[4]  # path: 6 x 6 in
    large = write_figures(res, pkg.metadata, tmp_path / "l", dpi=80)[4]
    assert mpimg.imread(small).shape[:2] == (240, 240)
    assert mpimg.imread(large).shape[:2] == (480, 480)
    with pytest.raises(ValueError, match=r"^figure format must be one of png, pdf, svg, "
                                         r"got 'gif'$"):
        write_figures(res, pkg.metadata, tmp_path / "g", fmt="gif")


def test_cli_plot_format_and_dpi(shared_package, tmp_path, capsys):
    out = tmp_path / "figs"
    rc = main(["simulate", str(shared_package("unicycle")), "--T", "0.05", "--goal",
               "x=1,y=0.5", "--plot", str(out), "--format", "svg", "--dpi", "50",
               "--no-ablation", "--quiet"])
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(
        f"{n}.svg" for n in ("fig2_states", "fig3_torques", "fig4_estimates", "lyapunov",
                             "path"))
    assert "goal" in (out / "path.svg").read_text(encoding="utf-8")
    with pytest.raises(SystemExit) as exc:  # argparse's choices: a usage error, exit 2
        main(["simulate", str(shared_package("unicycle")), "--plot", str(out), "--format",
              "gif"])
    assert exc.value.code == 2
    assert "argument --format: invalid choice: 'gif'" in capsys.readouterr().err
