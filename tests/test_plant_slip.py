"""Wheel slip in the built-in plant (issue 13): traction-limited wheels and slip bursts (docs/dynamics.md §2.5).

Analytic cases (a cart pushed on a low-μ floor accelerates at exactly μg; on soft ground it slips at the
set ratio), passivity (the ground only takes energy), the two code paths agreeing (unlimited traction is
rolling), the energy ledger closing with the slip losses booked, dt-halving, the bursts' statistics and
seed, and one end-to-end run.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ncsm.kinematics import advance_pose
from ncsm.plant import make_plant
from ncsm.plant.arm import STANDARD_GRAVITY
from ncsm.plant.builtin import BuiltinPlant, Traction
from ncsm.record import result_record
from ncsm.scenario import Arm, Motors, PlantConfig, Platform, Scenario, ScenarioError, parse_scenario
from ncsm.sim import simulate

P, M, A = Platform(), Motors(), Arm()
ALWAYS = np.array([[0.0, 1e9]])
NEVER = np.zeros((0, 2))


def _drive(traction: Traction | None, cmd=(10.0, 10.0), seconds: float = 3.0, dt: float = 1e-3) -> BuiltinPlant:
    """The plant from rest under held wheel-rate set points (rad/s) for ``seconds``, the arm held level."""
    plant = BuiltinPlant(P, M, A, dt, (0.0, 0.0, 0.0), 0.0, traction)
    plant.advance(round(seconds / dt), np.array(cmd, dtype=float), 0.0, 0.0, 0.0)
    return plant


def test_unlimited_traction_is_rolling():
    """The traction model's nine-mode maps, with no limit and no bursts, reproduce the rolling plant (another
    state, other maps: equal to rounding, measured 1.4e-13 m over a 3 s curve)."""
    roll = _drive(None, cmd=(8.0, 12.0))
    grip = _drive(Traction(math.inf), cmd=(8.0, 12.0))
    np.testing.assert_allclose(grip.pose, roll.pose, atol=1e-10)
    np.testing.assert_allclose(grip.wheel_angles, roll.wheel_angles, atol=1e-10)
    assert abs(grip.energy.slip_loss) < 1e-9 and not grip.sliding.any()  # F·σ with σ = 0 to rounding
    assert grip.energy.kinetic == pytest.approx(roll.energy.kinetic, rel=1e-10)


def test_a_cart_pushed_on_a_slippery_floor_accelerates_at_mu_g():
    """Both wheels commanded hard on μ = 0.02: they break loose from the first step and the ground pushes the
    cart with 2·μ·(mg/2), so x = ½ μ g t² exactly, whatever the wheels do; they spin far ahead of the ground
    (the encoders overstate the travel 7.5×), and the ledger closes with the sliding friction booked."""
    mu, T = 0.02, 2.0
    plant = _drive(Traction(mu), cmd=(20.0, 20.0), seconds=T)
    assert plant.sliding.all()
    assert plant.pose[0] == pytest.approx(0.5 * mu * STANDARD_GRAVITY * T**2, rel=1e-9)
    assert abs(plant.pose[1]) < 1e-12 and abs(plant.pose[2]) < 1e-12  # symmetric: straight on
    assert P.wheel_radius * plant.wheel_angles.mean() > 5.0 * plant.pose[0]
    e = plant.energy
    assert e.slip_loss > 0.1 * e.electrical_work
    assert abs(e.balance_error) < 1e-9 * e.electrical_work


def _losses(traction: Traction, legs, dt: float = 1e-3) -> tuple[BuiltinPlant, np.ndarray]:
    """The plant driven through ``legs`` ((seconds, wheel-rate set points) in turn), and its slip loss (J)
    after every millisecond."""
    plant = BuiltinPlant(P, M, A, dt, (0.0, 0.0, 0.0), 0.0, traction)
    losses = []
    for seconds, cmd in legs:
        for _ in range(round(seconds / 1e-3)):
            plant.advance(round(1e-3 / dt), np.array(cmd, dtype=float), 0.0, 0.0, plant.t)
            losses.append(plant.energy.slip_loss)
    return plant, np.array(losses)


def test_on_soft_ground_the_wheels_slip_at_the_set_ratio_and_the_ground_only_takes_energy():
    """Soft ground everywhere (a burst that never ends), s = 0.1: driving against its drag, the ground
    travels (1 − s) of the rim's, exactly in steady state (measured 0.9000000000004); the ground's losses
    only grow, and the ledger closes."""
    soft = Traction(math.inf, 0.1, 0.5, (ALWAYS, ALWAYS))
    early, _ = _losses(soft, [(3.0, (10.0, 10.0))])
    late, losses = _losses(soft, [(4.0, (10.0, 10.0))])
    ratio = (late.pose[0] - early.pose[0]) / (P.wheel_radius * (late.wheel_angles - early.wheel_angles).mean())
    assert ratio == pytest.approx(0.9, abs=1e-9)
    assert np.all(np.diff(losses) >= -1e-12) and losses[-1] > 0.0
    e = late.energy
    assert abs(e.balance_error) < 1e-9 * e.electrical_work


def test_sliding_through_a_reversal_and_across_burst_edges_is_passive_and_converges_in_dt():
    """μ = 0.05: a hard curve, then the drive reverses (the slip passes through zero: a wheel grips again only
    within what friction transmits in a step); and bursts that start while a wheel slides and end while it
    creeps. The ground's losses never fall by more than rounding and a transition step's first-order slip
    (< 1e-6 J; measured 1.1e-7 J once), the ledger closes, and 1 → 0.25 ms moves the end pose by < 1e-5 m
    (measured 1e-8 m for the reversal, 2e-7 m across the burst edges)."""
    cases = [(Traction(0.05), [(1.0, (5.0, 25.0)), (0.5, (-20.0, 10.0))]),
             (Traction(0.05, 0.1, 0.5, (np.array([[0.3, 1.2]]), np.array([[0.6, 2.0]]))),
              [(1.0, (25.0, 25.0)), (1.5, (0.0, 0.0))])]
    for traction, legs in cases:
        ends = []
        for dt in (1e-3, 2.5e-4):
            plant, losses = _losses(traction, legs, dt)
            assert np.all(np.diff(losses) > -1e-6) and losses[-1] > 0.0
            e = plant.energy
            assert abs(e.balance_error) < 1e-9 * e.electrical_work
            ends.append(plant.pose)
        np.testing.assert_allclose(ends[0], ends[1], atol=1e-5)


def test_slip_bursts_take_their_share_of_the_time_from_the_seed():
    """Alternating exponential bursts and gaps: over 20 000 s a share p = 0.2 of the time (±0.02), bursts of
    mean 1 s (±0.1), sorted and disjoint, different on the two wheels, the same for the same seed."""
    cfg = PlantConfig(slip_burst_fraction=0.2, slip_burst_s=1.0)
    tr = Traction.from_config(cfg, 20_000.0, np.random.default_rng(5))
    for w in tr.bursts:
        d = w[:, 1] - w[:, 0]
        assert np.all(d > 0) and np.all(w[1:, 0] > w[:-1, 1])
        assert d.sum() / 20_000.0 == pytest.approx(0.2, abs=0.02)
        assert d.mean() == pytest.approx(1.0, abs=0.1)
    assert not np.array_equal(tr.bursts[0][:5], tr.bursts[1][:5])
    again = Traction.from_config(cfg, 20_000.0, np.random.default_rng(5))
    assert all(np.array_equal(a, b) for a, b in zip(tr.bursts, again.bursts, strict=True))
    assert Traction.from_config(PlantConfig(), 100.0, np.random.default_rng(5)) == Traction(math.inf)
    with pytest.raises(ValueError, match="mu must be > 0"):
        Traction(0.0)  # zero grip is not "no limit" (from_config maps slip_mu = 0 to inf)


def test_slip_is_the_builtin_plants_and_off_by_default():
    assert not Scenario().plant.slips
    assert isinstance(make_plant(Scenario(), 1e-3, (0.0, 0.0, 0.0), 0.0), BuiltinPlant)
    with pytest.raises(ScenarioError, match=r"^plant\.slip_mu: the built-in plant's traction model"):
        parse_scenario('[plant]\nengine = "mujoco"\nslip_mu = 0.6\n')


def test_the_method_engages_while_the_encoders_disagree_with_the_ground():
    """Default scenario on a floor of μ = 0.6 with slip bursts (20 % of the time on soft ground, 10 % slip):
    engaged inside Table 1 (measured 0.032 mm), while dead reckoning from the encoders with the true r and b
    ends 1.9 cm and 1.2° from the true pose (measured): the camera-space method never relied on odometry for
    the end."""
    sc = Scenario()
    sc = replace(sc, plant=replace(sc.plant, slip_mu=0.6, slip_burst_fraction=0.2, slip_burst_ratio=0.1))
    res = simulate(sc)
    rec = result_record(res)
    assert rec["status"] == "engaged"
    e = rec["error_mm"]
    assert abs(e["normal"]) < 2.0 and abs(e["tangent_h"]) < 0.5 and abs(e["tangent_v"]) < 0.5
    pose, previous = np.array(sc.start_pose, dtype=float), np.zeros(2)
    for sample in res.samples:
        pose = advance_pose(pose, sample.encoders.wheel_angles - previous, sc.platform.wheel_radius, sc.platform.track)
        previous = sample.encoders.wheel_angles
    assert np.hypot(*(pose[:2] - res.final.pose[:2])) > 0.01
