"""MujocoPlant's offscreen frames: orientation, where scene points land, the principal point and image axes.

Centroids are measured with NumPy (and scipy.ndimage.label to keep neighbouring
blobs apart), independently of ncsm.vision. Skipped only if MuJoCo cannot be imported.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest
from numpy.typing import ArrayLike
from scipy.ndimage import label

from ncsm.geometry import world_to_cart
from ncsm.kinematics import arm_points
from ncsm.plant import make_terrain
from ncsm.plant.mjcf import HIDDEN_GROUP, MARKER_RELIEF, scene_assets
from ncsm.plant.mujoco_plant import MujocoPlant  # sets MUJOCO_GL before MuJoCo is imported
from ncsm.scenario import Camera, Scenario
from ncsm.sensors.camera import CameraModel, project
from ncsm.vision import detect

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is not installed (pip install mujoco==4.0.1)")

SC = Scenario()
CUE_UNOCCLUDED = (0, 2)  # cue 1 sits below the rod (perpendicular −0.02 m): the rod hides part of it from above
BRIGHT = 200  # grey level: cues and the marker centre are 255, wall ≈ 158, rod ≈ 115, ground ≈ 77


def bright_centroid(grey: np.ndarray, around: ArrayLike, half: int = 12) -> np.ndarray:
    """(u, v) px of the bright blob nearest ``around``: the pixels above BRIGHT connected to each other in a window
    of (2 half + 1)² px about it, weighted by their excess over BRIGHT (so a neighbouring blob cannot pull it)."""
    u0, v0 = (round(float(c)) for c in around)
    patch = grey[v0 - half:v0 + half + 1, u0 - half:u0 + half + 1].astype(float)
    labels, n = label(patch > BRIGHT)
    if n == 0:
        return np.array([np.nan, np.nan])
    v, u = np.mgrid[v0 - half:v0 + half + 1, u0 - half:u0 + half + 1]
    d2 = np.where(labels > 0, (u - around[0]) ** 2 + (v - around[1]) ** 2, np.inf)
    nearest = labels.flat[np.argmin(d2)]
    w = np.where(labels == nearest, patch - BRIGHT, 0.0)
    return np.array([np.sum(w * u), np.sum(w * v)]) / w.sum()


@pytest.fixture(scope="module")
def plant() -> Iterator[MujocoPlant]:
    p = MujocoPlant(SC, 1e-3, SC.start_pose, math.radians(20.0))
    yield p
    p.close()


def test_frames_are_8_bit_in_the_camera_resolution_top_row_first(plant):
    rgb, grey = plant.render(0), plant.render_grey(0)
    W, H = SC.cameras[0].resolution
    assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8
    assert grey.shape == (H, W) and grey.dtype == np.uint8
    np.testing.assert_allclose(grey, rgb @ [0.299, 0.587, 0.114], atol=0.5 + 1e-4)  # BT.601 luma, rounded
    # The cameras look down at the wall 3.8 m ahead: wall above, ground below, not the other way round.
    assert grey[100].mean() > grey[H - 1].mean() + 50


@pytest.mark.parametrize("theta3_deg", [-15.0, 20.0, 45.0])
def test_cues_and_target_render_where_the_true_cameras_project_them(theta3_deg):
    th = math.radians(theta3_deg)
    plant = MujocoPlant(SC, 1e-3, SC.start_pose, th)  # rendered at t = 0: the state is exactly the start
    cues_K = arm_points(th, SC.arm.pivot, SC.arm.cues)
    B_K = world_to_cart(plant.pose, SC.target.B)
    for i, cam in enumerate(SC.cameras):
        grey = plant.render_grey(i)
        model = CameraModel.from_config(cam)
        uv, seen = project(model, cues_K)
        assert seen.all()
        for j in CUE_UNOCCLUDED:
            np.testing.assert_allclose(bright_centroid(grey, uv[j]), uv[j], atol=0.3)  # measured ≤ 0.19 px
        uv_B, _ = project(model, B_K)
        np.testing.assert_allclose(bright_centroid(grey, uv_B, half=5), uv_B, atol=1.0)  # 3 px marker; measured ≤ 0.36
        # Without the rod, the cue below it is whole again and lands where it should too.
        without = plant.render_grey(i, link=False)
        np.testing.assert_allclose(bright_centroid(without, uv[1]), uv[1], atol=0.3)
        if theta3_deg > 0.0:  # seen from the mast, the rod hides part of it (up to 2.7 px at 50°)
            assert np.linalg.norm(bright_centroid(grey, uv[1]) - uv[1]) > 0.5
    plant.close()


def aimed_cameras(target_K: np.ndarray, principal: tuple[float, float], turn_deg: float) -> tuple[Camera, ...]:
    """A camera aimed at ``target_K``, the same turned left by ``turn_deg``, and the same pitched down by it."""
    position = np.array([-0.35, 0.25, 0.90])
    d = target_K - position
    yaw, pitch = math.degrees(math.atan2(d[1], d[0])), math.degrees(math.atan2(-d[2], math.hypot(d[0], d[1])))
    base = Camera(position=tuple(position), look_at=None, principal_px=principal)
    return (replace(base, rotation_deg=(yaw, pitch, 0.0)), replace(base, rotation_deg=(yaw + turn_deg, pitch, 0.0)),
            replace(base, rotation_deg=(yaw, pitch + turn_deg, 0.0)))


def test_principal_point_and_image_axes():
    """On the optical axis → the principal point (off-centre here); turn left → moves right; pitch down → moves up.

    The expected positions come from the rotations alone, not from ``project``, which is checked after.
    """
    th = math.radians(20.0)
    tip_cue = arm_points(th, SC.arm.pivot, SC.arm.cues)[2]
    principal = (600.0, 520.25)
    cams = aimed_cameras(tip_cue, principal, 2.0)
    np.testing.assert_allclose(cams[0].R_KC[:, 2], (tip_cue - cams[0].position) / np.linalg.norm(tip_cue - cams[0].position),
                               atol=1e-12)
    plant = MujocoPlant(replace(SC, cameras=cams), 1e-3, SC.start_pose, th)
    try:
        on_axis = bright_centroid(plant.render_grey(0), np.array(principal))
        np.testing.assert_allclose(on_axis, principal, atol=0.3)
        shift = SC.cameras[0].focal_px * math.tan(math.radians(2.0))  # ≈ 34.9 px for a turn about the camera's own axis
        level = math.hypot(*cams[0].R_KC[:2, 2])  # cos(pitch): the turn is about the vertical, not the camera's y
        turned = bright_centroid(plant.render_grey(1), np.add(principal, (shift * level, 0.0)))
        assert turned[0] - principal[0] == pytest.approx(shift * level, abs=1.0) and abs(turned[1] - principal[1]) < 1.0
        pitched = bright_centroid(plant.render_grey(2), np.subtract(principal, (0.0, shift)))
        assert pitched[1] - principal[1] == pytest.approx(-shift, abs=0.5) and abs(pitched[0] - principal[0]) < 0.5
        for i, cam in enumerate(cams[1:], start=1):  # and exactly where the pinhole model says
            uv, _ = project(CameraModel.from_config(cam), tip_cue)
            np.testing.assert_allclose(bright_centroid(plant.render_grey(i), uv), uv, atol=0.3)
    finally:
        plant.close()


@pytest.mark.parametrize("scene", ["uniform", "realistic"])
def test_marker_centre_face_is_b_plane_and_what_is_drawn_steps_back(scene):
    """B's image is taken from the marker's white centre, so its face is B's plane (where the tip meets the
    contact wall); the ring and the drawn wall lie behind it in that order, each by MARKER_RELIEF or more (a
    marker standing 1 mm proud stopped the tip 1 mm short). Offsets along n of each geom's face toward the
    cameras, in m."""
    sc = replace(SC, vision=replace(SC.vision, scene=scene))
    plant = MujocoPlant(sc, 1e-3, sc.start_pose, 0.0)
    model = mujoco.MjModel.from_xml_string(plant.xml, scene_assets(sc))
    plant.close()
    n = np.asarray(sc.target.normal, dtype=float) / np.linalg.norm(sc.target.normal)
    B = np.asarray(sc.target.B, dtype=float)

    def face(name: str) -> float:
        g = model.geom(name)
        kind = model.geom_type[g.id]  # half thickness along n: a box's 3rd size, a cylinder's 2nd, a plane none
        thickness = {int(mujoco.mjtGeom.mjGEOM_BOX): model.geom_size[g.id][2],
                     int(mujoco.mjtGeom.mjGEOM_CYLINDER): model.geom_size[g.id][1]}.get(int(kind), 0.0)
        return float((model.geom_pos[g.id] - B) @ n + thickness)

    assert face("wall") == pytest.approx(0.0, abs=1e-12)
    assert face("marker_centre") == pytest.approx(0.0, abs=1e-12)
    assert face("marker_ring") == pytest.approx(-MARKER_RELIEF, abs=1e-12)
    drawn = face("wall_face") if scene == "realistic" else face("wall_look")
    assert drawn == pytest.approx(-2.0 * MARKER_RELIEF, abs=1e-12)
    assert model.geom_group[model.geom("wall").id] == HIDDEN_GROUP


@pytest.mark.parametrize("terrain_m", [0.0, 0.01])
def test_realistic_scene_renders_and_its_contact_wall_is_b_plane(terrain_m):
    """The realistic scene in MuJoCo (flat, and on a height field): the wall's face is textured (its grey varies
    far more than the uniform wall's), the detector finds B and the cues where the cameras project them, and
    the wall's contact box (not drawn) has its face through B as in the uniform scene."""
    sc = replace(SC, vision=replace(SC.vision, scene="realistic"), plant=replace(SC.plant, terrain_amplitude_m=terrain_m))
    th = math.radians(30.0)
    plant = MujocoPlant(sc, 1e-3, sc.start_pose, th, terrain=make_terrain(sc))
    flat = MujocoPlant(SC, 1e-3, SC.start_pose, th)
    cues_K = arm_points(th, sc.arm.pivot, sc.arm.cues)
    B_K = plant.to_body(sc.target.B, np.zeros(3))[0]
    model = mujoco.MjModel.from_xml_string(plant.xml, scene_assets(sc))
    wall = model.geom("wall")
    n = np.asarray(sc.target.normal, dtype=float) / np.linalg.norm(sc.target.normal)
    np.testing.assert_allclose(model.geom_pos[wall.id] + n * model.geom_size[wall.id][2], sc.target.B, atol=1e-12)
    assert model.geom_group[wall.id] == HIDDEN_GROUP  # not drawn: the textured plane just behind B's is
    for i, cam in enumerate(sc.cameras):
        grey, plain = plant.render_grey(i, link=False), flat.render_grey(i, link=False)
        cam_model = CameraModel.from_config(cam)
        uv_B = project(cam_model, B_K)[0]
        u, v = (round(float(c)) for c in uv_B)
        patch = (slice(v - 120, v - 40), slice(u - 200, u + 200))  # wall above B, clear of marker and cues
        assert grey[patch].std() > 3.0 * plain[patch].std() + 1.0
        d = detect(grey, len(cues_K), project(cam_model, cues_K)[0] + 0.5, uv_B + 1.0)
        np.testing.assert_allclose(d.target_uv, uv_B, atol=0.5)
        found = np.isfinite(d.cues_uv).all(axis=1)
        assert found[list(CUE_UNOCCLUDED)].all()
    plant.close()
    flat.close()
