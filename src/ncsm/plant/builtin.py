"""``BuiltinPlant``: the true cart, wheel drives and arm, advanced in fixed steps dt.

Per step (all maps precomputed at construction):

1. At servo instants (every 1/``servo_rate_hz``) the drives sample the
   commands and the true joint states and set the voltages (``ncsm.plant.drives``);
   the voltages are held until the next servo instant.
2. Wheels: ξ = (i1, i2, θ̇1, θ̇2, V1, V2) advances by the exact exponential
   map (``ncsm.plant.discretize``), which also carries the held voltages.
3. Arm: ξ = (i3, θ̇3, θ3, V3, τ_g, τ̇_g) likewise, gravity as a ramp input
   (see ``ncsm.plant.arm.arm_system``), then the hard stops.

The per-step work is two small matrix–vector products written into a
preallocated history of ξ. Everything that is not fed back, the wheel angles,
the pose and the energy integrals, is computed from that history in blocks
(when the buffer is full or when they are read), vectorised:

- Δθ = ∫θ̇ and the charge ∫i of each step are exact linear maps of ξ; the
  electrical work is V·∫i, the Joule and friction losses exact quadratic forms.
- Pose: each step moves along the circular arc of its increments
  (``advance_pose``), exact when the wheel-rate ratio is constant over the
  step. The heading is exact always (φ − φ0 is linear in θ), so each step's
  displacement depends only on its start heading and increments and the
  positions are a sum. The position error per step is O(Δs² Δκ) for a
  curvature change Δκ over the step; the pose converges as dt², about 1e-7 m
  after a 5 s manoeuvre at dt = 1 ms (tests/test_plant_motion.py).

Joint limits: the drive clamps the reference θ3_r into ``Arm.limits_deg``
(software limits; the rate reference is zeroed while clamped), and the
mechanics has rigid, inelastic hard stops at the same angles. Impact: a step
that would carry θ3 past a limit ends with θ3 on the limit and an outward rate
set to zero, the removed kinetic and potential energy booked as ``stop_loss``
(currents unchanged). Contact: a step that starts on a limit with the net
torque N_a Km i3 + τ_g pushing outward uses the locked-rotor map
(``locked_arm_system``), so a joint pressed into its stop does no work and
loses no energy there; the contact is re-examined every step. A reference held
on a limit can leave the PID integral pressing the arm into the stop, as it
would on a real drive.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ncsm.geometry import cart_to_world
from ncsm.kinematics import advance_pose, body_rates, tip_point
from ncsm.plant.arm import (
    ARM_ANGLE,
    ARM_CURRENT,
    ARM_GRAVITY,
    ARM_GRAVITY_RATE,
    ARM_RATE,
    ARM_VOLTAGE,
    arm_kinetic_energy,
    arm_loss_weight,
    arm_potential_energy,
    arm_system,
    gravity_torque,
    gravity_torque_rate,
    locked_arm_system,
)
from ncsm.plant.discretize import exact_step
from ncsm.plant.drives import joint_voltage, wheel_rate_voltage
from ncsm.plant.dynamics import (
    WHEEL_CURRENTS,
    WHEEL_RATES,
    WHEEL_VOLTAGES,
    cart_kinetic_energy,
    magnetic_energy,
    wheel_loss_weights,
    wheel_system,
)
from ncsm.plant.interface import Array, EnergyLedger
from ncsm.scenario import Arm, Motors, Platform

BLOCK = 1024  # steps of history processed together (pose, wheel angles, energy)


class BuiltinPlant:
    """Cart on flat ground without slip, two PI wheel-rate drives, a PID-driven arm joint.

    Starts at rest at ``pose0`` (x, y, φ in W; m, m, rad) with the arm at
    ``theta3_0`` (rad, inside the limits) and zero currents. ``dt`` (s) must
    divide the servo period 1/``motors.servo_rate_hz``.
    """

    def __init__(self, platform: Platform, motors: Motors, arm: Arm, dt: float, pose0: ArrayLike,
                 theta3_0: float) -> None:
        ratio = 1.0 / (motors.servo_rate_hz * dt)
        if not dt > 0.0 or round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"dt = {dt} s must divide the servo period 1/servo_rate_hz = {1 / motors.servo_rate_hz} s")
        self._lo, self._hi = (math.radians(a) for a in arm.limits_deg)
        if not self._lo <= theta3_0 <= self._hi:
            raise ValueError(f"theta3_0 = {theta3_0} rad is outside the joint limits {arm.limits_deg} deg")
        self._platform, self._motors, self._arm = platform, motors, arm
        self._dt = float(dt)
        self._servo_every = round(ratio)
        self._servo_period = 1.0 / motors.servo_rate_hz

        wheel = exact_step(wheel_system(platform, motors), dt, wheel_loss_weights(platform, motors))
        self._Phi_w = wheel.transition
        self._Psi_theta = wheel.integral[WHEEL_RATES]  # Δθ1, Δθ2 (rad) over a step
        self._Psi_charge = wheel.integral[WHEEL_CURRENTS]  # ∫i1, ∫i2 (A·s) over a step
        self._W_w = wheel.quadratic  # (2, 6, 6): Joule, friction energy of a step (J)
        # Arm, free and held by a stop: transition, ∫i3 (A·s) and Joule energy (J) of a step.
        free = exact_step(arm_system(arm, motors), dt, [arm_loss_weight(motors)])
        held = exact_step(locked_arm_system(arm, motors), dt, [arm_loss_weight(motors)])
        self._Phi_a, self._Phi_a_held = free.transition, held.transition
        self._psi_a = (free.integral[ARM_CURRENT], held.integral[ARM_CURRENT])
        self._W_a = (free.quadratic[0], held.quadratic[0])
        self._k_arm = arm.gear_ratio * motors.torque_constant

        # History of ξ: row n is the current state, rows < n the starts of steps not yet processed.
        self._Xw = np.zeros((BLOCK + 1, 6))
        self._Xa = np.zeros((BLOCK + 1, 6))
        self._held = np.zeros(BLOCK, dtype=bool)  # arm step taken with the locked-rotor map
        self._n = 0
        self._n_pose = 0  # rows before this are integrated into the pose
        xa = self._Xa[0]
        xa[ARM_ANGLE] = theta3_0
        xa[ARM_GRAVITY] = gravity_torque(theta3_0, arm)
        self._theta3_0 = float(theta3_0)
        self._theta = np.zeros(2)  # wheel angles at history row _n_pose
        self._pose0 = np.array(pose0, dtype=float).reshape(3)
        self._pose = self._pose0.copy()  # pose at history row _n_pose
        self._int_w = [0.0, 0.0]
        self._int_a = 0.0
        self._k = 0
        self._work = 0.0
        self._joule = 0.0
        self._friction = 0.0
        self._stop = 0.0

    # ------------------------------------------------------------ stepping

    def step(self, wheel_rate_cmd: ArrayLike, theta3_ref: float, theta3_rate_ref: float) -> None:
        """Advance one dt. Commands: wheel rates (2,) rad/s; arm θ3_r (rad) and θ̇3_r (rad/s).

        The drives sample the commands only at servo instants.
        """
        n = self._n
        xw, xa = self._Xw[n], self._Xa[n]
        if self._k % self._servo_every == 0:
            self._servo(xw, xa, wheel_rate_cmd, float(theta3_ref), float(theta3_rate_ref))
        np.dot(self._Phi_w, xw, out=self._Xw[n + 1])
        Phi_a = self._Phi_a
        if (xa[ARM_ANGLE] == self._hi or xa[ARM_ANGLE] == self._lo) and self._pressed(xa):
            Phi_a = self._Phi_a_held
            self._held[n] = True
        np.dot(Phi_a, xa, out=self._Xa[n + 1])
        xa = self._Xa[n + 1]
        th3 = xa[ARM_ANGLE]
        if not self._lo <= th3 <= self._hi:
            th3 = self._hard_stop(xa)
        xa[ARM_GRAVITY] = gravity_torque(th3, self._arm)
        xa[ARM_GRAVITY_RATE] = gravity_torque_rate(th3, xa[ARM_RATE], self._arm)
        self._k += 1
        self._n = n + 1
        if self._n == BLOCK:
            self._restart_history()

    def _servo(self, xw: Array, xa: Array, wheel_rate_cmd: ArrayLike, theta3_ref: float,
               theta3_rate_ref: float) -> None:
        """Drive update: voltages into the current ξ rows from commands and measured joint states."""
        m, T, lim = self._motors, self._servo_period, self._motors.voltage_limit
        for j in range(2):
            xw[4 + j], self._int_w[j] = wheel_rate_voltage(
                float(wheel_rate_cmd[j]), float(xw[2 + j]), self._int_w[j], m.rate_kp, m.rate_ki, T, lim
            )
        if not self._lo <= theta3_ref <= self._hi:
            theta3_ref, theta3_rate_ref = min(max(theta3_ref, self._lo), self._hi), 0.0
        a = self._arm
        xa[ARM_VOLTAGE], self._int_a = joint_voltage(
            theta3_ref, theta3_rate_ref, float(xa[ARM_ANGLE]), float(xa[ARM_RATE]), self._int_a, a.kp, a.ki, a.kd,
            T, lim,
        )

    def _pressed(self, xa: Array) -> bool:
        """Whether the arm row ``xa``, on a limit, is held there: net torque and rate not inward."""
        outward = 1.0 if xa[ARM_ANGLE] == self._hi else -1.0
        torque = self._k_arm * xa[ARM_CURRENT] + xa[ARM_GRAVITY]
        return bool(outward * torque >= 0.0 and outward * xa[ARM_RATE] >= 0.0)

    def _hard_stop(self, xa: Array) -> float:
        """Inelastic stop on the arm row ``xa``: θ3 onto the limit, an outward rate to zero; books the lost energy."""
        arm, m = self._arm, self._motors
        th3, rate = float(xa[ARM_ANGLE]), float(xa[ARM_RATE])
        before = arm_kinetic_energy(rate, arm, m) + arm_potential_energy(th3, arm)
        limit = self._hi if th3 > self._hi else self._lo
        if (th3 - limit) * rate > 0.0:
            rate = 0.0
        xa[ARM_ANGLE], xa[ARM_RATE] = limit, rate
        self._stop += before - arm_kinetic_energy(rate, arm, m) - arm_potential_energy(limit, arm)
        return limit

    def _advance_pose(self) -> None:
        """Wheel angles and pose over the history rows not yet integrated (``_n_pose`` to ``_n``)."""
        m, n = self._n_pose, self._n
        if m == n:
            return
        p = self._platform
        dtheta = self._Xw[m:n] @ self._Psi_theta.T  # (k, 2) wheel-angle increment of each step
        theta = np.cumsum(dtheta, axis=0)
        theta += self._theta  # wheel angles at the end of each step
        phi = self._pose0[2] + body_rates(theta, p.wheel_radius, p.track)[1]
        starts = np.zeros((n - m, 3))
        starts[0, 2] = self._pose[2]
        starts[1:, 2] = phi[:-1]
        moves = advance_pose(starts, dtheta, p.wheel_radius, p.track).sum(axis=0)
        self._pose = np.array([self._pose[0] + moves[0], self._pose[1] + moves[1], phi[-1]])
        self._theta = theta[-1]
        self._n_pose = n

    def _restart_history(self) -> None:
        """Energy integrals over all history rows (after the pose); then the current row becomes row 0."""
        self._advance_pose()
        n = self._n
        Xw, Xa = self._Xw[:n], self._Xa[:n]
        self._work += float(np.sum(Xw[:, WHEEL_VOLTAGES] * (Xw @ self._Psi_charge.T)))
        losses = np.einsum("ki,jil,kl->j", Xw, self._W_w, Xw)
        self._joule += float(losses[0])
        self._friction += float(losses[1])
        held = self._held[:n]
        for rows, psi, W in zip((Xa[~held], Xa[held]), self._psi_a, self._W_a, strict=True):
            self._work += float(rows[:, ARM_VOLTAGE] @ (rows @ psi))
            self._joule += float(np.einsum("ki,il,kl->", rows, W, rows))
        self._Xw[0] = self._Xw[n]
        self._Xa[0] = self._Xa[n]
        held[:] = False
        self._n = self._n_pose = 0

    # ------------------------------------------------------------ state (copies)

    @property
    def dt(self) -> float:
        """Physics step (s)."""
        return self._dt

    @property
    def t(self) -> float:
        """Simulated time (s)."""
        return self._k * self._dt

    @property
    def pose(self) -> Array:
        """(3,) x, y, φ of K in W (m, m, rad); φ is not wrapped."""
        self._advance_pose()
        return self._pose.copy()

    @property
    def wheel_angles(self) -> Array:
        """(2,) θ1 left, θ2 right (rad) since the start."""
        self._advance_pose()
        return self._theta.copy()

    @property
    def wheel_rates(self) -> Array:
        """(2,) θ̇1, θ̇2 (rad/s)."""
        return self._Xw[self._n, WHEEL_RATES].copy()

    @property
    def theta3(self) -> float:
        """Arm angle θ3 (rad)."""
        return float(self._Xa[self._n, ARM_ANGLE])

    @property
    def tip(self) -> Array:
        """(3,) the true tip A in W (m): the arm's kinematics at θ3 placed at the current pose (flat ground)."""
        return cart_to_world(self.pose, tip_point(self.theta3, self._arm.pivot, self._arm.length))

    @property
    def theta3_rate(self) -> float:
        """Arm rate θ̇3 (rad/s)."""
        return float(self._Xa[self._n, ARM_RATE])

    @property
    def currents(self) -> Array:
        """(3,) armature currents left, right, arm (A)."""
        xw, xa = self._Xw[self._n], self._Xa[self._n]
        return np.array([xw[0], xw[1], xa[ARM_CURRENT]])

    @property
    def voltages(self) -> Array:
        """(3,) voltages held since the last servo instant: left, right, arm (V)."""
        xw, xa = self._Xw[self._n], self._Xa[self._n]
        return np.array([xw[4], xw[5], xa[ARM_VOLTAGE]])

    @property
    def energy(self) -> EnergyLedger:
        """Energy bookkeeping since the start (J)."""
        self._restart_history()
        p, m, a = self._platform, self._motors, self._arm
        return EnergyLedger(
            electrical_work=self._work,
            resistive_loss=self._joule,
            friction_loss=self._friction,
            stop_loss=self._stop,
            kinetic=float(cart_kinetic_energy(self.wheel_rates, p, m)) + arm_kinetic_energy(self.theta3_rate, a, m),
            magnetic=float(magnetic_energy(self.currents, m)),
            potential=arm_potential_energy(self.theta3, a) - arm_potential_energy(self._theta3_0, a),
        )
