"""Targeting with estimated models: the tip's trace, the distance δ to it (paper Fig. 2), solve_joint, locate."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncsm.csm import (
    Flatten,
    distance_to_trace,
    estimate,
    initial_from_camera,
    jacobian_P,
    locate,
    project,
    solve_joint,
    trace,
    weights_by_proximity,
)
from ncsm.errors import EstimationError
from ncsm.kinematics import arm_points, tip_point
from ncsm.scenario import Scenario
from ncsm.sensors.camera import CameraModel
from ncsm.sensors.camera import project as pinhole

SC = Scenario()
ARM = SC.arm
LIMITS = np.radians(ARM.limits_deg)
THETA_T = math.asin((0.42 - ARM.pivot[2]) / ARM.length)
CAMS = [CameraModel.from_config(c) for c in SC.cameras]
CS = np.array([initial_from_camera(c.R_KC, c.p_KO, c.focal_px, 1.2) for c in CAMS])
C = CS[0]


def f_tip(theta3):
    return tip_point(theta3, ARM.pivot, ARM.length)


def tangent(C, theta3):
    """Analytic d h*/dθ3 of the tip: A(C) · L(−sin θ3, 0, cos θ3)."""
    return jacobian_P(C, f_tip(theta3)) @ (ARM.length * np.array([-math.sin(theta3), 0.0, math.cos(theta3)]))


def image(cam, P):
    return pinhole(cam, P)[0] - cam.principal_px


def test_trace_samples_the_joint_range():
    theta, xy = trace(C, ARM.pivot, ARM.length, LIMITS, num=50)
    assert theta.shape == (50,) and xy.shape == (50, 2)
    assert theta[0] == LIMITS[0] and theta[-1] == LIMITS[1]
    np.testing.assert_allclose(xy, project(C, f_tip(theta)), atol=1e-12)
    assert xy[-1, 1] < xy[0, 1]  # raising the arm moves the tip up the image (v decreases)
    with pytest.raises(ValueError):
        trace(C, ARM.pivot, ARM.length, LIMITS[::-1])


@settings(max_examples=30, deadline=None)
@given(st.floats(float(LIMITS[0]) + 1e-3, float(LIMITS[1]) - 1e-3), st.floats(-25.0, 25.0))
def test_distance_to_a_point_at_a_known_normal_offset(theta0, offset):
    t = tangent(C, theta0)
    normal = np.array([-t[1], t[0]]) / np.linalg.norm(t)  # t × normal = +1: the right-hand side in the image
    x = project(C, f_tip(theta0)) + offset * normal
    delta, theta = distance_to_trace(C, ARM.pivot, ARM.length, LIMITS, x)
    assert delta == pytest.approx(offset, abs=1e-7)
    assert theta == pytest.approx(theta0, abs=1e-9 + 1e-12 * abs(offset))
    on, theta_on = distance_to_trace(C, ARM.pivot, ARM.length, LIMITS, project(C, f_tip(theta0)))
    assert abs(on) < 1e-9 and theta_on == pytest.approx(theta0, abs=1e-10)


def test_sign_convention_right_of_the_upward_trace_is_positive():
    x = project(C, f_tip(THETA_T))
    du = np.array([5.0, 0.0])  # larger u: to the right in the displayed image
    right, _ = distance_to_trace(C, ARM.pivot, ARM.length, LIMITS, x + du)
    left, _ = distance_to_trace(C, ARM.pivot, ARM.length, LIMITS, x - du)
    assert right > 0 > left
    assert right == pytest.approx(-left, rel=1e-3)


def test_beyond_the_limits_the_distance_is_to_the_end_point():
    for end, outward in ((LIMITS[1], 1.0), (LIMITS[0], -1.0)):
        t = tangent(C, end)
        x = project(C, f_tip(end)) + outward * 10.0 * t / np.linalg.norm(t) + np.array([0.3, -0.2])
        delta, theta = distance_to_trace(C, ARM.pivot, ARM.length, LIMITS, x)
        assert theta == end
        assert abs(delta) == pytest.approx(np.linalg.norm(x - project(C, f_tip(end))), abs=1e-9)


def test_distance_matches_brute_force_and_broadcasts():
    rng = np.random.default_rng(0)
    lo = project(C, f_tip(np.linspace(*LIMITS, 100))).min(axis=0) - 150.0
    hi = project(C, f_tip(np.linspace(*LIMITS, 100))).max(axis=0) + 150.0
    x = rng.uniform(lo, hi, (4, 5, 2))
    delta, theta = distance_to_trace(C, ARM.pivot, ARM.length, LIMITS, x)
    assert delta.shape == theta.shape == (4, 5)
    fine = np.linspace(*LIMITS, 400_001)
    h = project(C, f_tip(fine))
    for idx in np.ndindex(4, 5):
        d = np.linalg.norm(h - x[idx], axis=1)
        assert abs(delta[idx]) <= d.min() + 1e-9
        assert abs(delta[idx]) == pytest.approx(d.min(), abs=1e-6)
        assert np.all(theta[idx] >= LIMITS[0]) and np.all(theta[idx] <= LIMITS[1])


def test_solve_joint_round_trip_and_least_squares():
    theta0 = 0.31
    targets = project(CS, f_tip(theta0)[None, :])  # (J, 2): the tip's images at θ0 in both cameras
    assert solve_joint(CS, ARM.pivot, ARM.length, LIMITS, targets) == pytest.approx(theta0, abs=1e-11)
    rng = np.random.default_rng(2)
    noisy = targets + rng.normal(0.0, 2.0, (6, 2, 2))  # inconsistent targets: least squares over cameras
    theta = solve_joint(CS, ARM.pivot, ARM.length, LIMITS, noisy)
    assert theta.shape == (6,)
    fine = np.linspace(*LIMITS, 200_001)
    h = project(CS[:, None, :], f_tip(fine)[None])  # (J, M, 2)
    for k in range(6):
        phi = np.sum((h - noisy[k][:, None, :]) ** 2, axis=(0, 2))
        assert theta[k] == pytest.approx(fine[np.argmin(phi)], abs=2e-5)
        phi_theta = np.sum((project(CS, f_tip(theta[k])[None, :]) - noisy[k]) ** 2)
        assert phi_theta <= phi.min() + 1e-9
    beyond = project(CS, f_tip(LIMITS[1] + 0.2)[None, :])
    assert solve_joint(CS, ARM.pivot, ARM.length, LIMITS, beyond) == LIMITS[1]


def test_locate_round_trip_and_degenerate_cameras():
    rng = np.random.default_rng(3)
    P = rng.uniform([0.5, -0.5, 0.0], [4.0, 0.5, 1.0], (7, 3))
    x = project(CS[:, None, :], P[None]).transpose(1, 0, 2)  # (7, J, 2)
    np.testing.assert_allclose(locate(CS, x), P, atol=1e-9)
    with pytest.raises(EstimationError):
        locate(CS[:1], x[:, :1])
    with pytest.raises(EstimationError):
        locate(np.stack([CS[0], CS[0]]), x[:, [0, 0]])


def test_flattened_models_locate_the_target_and_solve_the_terminal_joint():
    """End to end on true pinhole images: models flattened toward a point are exact there in both cameras."""
    B = np.array([3.5, 0.3, 0.42])
    theta = np.linspace(*LIMITS, 36)
    P = arm_points(theta, ARM.pivot, ARM.cues).reshape(-1, 3)
    w = weights_by_proximity(np.repeat(theta, 3), THETA_T, math.radians(10.0))

    def fits(reference):
        flats = [None if reference is None else Flatten(cam.focal_px, reference) for cam in CAMS]
        return np.array([estimate(P, image(cam, P), w, initial=C0, flatten=fl).C
                         for cam, C0, fl in zip(CAMS, CS, flats, strict=True)])

    x_B = np.array([image(cam, B) for cam in CAMS])
    assert np.linalg.norm(locate(fits(B), x_B) - B) < 1e-7
    assert np.linalg.norm(locate(fits(None), x_B) - B) > 0.05  # unflattened: centimetres off at 3 m
    tip = f_tip(THETA_T)
    x_tip = np.array([image(cam, tip) for cam in CAMS])
    assert solve_joint(fits(tip), ARM.pivot, ARM.length, LIMITS, x_tip) == pytest.approx(THETA_T, abs=1e-10)
    delta, theta_closest = distance_to_trace(fits(tip)[0], ARM.pivot, ARM.length, LIMITS, x_tip[0])
    assert abs(delta) < 1e-8 and theta_closest == pytest.approx(THETA_T, abs=1e-10)
