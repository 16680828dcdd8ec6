"""Platform sweeps (issue 11): the feasibility of a draw, its own status, and how sweeps and reports count it.

Nothing here simulates a maneuver: an infeasible draw ends at t = 0, and the feasibility check is a pure
function of the true scenario.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ncsm.cli import main
from ncsm.experiments.progress import Progress, render_progress, render_summary
from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.experiments.stats import sweep_summary, wilson_interval
from ncsm.experiments.store import SUMMARY_FILE, read_sweep
from ncsm.feasibility import INFEASIBLE, TERMINAL_WINDOW_DEG, feasibility
from ncsm.record import result_record
from ncsm.scenario import Scenario, parse_scenario
from ncsm.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
PLATFORMS = ROOT / "scenarios" / "sweep_platforms.toml"


def _with(sc: Scenario, **tables: dict) -> Scenario:
    return replace(sc, **{name: replace(getattr(sc, name), **fields) for name, fields in tables.items()})


def test_the_default_platform_is_feasible_and_a_camera_looking_away_is_not():
    assert feasibility(Scenario()).feasible and feasibility(Scenario()).message == ""
    left, right = Scenario().cameras
    away = replace(Scenario(), cameras=(left, replace(right, look_at=None, rotation_deg=(-90.0, 10.0, 0.0))))
    f = feasibility(away)
    assert not f.feasible
    assert [p.split(" (")[0] for p in f.problems] == ["B not in camera[1]", "arm cues not in camera[1]"]
    assert f.message.startswith("infeasible draw: B not in camera[1] (right)'s image at the start")


def test_a_target_out_of_the_arms_reach_is_infeasible():
    sc = Scenario()  # pivot 0.30 m high, 0.50 m long, θ3 ≤ 50°: the tip reaches 0.30 + 0.5 sin 50° ≈ 0.683 m
    assert feasibility(_with(sc, target={"height": 0.68})).feasible
    (problem,) = feasibility(_with(sc, target={"height": 0.69})).problems
    assert problem.startswith("B at height 0.690 m is out of the arm's reach")


def test_only_the_terminal_trace_must_be_in_view():
    """Cues out of view far below θ3* (the start's arm sweep reaches there) leave the draw feasible; out of view
    within TERMINAL_WINDOW_DEG of θ3* they make it infeasible."""
    sc = _with(Scenario(), arm={"limits_deg": (-80.0, 50.0)}, target={"height": 0.55})
    theta_star = math.degrees(math.asin((0.55 - 0.30) / 0.50))  # 30°
    assert feasibility(sc).feasible  # at −80° the cues are under the ground, and far out of the images
    left, right = sc.cameras
    # look higher: the bottom edge of the images rises until it cuts the trace just inside θ3* − window
    for z, feasible in ((0.9, True), (1.6, False)):
        cams = tuple(replace(c, look_at=(1.6, 0.0, z)) for c in (left, right))
        f = feasibility(replace(sc, cameras=cams))
        assert f.feasible is feasible, (z, f.message)
    assert f"θ3* = {theta_star:.1f}° ± {TERMINAL_WINDOW_DEG:g}°" in f.message


def test_an_infeasible_draw_ends_at_once_with_its_own_status_neither_engaged_nor_failed():
    sc = _with(Scenario(), target={"height": 0.9})
    result = simulate(sc)
    assert (result.status, result.time_s, len(result.samples)) == (INFEASIBLE, 0.0, 0)
    record = result_record(result)
    assert record["status"] == "infeasible" and record["engaged"] is False
    assert record["message"] == feasibility(sc).message
    np.testing.assert_allclose(record["final_state"]["pose"], sc.start_pose, atol=1e-12)  # it never moved


def test_the_shipped_platform_sweep_draws_mirrored_platforms_and_few_infeasible_ones():
    spec = load_spec(PLATFORMS, 400, None, ())
    paths = [p for p, _, _ in spec.template.ranges]
    assert paths[:6] == ["camera[0].position[0]", "camera[0].position[1]", "camera[0].position[2]",
                         "camera[0].look_at[0]", "camera[0].look_at[2]", "camera[0].focal_px"]
    assert not any(p.startswith("camera[1]") for p in paths)
    default = Scenario()
    infeasible = 0
    for _, sc in trial_scenarios(spec, range(400)):
        a, b = sc.cameras
        assert b.position == (a.position[0], -a.position[1], a.position[2]) and b.focal_px == a.focal_px
        assert 0.15 <= a.position[1] <= 0.35 and 850.0 <= a.focal_px <= 1400.0
        steps = sc.vision.latency_s / sc.run.dt
        assert abs(steps - round(steps)) < 1e-6 and 0.05 - 1e-12 <= sc.vision.latency_s <= 0.2 + 1e-12
        assert abs(sc.model.arm_length_error) <= 2 * default.model.arm_length_error
        assert sc.model.camera_rotation_error_deg <= 2 * default.model.camera_rotation_error_deg
        infeasible += not feasibility(sc).feasible
    # measured: 65 of 2000 draws (3.25 %), all with the low end of the terminal trace below the images
    assert infeasible <= 0.06 * 400


def test_the_success_rate_and_its_interval_are_over_the_feasible_trials():
    statuses = np.array(["engaged"] * 90 + ["timeout"] * 2 + ["infeasible"] * 8)
    table = {"trial": np.arange(100), "status": statuses, "engaged": statuses == "engaged",
             **{c: np.zeros(100) for c in ("error_normal_mm", "error_tangent_h_mm", "error_tangent_v_mm", "error_norm_mm")}}
    s = sweep_summary(table, 100)
    assert (s["finished"], s["feasible"], s["infeasible"], s["engaged"]) == (100, 92, 8, 90)
    assert s["success_rate"] == pytest.approx(90 / 92)
    assert s["success_rate_wilson_95"] == list(wilson_interval(90, 92))
    p = Progress(total=100, done=100, engaged=90, ran_now=100, elapsed_s=60.0, infeasible=8)
    assert "engaged 90/92 (97.8%), 8 infeasible" in render_progress(p)
    lo, hi = wilson_interval(90, 92)
    assert f"engaged 90/92 = 97.8% (95% CI {100 * lo:.1f}–{100 * hi:.1f}%), 8 infeasible;" in render_summary(p, "D", "x")


def test_a_sweep_of_infeasible_draws_stores_them_and_reports_them_apart(tmp_path, capsys):
    """B at 0.55–0.95 m: the draws above the arm's reach (0.683 m) end at t = 0 as infeasible; the others run
    the scripted drive for 0.2 s and time out."""
    scenario = tmp_path / "reach.toml"
    scenario.write_text('[target]\nheight = [0.55, 0.95]\n[control]\nbase = "open-loop"\n[run]\nduration_s = 0.2\n')
    out = tmp_path / "s"
    assert main(["sweep", str(scenario), "--trials", "6", "--out", str(out)]) == 0
    table = read_sweep(out).table
    heights = table["target_height_m"]
    np.testing.assert_array_equal(table["status"] == "infeasible", heights > 0.6830127)
    assert 0 < int((heights > 0.6830127).sum()) < 6  # both kinds in this draw (seed 0)
    k = int((heights > 0.6830127).sum())
    summary = json.loads((out / SUMMARY_FILE).read_text(encoding="utf-8"))
    assert (summary["feasible"], summary["infeasible"], summary["engaged"]) == (6 - k, k, 0)
    assert f"engaged 0/{6 - k} = 0.0%" in capsys.readouterr().out
    assert main(["report", str(out)]) == 0
    text = (out / "report.md").read_text(encoding="utf-8")
    assert f"**Success rate (engaged): 0/{6 - k} = 0.0 %" in text and f"{k} drawn platforms" in text


def test_range_paths_of_a_platform_template_survive_a_set_override():
    spec = load_spec(PLATFORMS, 10, None, ("control.base=arc", "vision.noise_px=[0.1, 0.2]"))
    assert spec.template.control.base == "arc"
    ranges = {p: (lo, hi) for p, lo, hi in spec.template.ranges}
    assert ranges["vision.noise_px"] == (0.1, 0.2) and ranges["camera[0].focal_px"] == (850.0, 1400.0)
    before = [p for p, _, _ in load_spec(PLATFORMS, 10, None, ()).template.ranges]
    assert [p for p, _, _ in spec.template.ranges] == before  # an overridden range keeps its place in the draw order
    assert parse_scenario(PLATFORMS.read_text(), allow_ranges=True).sweep.symmetric_cameras
