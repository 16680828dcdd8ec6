"""``MujocoPlant``: the true robot simulated by MuJoCo, a second, independent physics engine.

The model is generated from the scenario (``ncsm.plant.mjcf``): a free-floating
cart on wheel and caster contacts, the arm on a hinge under MuJoCo's gravity,
the on-board cameras. Wheel slip, the centre-of-mass offset, the arm's reaction
on the cart and the cart's pitch all come from MuJoCo's contact dynamics;
nothing is scripted. The drives and the motors' electrical side are the
project's own:

1. At servo instants (every 1/``servo_rate_hz``) the wheel-rate PI and the arm
   PID of ``ncsm.plant.drives`` set the voltages from the commands and the true
   joint rates and angle; the voltages are held until the next instant.
2. dt is split into ``substeps`` MuJoCo steps of h ≤ ``SUBSTEP``. Over each,
   L di/dt = V − R i − k q̇ (k = N·Km, per motor) is integrated exactly with the
   joint rate q̇ held at its value at the step's start:
   i(s) = i∞ + (i0 − i∞) e^{−sR/L}, i∞ = (V − k q̇)/R. The mean current ī over
   the step is the ``ctrl`` of a MuJoCo ``motor`` actuator of gear k, so the
   joint torque k·ī is constant over the step.
3. ``mujoco.mj_step`` advances the mechanics by h (``implicitfast``; the
   wheels' ``wheel_damping`` is MuJoCo joint damping, the rotors armature).

The back-EMF coupling is explicit over h, and MuJoCo's integrator is first
order, so the result converges as h: with h = 0.25 ms the arm angle is within
0.13 mrad and the pose within 0.02 mm of a 16× finer run on a brisk 4 s
manoeuvre (docs/mujoco.md §4).

Rendering: ``render`` draws one on-board camera offscreen with
``mujoco.Renderer`` (no shadows). ``MUJOCO_GL`` defaults to "egl" here; it must
be set before MuJoCo is first imported, so this module imports MuJoCo lazily.
Frames are top-row-first, pixel (u, v) = (column, row) with integer values at
pixel centres, the pinhole of ``ncsm.sensors.camera`` with the scenario's true
camera.
"""

from __future__ import annotations

import math
import os
from types import ModuleType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.errors import NcsmError
from ncsm.plant.drives import joint_voltage, wheel_rate_voltage
from ncsm.plant.interface import (
    OBS_SIZE,
    TICK_OBS,
    TICK_RATE_REF,
    TICK_REF,
    TICK_T,
    TICK_WHEEL_RATES,
    Array,
    EnergyLedger,
    WallContact,
    encoder_readings,
    sane,
)
from ncsm.plant.mjcf import (
    ARM_JOINT,
    CART,
    CASTER_RADIUS,
    LINK_GROUP,
    MOTORS,
    TIP_CONTACT,
    TIP_CONTACT_RADIUS,
    WHEEL_JOINTS,
    build_mjcf,
    camera_name,
    mass_layout,
    scene_assets,
)
from ncsm.plant.terrain import Terrain, body_rotation
from ncsm.scenario import Scenario
from ncsm.trajectory import Quintic, WheelPlan

os.environ.setdefault("MUJOCO_GL", "egl")

SUBSTEP = 2.5e-4  # s, the largest MuJoCo step: dt is split into ceil(dt / SUBSTEP) equal steps
GREY_WEIGHTS = np.array([0.299, 0.587, 0.114], dtype=np.float32)  # ITU-R BT.601 luma (float32: 3x faster than float64)


class MujocoUnavailableError(NcsmError, RuntimeError):
    """MuJoCo, or its offscreen OpenGL, is not available here; the message says what to install or set."""


def _mujoco() -> ModuleType:
    """The ``mujoco`` module, imported on first use (after MUJOCO_GL is set)."""
    try:
        import mujoco
    except ImportError as e:
        raise MujocoUnavailableError(f"plant.engine = 'mujoco' needs the mujoco package (pip install mujoco==4.0.1): {e}") from e
    # MuJoCo's default handler prints its warnings and appends them to MUJOCO_LOG.TXT in the working directory;
    # the plant reads the warning counters instead (``_blew_up``).
    mujoco.set_mju_user_warning(_ignore_warning)
    return mujoco


def _ignore_warning(message: str) -> None:
    """A MuJoCo warning handler that does nothing (the counters in ``MjData.warning`` still count)."""


def resting_attitude(scenario: Scenario, terrain: Terrain, x: float, y: float, phi: float) -> tuple[float, Array]:
    """K's height z (m) and rotation R_WK (3, 3) for the model's cart at (x, y, φ) on ``terrain``: the wheels
    and the midpoint of its two casters on the ground (``ncsm.plant.terrain.attitude`` with the model's
    caster x), then lifted until none of its contact spheres (wheels, casters, skid) is below the ground,
    so the start drops at most a fraction of a millimetre instead of springing out of the ground."""
    lay, p = mass_layout(scenario), scenario.platform
    supports = Terrain(terrain.waves, terrain.track, float(lay.supports[0, 0]))
    z, pitch, roll = supports.attitude(np.array([x, y, phi]))
    R = body_rotation(phi, pitch, roll)
    b, r = 0.5 * p.track, p.wheel_radius
    centres = np.vstack([[0.0, b, r], [0.0, -b, r], lay.supports])
    radii = np.array([r, r, *[CASTER_RADIUS] * len(lay.supports)])
    gaps = []
    for c, radius in zip(centres, radii, strict=True):
        w = np.array([x, y, z]) + R @ c
        gaps.append(w[2] - radius - terrain.height(w[0], w[1]))
    return z + max(0.0, -min(gaps)), R


class MujocoPlant:
    """The scenario's true robot in MuJoCo, driven by the project's drives and DC-motor model.

    Implements ``ncsm.plant.Plant``; besides, ``render``/``render_grey`` draw the
    on-board cameras, ``tip`` is the tip by MuJoCo's kinematics, ``xml`` the model.

    Starts at rest at ``pose0`` (x, y, φ of K in W; m, m, rad) with the arm at
    ``theta3_0`` (rad, inside the limits), zero currents and the cart's contacts
    just touching the ground. ``dt`` (s) must divide the servo period
    1/``motors.servo_rate_hz``; ``substep`` (s) bounds the MuJoCo step.
    Raises ScenarioError (naming the field) if MuJoCo cannot model the
    scenario, ValueError for a bad dt, substep or θ3_0.
    """

    def __init__(self, scenario: Scenario, dt: float, pose0: ArrayLike, theta3_0: float, substep: float = SUBSTEP,
                 terrain: Terrain | None = None) -> None:
        motors, arm = scenario.motors, scenario.arm
        ratio = 1.0 / (motors.servo_rate_hz * dt)
        if not dt > 0.0 or round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"dt = {dt} s must divide the servo period 1/servo_rate_hz = {1 / motors.servo_rate_hz} s")
        self._lo, self._hi = (math.radians(a) for a in arm.limits_deg)
        if not self._lo <= theta3_0 <= self._hi:
            raise ValueError(f"theta3_0 = {theta3_0} rad is outside the joint limits {arm.limits_deg} deg")
        if not substep > 0.0:
            raise ValueError(f"substep = {substep} s must be positive")
        mj = _mujoco()
        self._scenario = scenario
        self._dt = float(dt)
        self._servo_every = round(ratio)
        self._servo_period = 1.0 / motors.servo_rate_hz
        self._substeps = math.ceil(dt / substep - 1e-9)
        self._h = h = self._dt / self._substeps
        self.terrain = terrain
        self._xml = build_mjcf(scenario, h, terrain, np.asarray(pose0, dtype=float)[:2])
        self._model = model = mj.MjModel.from_xml_string(self._xml, scene_assets(scenario))
        self._data = data = mj.MjData(model)

        joints = [model.joint(name) for name in (*WHEEL_JOINTS, ARM_JOINT)]
        self._jq = [int(j.qposadr[0]) for j in joints]  # θ1, θ2, θ3 in data.qpos
        dof = [int(j.dofadr[0]) for j in joints]  # θ̇1, θ̇2, θ̇3 in data.qvel
        if dof != list(range(dof[0], dof[0] + 3)) or [model.actuator(name).id for name in MOTORS] != [0, 1, 2]:
            raise RuntimeError("the generated model must list the wheel and arm joints, and their motors, in order")
        self._dof = slice(dof[0], dof[0] + 3)  # slices: 4x faster than index lists in the step loop
        self._wheel_dof = slice(dof[0], dof[0] + 2)
        self._arm_dof = dof[2]
        cart_q = int(model.joint(CART).qposadr[0])
        # Views into MuJoCo's state, valid for the life of ``data``.
        self._qpos, self._qvel, self._ctrl = data.qpos, data.qvel, data.ctrl
        self._qfrc_constraint = data.qfrc_constraint
        self._qpos_cart = data.qpos[cart_q:cart_q + 7]  # cart body origin in W, quaternion (w, x, y, z) of R_WK
        x, y, phi = np.array(pose0, dtype=float).reshape(3)
        self._qpos_cart[:] = [x, y, 0.0, math.cos(0.5 * phi), 0.0, 0.0, math.sin(0.5 * phi)]
        if terrain is not None:
            z, R = resting_attitude(scenario, terrain, x, y, phi)
            quaternion = np.empty(4)
            mj.mju_mat2Quat(quaternion, R.ravel())
            self._qpos_cart[2], self._qpos_cart[3:] = z, quaternion
        self._cart_body = int(model.body(CART).id)
        self._qpos[self._jq[2]] = theta3_0
        self._phi = float(phi)  # heading, unwrapped every step
        self._potential0 = self._energies()[0]

        R, L = motors.resistance, motors.inductance
        self._k = [motors.gear_ratio * motors.torque_constant] * 2 + [arm.gear_ratio * motors.torque_constant]  # N·m/A
        self._conductance = 1.0 / R
        self._decay = math.exp(-R * h / L)  # i(h) = i∞ + (i0 − i∞)·decay
        self._mean = (1.0 - self._decay) * L / (R * h)  # ī = i∞ + (i0 − i∞)·mean
        self._i = [0.0, 0.0, 0.0]  # A, left, right, arm
        self._V = [0.0, 0.0, 0.0]  # V, held since the last servo instant
        self._int_w = [0.0, 0.0]
        self._int_a = 0.0
        self._step_count = 0
        self._work = 0.0  # J, ∫ Σ V i dt
        self._emf_free = 0.0  # A²·s, ∫ Σ i∞ i dt: R times it is the Joule loss plus the magnetic energy (exact)
        self._spin = 0.0  # rad²/s, ∫ (θ̇1² + θ̇2²) dt: wheel_damping times it is the wheels' viscous loss
        self._contact_work = 0.0  # J, work of the contact forces (slip, contact damping), ≤ 0
        self._stop_work = 0.0  # J, work of the arm's joint-limit forces, ≤ 0
        self._renderers: dict[tuple[int, int], object] = {}
        self._arm_geom = int(model.geom(TIP_CONTACT).id)
        self._touch = int(model.sensor(TIP_CONTACT).adr[0])  # the arm's touch sensor in data.sensordata
        self._force6 = np.zeros(6)
        self._wall: WallContact | None = None  # the arm's contact with the wall so far (``wall_contact``)
        # The deepest the tip went behind the target's surface (m), from MuJoCo's pose of the link at each step.
        self._link = int(model.body(ARM_JOINT).id)
        # B, the outward normal and the arm's length, as plain floats for the per-step check.
        self._surface = (scenario.target.B.tolist(), scenario.target.frame[0].tolist(), float(arm.length))
        self._deepest = -math.inf

    # ------------------------------------------------------------ stepping

    def observe(self) -> Array:
        """(OBS_SIZE,) pose, wheel angles and rates, θ3 and its rate, voltages (``ncsm.plant.interface.OBS_*``)."""
        return np.concatenate([self.pose, self.wheel_angles, self.wheel_rates, [self.theta3, self.theta3_rate],
                               self.voltages])

    def advance(self, n: int, wheel_rate_cmd: ArrayLike, theta3_ref: float, theta3_rate_ref: float,
                t_ref: float, plan: Quintic | None = None, every: int = 0, ticks: Array | None = None,
                wheels: WheelPlan | None = None, encoder_resolution: float = 0.0) -> bool:
        """Advance n steps of dt as ``BuiltinPlant.advance`` (the ``Plant`` protocol); False once the state is
        no longer sane."""
        k0, row = self._step_count, 0
        for _ in range(int(n)):
            k = self._step_count
            if every > 0 and k != k0 and k % every == 0:  # a tick inside the window: resample, observe
                t = self.t
                if plan is not None:
                    theta3_ref, theta3_rate_ref, _ = plan.evaluate(t)
                    t_ref = t
                if wheels is not None:
                    wheel_rate_cmd = wheels.rates(t, encoder_readings(self.wheel_angles, encoder_resolution))
                if ticks is not None and row < len(ticks):
                    ticks[row, TICK_T] = t
                    ticks[row, TICK_OBS:TICK_OBS + OBS_SIZE] = self.observe()
                    ticks[row, TICK_REF] = theta3_ref + theta3_rate_ref * (t - t_ref)
                    ticks[row, TICK_RATE_REF] = theta3_rate_ref
                    ticks[row, TICK_WHEEL_RATES:TICK_WHEEL_RATES + 2] = wheel_rate_cmd
                    row += 1
            self.step(wheel_rate_cmd, theta3_ref + theta3_rate_ref * (self.t - t_ref), theta3_rate_ref)
        x, y, phi = self.pose
        return not self._blew_up() and sane(float(x), float(y), float(phi), self.theta3)

    def _blew_up(self) -> bool:
        """Whether MuJoCo met a non-finite or huge qpos, qvel or qacc (it then resets the state to the model's
        initial one and goes on, so the pose alone would not tell)."""
        w = _mujoco().mjtWarning
        return any(self._data.warning[k].number > 0 for k in (w.mjWARN_BADQPOS, w.mjWARN_BADQVEL, w.mjWARN_BADQACC))

    def step(self, wheel_rate_cmd: ArrayLike, theta3_ref: float, theta3_rate_ref: float) -> None:
        """Advance one dt. Commands: wheel rates (2,) rad/s; arm θ3_r (rad) and θ̇3_r (rad/s).

        The drives sample the commands only at servo instants. The three motors
        are updated in plain floats, twice as fast as NumPy on arrays of three.
        """
        mj = _mujoco()
        model, data = self._model, self._data
        if self._step_count % self._servo_every == 0:
            self._servo(wheel_rate_cmd, float(theta3_ref), float(theta3_rate_ref))
        qvel, qfrc_constraint, ctrl, dof, arm = self._qvel, self._qfrc_constraint, self._ctrl, self._dof, self._arm_dof
        V, i, k, G, mean, decay = self._V, self._i, self._k, self._conductance, self._mean, self._decay
        work = emf_free = spin = constraint = limit = 0.0
        for _ in range(self._substeps):
            v0 = qvel.copy()
            rate = v0[dof].tolist()
            i_mean = [0.0, 0.0, 0.0]
            for j in range(3):
                i_inf = (V[j] - k[j] * rate[j]) * G
                d = i[j] - i_inf
                i_mean[j] = i_inf + d * mean
                i[j] = i_inf + d * decay
                work += V[j] * i_mean[j]
                emf_free += i_inf * i_mean[j]
            ctrl[:] = i_mean
            spin += rate[0] * rate[0] + rate[1] * rate[1]
            mj.mj_step(model, data)
            # Power of the constraint forces at the step's start, where mj_step evaluated them (qfrc_constraint = Jᵀf,
            # so this is f·Jv). The arm's constraint torque is the joint limit's, and the wall's while it touches
            # (booked with the stops: both only take energy).
            constraint += qfrc_constraint.dot(v0)
            limit += qfrc_constraint[arm] * rate[2]
            if data.sensordata[self._touch] > 0.0:  # the wall touches the arm: see how
                self._note_wall_contacts()
        h = self._h
        self._work += h * work
        self._emf_free += h * emf_free
        self._spin += h * spin
        self._stop_work += h * float(limit)
        self._contact_work += h * float(constraint - limit)
        q = self._qpos_cart
        raw = math.atan2(2.0 * (q[3] * q[6] + q[4] * q[5]), 1.0 - 2.0 * (q[5] * q[5] + q[6] * q[6]))
        self._phi += (raw - self._phi + math.pi) % (2.0 * math.pi) - math.pi
        self._step_count += 1
        # The tip at this step's start (where mj_step evaluated the kinematics), in plain floats: every step.
        xp, xm = data.xpos[self._link].tolist(), data.xmat[self._link].tolist()
        B, n, L = self._surface
        depth = -sum((xp[i] + L * xm[3 * i] - B[i]) * n[i] for i in range(3))
        if depth > self._deepest:
            self._deepest = depth

    def _note_wall_contacts(self) -> None:
        """Fold the arm's contacts of the last MuJoCo step (its capsule against the wall: nothing else meets it)
        into ``wall_contact``; called only when its touch sensor reads a force."""
        data = self._data
        hits = np.flatnonzero((data.contact.geom == self._arm_geom).any(axis=1))
        if not len(hits):
            return
        mj = _mujoco()
        force, depth = 0.0, -math.inf
        for c in hits.tolist():
            mj.mj_contactForce(self._model, data, c, self._force6)
            force = max(force, abs(float(self._force6[0])))
            depth = max(depth, -float(data.contact.dist[c]) - TIP_CONTACT_RADIUS)
        w = self._wall
        t = self._step_count * self._dt
        self._wall = WallContact(force, 1e3 * depth, t) if w is None else WallContact(
            max(w.force_N, force), max(w.depth_mm, 1e3 * depth), w.first_s)

    @property
    def tip_depth_mm(self) -> float:
        """The deepest the tip went behind the target's surface plane so far, mm (0 if it never did), by MuJoCo's
        kinematics at every step: its true pitch and roll included (``ncsm.safety`` would need them from a
        planar record)."""
        return max(0.0, 1e3 * self._deepest) if math.isfinite(self._deepest) else 0.0

    @property
    def wall_contact(self) -> WallContact | None:
        """The arm's contact with the wall so far (largest normal force, deepest, first time), None if it never
        touched."""
        return self._wall

    def _servo(self, wheel_rate_cmd: ArrayLike, theta3_ref: float, theta3_rate_ref: float) -> None:
        """Drive update: the held voltages from the commands and the true joint states (as ``BuiltinPlant``)."""
        m, T = self._scenario.motors, self._servo_period
        rate = self._qvel[self._dof].tolist()
        for j in range(2):
            self._V[j], self._int_w[j] = wheel_rate_voltage(
                float(wheel_rate_cmd[j]), rate[j], self._int_w[j], m.rate_kp, m.rate_ki, T, m.voltage_limit
            )
        if not self._lo <= theta3_ref <= self._hi:
            theta3_ref, theta3_rate_ref = min(max(theta3_ref, self._lo), self._hi), 0.0
        a = self._scenario.arm
        self._V[2], self._int_a = joint_voltage(
            theta3_ref, theta3_rate_ref, self.theta3, rate[2], self._int_a, a.kp, a.ki, a.kd, T, m.voltage_limit
        )

    def _energies(self) -> tuple[float, float]:
        """MuJoCo's potential (gravity, all bodies) and kinetic energy (J) of the current state."""
        mj = _mujoco()
        mj.mj_forward(self._model, self._data)
        mj.mj_energyPos(self._model, self._data)
        mj.mj_energyVel(self._model, self._data)
        return float(self._data.energy[0]), float(self._data.energy[1])

    # ------------------------------------------------------------ rendering

    def render(self, camera_index: int, link: bool = True) -> NDArray[np.uint8]:
        """(H, W, 3) RGB frame of ``scenario.cameras[camera_index]`` in the current state, top row first.

        ``link=False`` leaves the arm's rod out (cues float), as ``ncsm.vision``'s
        renderer draws them: the rod hides part of a cue below it from cameras
        above. The first call per resolution opens an offscreen GL context
        (``close`` releases them).
        """
        mj = _mujoco()
        W, H = self._scenario.cameras[camera_index].resolution
        renderer = self._renderers.get((W, H))
        if renderer is None:
            try:
                renderer = self._renderers[(W, H)] = mj.Renderer(self._model, height=H, width=W)
            except mj.FatalError as e:
                raise MujocoUnavailableError(
                    f"no offscreen OpenGL context (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): set MUJOCO_GL=egl before "
                    "mujoco is first imported, and install EGL (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri)"
                ) from e
        mj.mj_forward(self._model, self._data)  # geometry of the current state (mj_step leaves it one step behind)
        option = mj.MjvOption()
        option.geomgroup[LINK_GROUP] = link
        renderer.update_scene(self._data, camera=camera_name(camera_index), scene_option=option)
        return renderer.render()

    def render_grey(self, camera_index: int, link: bool = True) -> NDArray[np.uint8]:
        """(H, W) grey frame: the ITU-R BT.601 luma of ``render``, rounded."""
        return np.rint(self.render(camera_index, link).astype(np.float32) @ GREY_WEIGHTS).astype(np.uint8)

    def close(self) -> None:
        """Release the offscreen GL contexts (rendering opens them again on demand)."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    # ------------------------------------------------------------ state (copies)

    @property
    def xml(self) -> str:
        """The generated MJCF of this plant (its timestep is dt / substeps)."""
        return self._xml

    @property
    def substeps(self) -> int:
        """MuJoCo steps per plant step dt."""
        return self._substeps

    @property
    def dt(self) -> float:
        """Physics step (s)."""
        return self._dt

    @property
    def t(self) -> float:
        """Simulated time (s)."""
        return self._step_count * self._dt

    @property
    def pose(self) -> Array:
        """(3,) x, y, φ of K in W (m, m, rad): the ground point under the axle midpoint, and the heading
        of x_K projected on the ground (not wrapped). Level cart: the cart body's origin."""
        w, qx, qy, qz = self._qpos_cart[3:7].tolist()
        r = self._scenario.platform.wheel_radius  # axle midpoint = body origin + R_WK (0, 0, r)
        return np.array([self._qpos_cart[0] + 2.0 * r * (qx * qz + w * qy), self._qpos_cart[1] + 2.0 * r * (qy * qz - w * qx),
                         self._phi])

    planar = False  # K is MuJoCo's cart body, which pitches and rolls: ``to_body`` reads its 3-D pose

    def to_body(self, p_W: Array, d_W: Array) -> tuple[Array, Array]:
        """A point p_W (3,) and a direction d_W (3,) of W in K now, by MuJoCo's pose of the cart body (its frame is
        K): includes the pitch, roll and sinkage that ``pose`` cannot carry."""
        mj = _mujoco()
        mj.mj_kinematics(self._model, self._data)
        R = self._data.xmat[self._cart_body].reshape(3, 3)  # R_WK
        return R.T @ (np.asarray(p_W, dtype=float) - self._data.xpos[self._cart_body]), R.T @ np.asarray(d_W, dtype=float)

    @property
    def tip(self) -> Array:
        """(3,) the arm's tip A in W (m) by MuJoCo's own kinematics: includes the cart's pitch, roll and sinkage,
        which ``pose`` (x, y, φ) cannot carry."""
        mj = _mujoco()
        mj.mj_kinematics(self._model, self._data)
        link = self._model.body(ARM_JOINT).id
        return self._data.xpos[link] + self._data.xmat[link].reshape(3, 3)[:, 0] * self._scenario.arm.length

    @property
    def wheel_angles(self) -> Array:
        """(2,) θ1 left, θ2 right (rad) since the start, relative to the cart."""
        return self._qpos[self._jq[:2]].copy()

    @property
    def wheel_rates(self) -> Array:
        """(2,) θ̇1, θ̇2 (rad/s) relative to the cart."""
        return self._qvel[self._wheel_dof].copy()

    @property
    def theta3(self) -> float:
        """Arm angle θ3 (rad)."""
        return float(self._qpos[self._jq[2]])

    @property
    def theta3_rate(self) -> float:
        """Arm rate θ̇3 (rad/s)."""
        return float(self._qvel[self._arm_dof])

    @property
    def currents(self) -> Array:
        """(3,) armature currents left, right, arm (A) at the end of the last step."""
        return np.array(self._i)

    @property
    def voltages(self) -> Array:
        """(3,) voltages held since the last servo instant: left, right, arm (V)."""
        return np.array(self._V)

    @property
    def energy(self) -> EnergyLedger:
        """Energy bookkeeping since the start (J).

        electrical_work, resistive_loss and magnetic are exact for the
        motor model; friction_loss is the wheels' viscous loss plus the work
        lost in the contacts (slip, contact damping); stop_loss the work lost in
        the arm's (soft) joint limits; kinetic and potential are MuJoCo's for the
        whole model (rotors as armature, gravity of every body, potential
        relative to the start). ``balance_error`` is then the integration error,
        first order in the MuJoCo step (docs/mujoco.md §5).
        """
        potential, kinetic = self._energies()
        m = self._scenario.motors
        magnetic = 0.5 * m.inductance * sum(x * x for x in self._i)
        return EnergyLedger(
            electrical_work=self._work,
            resistive_loss=m.resistance * self._emf_free - magnetic,
            friction_loss=self._scenario.platform.wheel_damping * self._spin - self._contact_work,
            stop_loss=-self._stop_work,
            kinetic=kinetic,
            magnetic=magnetic,
            potential=potential - self._potential0,
        )
