"""The env's ``rgb_array`` frame: what every camera sees now, side by side, with the goals drawn on it.

Each camera's picture is ncsm's own renderer (``ncsm.vision.render_frame``, noise-free: the cues and the
target marker as the cameras image them, the arm's link as a line from the pivot to the tip), at half
resolution, with the desired goal (B's latest detected image) as a red circle and the achieved goal (the
tip's image as the env's C predicts it) as a green cross. It is drawn from the true state, for people to
look at; agents observe only the ``observation`` dict.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.geometry import world_to_cart
from ncsm.kinematics import arm_points, tip_point
from ncsm.scenario import Scenario
from ncsm.sensors.camera import CameraModel, project
from ncsm.vision import render_frame

SCALE = 0.5  # of the camera's resolution
RED, GREEN, YELLOW = (220, 40, 40), (40, 200, 40), (230, 200, 40)


def camera_frames(sc: Scenario, pose_W: ArrayLike, theta3: float, achieved_goal: ArrayLike, desired_goal: ArrayLike,
                  target_seen: ArrayLike, label: str) -> NDArray[np.uint8]:
    """(H/2, ΣW/2, 3) uint8 RGB: each camera's frame at the cart pose (x, y, φ in W) and arm angle θ3 (rad), the
    goals (2J,) px drawn (the desired one only in the cameras where ``target_seen``), ``label`` in the first."""
    arm = sc.arm
    cues_K = arm_points(theta3, np.array(arm.pivot), np.array(arm.cues))
    B_K = world_to_cart(pose_W, sc.target.B)
    normal_K = world_to_cart(np.array([0.0, 0.0, pose_W[2]]), np.array(sc.target.normal, dtype=float))
    link_K = np.stack([np.array(arm.pivot, dtype=float), tip_point(theta3, np.array(arm.pivot), arm.length)])
    achieved = np.asarray(achieved_goal, dtype=float).reshape(-1, 2)
    desired = np.asarray(desired_goal, dtype=float).reshape(-1, 2)
    pictures = []
    for j, config in enumerate(sc.cameras):
        cam = CameraModel.from_config(config)
        grey = render_frame(cam, cues_K, sc.vision.cue_radius, B_K, normal_K, sc.vision.target_radius, 0.0, 0.0,
                            np.random.default_rng(0))  # noise-free: the generator is not drawn from
        W, H = cam.resolution
        rgb = cv2.cvtColor(cv2.resize(grey, (round(W * SCALE), round(H * SCALE)), interpolation=cv2.INTER_AREA),
                           cv2.COLOR_GRAY2RGB)
        link = project(cam, link_K)[0]
        if np.all(np.isfinite(link)):  # both ends in front of the camera (OpenCV clips the line to the frame)
            cv2.line(rgb, *(_pixel(p) for p in link), YELLOW, 1, cv2.LINE_AA)
        if target_seen[j]:
            cv2.circle(rgb, _pixel(desired[j]), 8, RED, 1, cv2.LINE_AA)
        cv2.drawMarker(rgb, _pixel(achieved[j]), GREEN, cv2.MARKER_CROSS, 12, 1, cv2.LINE_AA)
        cv2.putText(rgb, config.name + ("   " + label if j == 0 else ""), (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (255, 255, 255), 1, cv2.LINE_AA)
        pictures.append(rgb)
    return np.hstack(pictures)


def _pixel(uv_px: np.ndarray) -> tuple[int, int]:
    """A full-resolution image point (pixel-centre coordinates) as the nearest pixel of the scaled frame."""
    return round(float(uv_px[0] + 0.5) * SCALE - 0.5), round(float(uv_px[1] + 0.5) * SCALE - 0.5)
