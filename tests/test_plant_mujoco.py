"""MujocoPlant: the model's masses, straight lines and turns against the built-in plant, the arm, slip, energy.

Skipped only if MuJoCo cannot be imported (CI installs it: docs/mujoco.md §8).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ncsm.errors import ScenarioError
from ncsm.geometry import cart_to_world
from ncsm.kinematics import tip_point
from ncsm.plant import make_plant
from ncsm.plant.arm import STANDARD_GRAVITY
from ncsm.plant.builtin import BuiltinPlant
from ncsm.plant.interface import Plant
from ncsm.plant.mjcf import ARM_JOINT, CART, CASTER_LOAD_FRACTION, SUPPORTS, build_mjcf, mass_layout
from ncsm.plant.mujoco_plant import MujocoPlant  # sets MUJOCO_GL before MuJoCo is imported
from ncsm.scenario import Scenario, with_overrides
from test_plant_motion import drive, swing_arm

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is not installed (pip install mujoco==4.0.1)")

# The default robot, with the wall moved far out of the way of the manoeuvres.
SC = with_overrides(Scenario(), target={"position": [30.0, 0.0, 0.42]})
P, A = SC.platform, SC.arm
r, b = P.wheel_radius, P.track
START = (-5.0, 0.2, 0.4)


def pair(scenario: Scenario = SC, pose0=START, theta3_0: float = 0.0) -> tuple[MujocoPlant, BuiltinPlant]:
    """The same robot in MuJoCo and in the built-in plant."""
    return (MujocoPlant(scenario, 1e-3, pose0, theta3_0),
            BuiltinPlant(scenario.platform, scenario.motors, scenario.arm, 1e-3, pose0, theta3_0))


def ramp(rate: float, rise: float = 1.0):
    """Wheel-rate command rising linearly from 0 to ``rate`` (rad/s) over ``rise`` s: gentle enough not to slip."""
    return lambda t: (rate * min(t / rise, 1.0),) * 2


def test_conforms_to_the_plant_protocol_and_returns_copies():
    plant = MujocoPlant(SC, 1e-3, START, 0.1)
    assert isinstance(plant, Plant)
    assert plant.t == 0.0 and plant.dt == 1e-3
    np.testing.assert_allclose(plant.pose, START, atol=1e-12)
    assert plant.theta3 == pytest.approx(0.1, abs=1e-15)
    plant.step(np.array([1.0, 1.0]), 0.1, 0.0)
    assert plant.t == pytest.approx(1e-3)
    for name in ("pose", "wheel_angles", "wheel_rates", "currents", "voltages"):
        value = getattr(plant, name)
        value += 1.0
        assert not np.allclose(getattr(plant, name), value), name
    assert plant.voltages[0] == pytest.approx(SC.motors.rate_kp * 1.0)  # the first PI update: kp·e, integral still 0


def test_mujocos_tip_is_ncsm_kinematics_tip_of_the_true_pose():
    plant = MujocoPlant(SC, 1e-3, START, math.radians(35.0))

    def kinematic_tip() -> np.ndarray:
        return cart_to_world(plant.pose, tip_point(plant.theta3, A.pivot, A.length))

    np.testing.assert_allclose(plant.tip, kinematic_tip(), atol=1e-12)  # same frames, same geometry
    drive(plant, ramp(3.0, 0.5), 1.0, arm=swing_arm)  # moving: the cart rocks a little on its contacts
    difference = np.linalg.norm(plant.tip - kinematic_tip())
    assert 1e-7 < difference < 1e-4  # m; measured 3.5e-5: the pitch that (x, y, φ) cannot carry


def test_compiled_model_has_the_platforms_mass_yaw_inertia_and_centre_of_mass():
    """Measured on MuJoCo's compiled model, independently of ``mass_layout``'s arithmetic."""
    model = mujoco.MjModel.from_xml_string(build_mjcf(SC, 2.5e-4))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)  # K at the world origin, θ3 = 0
    assert model.body_subtreemass[model.body(CART).id] == pytest.approx(P.mass, rel=1e-12)
    yaw = 0.0  # about K's vertical: central inertia in W plus the parallel-axis term of each body
    for body in range(1, model.nbody):
        R = data.ximat[body].reshape(3, 3)
        yaw += (R @ np.diag(model.body_inertia[body]) @ R.T)[2, 2] + model.body_mass[body] * np.sum(data.xipos[body, :2] ** 2)
    assert yaw == pytest.approx(P.yaw_inertia + 2.0 * P.wheel_yaw_inertia, rel=1e-9)  # J, plus each wheel's own I2
    com = data.subtree_com[model.body(CART).id]
    np.testing.assert_allclose(com, mass_layout(SC).com, atol=1e-12)
    assert com[0] < 0.0 and abs(com[1]) < 1e-12  # behind the axle, in the mid-plane


def test_the_casters_carry_their_share_of_the_weight_and_the_skid_none():
    model = mujoco.MjModel.from_xml_string(build_mjcf(SC, 2.5e-4))
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[model.joint(CART).id]] = -5.0
    data.qfrc_applied[model.jnt_dofadr[model.joint(ARM_JOINT).id]] = A.mass * STANDARD_GRAVITY * 0.5 * A.length  # θ3 held at 0
    for _ in range(2000):  # 0.5 s at rest: settled
        mujoco.mj_step(model, data)
    load = dict.fromkeys(SUPPORTS, 0.0)
    force = np.zeros(6)
    for i, contact in enumerate(data.contact[: data.ncon]):
        names = {model.geom(contact.geom1).name, model.geom(contact.geom2).name}
        mujoco.mj_contactForce(model, data, i, force)
        for name in names & set(SUPPORTS):
            load[name] += force[0]
    weight = P.mass * STANDARD_GRAVITY
    assert load["caster_left"] + load["caster_right"] == pytest.approx(CASTER_LOAD_FRACTION * weight, rel=1e-3)
    assert load["caster_left"] == pytest.approx(load["caster_right"], rel=1e-6)
    assert load["skid"] == 0.0


def test_equal_rates_drive_straight_and_the_distance_is_r_dtheta_without_slip():
    mj, bi = pair()
    drive(mj, ramp(6.0), 3.0)
    drive(bi, ramp(6.0), 3.0)
    th = mj.wheel_angles
    assert th[0] == pytest.approx(th[1], abs=1e-9)
    x, y, phi = mj.pose
    d = np.array([x - START[0], y - START[1]])
    along = d @ [math.cos(START[2]), math.sin(START[2])]
    across = d @ [-math.sin(START[2]), math.cos(START[2])]
    assert along == pytest.approx(r * th[0], rel=2e-4)  # measured 3.3e-5: contact creep under the ramp's traction
    assert abs(across) < 1e-6 and phi == pytest.approx(START[2], abs=1e-9)
    assert math.hypot(*(mj.pose - bi.pose)[:2]) < 2e-4  # m; measured 0.02 mm after 1.1 m


def test_opposite_rates_turn_in_place_about_the_axle_midpoint_and_the_heading_is_not_wrapped():
    start = (-5.0, 0.2, 3.0)
    mj, bi = pair(pose0=start)
    drive(mj, lambda t: (-3.0, 3.0), 3.0)
    drive(bi, lambda t: (-3.0, 3.0), 3.0)
    x, y, phi = mj.pose
    assert math.hypot(x - start[0], y - start[1]) < 5e-4  # m; measured 0.08 mm
    th = mj.wheel_angles
    assert phi - start[2] == pytest.approx(-(r / b) * (th[0] - th[1]), rel=1e-3)  # measured 3.5e-5
    assert phi > 2.0 * math.pi  # turned through +π and on, unwrapped
    assert phi == pytest.approx(bi.pose[2], abs=5e-4)  # measured 0.02 mrad


def test_arm_tracks_a_reference_like_the_builtin_plant_and_holds_against_mujocos_gravity():
    mj, bi = pair(theta3_0=0.2)
    n = 3000
    th_mj, th_bi, ref = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        tc = math.floor(k * 1e-3 * 100.0 + 1e-9) / 100.0
        for plant in (mj, bi):
            plant.step(np.zeros(2), *swing_arm(tc))
        th_mj[k], th_bi[k], ref[k] = mj.theta3, bi.theta3, swing_arm(tc)[0]
    assert np.max(np.abs(th_mj - th_bi)) < 1.5e-3  # rad; measured 0.41 mrad (the cart rocks under the arm here)
    assert np.max(np.abs(th_mj - ref)[500:]) < 1e-2  # built-in: 7.2 mrad

    hold = math.radians(30.0)
    mj = MujocoPlant(SC, 1e-3, START, 0.0)
    drive(mj, lambda t: (0.0, 0.0), 3.0, arm=lambda t: (hold, 0.0))
    assert mj.theta3 == pytest.approx(hold, abs=1e-6)
    holding = A.mass * STANDARD_GRAVITY * 0.5 * A.length * math.cos(hold) / (A.gear_ratio * SC.motors.torque_constant)
    assert mj.currents[2] == pytest.approx(holding, rel=1e-4)  # measured 5e-6


def test_low_friction_lets_the_wheels_slip_at_the_coulomb_limit():
    def launch(friction: float) -> tuple[float, float]:
        plant = MujocoPlant(with_overrides(SC, plant={"friction": friction}), 1e-3, START, 0.0)
        drive(plant, lambda t: (15.0, 15.0), 1.5)
        return math.hypot(*(plant.pose[:2] - START[:2])), r * float(np.mean(plant.wheel_angles))

    dist, rolled = launch(0.05)
    assert dist < 0.5 * rolled  # measured 0.29: the wheels spin at 15 rad/s, the cart crawls
    coulomb = 0.5 * (1.0 - CASTER_LOAD_FRACTION) * 0.05 * STANDARD_GRAVITY * 1.5**2  # a = μ g × load on the wheels
    assert 0.9 * coulomb < dist <= coulomb  # measured 0.982 × coulomb
    dist, rolled = launch(1.0)
    assert 0.95 * rolled < dist < rolled  # measured 0.965: this launch (≈ 20 m/s² asked) slips even at μ = 1


def test_energy_ledger_closes_to_the_integration_error():
    drives = ((1.0, lambda t: (min(t, 1.0) * 6.0, min(t, 1.0) * 5.0), 0.03), (0.05, lambda t: (15.0, 15.0), 0.05))
    for friction, command, bound in drives:
        plant = MujocoPlant(with_overrides(SC, plant={"friction": friction}), 1e-3, START, 0.2)
        drive(plant, command, 3.0, arm=swing_arm)
        e = plant.energy
        assert e.electrical_work > 0.0 and e.resistive_loss > 0.0 and e.kinetic > 0.0
        viscous = P.wheel_damping * 3.0 * 2 * 4.0**2  # a lower bound: both wheels above 4 rad/s for most of the run
        assert e.friction_loss > 0.5 * viscous
        assert abs(e.balance_error) < bound * e.electrical_work  # measured 1.5 % (arm swinging), 2.6 % (slipping)


def test_same_commands_give_identical_rollouts_whatever_is_read_in_between():
    a, b_ = MujocoPlant(SC, 1e-3, START, 0.0), MujocoPlant(SC, 1e-3, START, 0.0)
    for k in range(400):
        cmd = np.array([3.0, 4.0])
        a.step(cmd, 0.3, 0.0)
        b_.step(cmd, 0.3, 0.0)
        if k % 50 == 0:
            _ = b_.energy, b_.pose  # energy runs mj_forward: it must not disturb the next step
    assert np.array_equal(a.pose, b_.pose) and np.array_equal(a.wheel_angles, b_.wheel_angles)
    assert a.theta3 == b_.theta3 and np.array_equal(a.currents, b_.currents)


def test_halving_the_mujoco_step_converges():
    def run(substep: float) -> tuple[np.ndarray, float]:
        plant = MujocoPlant(SC, 1e-3, START, 0.2, substep=substep)
        drive(plant, lambda t: (4.0, 2.0) if t < 0.5 else (-2.0, 2.0), 1.0, arm=swing_arm)
        return plant.pose, plant.theta3

    ref_pose, ref_th = run(6.25e-5)
    runs = [run(h) for h in (1e-3, 5e-4, 2.5e-4)]
    errors = [abs(th - ref_th) for _, th in runs]
    assert errors[1] < 0.7 * errors[0] and errors[2] < 0.7 * errors[1]  # first order: ratios near 0.5
    assert np.linalg.norm((runs[-1][0] - ref_pose)[:2]) < 1e-4  # m, at the default 0.25 ms


def test_bad_input_is_rejected_with_the_field_named():
    with pytest.raises(ValueError, match="dt"):
        MujocoPlant(SC, 3e-4, START, 0.0)
    with pytest.raises(ValueError, match="theta3_0"):
        MujocoPlant(SC, 1e-3, START, 1.0)
    distorted = replace(SC, cameras=(SC.cameras[0], replace(SC.cameras[1], distortion=(-0.1, 0.0))))
    with pytest.raises(ScenarioError, match=r"camera\[1\]\.distortion"):
        MujocoPlant(distorted, 1e-3, START, 0.0)
    with pytest.raises(ScenarioError, match=r"platform\.yaw_inertia"):
        mass_layout(with_overrides(SC, platform={"yaw_inertia": 0.3}))
    with pytest.raises(ScenarioError, match=r"platform\.wheel_yaw_inertia"):
        mass_layout(with_overrides(SC, platform={"wheel_yaw_inertia": 0.004}))
    with pytest.raises(ScenarioError, match=r"platform\.outline"):
        mass_layout(with_overrides(SC, platform={"outline": [-0.05, 0.15, 0.25]}))
    with pytest.raises(ValueError, match="timestep"):
        build_mjcf(SC, 1.5e-3)  # coarser than half the contact time constant


def test_an_unstable_mujoco_run_ends_aborted_not_reset(tmp_path, monkeypatch):
    """A motor constant this large makes the implicit step blow up within a few ms; MuJoCo then resets the
    state to the model's initial one and goes on, which must end the run, not restart it silently."""
    from ncsm.sim import simulate

    monkeypatch.chdir(tmp_path)  # MuJoCo's default warning handler would write MUJOCO_LOG.TXT here
    sc = replace(Scenario(), plant=replace(Scenario().plant, engine="mujoco"),
                 motors=replace(Scenario().motors, torque_constant=1.0), run=replace(Scenario().run, duration_s=2.0))
    result = simulate(sc)
    assert result.status == "aborted" and result.message.startswith("plant diverged before t = ")
    assert result.time_s < 0.5 and not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_the_wall_stops_a_tip_pushed_into_it_and_the_contact_is_recorded():
    """The arm lowered onto a B it overreaches by 5 mm: the built-in plant's tip passes through the surface
    (5.0 mm deep: its wall is only a plane for the safety check), MuJoCo's stops on it (measured 0.09 mm short:
    the contact capsule's 0.1 mm radius less its compression) while the arm's drive presses (measured 160 N at
    most; the reaction pushes the cart back 6.1 mm), and the contact is recorded (first at 1.88 s)."""
    sc = Scenario()
    a, B = sc.arm, sc.target.B
    theta = math.asin((B[2] - a.pivot[2]) / a.length)
    pose0 = (-(a.pivot[0] + a.length * math.cos(theta)) + 0.005, 0.0, 0.0)
    raised = math.radians(a.limits_deg[1])
    plants = (MujocoPlant(sc, 1e-3, pose0, raised), BuiltinPlant(sc.platform, sc.motors, a, 1e-3, pose0, raised))
    for plant in plants:
        assert plant.wall_contact is None
        drive(plant, lambda t: (0.0, 0.0), 3.0, arm=lambda t: (raised + (theta - raised) * min(t / 2.0, 1.0), 0.0))
    mj = plants[0]
    depth = [float(-(p.tip - B) @ sc.target.frame[0]) for p in plants]  # m behind the surface
    assert depth[1] == pytest.approx(0.005, abs=1e-4)
    assert -0.3e-3 < depth[0] < 0.0
    contact = mj.wall_contact
    assert contact is not None and contact.force_N > 10.0 and 1.0 < contact.first_s < 2.0
    assert contact.depth_mm == pytest.approx(1e3 * depth[0], abs=0.05)


# ---------------------------------------------------------------- uneven ground: MuJoCo's height field

def _on_terrain(amplitude: float = 0.01, seed: int = 3) -> tuple[Scenario, MujocoPlant]:
    sc = with_overrides(SC, plant={"engine": "mujoco", "terrain_amplitude_m": amplitude}, run={"seed": seed})
    return sc, make_plant(sc, 1e-3, START, 0.0)


def test_the_height_field_is_the_terrain_to_its_grid_interpolation():
    """MuJoCo's ground under the cart's working area is the seeded terrain (within the linear interpolation
    between samples 2.5 cm apart: ≈ A (k h)²/8 ≲ 0.1 mm on 1 cm over 1 m)."""
    _, plant = _on_terrain()
    model, data = plant._model, plant._data
    mujoco.mj_forward(model, data)
    ground, found = model.geom("ground").id, np.zeros(1, np.int32)
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(100):
        x, y = START[0] + rng.uniform(-2.0, 2.0), START[1] + rng.uniform(-2.0, 2.0)
        down = mujoco.mj_ray(model, data, np.array([x, y, 1.0]), np.array([0.0, 0.0, -1.0]), None, 1,
                             model.body(CART).id, found)
        assert found[0] == ground
        errors.append(1.0 - down - plant.terrain.height(x, y))
    assert np.abs(errors).max() < 2e-4  # m; measured 0.06 mm
    assert np.std([plant.terrain.height(x, 0.0) for x in np.linspace(-8.0, 0.0, 400)]) > 3e-3  # it is uneven


def test_on_uneven_ground_the_cart_starts_at_rest_on_its_wheels_and_drives_straight():
    """Placed on the ground by ``resting_attitude``, the cart settles within half a second and then stands
    (no creep down the slope); equal wheel rates then drive it along its heading (the skid stands clear of
    the bumps). Before the resting attitude it sprang out of the ground and yawed 0.6 rad."""
    _, plant = _on_terrain()
    start = plant.pose
    drive(plant, lambda t: (0.0, 0.0), 0.5)
    settled = plant.pose
    assert np.abs(settled - start).max() < 1e-2  # m, rad; measured 1.5 mm and 4.0 mrad (seeds 3–5: ≤ 4.7 mrad)
    drive(plant, lambda t: (0.0, 0.0), 1.0)
    assert np.abs(plant.pose - settled).max() < 1e-4  # measured 0.01 mrad
    start = plant.pose
    drive(plant, ramp(4.0, 0.5), 2.0)
    heading = plant.pose[2]
    assert abs(heading - start[2]) < 0.02  # rad; measured 1.5 mrad (the slopes steer a little)
    along = (plant.pose[:2] - start[:2]) @ np.array([math.cos(start[2]), math.sin(start[2])])
    assert along == pytest.approx(r * plant.wheel_angles.mean(), rel=0.02)


def test_mujocos_body_frame_is_k_and_carries_the_tilt():
    """``to_body`` maps MuJoCo's own tip into K exactly where ncsm's kinematics put it, on tilted ground,
    while the level frame of the planar pose misses it by the tilt."""
    _, plant = _on_terrain(0.02)
    drive(plant, ramp(3.0, 0.5), 1.0, arm=swing_arm)
    tip_K, up_K = plant.to_body(plant.tip, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(tip_K, tip_point(plant.theta3, A.pivot, A.length), atol=1e-9)
    assert 1e-3 < math.hypot(up_K[0], up_K[1]) < 0.2  # the cart pitches or rolls by 0.06–11°
    assert np.linalg.norm(plant.tip - cart_to_world(plant.pose, tip_K)) > 1e-3
