"""Scenes and exact oracles shared by the tests of ncsm.vision (imported by the other test_vision_* modules).

Scenes: the default scenario's true cameras, the arm's cues at random joint
angles, the target on the default wall seen from random default-sweep starts.
Oracles (independent of the renderer): the exact image centre of a sphere (the
ellipse cut by its silhouette cone) and the area centroid of the exact image
of a planar circle (a finely sampled projected polygon).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ncsm.geometry import rot_z, world_to_cart
from ncsm.kinematics import arm_points
from ncsm.scenario import Scenario, Start
from ncsm.sensors.camera import CameraModel, project, to_camera_frame

SC = Scenario()
V = SC.vision
CAMS = tuple(CameraModel.from_config(c) for c in SC.cameras)
LIMITS = np.radians(SC.arm.limits_deg)


def cues_at(theta3: float) -> np.ndarray:
    """True cue centres (3, 3) in K at joint angle θ3 (rad)."""
    return arm_points(theta3, SC.arm.pivot, SC.arm.cues)


def random_target(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """B and the wall normal in K for a random start of the default sweep ranges."""
    sc, pose = random_start(rng)
    return world_to_cart(pose, sc.target.B), rot_z(-pose[2]) @ np.array(sc.target.normal, dtype=float)


def random_start(rng: np.random.Generator) -> tuple[Scenario, np.ndarray]:
    """A default scenario with a start drawn from the default sweep ranges, and its start pose (x, y, φ) in W."""
    height = rng.uniform(0.25, 0.60)
    bearing, distance, heading = rng.uniform(-30.0, 30.0), rng.uniform(2.0, 5.0), rng.uniform(-15.0, 15.0)
    sc = replace(SC, start=Start(distance=distance, bearing_deg=bearing, heading_deg=heading),
                 target=replace(SC.target, height=height))
    return sc, sc.start_pose


def sphere_image_centre(cam: CameraModel, center_K: np.ndarray, radius: float) -> np.ndarray:
    """Exact centre (= area centroid) of a sphere's image, px: ½(tan(θ+β) + tan(θ−β)) radially (no distortion)."""
    c = to_camera_frame(cam, center_K)
    beta = np.arcsin(radius / np.linalg.norm(c))
    m = c[:2] / c[2]
    rho = np.linalg.norm(m)
    theta = np.arctan(rho)
    m_e = m / rho * 0.5 * (np.tan(theta + beta) + np.tan(theta - beta))
    return cam.principal_px + cam.focal_px * m_e


def circle_image_centroid(cam: CameraModel, center_K: np.ndarray, normal_K: np.ndarray, radius: float) -> np.ndarray:
    """Area centroid (px) of the image of a planar circle: its projection as a 20 000-gon."""
    n = normal_K / np.linalg.norm(normal_K)
    t1 = np.cross(n, [0.0, 0.0, 1.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    a = np.linspace(0.0, 2.0 * np.pi, 20000, endpoint=False)
    uv, _ = project(cam, center_K + radius * (np.cos(a)[:, None] * t1 + np.sin(a)[:, None] * t2))
    x, y = uv[:, 0], uv[:, 1]
    x2, y2 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y2 - x2 * y
    return np.array([((x + x2) * cross).sum(), ((y + y2) * cross).sum()]) / (3.0 * cross.sum())


def test_sphere_oracle_matches_projected_tangent_circle():
    """The closed-form ellipse centre equals the centroid of the projected silhouette (the tangent circle)."""
    rng = np.random.default_rng(0)
    for cam in CAMS:
        for theta3 in rng.uniform(*LIMITS, size=5):
            for p in cues_at(theta3):
                c = p - cam.p_KO
                D = np.linalg.norm(c)
                R = V.cue_radius
                # Silhouette: the circle of tangency, centre p − c·R²/D², radius R·√(D² − R²)/D, normal c.
                centre = p - c * (R / D) ** 2
                got = circle_image_centroid(cam, centre, c, R * np.sqrt(D * D - R * R) / D)
                np.testing.assert_allclose(sphere_image_centre(cam, p, R), got, atol=1e-6)


def test_default_scenes_are_in_view():
    rng = np.random.default_rng(1)
    for _ in range(20):
        B_K, _ = random_target(rng)
        P = cues_at(rng.uniform(*LIMITS))
        for cam in CAMS:
            assert project(cam, B_K)[1] and project(cam, P)[1].all()
