"""Uneven ground in the built-in plant (issue 13): the height field, the cart's attitude on it, the slope's
pull on the drives, and what the cameras see (docs/dynamics.md §2.6).

Analytic cases (a cart held on a slope draws the current that carries its weight; straight travel on a slope
covers the horizontal share of the wheels' travel), the defining property (all three contacts on the
ground), the energy ledger with the cart's potential energy (closing as dt → 0), the field's statistics
and seed, and one end-to-end run.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.plant import make_plant, make_terrain
from ncsm.plant.arm import STANDARD_GRAVITY
from ncsm.plant.builtin import BuiltinPlant, Traction
from ncsm.plant.terrain import Terrain, height
from ncsm.record import result_record
from ncsm.scenario import Arm, Motors, Platform, Scenario, ScenarioError, parse_scenario
from ncsm.sensors.vision import VisionSensor
from ncsm.sim import make_imager, simulate

P, M, A = Platform(), Motors(), Arm()
FIELD = Terrain.draw(0.01, 1.0, P.track, P.caster_x, np.random.default_rng(7))


def _ramp(slope: float) -> Terrain:
    """Ground rising along +x at ``slope`` near the origin: h = (slope/k) sin(k x), one wave so long
    (k = 1e-3 rad/m) that over the few metres used here its slope changes by less than 1e-5 relative."""
    k = 1e-3
    return Terrain(np.array([[k, 0.0, math.pi / 2, -slope / k]]), P.track, P.caster_x)


def _terrain_scenario(amplitude_m: float = 0.01, seed: int = 0) -> Scenario:
    sc = Scenario()
    return replace(sc, plant=replace(sc.plant, terrain_amplitude_m=amplitude_m), run=replace(sc.run, seed=seed))


def test_field_has_the_rms_of_a_sinusoid_of_that_amplitude():
    """RMS height A/√2 over a large area (the waves' cross terms average out: 3 % over 40 m × 40 m)."""
    x, y = np.meshgrid(np.linspace(-20, 20, 401), np.linspace(-20, 20, 401))
    h = np.array([FIELD.height(a, b) for a, b in zip(x.ravel()[::7], y.ravel()[::7], strict=True)])
    assert np.sqrt(np.mean(h**2)) == pytest.approx(0.01 / math.sqrt(2), rel=0.05)
    k = np.hypot(FIELD.waves[:, 0], FIELD.waves[:, 1])
    assert np.all((2 * math.pi / k >= 1 / math.sqrt(2) - 1e-12) & (2 * math.pi / k <= math.sqrt(2) + 1e-12))


def test_gradient_is_the_fields_derivative():
    h = 1e-6
    for x, y in [(0.3, -1.2), (2.0, 0.7), (-4.1, 3.3)]:
        _, hx, hy = height(FIELD.waves, x, y)
        assert hx == pytest.approx((FIELD.height(x + h, y) - FIELD.height(x - h, y)) / (2 * h), abs=1e-8)
        assert hy == pytest.approx((FIELD.height(x, y + h) - FIELD.height(x, y - h)) / (2 * h), abs=1e-8)


@settings(max_examples=60, deadline=None)
@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi))
def test_every_contact_is_on_the_ground(x, y, phi):
    """The attitude puts both wheels' feet and the caster's on the ground (measured ≤ 5e-15 m on 5 cm terrain,
    slopes up to 0.36: the fixed point runs until a pass changes nothing)."""
    field = Terrain(FIELD.waves * np.array([1, 1, 1, 5.0]), P.track, P.caster_x)  # 5 cm: slopes up to ≈ 0.5
    feet = field.to_world(np.array([x, y, phi]), field.contacts_K())
    for foot in feet:
        assert foot[2] == pytest.approx(field.height(foot[0], foot[1]), abs=1e-12)


def test_attitude_signs_on_a_ramp():
    """Ground rising ahead: nose up (pitch < 0); rising to the left: left side up (roll > 0); angles =
    atan(slope) for a plane."""
    ramp = _ramp(0.05)
    z, pitch, roll = ramp.attitude(np.array([0.0, 0.0, 0.0]))
    assert pitch == pytest.approx(-math.atan(0.05), abs=1e-6) and abs(roll) < 1e-9 and abs(z) < 1e-9
    z, pitch, roll = ramp.attitude(np.array([0.0, 0.0, math.pi / 2]))  # facing +y: the ground rises to the right
    assert roll == pytest.approx(-math.atan(0.05), abs=1e-6) and abs(pitch) < 1e-9


def test_level_ground_is_the_flat_plant():
    """A terrain of zero height runs the terrain code path (attitude, horizontal share, slope pull) and
    must reproduce the flat plant to rounding."""
    flat = Terrain(np.zeros((4, 4)), P.track, P.caster_x)
    plants = [BuiltinPlant(P, M, A, 1e-3, (0.0, 0.0, 0.3), 0.0, terrain=t) for t in (None, flat)]
    for p in plants:
        p.advance(3000, np.array([8.0, 12.0]), 0.0, 0.0, 0.0)
    assert np.max(np.abs(plants[0].pose - plants[1].pose)) < 1e-12
    assert np.max(np.abs(plants[0].wheel_rates - plants[1].wheel_rates)) < 1e-12


def test_held_on_a_slope_the_drives_carry_the_weight():
    """Zero wheel-rate set point on a 5 % downhill: once the PI loops settle, each motor holds r/2 of the
    weight's share along the ground, N Km i = −(r/2) m g sin(atan 0.05) (wheels at rest: no back-EMF, no
    damping). The slope's pull enters as half-step kicks, so the current sampled at step ends carries a
    ripple of O(dt²): measured 2.2e-3, 5.8e-4, 1.5e-4 relative at dt = 1, 0.5, 0.25 ms."""
    ramp = Terrain(_ramp(0.05).waves * np.array([1, 1, 1, -1.0]), P.track, P.caster_x)  # falling ahead
    expected = -0.5 * P.wheel_radius * P.mass * STANDARD_GRAVITY * math.sin(math.atan(0.05)) / (
        M.gear_ratio * M.torque_constant)
    error = []
    for dt in (1e-3, 5e-4):
        plant = BuiltinPlant(P, M, A, dt, (0.0, 0.0, 0.0), 0.0, terrain=ramp)
        plant.advance(round(4.0 / dt), np.zeros(2), 0.0, 0.0, 0.0)
        assert plant.attitude[1] == pytest.approx(math.atan(0.05), rel=1e-3)  # nose down
        assert np.max(np.abs(plant.wheel_rates)) < 1e-9
        assert plant.currents[0] == pytest.approx(plant.currents[1], rel=1e-12)
        error.append(abs(plant.currents[0] / expected - 1.0))
    assert error[0] < 3e-3
    assert error[1] == pytest.approx(error[0] / 4, rel=0.2)


def test_straight_on_a_slope_covers_the_horizontal_share():
    """Driving straight up a 5 % ramp: the horizontal travel is cos(pitch) of the wheels' r θ (the encoders
    overstate it by 0.12 %) and the cart climbs the ramp's height."""
    plant = BuiltinPlant(P, M, A, 1e-3, (0.0, 0.0, 0.0), 0.0, terrain=_ramp(0.05))
    plant.advance(3000, np.array([10.0, 10.0]), 0.0, 0.0, 0.0)
    travel = P.wheel_radius * float(np.mean(plant.wheel_angles))
    assert plant.pose[0] == pytest.approx(travel * math.cos(math.atan(0.05)), rel=1e-5)
    assert abs(plant.pose[1]) < 1e-12
    assert plant.attitude[0] == pytest.approx(0.05 * plant.pose[0], rel=1e-4)


def test_energy_ledger_closes_with_the_carts_potential_energy():
    """Over a curve on bumpy ground the work balances losses, kinetic energy and the potential energy m g z_g
    the slope forces derive from; the horizontal share is taken at each step's start, so the residual halves
    with dt (measured 2.3e-6 → 1.2e-6 of the work on this 4 s curve, where the potential is 5.7 % of it)."""
    residual = []
    field = Terrain(FIELD.waves * np.array([1, 1, 1, 3.0]), P.track, P.caster_x)
    for dt in (1e-3, 5e-4):
        plant = BuiltinPlant(P, M, A, dt, (0.0, 0.0, 0.0), 0.0, terrain=field)
        plant.advance(round(4.0 / dt), np.array([9.0, 12.0]), 0.0, 0.0, 0.0)
        e = plant.energy
        assert abs(e.potential) > 0.03 * e.electrical_work  # the ground's height does matter here
        residual.append(abs(e.balance_error) / e.electrical_work)
    assert residual[0] < 1e-5
    assert residual[1] == pytest.approx(residual[0] / 2, rel=0.15)


def test_terrain_is_drawn_from_the_seed():
    a, b, c = (make_terrain(_terrain_scenario(seed=s)) for s in (3, 3, 4))
    assert np.array_equal(a.waves, b.waves) and not np.array_equal(a.waves, c.waves)
    assert make_terrain(Scenario()) is None
    assert make_plant(Scenario(), 1e-3, (0, 0, 0), 0.0).terrain is None


def test_terrain_tilts_what_the_cameras_see():
    """The cameras ride on the tilted cart: B's noise-free images move (here by ≥ 2 px at the start), the
    cues' do not (the arm is on the cart too)."""
    sc = _terrain_scenario(0.02)
    plant = make_plant(sc, sc.run.dt, sc.start_pose, 0.5)
    assert abs(plant.attitude[1]) > 1e-3
    images = []
    for body in (None, plant.to_body):
        imager = make_imager(replace(sc, vision=replace(sc.vision, noise_px=0.0, dropout=0.0)), plant,
                             np.random.default_rng(0))
        sensor = VisionSensor(imager, sc.arm, sc.vision, sc.target, sc.run.dt, body=body)
        sensor.capture(0, plant.pose, plant.wheel_angles, 0.5)
        images.append(sensor.deliver(10**6)[0])
    assert np.linalg.norm(images[0].target_uv - images[1].target_uv, axis=1).min() > 2.0
    assert np.allclose(images[0].cues_uv, images[1].cues_uv, atol=1e-12, equal_nan=True)


def test_end_to_end_on_uneven_ground():
    """Default scenario on 1 cm terrain (seed 0): engaged inside Table 1, the tip never deeper than 1 mm;
    the record carries what re-draws the ground (the scenario and seed)."""
    sc = _terrain_scenario(0.01)
    rec = result_record(simulate(sc))
    assert rec["status"] == "engaged"
    e = rec["error_mm"]
    assert abs(e["normal"]) < 2.0 and abs(e["tangent_h"]) < 0.5 and abs(e["tangent_v"]) < 0.5
    assert rec["penetration_mm"] < 1.0


def test_the_arm_changes_side_when_the_tilt_moves_b_across_the_pivot():
    """Trial 2 of the default sweep on 1 cm terrain: at the start (2.25 m out, pitched) B's estimated height
    in K put θ3* below 0, so the arm rested below; at the final pose θ3* = +5.5°, and the engagement from
    below passed the tip's farthest reach, 1.58 mm into the surface (``unsafe``; 60 of 1000 trials, up to
    16 mm when the side was revisited during the approach instead). The first look near the goal now
    checks the side (``phases.change_side``): the cart backs off, the arm swings over, the cart approaches
    again: engaged, 0 mm deep (measured)."""
    spec = load_spec(Path(__file__).parents[1] / "scenarios" / "sweep_default.toml", 3, 0,
                     ["plant.terrain_amplitude_m=0.01"])
    ((_, sc),) = list(trial_scenarios(spec, [2]))
    result = simulate(sc)
    rec = result_record(result)
    assert rec["status"] == "engaged", rec["message"]
    assert rec["penetration_mm"] < 0.2
    assert result.diagnostics["changed_side"]
    labels = [label for _, label in result.phases]
    assert labels.index("back off") < labels.index("swing") < labels.index("probe")


def test_terrain_combines_with_slip_and_with_either_plant():
    assert parse_scenario("[plant]\nterrain_amplitude_m = 0.01\nslip_mu = 0.6\n").plant.slips
    assert parse_scenario('[plant]\nterrain_amplitude_m = 0.01\nengine = "mujoco"\n').plant.engine == "mujoco"
    with pytest.raises(ScenarioError, match=r"plant\.slip_mu: .*MuJoCo"):  # MuJoCo's wheels slip by its friction
        parse_scenario('[plant]\nterrain_amplitude_m = 0.01\nslip_mu = 0.6\nengine = "mujoco"\n')
    with pytest.raises(ScenarioError, match=r"plant\.slip_burst_fraction: soft ground on uneven ground"):
        parse_scenario("[plant]\nterrain_amplitude_m = 0.01\nslip_burst_fraction = 0.2\n")


def test_traction_without_a_limit_on_uneven_ground_is_the_rolling_plant():
    """Traction-limited wheels that never reach the limit (μ = ∞) ride the bumps as the rolling plant does:
    the slopes' kick on the cart, projected onto the gripping wheels' constraints, is the rolling plant's
    M⁻¹Q (measured: poses equal to 4e-14 m over a 4 s curve), and the ledger closes the same way."""
    field = Terrain(FIELD.waves * np.array([1, 1, 1, 3.0]), P.track, P.caster_x)
    rolling = BuiltinPlant(P, M, A, 1e-3, (0.0, 0.0, 0.0), 0.0, terrain=field)
    gripping = BuiltinPlant(P, M, A, 1e-3, (0.0, 0.0, 0.0), 0.0, traction=Traction(mu=math.inf), terrain=field)
    for plant in (rolling, gripping):
        plant.advance(4000, np.array([9.0, 12.0]), 0.0, 0.0, 0.0)
    np.testing.assert_allclose(gripping.pose, rolling.pose, atol=1e-11)
    np.testing.assert_allclose(gripping.wheel_angles, rolling.wheel_angles, atol=1e-11)
    e = gripping.energy
    assert abs(e.balance_error) < 1e-5 * e.electrical_work and abs(e.potential) > 0.03 * e.electrical_work


def test_held_on_a_slope_the_cart_slides_once_friction_cannot_hold_it():
    """Wheels held at rest on a 5 % downhill: the slope pulls m g sin α along the ground, friction holds up to
    μ m g. At μ = 0.055 the cart stands; at μ = 0.03 both wheels slide and the cart accelerates at
    g (sin α − μ), cos α of it horizontally (measured 0.2 % above: the friction's normal force is m g, not
    m g cos α)."""
    down = Terrain(_ramp(0.05).waves * np.array([1, 1, 1, -1.0]), P.track, P.caster_x)
    alpha = math.atan(0.05)
    for mu, slides in ((0.055, False), (0.03, True)):
        plant = BuiltinPlant(P, M, A, 1e-3, (0.0, 0.0, 0.0), 0.0, traction=Traction(mu=mu), terrain=down)
        x = []
        for _ in range(3):
            plant.advance(1000, np.zeros(2), 0.0, 0.0, 0.0)
            x.append(plant.pose[0])
        assert bool(plant.sliding.all()) is slides and np.abs(plant.wheel_rates).max() < 1e-9
        if not slides:
            assert abs(x[2] - x[1]) < 1e-6  # m in a second: it stands (measured 0.04 µm, the PI loop settling)
            continue
        accel = (x[2] - 2 * x[1] + x[0]) / 1.0**2  # second difference over 1 s steps: constant acceleration
        assert accel == pytest.approx(STANDARD_GRAVITY * (math.sin(alpha) - mu) * math.cos(alpha), rel=0.01)
