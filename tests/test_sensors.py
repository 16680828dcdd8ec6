"""Cameras (pinhole + distortion), detection limits, noise, dropout, latency, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from ncsm.geometry import look_at_rotation, world_to_cart
from ncsm.scenario import Scenario, Vision
from ncsm.sensors.camera import CameraModel, back_project, project, to_camera_frame
from ncsm.sensors.vision import IdealImager, VisionSensor

CAM = CameraModel.from_config(Scenario().cameras[0])


def test_optical_axis_lands_on_principal_point():
    cam_cfg = Scenario().cameras[0]
    for s in (0.3, 1.0, 4.0):
        p = np.array(cam_cfg.position) + s * (np.array(cam_cfg.look_at) - np.array(cam_cfg.position))
        uv, vis = project(CAM, p)
        assert vis
        np.testing.assert_allclose(uv, CAM.principal_px, atol=1e-9)


def test_pinhole_matches_paper_equation():
    """u − cu = f X/Z, v − cv = f Y/Z (paper eq. 1–2) in the camera frame."""
    p = np.array([1.2, -0.1, 0.4])
    X, Y, Z = to_camera_frame(CAM, p)
    uv, _ = project(CAM, p)
    np.testing.assert_allclose(uv - CAM.principal_px, CAM.focal_px * np.array([X / Z, Y / Z]), rtol=1e-12)


def test_image_axes_right_and_down():
    """A camera looking along +x_K: a point to the cart's left is left in the image, a higher one is up."""
    cam = CameraModel(look_at_rotation([0, 0, 1], [5, 0, 1]), np.array([0, 0, 1.0]), 1000.0, np.array([640, 480.0]), (1280, 960))
    uv_left, _ = project(cam, [5, 0.5, 1])
    uv_up, _ = project(cam, [5, 0, 1.5])
    assert uv_left[0] < 640 and uv_up[1] < 480


def test_behind_and_outside_not_detected():
    _, vis = project(CAM, np.array([[-3.0, 0.25, 0.9], [1.6, 40.0, 0.4], [1.6, 0.0, 0.4]]))
    assert list(vis) == [False, False, True]


@settings(max_examples=60, deadline=None)
@example(u=0.0, v=0.0, depth=1.0, k1=-0.1953125, k2=-0.03125)  # beyond the fold (found by hypothesis)
@given(
    u=st.floats(0, 1279), v=st.floats(0, 959), depth=st.floats(0.2, 20.0),
    k1=st.floats(-0.2, 0.2), k2=st.floats(-0.05, 0.05),
)
def test_project_back_project_round_trip(u, v, depth, k1, k2):
    """Every pixel a ray images round-trips; a pixel beyond the fold of a strong barrel distortion (no ray
    images it: e.g. the corner for k1 = −0.195, k2 = −0.031) back-projects to NaN, never to a wrong ray."""
    cam = CameraModel(CAM.R_KC, CAM.p_KO, CAM.focal_px, CAM.principal_px, CAM.resolution, (k1, k2))
    p = back_project(cam, np.array([u, v]), depth)
    rho = np.linspace(0.0, 3.0, 300_001)
    d = rho * (1.0 + k1 * rho**2 + k2 * rho**4)
    rising = np.diff(d) > 0
    d_max = d[: np.argmin(rising)].max() if not rising.all() else np.inf  # the fold: d's first maximum
    rho_d = float(np.hypot(u - CAM.principal_px[0], v - CAM.principal_px[1]) / CAM.focal_px)
    if np.isnan(p).any():
        assert rho_d > d_max * (1.0 - 1e-3)
        return
    assert rho_d < d_max * (1.0 + 1e-3)
    assert to_camera_frame(cam, p)[2] == pytest.approx(depth, rel=1e-12)
    uv, _ = project(cam, p)
    np.testing.assert_allclose(uv, [u, v], atol=1e-6)


def _sensor(seed: int, vision: Vision, dt: float = 0.001) -> VisionSensor:
    sc = Scenario()
    imager = IdealImager(sc.cameras, vision, np.random.default_rng(seed))
    return VisionSensor(imager, sc.arm, vision, sc.target, dt)


def _drive(sensor: VisionSensor, n_steps: int):
    sc = Scenario()
    pose = sc.start_pose
    got = []
    for step in range(n_steps):
        if step == sensor.next_capture_step:
            sensor.capture(step, pose, np.array([step * 0.01, step * 0.02]), 0.2)
        for s in sensor.deliver(step):
            got.append((step, s))
    return got


def test_latency_delivers_exactly_latency_after_capture_and_frames_at_rate():
    dt = 0.001
    got = _drive(_sensor(0, Vision(rate_hz=30.0, latency_s=0.1), dt), 2000)
    assert len(got) > 50
    for step, s in got:
        assert step * dt == pytest.approx(s.t_taken + 0.1, abs=1e-12)
        assert s.t_delivered == pytest.approx(s.t_taken + 0.1, abs=1e-12)
        assert s.encoders.t == s.t_taken  # one reading of the clock, stored twice: exact
        # encoders taken at the same instant as the image
        assert s.encoders.wheel_angles[0] == pytest.approx(round(s.t_taken / dt) * 0.01)
    taken = np.array([s.t_taken for _, s in got])
    # frames at the first physics step at or after k/30 s
    np.testing.assert_allclose(taken, np.ceil(np.arange(len(taken)) / 30.0 / dt - 1e-9) * dt, atol=1e-12)


def test_same_seed_identical_samples_different_seed_differs():
    v = Vision(noise_px=0.5, dropout=0.2)
    a, b, c = (_drive(_sensor(s, v), 500) for s in (7, 7, 8))
    for (_, x), (_, y) in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.cues_uv, y.cues_uv)
        np.testing.assert_array_equal(x.target_uv, y.target_uv)
    assert not np.array_equal(np.nan_to_num(a[0][1].cues_uv), np.nan_to_num(c[0][1].cues_uv))


def test_noise_statistics_and_dropout_rate():
    sc = Scenario()
    sigma, drop = 0.3, 0.25
    noisy = _drive(_sensor(1, Vision(noise_px=sigma, dropout=drop)), 20000)
    exact = _drive(_sensor(1, Vision(noise_px=0.0, dropout=0.0)), 20000)
    d = np.concatenate([(x.cues_uv - y.cues_uv).reshape(-1, 2) for (_, x), (_, y) in zip(noisy, exact, strict=True)])
    missing = np.isnan(d[:, 0])
    assert missing.mean() == pytest.approx(drop, abs=0.03)
    assert np.std(d[~missing]) == pytest.approx(sigma, rel=0.05)
    assert abs(np.mean(d[~missing])) < 0.02
    # The target B seen from the start pose is where the exact projection puts it.
    B_K = world_to_cart(sc.start_pose, sc.target.B)
    uv, vis = project(CameraModel.from_config(sc.cameras[0]), B_K)
    assert vis
    np.testing.assert_allclose(exact[0][1].target_uv[0], uv, atol=1e-12)
