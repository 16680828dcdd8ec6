"""Wheel-rate and joint loops, the arm, and the energy ledger of the BuiltinPlant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ncsm.plant.arm import STANDARD_GRAVITY
from ncsm.plant.builtin import BuiltinPlant
from ncsm.plant.drives import saturated_pid
from ncsm.scenario import Arm, Motors, Platform

P, M, A = Platform(), Motors(), Arm()
DT = 1e-3


def make(theta3_0: float = 0.0, motors: Motors = M) -> BuiltinPlant:
    return BuiltinPlant(P, motors, A, DT, (0.0, 0.0, 0.0), theta3_0)


def wheel_step(target: float, duration: float = 1.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both wheels commanded from rest to ``target`` rad/s: times (s), left wheel rates, left voltages."""
    plant = make()
    n = round(duration / DT)
    w, V = np.empty(n), np.empty(n)
    for k in range(n):
        plant.step(np.array([target, target]), 0.0, 0.0)
        w[k], V[k] = plant.wheel_rates[0], plant.voltages[0]
    return (np.arange(n) + 1) * DT, w, V


def settling_time(t: np.ndarray, y: np.ndarray, target: float, band: float) -> float:
    """First time after which |y − target| stays within band·|target|."""
    outside = np.nonzero(np.abs(y - target) > band * abs(target))[0]
    return float(t[outside[-1] + 1]) if outside.size else float(t[0])


@pytest.mark.parametrize("target", [10.0, 20.0])
def test_wheel_rate_step_settles_within_2_percent_in_0_25_s_inside_the_voltage_limit(target):
    t, w, V = wheel_step(target)
    assert settling_time(t, w, target, 0.02) < 0.25
    assert w.max() < 1.05 * target  # overshoot below 5 %
    assert np.max(np.abs(V)) <= M.voltage_limit
    if target == 20.0:  # this step needs more than the supply: it saturates, and anti-windup keeps it tame
        assert np.max(np.abs(V)) == M.voltage_limit
        assert w.max() < 1.01 * target


def test_anti_windup_freezes_the_integral_only_when_pushing_into_saturation():
    u, i = saturated_pid(10.0, 0.0, 0.0, kp=5.0, ki=1.0, kd=0.0, period=1e-3, limit=24.0)
    assert (u, i) == (24.0, 0.0)  # saturated, error pushes further: integral frozen
    u, i = saturated_pid(-1.0, 0.0, 30.0, kp=5.0, ki=1.0, kd=0.0, period=1e-3, limit=24.0)
    assert u == 24.0 and i == pytest.approx(30.0 - 1e-3)  # saturated, error pulls back: integrate
    u, i = saturated_pid(1.0, 2.0, 3.0, kp=5.0, ki=1.0, kd=0.5, period=1e-3, limit=24.0)
    assert u == pytest.approx(5.0 + 1.0 + 3.0) and i == pytest.approx(3.001)


def test_voltage_is_held_between_servo_instants():
    motors = Motors(servo_rate_hz=250.0)  # 4 ms period, 4 physics steps
    plant = make(motors=motors)
    V = []
    for _ in range(12):
        plant.step(np.array([5.0, 5.0]), 0.0, 0.0)
        V.append(plant.voltages[0])
    V = np.array(V).reshape(3, 4)
    assert np.all(V == V[:, :1]) and len(set(V[:, 0])) == 3


def test_energy_balance_over_a_wheel_spin_up_within_1e_minus_9():
    """Electrical work = kinetic + magnetic + Joule + friction, the arm resting at θ3 = 0 (required: 1 %)."""
    plant = make()
    for k in range(1500):
        plant.step(np.array([10.0, 14.0]) if k < 1000 else np.array([-6.0, 6.0]), 0.0, 0.0)
    e = plant.energy
    assert e.kinetic > 1.0 and e.resistive_loss > 1.0 and e.friction_loss > 0.1 and e.magnetic > 0.0
    assert abs(e.balance_error) < 1e-9 * e.electrical_work


def test_energy_balance_with_the_arm_lifting_within_1e_minus_6():
    """Adds the arm's potential energy; the only residual is the gravity ramp's O(dt²) error."""
    plant = make()
    for k in range(1500):
        t = min(k * DT, 1.0)  # θ3_r rises smoothly from 0 to 0.6 rad in 1 s, then holds
        plant.step(np.array([6.0, 6.0]), 0.3 * (1 - math.cos(math.pi * t)), 0.3 * math.pi * math.sin(math.pi * t))
    e = plant.energy
    assert e.potential == pytest.approx(A.mass * STANDARD_GRAVITY * A.length / 2 * math.sin(plant.theta3), rel=1e-12)
    assert e.potential > 1.0
    assert abs(e.balance_error) < 1e-6 * e.electrical_work


def test_arm_tracks_a_smooth_reference_within_4_mrad():
    """θ3_r = 0.3 + 0.4 sin(π t) rad (peak rate 1.26 rad/s) from rest, error after the first second."""
    plant = make(theta3_0=0.3)
    err = []
    for k in range(5000):
        t = k * DT
        plant.step(np.zeros(2), 0.3 + 0.4 * math.sin(math.pi * t), 0.4 * math.pi * math.cos(math.pi * t))
        if t >= 1.0:
            err.append(plant.theta3 - (0.3 + 0.4 * math.sin(math.pi * (t + DT))))
    assert np.max(np.abs(err)) < 4e-3
    assert np.max(np.abs(err)) > 1e-5  # a real loop, not a copy of the reference


def test_arm_holds_against_gravity_with_the_gravity_current():
    theta = math.radians(30.0)
    plant = make(theta3_0=theta)
    sag = 0.0
    for _ in range(2000):
        plant.step(np.zeros(2), theta, 0.0)
        sag = min(sag, plant.theta3 - theta)
    assert sag < -1e-6  # gravity does pull before the integral catches up
    assert abs(plant.theta3 - theta) < 1e-5
    i_hold = A.mass * STANDARD_GRAVITY * A.length / 2 * math.cos(theta) / (A.gear_ratio * M.torque_constant)
    assert plant.currents[2] == pytest.approx(i_hold, rel=1e-3)
    assert abs(plant.theta3_rate) < 1e-6


def test_arm_reference_beyond_the_limit_stops_at_the_limit():
    """Software limit on the reference, rigid stop in the mechanics: the arm ends on the limit, a static
    contact loses no energy, and the integral is not wound up to the stall current."""
    hi = math.radians(A.limits_deg[1])
    plant = make(theta3_0=0.0)
    top, loss_1s = -math.inf, 0.0
    for k in range(2000):
        plant.step(np.zeros(2), math.radians(70.0), 0.0)
        top = max(top, plant.theta3)
        if k == 999:
            loss_1s = plant.energy.stop_loss
    assert top <= hi
    # Exact, not a tolerance: the stop sets θ3 to the limit (a clamp) and the locked map's rate row is
    # structurally zero (discretize.exact_step), so no rounding reaches either.
    assert plant.theta3 == hi and plant.theta3_rate == 0.0  # overshoot carries it into the stop, and it stays
    e = plant.energy
    assert e.stop_loss > 0.0  # the impact
    assert e.stop_loss == loss_1s  # pressed into the stop, nothing more is lost there
    assert abs(e.balance_error) < 1e-6 * e.electrical_work
    assert abs(plant.currents[2]) < 0.5 * M.voltage_limit / M.resistance
