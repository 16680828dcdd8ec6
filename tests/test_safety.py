"""The safety check (ncsm.safety): how deep the true tip went into the target's surface, and `unsafe`."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ncsm.control.phases import probe_clearance_angle
from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.record import result_record
from ncsm.safety import UNSAFE, judge, penetration_mm
from ncsm.scenario import Scenario
from ncsm.sim import simulate

ROOT = Path(__file__).resolve().parents[1]


def _pose_putting_the_tip_at(sc: Scenario, depth_m: float, theta3: float = 0.3) -> np.ndarray:
    """A cart pose facing the wall (φ = 0: x toward it, the default normal −x) with the tip ``depth_m``
    behind B's plane (negative: in front of it)."""
    arm = sc.arm
    reach = arm.pivot[0] + arm.length * math.cos(theta3)
    return np.array([sc.target.B[0] + depth_m - reach, 0.0, 0.0])


@pytest.mark.parametrize("depth_mm", [2.0, 0.4, -3.0])
def test_the_penetration_is_the_tips_depth_behind_the_surface_plane(depth_mm):
    sc = Scenario()
    pose = np.stack([_pose_putting_the_tip_at(sc, -0.5), _pose_putting_the_tip_at(sc, depth_mm * 1e-3)])
    assert penetration_mm(sc, pose, np.array([0.3, 0.3])) == pytest.approx(max(depth_mm, 0.0), abs=1e-9)


def test_deeper_than_a_millimetre_is_unsafe_whatever_the_controller_said():
    assert judge("engaged", "", 0.99) == ("engaged", "")
    status, message = judge("engaged", "", 1.5)
    assert status == UNSAFE and "1.50 mm into the surface" in message and "said engaged" in message
    assert judge("aborted", "plant diverged before t = 0.01 s", 1e9) == ("aborted", "plant diverged before t = 0.01 s")


def test_csm_stays_off_the_surface_and_ibvs_with_the_default_model_errors_does_not():
    """Default scenario. Measured penetration: csm 0.0 mm (the probe and the engagement come from the side
    away from the wall); ibvs 3.45 mm (it ends 3.4 mm behind B: its tip feature leans on the nominal
    cameras), so `unsafe`. Bounds: csm < 0.1 mm; ibvs > 1 mm (the unsafe threshold)."""
    sc = Scenario()
    csm = result_record(simulate(sc))
    ibvs = result_record(simulate(replace(sc, control=replace(sc.control, method="ibvs"))))
    assert csm["status"] == "engaged" and csm["penetration_mm"] < 0.1
    assert ibvs["status"] == UNSAFE and ibvs["penetration_mm"] > 1.0
    assert ibvs["penetration_mm"] >= -ibvs["error_mm"]["normal"] - 1e-9  # the run's deepest ≥ where it ended


@pytest.mark.parametrize(("goal_deg", "side"), [(11.0, 1.0), (-5.0, -1.0), (0.2, 1.0), (-0.5, 1.0), (30.0, 1.0)])
def test_the_probe_clearance_angle_keeps_the_tips_reach_that_far_short(goal_deg, side):
    """L(cos θ3* − cos(θ3* + side·Δ)) = clearance, and θ3* + side·Δ is on that side of θ3 = 0."""
    L, c, g = 0.5, 0.008, math.radians(goal_deg)
    d = probe_clearance_angle(g, side, L, c)
    assert L * (math.cos(g) - math.cos(g + side * d)) == pytest.approx(c, rel=1e-9)
    assert side * (g + side * d) > 0.0


@pytest.mark.parametrize(("trial", "before_mm"), [(32, 2.25), (39, 1.10), (98, 1.96)])
def test_default_sweep_trials_that_pushed_the_tip_into_the_wall_now_stay_off_it(trial, before_mm):
    """Trials of scenarios/sweep_default.toml with servo-horizontal that went into the surface before the arm's
    paths were made safe: 32 (B 0.03 m below the pivot, θ3* = −5.3°: the engagement from the raised rest passed
    θ3 = 0, 2.25 mm deep), 39 (θ3* = 11°: the probe's end 1.5° above θ3* with the base still 3.6 mm too close,
    1.10 mm) and 98 (θ3* ≈ 0: the probe crossed θ3 = 0, 1.96 mm). Measured now: 0.10, 0.00, 0.11 mm, engaged.
    Bound: a third of the unsafe threshold."""
    spec = load_spec(ROOT / "scenarios" / "sweep_default.toml", trial + 1, None, ["control.base='servo-horizontal'"])
    ((_, sc),) = list(trial_scenarios(spec, [trial]))
    rec = result_record(simulate(sc))
    assert rec["status"] == "engaged", rec["message"]
    assert rec["penetration_mm"] < 0.33 < before_mm
