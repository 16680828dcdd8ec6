"""Convergence as a property of the method: the stop rule and the refined Jacobian end to end.

The harsh platform below is the issue's example (f = 1100 px cameras looking at a nearer point, 20 Hz
frames, 0.15 s latency, 0.2 px noise, cameras 1.5° / 1.5 cm off their nominal pose); the start is trial 37
of a 40-trial sweep of it, on which servo-trace and servo-horizontal both ran into the 60 s time limit
with a fixed 0.03 px stop threshold (δ alternating around it at 0.03–0.06 px, 1.5–2.7 standard errors of
the 90-frame looks).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from ncsm.control.maneuver import CSMManeuver
from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.record import result_record
from ncsm.scenario import Scenario, parse_scenario
from ncsm.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
HARSH = parse_scenario("""
[[camera]]
name = "left"
position = [-0.35, 0.25, 0.9]
look_at = [1.3, 0.0, 0.4]
focal_px = 1100.0

[[camera]]
name = "right"
position = [-0.35, -0.25, 0.9]
look_at = [1.3, 0.0, 0.4]
focal_px = 1100.0

[vision]
rate_hz = 20.0
latency_s = 0.15
noise_px = 0.2

[model]
camera_position_error = 0.015
camera_rotation_error_deg = 1.5

[start]
distance = 3.6499078215702316
bearing_deg = -8.941690222444347
heading_deg = 1.0872399683882712

[target]
height = 0.30372661978026566

[run]
seed = 2750118298159422504
""")


@pytest.mark.parametrize("base", ["servo-trace", "servo-horizontal"])
def test_harsh_platform_that_timed_out_now_engages(base):
    """Measured: servo-trace engaged at 43.9 s, |A − B| 0.076 mm; servo-horizontal at 39.8 s, 0.063 mm
    (before: both 'timeout' at 60 s). Bounds: Table 1, and well before the time limit (50 s)."""
    rec = result_record(simulate(replace(HARSH, control=replace(HARSH.control, base=base))))
    assert rec["status"] == "engaged", rec["message"]
    e = rec["error_mm"]
    assert abs(e["normal"]) < 2.0 and abs(e["tangent_h"]) < 0.5 and abs(e["tangent_v"]) < 0.5
    assert rec["time_s"] < 50.0


def test_an_unreachable_physical_tolerance_ends_unconverged_with_why_not_by_the_time_limit():
    """Ask for 1 µm with a 0.0001 px threshold: the base cannot get there; it must say so and stop."""
    sc = Scenario()
    sc = replace(sc, control=replace(sc.control, tolerance_px=1e-4, stop_tolerance_mm=(0.001, 0.001)))
    rec = result_record(simulate(sc))
    assert rec["status"] == "unconverged"
    assert "stop_tolerance_mm" in rec["message"] or "max_fine_steps" in rec["message"]
    assert rec["time_s"] < sc.run.duration_s - 10.0


def test_phases_run_in_the_paper_order():
    """sweep → approach → look-then-move → probe (once) → look-then-move → engage, nothing else."""
    res = simulate(Scenario())
    labels = [p for _, p in res.phases]
    assert labels[:3] == ["sweep", "approach", "settle"]
    assert labels.count("probe") == 1 and labels[-1] == "engage"
    assert set(labels[2:-1]) <= {"settle", "step", "probe"}
    assert labels[labels.index("probe") + 1] == "settle"


def test_pure_csm_base_never_reads_the_nominal_wheel_radius_or_track():
    """base = "csm" with the belief's r and b replaced by NaN: any use would poison J, the saturation or the
    moves. It engages inside Table 1, and the motion model it learned is within 5 % of the true r and b
    (measured: see the assertion message)."""
    sc = replace(Scenario(), control=replace(Scenario().control, base="csm"))
    ctls: list = []

    def factory(belief):
        ctls.append(CSMManeuver(replace(belief, wheel_radius=math.nan, track=math.nan)))
        return ctls[0]

    res = simulate(sc, controller_factory=factory)
    rec = result_record(res)
    r, b = res.diagnostics["motion_model_m"]
    assert rec["status"] == "engaged", rec["message"]
    e = rec["error_mm"]
    assert abs(e["normal"]) < 2.0 and abs(e["tangent_h"]) < 0.5 and abs(e["tangent_v"]) < 0.5
    msg = f"learned r = {r:.4f} m, b = {b:.4f} m"
    assert r == pytest.approx(sc.platform.wheel_radius, rel=0.05), msg
    assert b == pytest.approx(sc.platform.track, rel=0.05), msg
    assert "identify" in [p for _, p in res.phases]


def test_a_slow_platform_decides_before_its_deadline():
    """Trial 655 of scenarios/sweep_platforms.toml (15–20 Hz-class frames, σ ≈ 0.3 px: looks of ≈ 6.7 s) ran
    into the 60 s limit at 0.05–0.08 px, one look short of the stop rule (the one timeout of the 1000-trial
    platform studies of servo-trace and csm). Knowing its deadline, the base judges the error physically
    when no further step fits: measured engaged at 50.05 s, |A − B| 0.309 mm."""
    spec = load_spec(ROOT / "scenarios" / "sweep_platforms.toml", 656, None, [])
    ((_, sc),) = list(trial_scenarios(spec, [655]))
    rec = result_record(simulate(sc))
    assert rec["status"] == "engaged", rec["message"]
    e = rec["error_mm"]
    assert abs(e["normal"]) < 2.0 and abs(e["tangent_h"]) < 0.5 and abs(e["tangent_v"]) < 0.5
    assert rec["time_s"] < sc.run.duration_s - 5.0


@pytest.mark.parametrize("base", ["servo-trace", "servo-horizontal"])
def test_looks_after_the_probe_judge_the_trace_where_the_tip_will_go(base):
    """Trial 603 of scenarios/sweep_platforms.toml (cameras 0.18 m apart, σ = 0.23 px) engaged outside
    Table 1 in both servo studies (|tangent_v| 0.60 / 0.58 mm, |normal| 1.11 / 1.03 mm): the looks after the
    probe judged δ with C weighted and flattened at the θ3* of the probe, 0.24° from where B had moved, and
    the trace near B was 0.14 px off (δ read −0.05 / +0.06 px, truly ∓0.19 / ±0.20 px). Each look now
    re-aims (θ3*, refit, θ3*). Measured: servo-trace |normal| 0.164, |tangent_v| 0.111 mm; servo-horizontal
    0.117, 0.018 mm. Bound: a third of Table 1 on tangent_v and normal/2 (the old errors were 1.2–2× these)."""
    spec = load_spec(ROOT / "scenarios" / "sweep_platforms.toml", 604, None, [f"control.base={base!r}"])
    ((_, sc),) = list(trial_scenarios(spec, [603]))
    rec = result_record(simulate(sc))
    assert rec["status"] == "engaged", rec["message"]
    e = rec["error_mm"]
    assert abs(e["normal"]) < 0.5 and abs(e["tangent_h"]) < 0.25 and abs(e["tangent_v"]) < 0.25, e


@pytest.mark.parametrize("trial, before", [(124, "engaged at |tangent_v| 0.519 mm"), (947, "1.12 mm into the surface")])
def test_a_lucky_look_no_longer_stops_the_base_short(trial, before):
    """Servo-horizontal, scenarios/sweep_platforms.toml at b8a40fd: the last look read 0.061 px within a
    resolution of 0.065 px (trial 124; truly 0.10 px, the base 0.50 mm too close, the tip's height 0.52 mm
    off) and 0.076 px within 0.078 px (trial 947: truly 0.22 px, a 3.3σ draw; 1.12 mm too close, unsafe).
    Their error + resolution mapped to 0.54 and 0.78 mm normal, over today's 0.5 mm tolerance: the look now
    averages on until it could vouch for the error (``max_vouch_frames``), sees it, and steps once more.
    Measured 124: 0.106 / 0.059 / 0.173 mm, 947: 0.293 / 0.021 / 0.040 mm (|normal| / |tangent_h| /
    |tangent_v|). Bound: half of Table 1 on each, and off the surface by the safety check."""
    spec = load_spec(ROOT / "scenarios" / "sweep_platforms.toml", trial + 1, None, ["control.base='servo-horizontal'"])
    ((_, sc),) = list(trial_scenarios(spec, [trial]))
    rec = result_record(simulate(sc))
    assert rec["status"] == "engaged", (before, rec["message"])
    e = rec["error_mm"]
    assert abs(e["normal"]) < 1.0 and abs(e["tangent_h"]) < 0.25 and abs(e["tangent_v"]) < 0.25, e
    assert rec["penetration_mm"] < 0.5
