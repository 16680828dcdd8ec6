"""Cart motion of the BuiltinPlant: lines, turns in place, circles, step-size convergence, contract."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from ncsm.kinematics import advance_pose, pose_derivative, turning_radius
from ncsm.plant.builtin import BuiltinPlant
from ncsm.plant.interface import Plant
from ncsm.scenario import Arm, Motors, Platform

P, M, A = Platform(), Motors(), Arm()
r, b = P.wheel_radius, P.track


def make(dt: float = 1e-3, pose0=(0.0, 0.0, 0.0), theta3_0: float = 0.0) -> BuiltinPlant:
    return BuiltinPlant(P, M, A, dt, pose0, theta3_0)


def hold_arm(t: float) -> tuple[float, float]:
    return 0.0, 0.0


def swing_arm(t: float) -> tuple[float, float]:
    return 0.2 + 0.4 * math.sin(math.pi * t), 0.4 * math.pi * math.cos(math.pi * t)


def drive(plant: BuiltinPlant, cmd: Callable[[float], tuple[float, float]], duration: float,
          every: int = 0, arm: Callable[[float], tuple[float, float]] = hold_arm) -> np.ndarray:
    """Step for ``duration`` s with wheel-rate commands cmd(t) and arm reference arm(t) (θ3_r, θ̇3_r),
    both held over 10 ms (a 100 Hz controller); returns the poses every ``every`` steps (empty if 0)."""
    n = round(duration / plant.dt)
    poses = []
    for k in range(n):
        tc = math.floor(k * plant.dt * 100.0 + 1e-9) / 100.0
        plant.step(np.array(cmd(tc)), *arm(tc))
        if every and (k + 1) % every == 0:
            poses.append(plant.pose)
    return np.array(poses)


def test_kinematics_equal_constant_rates_drive_a_straight_line_of_length_r_dtheta():
    pose = np.array([1.0, -2.0, 0.7])
    for _ in range(1000):
        pose = advance_pose(pose, [0.01, 0.01], r, b)
    np.testing.assert_allclose(pose[:2], [1.0 + 10 * r * math.cos(0.7), -2.0 + 10 * r * math.sin(0.7)], atol=1e-12)
    assert pose[2] == pytest.approx(0.7, abs=1e-15)


def test_dynamics_equal_rates_drive_straight_and_distance_is_r_dtheta():
    plant = make(pose0=(0.5, 0.2, 0.4))
    drive(plant, lambda t: (8.0, 8.0), 2.0)
    np.testing.assert_allclose(plant.wheel_rates, [8.0, 8.0], rtol=1e-3)  # spun up and settled
    th = plant.wheel_angles
    assert th[0] == pytest.approx(th[1], abs=1e-12)  # identical wheels, identical commands
    x, y, phi = plant.pose
    dist = math.hypot(x - 0.5, y - 0.2)
    assert dist == pytest.approx(r * th[0], rel=1e-12)
    assert math.atan2(y - 0.2, x - 0.5) == pytest.approx(0.4, abs=1e-12)
    assert phi == pytest.approx(0.4, abs=1e-12)
    # and the spin-up lag: the distance is short of r·8·2 s by about the loop's lag
    assert 0.9 * r * 16.0 < dist < r * 16.0


def test_opposite_rates_turn_in_place_about_the_axle_midpoint():
    plant = make(pose0=(2.0, 1.0, 0.1))
    drive(plant, lambda t: (-3.0, 3.0), 3.0)
    x, y, phi = plant.pose
    assert math.hypot(x - 2.0, y - 1.0) < 1e-12
    th = plant.wheel_angles
    assert phi - 0.1 == pytest.approx(-(r / b) * (th[0] - th[1]), rel=1e-12)
    omega = -(r / b) * (plant.wheel_rates[0] - plant.wheel_rates[1])
    assert omega == pytest.approx(-(r / b) * (-6.0), rel=1e-3)  # the commanded yaw rate, left turn


def test_constant_rate_ratio_drives_a_circle_of_the_kinematic_radius():
    cmd = (4.0, 7.0)
    plant = make()
    drive(plant, lambda t: cmd, 1.0)  # spin-up transient
    pts = drive(plant, lambda t: cmd, 6.0, every=50)[:, :2]
    # algebraic circle fit x² + y² + D x + E y + F = 0
    G = np.column_stack([pts, np.ones(len(pts))])
    D, E, F = np.linalg.lstsq(G, -np.sum(pts**2, axis=1), rcond=None)[0]
    radius = math.sqrt(D**2 / 4 + E**2 / 4 - F)
    R_pred = float(turning_radius(np.array(cmd), r, b))
    assert radius == pytest.approx(R_pred, rel=1e-4)
    assert np.max(np.abs(np.hypot(pts[:, 0] + D / 2, pts[:, 1] + E / 2) - radius)) < 1e-5
    assert R_pred > 0 and -E / 2 > 0  # a left turn: centre on the +y side of the start heading


def manoeuvre(t: float) -> tuple[float, float]:
    """Spin-up, an arc, a turn in place, a hard reversal: rate changes every segment."""
    if t < 1.0:
        return (6.0, 6.0)
    if t < 2.5:
        return (3.0, 9.0)
    if t < 3.5:
        return (-4.0, 4.0)
    return (12.0, -2.0) if t < 4.2 else (-10.0, -9.0)


def test_halving_dt_changes_the_pose_after_a_5s_manoeuvre_by_less_than_a_micrometre_and_the_arm_barely():
    coarse, fine = make(1e-3, (1.0, 2.0, 0.3)), make(5e-4, (1.0, 2.0, 0.3))
    drive(coarse, manoeuvre, 5.0, arm=swing_arm)
    drive(fine, manoeuvre, 5.0, arm=swing_arm)
    assert coarse.t == pytest.approx(fine.t)
    p1, p2 = coarse.pose, fine.pose
    assert math.hypot(*(p1[:2] - p2[:2])) < 1e-6
    assert abs(p1[2] - p2[2]) < 1e-9
    # the arm under gravity: 1.6e-10 rad with the gravity ramp, 2.7e-9 rad if gravity were held per step
    assert abs(coarse.theta3 - fine.theta3) < 1e-9
    assert math.hypot(p1[0] - 1.0, p1[1] - 2.0) > 0.5  # it did go somewhere


def test_plant_satisfies_the_protocol_and_returns_copies():
    plant = make()
    assert isinstance(plant, Plant)
    drive(plant, lambda t: (2.0, 3.0), 0.1)
    for name in ("pose", "wheel_angles", "wheel_rates", "currents", "voltages"):
        a = getattr(plant, name)
        a[...] = 1e6
        assert not np.any(getattr(plant, name) == 1e6), name


def test_same_commands_same_rollout_and_reading_does_not_perturb():
    quiet, watched = make(), make()
    drive(quiet, manoeuvre, 2.0)
    drive(watched, manoeuvre, 2.0, every=7)  # pose read every 7 steps
    np.testing.assert_array_equal(quiet.wheel_rates, watched.wheel_rates)
    np.testing.assert_array_equal(quiet.currents, watched.currents)
    np.testing.assert_allclose(quiet.pose, watched.pose, rtol=0, atol=1e-12)
    np.testing.assert_allclose(quiet.wheel_angles, watched.wheel_angles, rtol=1e-14)


def test_bad_step_size_and_start_angle_are_rejected():
    with pytest.raises(ValueError, match="servo period"):
        BuiltinPlant(P, M, A, 3e-4, (0, 0, 0), 0.0)
    with pytest.raises(ValueError, match="joint limits"):
        BuiltinPlant(P, M, A, 1e-3, (0, 0, 0), math.radians(80.0))


def test_paper_kinematics_is_the_derivative_of_the_exact_arc_step():
    """pose_derivative (the paper's nonholonomic constraints) equals the rate of advance_pose for a small step."""
    r, b, h = 0.075, 0.40, 1e-6
    for pose, rates in (([0.3, -1.0, 0.7], [2.0, 3.0]), ([0.0, 0.0, -2.0], [-1.0, 4.0]), ([1.0, 2.0, 0.0], [3.0, 3.0])):
        fd = (advance_pose(np.array(pose), h * np.array(rates), r, b) - np.array(pose)) / h
        np.testing.assert_allclose(fd, pose_derivative(np.array(pose), np.array(rates), r, b), rtol=1e-5, atol=1e-9)
