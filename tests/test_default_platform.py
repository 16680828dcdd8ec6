"""The default platform is consistent: B in both images over the whole start distribution,
and the arm's trace near the terminus in both images (DESIGN.md §4)."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np

from ncsm.geometry import world_to_cart
from ncsm.kinematics import arm_points
from ncsm.scenario import Scenario, Start
from ncsm.sensors.camera import CameraModel, project

SC = Scenario()
CAMS = [CameraModel.from_config(c) for c in SC.cameras]
MARGIN_PX = 50.0  # keep B clear of the image border, so noise and model error cannot push it out
# The default sweep ranges of DESIGN.md §4.
DISTANCE, BEARING, HEADING, HEIGHT = (2.0, 5.0), (-30.0, 30.0), (-15.0, 15.0), (0.25, 0.60)


def _margin(cam: CameraModel, uv: np.ndarray) -> np.ndarray:
    W, H = cam.resolution
    return np.minimum.reduce([uv[..., 0] + 0.5, W - 0.5 - uv[..., 0], uv[..., 1] + 0.5, H - 0.5 - uv[..., 1]])


def test_target_in_both_images_over_start_distribution():
    worst = np.inf
    grid = [np.linspace(*r, 5) for r in (DISTANCE, BEARING, HEADING, HEIGHT)]
    for d, b, h, z in itertools.product(*grid):
        sc = replace(SC, start=Start(distance=d, bearing_deg=b, heading_deg=h), target=replace(SC.target, height=z))
        B_K = world_to_cart(sc.start_pose, sc.target.B)
        for cam in CAMS:
            uv, vis = project(cam, B_K)
            assert vis, (d, b, h, z)
            worst = min(worst, float(_margin(cam, uv)))
    # Measured 283.8 px (B at 5 m, height 0.60 m, near the top edge); documented in the README.
    assert worst > MARGIN_PX


def test_terminal_arm_trace_and_cues_in_both_images():
    # Terminal θ3 for heights 0.25–0.60 m spans about −6°…37°; check the whole joint range.
    theta = np.radians(np.linspace(*SC.arm.limits_deg, 141))
    pts = arm_points(theta, SC.arm.pivot, np.vstack([SC.arm.cues, [[SC.arm.length, 0, 0]]]))
    for cam in CAMS:
        uv, vis = project(cam, pts)
        assert vis.all()
        assert _margin(cam, uv).min() > MARGIN_PX  # measured ≈ 90 px at the lower limit
