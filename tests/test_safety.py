"""The safety check (ncsm.safety): how deep the true tip went into the target's surface, and `unsafe`."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ncsm.record import result_record
from ncsm.safety import UNSAFE, judge, penetration_mm
from ncsm.scenario import Scenario
from ncsm.sim import simulate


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
