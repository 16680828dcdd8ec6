"""``BuiltinPlant``: the true cart, wheel drives and arm, advanced in fixed steps dt by one compiled kernel.

Per step (all maps precomputed at construction; ``_advance`` runs n steps in one call):

1. At servo instants (every 1/``servo_rate_hz``) the drives sample the
   commands and the true joint states and set the voltages (``ncsm.plant.drives``);
   the voltages are held until the next servo instant. The arm reference is
   extrapolated along its rate, θ3_r(t) = θ3_r + θ̇3_r (t − t_r), so a smooth plan
   stays smooth between controller calls.
2. Wheels: ξ = (i1, i2, θ̇1, θ̇2, V1, V2) advances by the exact exponential
   map (``ncsm.plant.discretize``), which also carries the held voltages.
3. Arm: ξ = (i3, θ̇3, θ3, V3, τ_g, τ̇_g) likewise, gravity as a ramp input
   (see ``ncsm.plant.arm.arm_system``), then the hard stops.
4. Everything that is not fed back follows from the step's start state by exact
   linear maps: the wheel-angle increments Δθ = ∫θ̇ and the charge ∫i; the
   electrical work V·∫i and the Joule and friction losses as exact quadratic
   forms (Van Loan).
5. Pose: the step moves along the circular arc of its increments
   (``ncsm.kinematics.arc_step``), exact when the wheel-rate ratio is constant
   over the step. The heading is exact always (φ − φ0 = −(r/b)(θ1 − θ2) is
   linear in θ). The position error per step is O(Δs² Δκ) for a curvature
   change Δκ over the step; the pose converges as dt², about 1e-7 m after a 5 s
   manoeuvre at dt = 1 ms (tests/test_plant_motion.py).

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

State: one float64 vector (layout below) that the kernel updates in place; the
properties read it (copies).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ncsm.geometry import cart_to_world
from ncsm.jit import kernel
from ncsm.kinematics import arc_step, tip_point
from ncsm.plant.arm import (
    ARM_ANGLE,
    ARM_CURRENT,
    ARM_GRAVITY,
    ARM_GRAVITY_RATE,
    ARM_RATE,
    ARM_VOLTAGE,
    arm_inertia,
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
    cart_kinetic_energy,
    magnetic_energy,
    wheel_loss_weights,
    wheel_system,
)
from ncsm.plant.interface import Array, EnergyLedger
from ncsm.scenario import Arm, Motors, Platform

# Layout of the state vector.
XW = 0  # 6 entries: wheels' ξ (i1, i2, θ̇1, θ̇2, V1, V2)
XA = 6  # 6 entries: arm's ξ (i3, θ̇3, θ3, V3, τ_g, τ̇_g), offsets ARM_* of ncsm.plant.arm
INT_W = 12  # 2 entries: wheel-rate PI integrals (rad)
INT_A = 14  # arm PID integral (rad·s)
THETA = 15  # 2 entries: wheel angles θ1, θ2 (rad)
POSE = 17  # 3 entries: x, y, φ of K in W (m, m, rad)
WORK, JOULE, FRICTION, STOP = 20, 21, 22, 23  # energy integrals (J)
STEP = 24  # steps taken (an integer, exact in a float64 up to 2^53)
STATE_SIZE = 25


class _Maps(NamedTuple):
    """Everything the step kernel needs besides the state (built once per plant)."""

    Phi_w: Array  # (6, 6) wheels' transition
    Psi_theta: Array  # (2, 6) Δθ1, Δθ2 of a step (rad)
    Psi_charge: Array  # (2, 6) ∫i1, ∫i2 of a step (A·s)
    W_w: Array  # (2, 6, 6) Joule, friction energy of a step (J)
    Phi_a: Array  # (2, 6, 6) arm's transition: free, held by a stop
    psi_a: Array  # (2, 6) ∫i3 of a step (A·s): free, held
    W_a: Array  # (2, 6, 6) arm's Joule energy of a step (J): free, held
    servo_every: int
    servo_period: float  # s
    dt: float  # s
    voltage_limit: float  # V
    rate_kp: float
    rate_ki: float
    kp: float
    ki: float
    kd: float
    lo: float  # rad
    hi: float  # rad
    k_arm: float  # N·m/A, N_a Km
    inertia_arm: float  # kg·m², J_a
    arm_mass: float  # kg
    arm_length: float  # m
    wheel_radius: float  # m
    track: float  # m
    phi0: float  # rad, start heading


@kernel
def _dot(a: Array, x: Array) -> float:
    """a·x for two vectors of six (a loop: NumPy's dot would allocate and dispatch per call)."""
    total = 0.0
    for i in range(6):
        total += a[i] * x[i]
    return total


@kernel
def _quadratic(W: Array, x: Array) -> float:
    """xᵀ W x for a (6, 6) W and a (6,) x."""
    total = 0.0
    for i in range(6):
        total += x[i] * _dot(W[i], x)
    return total


@kernel
def _advance(S: Array, m: _Maps, n: int, w1: float, w2: float, theta3_ref: float, theta3_rate_ref: float,
             t_ref: float) -> None:
    """Advance the state S by n steps under wheel-rate commands (w1, w2) rad/s and the arm reference
    θ3_r(t) = theta3_ref + theta3_rate_ref (t − t_ref) (rad, rad/s, s), extrapolated to each servo instant."""
    xw = S[XW:XW + 6]
    xa = S[XA:XA + 6]
    new = np.empty(6)
    for _ in range(n):
        k = int(S[STEP])
        if k % m.servo_every == 0:
            T, lim = m.servo_period, m.voltage_limit
            xw[4], S[INT_W] = wheel_rate_voltage(w1, xw[2], S[INT_W], m.rate_kp, m.rate_ki, T, lim)
            xw[5], S[INT_W + 1] = wheel_rate_voltage(w2, xw[3], S[INT_W + 1], m.rate_kp, m.rate_ki, T, lim)
            ref = theta3_ref + theta3_rate_ref * (k * m.dt - t_ref)
            rate = theta3_rate_ref
            if not m.lo <= ref <= m.hi:
                ref, rate = min(max(ref, m.lo), m.hi), 0.0
            xa[ARM_VOLTAGE], S[INT_A] = joint_voltage(ref, rate, xa[ARM_ANGLE], xa[ARM_RATE], S[INT_A], m.kp, m.ki,
                                                      m.kd, T, lim)
        # Energy and wheel angles over the step, from its start state.
        d1, d2 = _dot(m.Psi_theta[0], xw), _dot(m.Psi_theta[1], xw)
        S[THETA] += d1
        S[THETA + 1] += d2
        S[WORK] += xw[4] * _dot(m.Psi_charge[0], xw) + xw[5] * _dot(m.Psi_charge[1], xw)
        S[JOULE] += _quadratic(m.W_w[0], xw)
        S[FRICTION] += _quadratic(m.W_w[1], xw)
        # Pose: the arc of this step's increments from its start heading; the heading from the wheel angles.
        S[POSE], S[POSE + 1], _ = arc_step(S[POSE], S[POSE + 1], S[POSE + 2], d1, d2, m.wheel_radius, m.track)
        S[POSE + 2] = m.phi0 - (m.wheel_radius / m.track) * (S[THETA] - S[THETA + 1])
        for i in range(6):
            new[i] = _dot(m.Phi_w[i], xw)
        xw[:] = new
        # Arm: free, or held by the stop it starts on when the net torque and the rate push outward.
        held = 0
        th = xa[ARM_ANGLE]
        if th == m.hi or th == m.lo:
            outward = 1.0 if th == m.hi else -1.0
            torque = m.k_arm * xa[ARM_CURRENT] + xa[ARM_GRAVITY]
            if outward * torque >= 0.0 and outward * xa[ARM_RATE] >= 0.0:
                held = 1
        S[WORK] += xa[ARM_VOLTAGE] * _dot(m.psi_a[held], xa)
        S[JOULE] += _quadratic(m.W_a[held], xa)
        for i in range(6):
            new[i] = _dot(m.Phi_a[held, i], xa)
        xa[:] = new
        th = xa[ARM_ANGLE]
        if not m.lo <= th <= m.hi:  # inelastic hard stop: θ3 onto the limit, an outward rate to zero
            rate = xa[ARM_RATE]
            before = 0.5 * m.inertia_arm * rate * rate + arm_potential_energy(th, m.arm_mass, m.arm_length)
            limit = m.hi if th > m.hi else m.lo
            if (th - limit) * rate > 0.0:
                rate = 0.0
            xa[ARM_ANGLE], xa[ARM_RATE] = limit, rate
            S[STOP] += before - 0.5 * m.inertia_arm * rate * rate - arm_potential_energy(limit, m.arm_mass,
                                                                                           m.arm_length)
            th = limit
        xa[ARM_GRAVITY] = gravity_torque(th, m.arm_mass, m.arm_length)
        xa[ARM_GRAVITY_RATE] = gravity_torque_rate(th, xa[ARM_RATE], m.arm_mass, m.arm_length)
        S[STEP] = k + 1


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
        lo, hi = (math.radians(a) for a in arm.limits_deg)
        if not lo <= theta3_0 <= hi:
            raise ValueError(f"theta3_0 = {theta3_0} rad is outside the joint limits {arm.limits_deg} deg")
        self._platform, self._motors, self._arm = platform, motors, arm
        pose0 = np.array(pose0, dtype=float).reshape(3)
        wheel = exact_step(wheel_system(platform, motors), dt, wheel_loss_weights(platform, motors))
        free = exact_step(arm_system(arm, motors), dt, [arm_loss_weight(motors)])
        held = exact_step(locked_arm_system(arm, motors), dt, [arm_loss_weight(motors)])
        self._maps = _Maps(
            Phi_w=wheel.transition,
            Psi_theta=np.ascontiguousarray(wheel.integral[WHEEL_RATES]),
            Psi_charge=np.ascontiguousarray(wheel.integral[WHEEL_CURRENTS]),
            W_w=wheel.quadratic,
            Phi_a=np.stack([free.transition, held.transition]),
            psi_a=np.stack([free.integral[ARM_CURRENT], held.integral[ARM_CURRENT]]),
            W_a=np.stack([free.quadratic[0], held.quadratic[0]]),
            servo_every=round(ratio),
            servo_period=1.0 / motors.servo_rate_hz,
            dt=float(dt),
            voltage_limit=motors.voltage_limit,
            rate_kp=motors.rate_kp,
            rate_ki=motors.rate_ki,
            kp=arm.kp,
            ki=arm.ki,
            kd=arm.kd,
            lo=lo,
            hi=hi,
            k_arm=arm.gear_ratio * motors.torque_constant,
            inertia_arm=arm_inertia(arm, motors),
            arm_mass=arm.mass,
            arm_length=arm.length,
            wheel_radius=platform.wheel_radius,
            track=platform.track,
            phi0=float(pose0[2]),
        )
        self._S = np.zeros(STATE_SIZE)
        self._S[XA + ARM_ANGLE] = theta3_0
        self._S[XA + ARM_GRAVITY] = gravity_torque(theta3_0, arm.mass, arm.length)
        self._S[POSE:POSE + 3] = pose0
        self._theta3_0 = float(theta3_0)

    # ------------------------------------------------------------ stepping

    def advance(self, n: int, wheel_rate_cmd: ArrayLike, theta3_ref: float, theta3_rate_ref: float,
                t_ref: float) -> None:
        """Advance n steps of dt. Commands: wheel rates (2,) rad/s, held; the arm reference
        θ3_r(t) = theta3_ref + theta3_rate_ref·(t − t_ref) (rad, rad/s, s). The drives sample them at servo instants."""
        w1, w2 = wheel_rate_cmd
        _advance(self._S, self._maps, int(n), float(w1), float(w2), float(theta3_ref), float(theta3_rate_ref),
                 float(t_ref))

    def step(self, wheel_rate_cmd: ArrayLike, theta3_ref: float, theta3_rate_ref: float) -> None:
        """Advance one dt with θ3_r = ``theta3_ref`` held at this step (``advance`` of one step)."""
        self.advance(1, wheel_rate_cmd, theta3_ref, theta3_rate_ref, self.t)

    # ------------------------------------------------------------ state (copies)

    @property
    def dt(self) -> float:
        """Physics step (s)."""
        return self._maps.dt

    @property
    def steps(self) -> int:
        """Steps taken since the start."""
        return int(self._S[STEP])

    @property
    def t(self) -> float:
        """Simulated time (s)."""
        return self.steps * self._maps.dt

    @property
    def pose(self) -> Array:
        """(3,) x, y, φ of K in W (m, m, rad); φ is not wrapped."""
        return self._S[POSE:POSE + 3].copy()

    @property
    def wheel_angles(self) -> Array:
        """(2,) θ1 left, θ2 right (rad) since the start."""
        return self._S[THETA:THETA + 2].copy()

    @property
    def wheel_rates(self) -> Array:
        """(2,) θ̇1, θ̇2 (rad/s)."""
        return self._S[XW + 2:XW + 4].copy()

    @property
    def theta3(self) -> float:
        """Arm angle θ3 (rad)."""
        return float(self._S[XA + ARM_ANGLE])

    @property
    def tip(self) -> Array:
        """(3,) the true tip A in W (m): the arm's kinematics at θ3 placed at the current pose (flat ground)."""
        return cart_to_world(self.pose, tip_point(self.theta3, self._arm.pivot, self._arm.length))

    @property
    def theta3_rate(self) -> float:
        """Arm rate θ̇3 (rad/s)."""
        return float(self._S[XA + ARM_RATE])

    @property
    def currents(self) -> Array:
        """(3,) armature currents left, right, arm (A)."""
        return np.array([self._S[XW], self._S[XW + 1], self._S[XA + ARM_CURRENT]])

    @property
    def voltages(self) -> Array:
        """(3,) voltages held since the last servo instant: left, right, arm (V)."""
        return np.array([self._S[XW + 4], self._S[XW + 5], self._S[XA + ARM_VOLTAGE]])

    @property
    def energy(self) -> EnergyLedger:
        """Energy bookkeeping since the start (J)."""
        p, m, a, S = self._platform, self._motors, self._arm, self._S
        return EnergyLedger(
            electrical_work=float(S[WORK]),
            resistive_loss=float(S[JOULE]),
            friction_loss=float(S[FRICTION]),
            stop_loss=float(S[STOP]),
            kinetic=float(cart_kinetic_energy(self.wheel_rates, p, m)) + 0.5 * self._maps.inertia_arm * self.theta3_rate**2,
            magnetic=float(magnetic_energy(self.currents, m)),
            potential=arm_potential_energy(self.theta3, a.mass, a.length) - arm_potential_energy(self._theta3_0, a.mass,
                                                                                                   a.length),
        )
