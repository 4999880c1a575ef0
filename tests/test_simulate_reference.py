"""``simulate(goal=..., plan=True)`` and ``simulate(reference=...)`` (issue 26): the sampled
loop of the package's Controller (step_ref) and Plant.rk4, checked against that loop
stepped by hand; the saved reference and tracking errors; the CLI's --plan, --track, --q0.
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from codegen.cli import main
from codegen.errors import SpecError
from codegen.tools.references import make_reference, parse_track, steady_error
from codegen.tools.simulate import import_package, load_result, save_result

GOAL = (2.0, -1.0, 0.5)
R, V = 2.0, 0.5
W = V / R


class Circle:
    """The unicycle on a circle (radius R, speed V) from the origin, heading 0, in the
    chained coordinates X = (θ, x sinθ − y cosθ, x cosθ + y sinθ) of the world frame."""

    duration = 2.0

    def reference(self, t):
        th = W * t
        return ((0.0, 0.0, 0.0), [th, R * (1 - np.cos(th)), R * np.sin(th)],
                [W, V * np.cos(th)], [0.0, -V * W * np.sin(th)])

    def at(self, t):
        th = W * t
        return SimpleNamespace(q=np.array([R * np.sin(th), R * (1 - np.cos(th)), th]))


@pytest.fixture(scope="module")
def pkg(shared_package):
    return import_package(shared_package("unicycle"))


def _by_hand(pkg, ref, q0, T, dt, seed=0):
    """Controller(reference=ref) and Plant.rk4 stepped by hand, τ_d3 of
    ``disturbance_signal`` entering as τ_d1 = T2⁻ᵀ τ_d3 (T2⁻¹ from the package's ``u``)."""
    N = int(round(T / dt))
    w = pkg.disturbance_signal(N, dt, seed)
    ctl, plant = pkg.Controller(reference=ref), pkg.Plant()
    q, v = np.array(q0, dtype=float), np.zeros(pkg.N_V)
    qs, taus, ths = [q], [], [ctl.theta_hat]
    for k in range(N):
        tau = ctl.step(k * dt, q, v, dt)
        T2inv = np.column_stack([np.asarray(pkg.functions["u"](q, e, ctl.p)).ravel()
                                 for e in np.eye(pkg.N_V)])
        q, v = plant.rk4(q, v, tau, dt, T2inv.T @ w[k])
        qs.append(q)
        taus.append(tau)
        ths.append(ctl.theta_hat)
    return np.array(qs), np.array(taus), np.array(ths)


def test_a_planned_run_is_the_controller_and_the_plant_by_hand(pkg):
    T, dt = 1.2, 1e-3
    res = pkg.simulate(q0=np.zeros(3), goal=GOAL, plan=True, T=T)
    tr = res["plan"]
    assert isinstance(tr, pkg.Trajectory) and len(tr.segments) == 2
    qs, taus, ths = _by_hand(pkg, tr, np.zeros(3), T, dt)
    np.testing.assert_allclose(res["q"], qs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["tau"][:-1], taus, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["theta_hat"], ths, rtol=0, atol=1e-12)
    q_ref = np.array([tr.at(k * dt).q for k in range(len(qs))])
    np.testing.assert_allclose(res["q_ref"], q_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["q_error"], qs - q_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["position_error"],
                               np.hypot(*(qs - q_ref)[:, :2].T), rtol=0, atol=1e-12)
    assert res["sampled"] is True and res["t"][-1] == pytest.approx(T, abs=1e-12)
    # the goal frame of each sample: the segment's pose, the last one's after it
    assert res["p_steps"].shape == (len(qs), pkg.N_P)
    assert 0 < res["position_error"].max() < 0.01  # it tracks the first segment


def test_a_reference_run_starts_on_it_and_lasts_its_duration(pkg):
    ref = Circle()
    res = pkg.simulate(reference=ref, disturbance=None)
    assert res["t"][-1] == pytest.approx(ref.duration, abs=1e-12)
    np.testing.assert_array_equal(res["q"][0], ref.at(0.0).q)
    N = len(res["t"]) - 1
    ctl, plant = pkg.Controller(reference=ref), pkg.Plant()
    q, v = np.zeros(3), np.zeros(2)
    for k in range(N):
        q, v = plant.rk4(q, v, ctl.step(k * 1e-3, q, v, 1e-3), 1e-3, np.zeros(2))
    np.testing.assert_allclose(res["q"][-1], q, rtol=0, atol=1e-12)
    xy = np.array([ref.at(t).q[:2] for t in res["t"]])
    np.testing.assert_allclose(res["position_error"],
                               np.linalg.norm(res["q"][:, :2] - xy, axis=1), atol=1e-12)
    assert steady_error(res) == pytest.approx(
        float(res["position_error"][res["t"] >= 1.0].max()), abs=0)


def test_the_default_T_of_a_plan_is_its_duration_and_ten_seconds(pkg):
    res = pkg.simulate(q0=np.zeros(3), goal=(0.2, 0.0, 0.0), plan=True, disturbance=None)
    tr = res["plan"]
    assert len(res["t"]) - 1 == round((tr.duration + 10.0) / 1e-3)
    # after the plan the reference is the goal at rest: q_ref holds the goal's q
    np.testing.assert_array_equal(res["q_ref"][-1], pkg.goal_q((0.2, 0.0, 0.0)))


def test_a_goal_run_without_a_plan_is_today_s_run(pkg):
    a = pkg.simulate(goal=GOAL, T=0.5)
    b = pkg.simulate(goal=GOAL, T=0.5, plan=False, reference=None)
    assert set(a) == set(b) and "q_ref" not in b
    for k in ("q", "v", "tau", "theta_hat", "V"):
        np.testing.assert_array_equal(a[k], b[k])


def test_refusals_are_one_line_value_errors(pkg):
    with pytest.raises(ValueError, match=r"^unicycle: plan=True needs a goal pose to plan to$"):
        pkg.simulate(plan=True)
    with pytest.raises(ValueError, match=r"^unicycle: give plan=True \(with a goal\) or a "
                                         r"reference, not both$"):
        pkg.simulate(goal=GOAL, plan=True, reference=Circle())
    with pytest.raises(ValueError, match=r"^unicycle: a run with a plan or a reference runs "
                                         r"in q .*got coordinates='z'$"):
        pkg.simulate(reference=Circle(), coordinates="z")
    with pytest.raises(ValueError, match=r"^unicycle: a reference to simulate needs at\(t\) "
                                         r"giving q .*got object$"):
        pkg.simulate(reference=object())


def test_out_saves_the_reference_and_the_tracking_error(pkg, tmp_path):
    res = pkg.simulate(reference=Circle(), T=0.05)
    for suffix in (".npz", ".csv"):
        path = save_result(res, tmp_path / f"run{suffix}", pkg.metadata)
        back = load_result(path)
        cols = back["meta"]["columns"]
        assert cols[-7:] == ["q_ref.x", "q_ref.y", "q_ref.theta", "q_error.x", "q_error.y",
                             "q_error.theta", "position_error"]
        np.testing.assert_array_equal(back["q_ref"], res["q_ref"])
        np.testing.assert_array_equal(back["position_error"], res["position_error"])
    plain = save_result(pkg.simulate(T=0.01), tmp_path / "plain.npz", pkg.metadata)
    assert "q_ref" not in load_result(plain)


@pytest.mark.parametrize("args, message", [
    (["--plan"], "error: --plan: needs --goal (the pose to plan to)"),
    (["--track", "circle:r=2"], "error: --track: circle: needs v, e.g. circle:r=2,v=0.5"),
    (["--track", "circle:r=-2,v=1"], "error: --track: r: must be positive, got -2"),
    (["--track", "figure8:a=2,v=0.5,r=1"], "error: --track: r: not a key of figure8; keys: a, v"),
    (["--track", "circle:r=2,v=nan"], "error: --track: v: 'nan' is not a finite number"),
    (["--track", "square:a=1"], "error: --track: square:a=1: expected circle:r=R,v=V, "
                                "figure8:a=A,v=V or a file FILE.csv (columns t and the "
                                "coordinates)"),
    (["--track", "MISSING.csv"], "error: --track: MISSING.csv: no such file"),
    (["--track", "circle:r=2,v=1", "--goal", "x=1"], "error: --track: circle: a reference "
     "run has no --goal (it ends where the reference does); give one or the other"),
    (["--q0", "x=1,x=2"], "error: --q0: x: given twice"),
    (["--dpi", "300"], "error: --dpi: applies to the figures: give --plot DIR too"),
    (["--dpi", "5", "--plot", "figs"], "error: --dpi: must be an integer from 20 to 1200, "
                                       "got 5"),
])
def test_cli_refuses_bad_values_before_any_work(args, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(["simulate", "unicycle", "--gen-dir", str(tmp_path / "gen"), *args])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err == message
    assert not (tmp_path / "gen").exists() and not (tmp_path / "figs").exists()


def test_cli_plan_run_saves_the_reference_and_reports_the_error(pkg, shared_package, tmp_path,
                                                               capsys):
    out = tmp_path / "run.csv"
    rc = main(["simulate", str(shared_package("unicycle")), "--goal", "x=2,y=-1,theta=0.5",
               "--plan", "--q0", "x=0", "--T", "0.3", "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0
    back = load_result(out)
    res = pkg.simulate(q0=np.zeros(3), goal=GOAL, plan=True, T=0.3)
    np.testing.assert_array_equal(back["q_ref"], res["q_ref"])
    np.testing.assert_array_equal(back["tau"], res["tau"])
    err = np.linalg.norm(res["q"][-1] - pkg.goal_q(GOAL))
    line = next(ln for ln in text.splitlines() if ln.startswith("plan: "))
    assert line == (f"plan: 2 segment(s), duration {res['plan'].duration:.4g} s; final "
                    f"|q - goal_q| = {err:.4g} at t = 0.3 s; max |tau| = "
                    f"{np.abs(res['tau']).max():.4g}")
    assert json.loads(json.dumps(back["meta"]["goal"])) == {"x": 2.0, "y": -1.0, "theta": 0.5}


def test_cli_q0_names_coordinates(shared_package, capsys):
    rc = main(["simulate", str(shared_package("unicycle")), "--q0", "x=0,phi=1", "--T", "0.01"])
    assert rc == 2
    assert capsys.readouterr().err.strip() == (
        "error: --q0: phi: not a coordinate of unicycle; coordinates: x, y, theta")


def test_track_uses_the_package_s_references():
    calls = []
    pkg = SimpleNamespace(metadata={"name": "m", "goal": {"keys": ["x", "y", "theta"]}},
                          circle=lambda **kw: calls.append(("circle", kw)) or "C",
                          from_csv=lambda path: calls.append(("csv", path)) or "F")
    assert make_reference(parse_track("circle:r=2,v=0.5"), pkg) == "C"
    assert calls == [("circle", {"r": 2.0, "v": 0.5})]
    with pytest.raises(SpecError, match=r"^--track: m: this package has no built-in "
                                        r"references \(circle, figure8, from_csv\); "
                                        r"regenerate it$"):
        make_reference(parse_track("figure8:a=2,v=0.5"), pkg)

    def refuse(path):
        raise ValueError(f"{path}: line 3: column y: not a number")

    pkg.from_csv = refuse
    track = SimpleNamespace(kind="csv", path="ref.csv", values={})
    with pytest.raises(SpecError, match=r"^--track: ref.csv: line 3: column y: not a "
                                        r"number$"):
        make_reference(track, pkg)


def test_cli_tracks_the_package_s_circle(pkg, shared_package, tmp_path, capsys):
    out = tmp_path / "circle.npz"
    rc = main(["simulate", str(shared_package("unicycle")), "--track", "circle:r=2,v=0.5",
               "--T", "0.5", "--no-disturbance", "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0
    back = load_result(out)
    ref = pkg.circle(2.0, 0.5)
    for k in (0, 250, 500):
        np.testing.assert_array_equal(back["q_ref"][k], ref.at(k * 1e-3).q)
    np.testing.assert_array_equal(back["q"][0], ref.at(0.0).q)  # it starts on the circle
    line = next(ln for ln in text.splitlines() if ln.startswith("tracking: "))
    assert line == (f"tracking: steady error of the position point (max over the last 0.25 "
                    f"s) = {back['position_error'][250:].max():.4g}; max |tau| = "
                    f"{np.abs(back['tau']).max():.4g}")
