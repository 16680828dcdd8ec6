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
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from ncsm.geometry import world_to_cart_point
from ncsm.jit import kernel
from ncsm.kinematics import arc_step, tip_point
from ncsm.plant.arm import (
    ARM_ANGLE,
    ARM_CURRENT,
    ARM_GRAVITY,
    ARM_GRAVITY_RATE,
    ARM_RATE,
    ARM_VOLTAGE,
    STANDARD_GRAVITY,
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
    TRACTION_BODY,
    TRACTION_CURRENTS,
    TRACTION_RATES,
    TRACTION_SIZE,
    WHEEL_CURRENTS,
    WHEEL_RATES,
    cart_kinetic_energy,
    generalised_mass,
    magnetic_energy,
    mass_matrix,
    traction_loss_weights,
    traction_system,
    wheel_loss_weights,
    wheel_system,
)
from ncsm.plant.interface import (
    OBS_SIZE,
    TICK_OBS,
    TICK_RATE_REF,
    TICK_REF,
    TICK_SIZE,
    TICK_T,
    TICK_WHEEL_RATES,
    Array,
    EnergyLedger,
    encoder_reading,
    sane,
)
from ncsm.plant.terrain import Terrain, body_to_world, ground_load
from ncsm.scenario import Arm, Motors, PlantConfig, Platform
from ncsm.trajectory import Quintic, WheelPlan, quintic_at, tracked_rates

# Layout of the state vector.
XW = 0  # 6 entries: wheels' ξ (i1, i2, θ̇1, θ̇2, V1, V2)
XA = 6  # 6 entries: arm's ξ (i3, θ̇3, θ3, V3, τ_g, τ̇_g), offsets ARM_* of ncsm.plant.arm
INT_W = 12  # 2 entries: wheel-rate PI integrals (rad)
INT_A = 14  # arm PID integral (rad·s)
THETA = 15  # 2 entries: wheel angles θ1, θ2 (rad)
POSE = 17  # 3 entries: x, y, φ of K in W (m, m, rad)
WORK, JOULE, FRICTION, STOP = 20, 21, 22, 23  # energy integrals (J)
STEP = 24  # steps taken (an integer, exact in a float64 up to 2^53)
XS = 25  # TRACTION_SIZE entries: with slip, the traction ξ (ncsm.plant.dynamics.TRACTION_*)
SLIDING = XS + TRACTION_SIZE  # 2 entries: 1.0 while wheel i slides, else 0.0
SOFT = SLIDING + 2  # 2 entries: 1.0 while wheel i is on a slip burst's soft ground, else 0.0
SLIP = SOFT + 2  # energy the ground dissipated: slipping contacts, soft ground's drag, grip impacts (J)
BURST = SLIP + 1  # 2 entries: per wheel, the index of its first burst that has not ended
GROUND = BURST + 2  # 3 entries, on uneven ground at the current pose (``_ground``): the slope's generalised forces
# on the wheels Q1, Q2 (N·m) and the horizontal share of the wheels' travel, 1/√(1 + (∂z_g/∂s)²)
OBS = GROUND + 3  # OBS_SIZE entries: the observation (ncsm.plant.interface.OBS_*), written after every advance
STATE_SIZE = OBS + OBS_SIZE

# Layout of the maps vector: everything the step kernel needs besides the state, in one array (a kernel
# call then checks one argument's type, not thirty).
PHI_W = 0  # (6, 6) wheels' transition
PSI_THETA = 36  # (2, 6) Δθ1, Δθ2 of a step (rad)
PSI_CHARGE = 48  # (2, 6) ∫i1, ∫i2 of a step (A·s)
W_W = 60  # (2, 6, 6) Joule, friction energy of a step (J)
PHI_A = 132  # (2, 6, 6) arm's transition: free, held by a stop
PSI_A = 204  # (2, 6) ∫i3 of a step (A·s): free, held
W_A = 216  # (2, 6, 6) arm's Joule energy of a step (J): free, held
(SERVO_EVERY, SERVO_PERIOD, DT, VOLTAGE_LIMIT, RATE_KP, RATE_KI, KP, KI, KD, LO, HI, K_ARM, INERTIA_ARM, ARM_MASS,
 ARM_LENGTH, WHEEL_RADIUS, TRACK, PHI0) = range(288, 306)  # scalars: servo steps, s, s, V, gains, rad, N·m/A, …
# With slip (``Traction``): a flag, μ, the soft ground's creep c_g and drag k_rr (N·s/m), the load N per wheel
# (N), the bursts' offset and count per wheel, the generalised inverse mass diag(M)⁻¹ (4: 1/Jw, 1/Jw, 1/m,
# 1/(J + 2 I2)).
TRACTION, MU, CREEP, DRAG, LOAD, BURSTS, N_BURSTS = range(306, 313)
INV_MASS = 313
# On uneven ground (``Terrain``): a flag, the height field's offset in the maps and its wave count, the weight
# m g (N) and the rolling wheels' inverse mass matrix M⁻¹ (its entries (1, 1) and (1, 2), 1/(kg·m²)).
TERRAIN, WAVES, N_WAVES, WEIGHT, M_INV = range(317, 322)
MAPS_SIZE = 323
# The traction block at MAPS_SIZE (slip only): per mode (wheel 1's state + 4 × wheel 2's, a state being
# sliding + 2 × on soft ground) the (10, 10) transition, the rows of ∫θ̇ (2), ∫(v, ω) (2) and ∫(i1, i2) (2)
# over a step, the Joule, friction and ground-loss forms (3, 10, 10) and the rows of the gripping wheels'
# ground forces averaged over the step (2: a wheel whose drive is about to push hard slides from the step it
# starts pushing in, not one step late); then the bursts, per wheel K × (start, end) s.
TR_PHI, TR_THETA, TR_BODY, TR_CHARGE, TR_W, TR_FORCES = 0, 100, 120, 140, 160, 460
TR_MODE = 480
N_MODES = 16


# The step kernel indexes the state and maps vectors directly (offsets above): slicing them into views
# inside the loop costs more than the arithmetic of a step.

@kernel
def _dot(m: Array, row: int, S: Array, x: int, n: int = 6) -> float:
    """Σ_i m[row + i] S[x + i] over n entries: a row of a map times one of the state's ξ."""
    total = 0.0
    for i in range(n):
        total += m[row + i] * S[x + i]
    return total


@kernel
def _quadratic(m: Array, W: int, S: Array, x: int, n: int = 6) -> float:
    """ξᵀ W ξ for the (n, n) W at m[W:] and ξ = S[x:x + n]."""
    total = 0.0
    for i in range(n):
        total += S[x + i] * _dot(m, W + n * i, S, x, n)
    return total


@kernel
def _transition_n(m: Array, Phi: int, S: Array, x: int, n: int) -> None:
    """ξ ← Φ ξ in place, for the (n, n) Φ at m[Phi:] and ξ = S[x:x + n] (n ≤ 16)."""
    out = np.empty(16)
    for i in range(n):
        out[i] = _dot(m, Phi + n * i, S, x, n)
    for i in range(n):
        S[x + i] = out[i]


@kernel
def _transition(m: Array, Phi: int, S: Array, x: int) -> None:
    """ξ ← Φ ξ in place, for the (6, 6) Φ at m[Phi:] and ξ = S[x:x + 6]."""
    x0, x1, x2, x3, x4, x5 = _dot(m, Phi, S, x), _dot(m, Phi + 6, S, x), _dot(m, Phi + 12, S, x), \
        _dot(m, Phi + 18, S, x), _dot(m, Phi + 24, S, x), _dot(m, Phi + 30, S, x)
    S[x], S[x + 1], S[x + 2], S[x + 3], S[x + 4], S[x + 5] = x0, x1, x2, x3, x4, x5


@kernel
def _advance(S: Array, m: Array, n: int, w1: float, w2: float, theta3_ref: float, theta3_rate_ref: float,
             t_ref: float, plan: Array, every: int, ticks: Array, wheels: Array, gain: float, deadband: float,
             resolution: float) -> bool:
    """Advance the state S by n steps of the plant with maps m (``BuiltinPlant.advance``); ``plan`` is empty
    or a plan's 8 coefficients, ``wheels`` empty or a ``WheelPlan``'s (2, 8) with its gain and deadband, read
    through encoders of ``resolution``. Returns whether the state stayed sane (``ncsm.plant.interface.sane``)."""
    servo_every, dt, lo, hi = int(m[SERVO_EVERY]), m[DT], m[LO], m[HI]
    mass, length, inertia = m[ARM_MASS], m[ARM_LENGTH], m[INERTIA_ARM]
    A = XA  # the arm's ξ
    k0 = int(S[STEP])
    row = 0
    for _ in range(n):
        k = int(S[STEP])
        if every > 0 and k != k0 and k % every == 0:  # a tick inside the window: resample, observe
            t = k * dt
            if plan.shape[0] == 8:
                theta3_ref, theta3_rate_ref, _ = quintic_at(plan, t)
                t_ref = t
            if wheels.shape[0] == 2:
                w1, w2 = tracked_rates(wheels, t, encoder_reading(S[THETA], resolution),
                                       encoder_reading(S[THETA + 1], resolution), gain, deadband)
            if row < ticks.shape[0]:
                _observe(S)
                ticks[row, TICK_T] = t
                ticks[row, TICK_OBS:TICK_OBS + OBS_SIZE] = S[OBS:]
                ticks[row, TICK_REF] = theta3_ref + theta3_rate_ref * (t - t_ref)
                ticks[row, TICK_RATE_REF] = theta3_rate_ref
                ticks[row, TICK_WHEEL_RATES] = w1
                ticks[row, TICK_WHEEL_RATES + 1] = w2
                row += 1
        if k % servo_every == 0:
            T, lim = m[SERVO_PERIOD], m[VOLTAGE_LIMIT]
            S[XW + 4], S[INT_W] = wheel_rate_voltage(w1, S[XW + 2], S[INT_W], m[RATE_KP], m[RATE_KI], T, lim)
            S[XW + 5], S[INT_W + 1] = wheel_rate_voltage(w2, S[XW + 3], S[INT_W + 1], m[RATE_KP], m[RATE_KI], T, lim)
            ref = theta3_ref + theta3_rate_ref * (k * dt - t_ref)
            rate = theta3_rate_ref
            if not lo <= ref <= hi:
                ref, rate = min(max(ref, lo), hi), 0.0
            S[A + ARM_VOLTAGE], S[INT_A] = joint_voltage(ref, rate, S[A + ARM_ANGLE], S[A + ARM_RATE], S[INT_A], m[KP],
                                                         m[KI], m[KD], T, lim)
        if m[TRACTION] > 0.0:
            _traction_step(S, m, k * dt)
        else:
            _roll(S, m)
        # Arm: free, or held by the stop it starts on when the net torque and the rate push outward.
        held = 0
        th = S[A + ARM_ANGLE]
        if th == hi or th == lo:
            outward = 1.0 if th == hi else -1.0
            torque = m[K_ARM] * S[A + ARM_CURRENT] + S[A + ARM_GRAVITY]
            if outward * torque >= 0.0 and outward * S[A + ARM_RATE] >= 0.0:
                held = 1
        S[WORK] += S[A + ARM_VOLTAGE] * _dot(m, PSI_A + 6 * held, S, A)
        S[JOULE] += _quadratic(m, W_A + 36 * held, S, A)
        _transition(m, PHI_A + 36 * held, S, A)
        th = S[A + ARM_ANGLE]
        if not lo <= th <= hi:  # inelastic hard stop: θ3 onto the limit, an outward rate to zero
            rate = S[A + ARM_RATE]
            before = 0.5 * inertia * rate * rate + arm_potential_energy(th, mass, length)
            limit = hi if th > hi else lo
            if (th - limit) * rate > 0.0:
                rate = 0.0
            S[A + ARM_ANGLE], S[A + ARM_RATE] = limit, rate
            S[STOP] += before - 0.5 * inertia * rate * rate - arm_potential_energy(limit, mass, length)
            th = limit
        S[A + ARM_GRAVITY] = gravity_torque(th, mass, length)
        S[A + ARM_GRAVITY_RATE] = gravity_torque_rate(th, S[A + ARM_RATE], mass, length)
        S[STEP] = k + 1
    _observe(S)
    return sane(S[POSE], S[POSE + 1], S[POSE + 2], S[XA + ARM_ANGLE])


@kernel
def _roll(S: Array, m: Array) -> None:
    """One step of the wheels rolling without slip: energy, wheel angles and pose from the step's start state."""
    r, b = m[WHEEL_RADIUS], m[TRACK]
    terrain = m[TERRAIN] > 0.0
    if terrain:  # the slope's pull as half kicks around the step (Strang: second order in dt)
        _slope_kick(S, m)
    d1, d2 = _dot(m, PSI_THETA, S, XW), _dot(m, PSI_THETA + 6, S, XW)
    S[THETA] += d1
    S[THETA + 1] += d2
    S[WORK] += S[XW + 4] * _dot(m, PSI_CHARGE, S, XW) + S[XW + 5] * _dot(m, PSI_CHARGE + 6, S, XW)
    S[JOULE] += _quadratic(m, W_W, S, XW)
    S[FRICTION] += _quadratic(m, W_W + 36, S, XW)
    # Pose: the arc of this step's increments from its start heading; the heading from the wheel angles.
    if terrain:
        _tilted_step(S, d1, d2, r, b, S[GROUND + 2])
    else:
        S[POSE], S[POSE + 1], _ = arc_step(S[POSE], S[POSE + 1], S[POSE + 2], d1, d2, r, b)
    S[POSE + 2] = m[PHI0] - (r / b) * (S[THETA] - S[THETA + 1])
    _transition(m, PHI_W, S, XW)
    if terrain:
        _ground(S, m)
        _slope_kick(S, m)


@kernel
def _slope_kick(S: Array, m: Array) -> None:
    """Half a step's change of the rolling wheels' rates, M⁻¹ Q dt/2, under the slope's forces S[GROUND:]."""
    h = 0.5 * m[DT]
    a, c = m[M_INV], m[M_INV + 1]
    q1, q2 = S[GROUND], S[GROUND + 1]
    S[XW + 2] += h * (a * q1 + c * q2)
    S[XW + 3] += h * (c * q1 + a * q2)


@kernel
def _ground(S: Array, m: Array) -> None:
    """S[GROUND:] at the current pose: Q_i = −∂(m g z_g)/∂θ_i through the rolling constraints (travel
    share · r/2 along the heading, ∓ r/b in yaw; ``ncsm.plant.terrain.ground_load``) and the share."""
    K = int(m[N_WAVES])
    waves = m[int(m[WAVES]):int(m[WAVES]) + 4 * K].reshape((K, 4))
    _, dz_ds, dz_dphi = ground_load(waves, m[TRACK], S[POSE], S[POSE + 1], S[POSE + 2])
    share = 1.0 / math.sqrt(1.0 + dz_ds * dz_ds)
    r, b, w = m[WHEEL_RADIUS], m[TRACK], m[WEIGHT]
    along, turn = share * 0.5 * r * dz_ds, (r / b) * dz_dphi
    S[GROUND], S[GROUND + 1], S[GROUND + 2] = -w * (along - turn), -w * (along + turn), share


@kernel
def _tilted_step(S: Array, d1: float, d2: float, r: float, b: float, share: float) -> None:
    """The planar position after wheel increments (d1, d2) on sloping ground: the arc's chord, rolled along
    the ground, shrinks to its horizontal ``share``. The heading's change is kept (its tilt correction is
    second order in the slope)."""
    x, y = S[POSE], S[POSE + 1]
    x1, y1, _ = arc_step(x, y, S[POSE + 2], d1, d2, r, b)
    S[POSE], S[POSE + 1] = x + share * (x1 - x), y + share * (y1 - y)


@kernel
def _slip(S: Array, m: Array, i: int) -> float:
    """σ_i = r θ̇_i − (v ∓ ωb/2) (m/s): wheel i's contact slip (``ncsm.plant.dynamics.contact_rows``)."""
    side = 1.0 if i == 0 else -1.0
    return m[WHEEL_RADIUS] * S[XS + 2 + i] - S[XS + 4] + side * 0.5 * m[TRACK] * S[XS + 5]


@kernel
def _in_burst(S: Array, m: Array, i: int, t: float) -> bool:
    """Whether wheel i is inside one of its slip bursts at t (s)."""
    K = int(m[N_BURSTS])
    base = int(m[BURSTS]) + 2 * K * i
    p = int(S[BURST + i])
    while p < K and m[base + 2 * p + 1] <= t:
        p += 1
    S[BURST + i] = p
    return p < K and m[base + 2 * p] <= t


@kernel
def _mode_base(S: Array) -> int:
    """Offset of the traction block's current mode (each wheel: sliding + 2 × soft; wheel 1 + 4 × wheel 2)."""
    w1 = int(S[SLIDING]) + 2 * int(S[SOFT])
    w2 = int(S[SLIDING + 1]) + 2 * int(S[SOFT + 1])
    return MAPS_SIZE + TR_MODE * (w1 + 4 * w2)


@kernel
def _contact_impulse(S: Array, m: Array, also: int) -> tuple[Array, Array, Array]:
    """The rolling constraints σ = 0 (rows (k, 4) on q̇ = (θ̇1, θ̇2, v, ω)) of the wheels that grip firm ground and
    of wheel ``also`` (−1: none), those wheels (k,), and the plastic impulse (k,) N·s at their contacts that
    brings them all to σ = 0 from the state now (the constraints projected in the mass metric)."""
    r, b = m[WHEEL_RADIUS], m[TRACK]
    inv = m[INV_MASS:INV_MASS + 4]
    rows = np.zeros((2, 4))
    wheel = np.zeros(2, dtype=np.int64)
    k = 0
    for w in range(2):
        if w == also or (S[SLIDING + w] == 0.0 and S[SOFT + w] == 0.0):
            side = 1.0 if w == 0 else -1.0
            rows[k, w], rows[k, 2], rows[k, 3] = r, -1.0, side * 0.5 * b
            wheel[k] = w
            k += 1
    if k == 0:
        return rows[:0], wheel[:0], np.zeros(0)
    q = S[XS + 2:XS + 6]
    G = np.zeros((k, k))
    e = np.zeros(k)
    for a in range(k):
        for j in range(4):
            e[a] += rows[a, j] * q[j]
        for c in range(k):
            for j in range(4):
                G[a, c] += rows[a, j] * inv[j] * rows[c, j]
    return rows[:k], wheel[:k], np.linalg.solve(G, e)


@kernel
def _push(S: Array, m: Array, rows: Array, impulse: Array) -> tuple[float, float]:
    """Apply contact impulses (``_contact_impulse``) to q̇ = (θ̇1, θ̇2, v, ω); the kinetic energy (J) before and after."""
    inv = m[INV_MASS:INV_MASS + 4]
    before, after = 0.0, 0.0
    for j in range(4):
        q = S[XS + 2 + j]
        before += 0.5 * q * q / inv[j]
        for a in range(rows.shape[0]):
            q -= inv[j] * rows[a, j] * impulse[a]
        S[XS + 2 + j] = q
        after += 0.5 * q * q / inv[j]
    return before, after


@kernel
def _regrip(S: Array, m: Array, i: int, limit: float) -> bool:
    """Sliding wheel i grips firm ground again if friction can do it: the impulse at the contacts that
    brings every firm gripping wheel and i to σ = 0 (a plastic impact) must stay within ``limit`` (N·s,
    μN·dt: what friction transmits in a step) at each. Applies it, books the kinetic energy it removes
    as slip loss and returns True; else changes nothing."""
    rows, _, impulse = _contact_impulse(S, m, i)
    for a in range(impulse.shape[0]):
        if abs(impulse[a]) > limit:
            return False
    before, after = _push(S, m, rows, impulse)
    S[SLIP] += before - after
    S[SLIDING + i], S[XS + 8 + i] = 0.0, 0.0
    return True


@kernel
def _traction_slope_kick(S: Array, m: Array, limit: float) -> None:
    """Half a step's pull of the slopes (S[GROUND:], the rolling plant's generalised forces Q_i on the wheel
    angles) on traction-limited wheels: the force along the ground F_v = (Q1 + Q2)/r and the yaw torque
    F_ω = (Q2 − Q1) b/(2r) kick the cart's (v, ω); the wheels that grip firm ground then hold the cart to them
    by a contact impulse (the kick projected onto their rolling constraints in the mass metric: the rolling
    plant's M⁻¹Q dt/2 when both grip). A wheel whose impulse would exceed ``limit`` (μN dt/2: what friction
    transmits in half a step) slides, with μN against the slip, and the others are projected again."""
    h = 0.5 * m[DT]
    r, b = m[WHEEL_RADIUS], m[TRACK]
    inv = m[INV_MASS:INV_MASS + 4]
    q1, q2 = S[GROUND], S[GROUND + 1]
    S[XS + 4] += h * inv[2] * (q1 + q2) / r
    S[XS + 5] += h * inv[3] * (q2 - q1) * b / (2.0 * r)
    fmax = m[MU] * m[LOAD]
    for _ in range(2):
        rows, wheel, impulse = _contact_impulse(S, m, -1)
        slides = False
        for a in range(impulse.shape[0]):
            if abs(impulse[a]) > limit:  # friction cannot hold it: it slides, against its slip
                i = wheel[a]
                S[SLIDING + i], S[XS + 8 + i] = 1.0, math.copysign(fmax, _slip(S, m, i))
                slides = True
        if not slides:
            _push(S, m, rows, impulse)
            return


@kernel
def _traction_step(S: Array, m: Array, t: float) -> None:
    """One step of traction-limited wheels (``Traction``; docs/dynamics.md §2.5). On firm ground a wheel rolls,
    and slides when rolling through the step would need more than μN on average; a sliding wheel feels μN
    against its slip and grips again once friction has brought the slip to zero (within what friction can
    transmit in a step). On soft ground (a slip burst) it creeps, F = c_g σ, against the ground's drag, and
    slides while c_g |σ| would exceed μN. Each mode's step is exact (its own exponential map); the mode is
    chosen at the step's start. On uneven ground the slopes pull as half kicks around the step
    (``_traction_slope_kick``) and the planar position moves by the horizontal share of the ground's travel."""
    X, n = XS, TRACTION_SIZE
    r, b = m[WHEEL_RADIUS], m[TRACK]
    fmax = m[MU] * m[LOAD]
    limit = fmax * m[DT]
    terrain = m[TERRAIN] > 0.0
    for j in range(4):  # currents and wheel rates; then the held voltages
        S[X + j] = S[XW + j]
    S[X + 6], S[X + 7] = S[XW + 4], S[XW + 5]
    if terrain:
        _traction_slope_kick(S, m, 0.5 * limit)
    for i in range(2):
        soft = 1.0 if _in_burst(S, m, i, t) else 0.0
        sigma = _slip(S, m, i)
        if soft == 0.0 and S[SOFT + i] != 0.0 and S[SLIDING + i] == 0.0 and sigma != 0.0:
            S[SLIDING + i] = 1.0  # off the soft ground with a slip: friction has to take it away
        S[SOFT + i] = soft
        if S[SLIDING + i] != 0.0:
            if soft != 0.0 and m[CREEP] * abs(sigma) <= fmax:
                S[SLIDING + i], S[X + 8 + i] = 0.0, 0.0  # the creep can carry it: grips the soft ground
            elif soft == 0.0 and math.isinf(fmax):
                _regrip(S, m, i, math.inf)  # no traction limit: grips at once
            else:
                S[X + 8 + i] = math.copysign(fmax, sigma)
    for _ in range(2):  # one wheel sliding changes what the other needs to grip
        base = _mode_base(S)
        changed = False
        for i in range(2):
            if S[SLIDING + i] == 0.0:
                F = _dot(m, base + TR_FORCES + n * i, S, X, n)
                if abs(F) > fmax:
                    S[SLIDING + i] = 1.0
                    S[X + 8 + i] = math.copysign(fmax, F)
                    changed = True
        if not changed:
            break
    base = _mode_base(S)
    d1, d2 = _dot(m, base + TR_THETA, S, X, n), _dot(m, base + TR_THETA + n, S, X, n)
    ds, dphi = _dot(m, base + TR_BODY, S, X, n), _dot(m, base + TR_BODY + n, S, X, n)
    S[THETA] += d1
    S[THETA + 1] += d2
    S[WORK] += S[X + 6] * _dot(m, base + TR_CHARGE, S, X, n) + S[X + 7] * _dot(m, base + TR_CHARGE + n, S, X, n)
    S[JOULE] += _quadratic(m, base + TR_W, S, X, n)
    S[FRICTION] += _quadratic(m, base + TR_W + n * n, S, X, n)
    # The ground's losses: an exact form for creeping contacts and soft ground's drag; F ∫σ dt for a sliding
    # contact's held F (∫σ = r Δθ_i − the hub's travel).
    S[SLIP] += _quadratic(m, base + TR_W + 2 * n * n, S, X, n)
    S[SLIP] += S[X + 8] * (r * d1 - ds + 0.5 * b * dphi) + S[X + 9] * (r * d2 - ds - 0.5 * b * dphi)
    # Pose: the arc of the ground's increments (as wheel angles that would have rolled them), its chord
    # shrunk to the horizontal share on uneven ground.
    x, y = S[POSE], S[POSE + 1]
    x1, y1, S[POSE + 2] = arc_step(x, y, S[POSE + 2], (ds - 0.5 * b * dphi) / r, (ds + 0.5 * b * dphi) / r, r, b)
    if terrain:
        x1, y1 = x + S[GROUND + 2] * (x1 - x), y + S[GROUND + 2] * (y1 - y)
    S[POSE], S[POSE + 1] = x1, y1
    _transition_n(m, base + TR_PHI, S, X, n)
    for i in range(2):  # on firm ground, friction has brought the slip through zero
        if S[SLIDING + i] != 0.0 and S[SOFT + i] == 0.0 and S[X + 8 + i] * _slip(S, m, i) <= 0.0:
            _regrip(S, m, i, limit)
    if terrain:
        _ground(S, m)
        _traction_slope_kick(S, m, 0.5 * limit)
    for j in range(4):
        S[XW + j] = S[X + j]


@kernel
def _observe(S: Array) -> None:
    """Write the observation block S[OBS:] from the state."""
    o = S[OBS:OBS + OBS_SIZE]
    o[0:3] = S[POSE:POSE + 3]
    o[3:5] = S[THETA:THETA + 2]
    o[5:7] = S[XW + 2:XW + 4]
    o[7], o[8] = S[XA + ARM_ANGLE], S[XA + ARM_RATE]
    o[9], o[10], o[11] = S[XW + 4], S[XW + 5], S[XA + ARM_VOLTAGE]


@lru_cache(maxsize=16)
def _maps(platform: Platform, motors: Motors, arm: Arm, dt: float) -> Array:
    """The maps vector of a platform (φ0 left 0): matrix exponentials, so cached — a sweep's trials share
    their platform and would otherwise recompute them every trial. Read-only."""
    wheel = exact_step(wheel_system(platform, motors), dt, wheel_loss_weights(platform, motors))
    free = exact_step(arm_system(arm, motors), dt, [arm_loss_weight(motors)])
    held = exact_step(locked_arm_system(arm, motors), dt, [arm_loss_weight(motors)])
    m = np.concatenate([
        wheel.transition.ravel(), wheel.integral[WHEEL_RATES].ravel(), wheel.integral[WHEEL_CURRENTS].ravel(),
        wheel.quadratic.ravel(), free.transition.ravel(), held.transition.ravel(), free.integral[ARM_CURRENT],
        held.integral[ARM_CURRENT], free.quadratic[0].ravel(), held.quadratic[0].ravel(), np.zeros(MAPS_SIZE - 288),
    ])
    lo, hi = (math.radians(a) for a in arm.limits_deg)
    m[SERVO_EVERY:PHI0 + 1] = (
        round(1.0 / (motors.servo_rate_hz * dt)), 1.0 / motors.servo_rate_hz, dt, motors.voltage_limit, motors.rate_kp,
        motors.rate_ki, arm.kp, arm.ki, arm.kd, lo, hi, arm.gear_ratio * motors.torque_constant,
        arm_inertia(arm, motors), arm.mass, arm.length, platform.wheel_radius, platform.track, 0.0,
    )
    m[INV_MASS:INV_MASS + 4] = 1.0 / np.diag(generalised_mass(platform, motors))
    m[WEIGHT] = platform.mass * STANDARD_GRAVITY
    m[M_INV:M_INV + 2] = np.linalg.inv(mass_matrix(platform, motors))[0]
    m.setflags(write=False)
    return m


@lru_cache(maxsize=16)
def _traction_maps(platform: Platform, motors: Motors, dt: float, creep: float, drag: float) -> Array:
    """The traction block (``TR_*`` layout, sixteen modes) of a platform: exact maps of each combination of
    the wheels gripping or sliding on firm or soft ground (creep c_g, drag k_rr in N·s/m;
    ``ncsm.plant.dynamics.traction_system``). Read-only."""
    blocks = []
    for mode in range(N_MODES):
        w = (mode % 4, mode // 4)
        system, forces, ground = traction_system(platform, motors, (bool(w[0] & 1), bool(w[1] & 1)),
                                                 (bool(w[0] & 2), bool(w[1] & 2)), creep, drag)
        step = exact_step(system, dt, (*traction_loss_weights(platform, motors), ground))
        blocks += [step.transition.ravel(), step.integral[TRACTION_RATES].ravel(), step.integral[TRACTION_BODY].ravel(),
                   step.integral[TRACTION_CURRENTS].ravel(), step.quadratic.ravel(), (forces @ step.integral / dt).ravel()]
    out = np.concatenate(blocks)
    assert out.size == N_MODES * TR_MODE
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class Traction:
    """Traction-limited wheels: coefficient ``mu`` > 0 (inf: no limit; each driven wheel carries half the
    weight), and per wheel its slip bursts ((K, 2) start, end in s; sorted, disjoint): soft ground where the
    wheel slips at the steady ratio ``ratio`` against a rolling resistance of ``drag`` (s/m) × load × hub
    speed (docs/dynamics.md §2.5)."""

    mu: float
    ratio: float = 0.1
    drag: float = 0.5
    bursts: tuple[Array, Array] = (np.zeros((0, 2)), np.zeros((0, 2)))

    def __post_init__(self) -> None:
        if not self.mu > 0.0:
            raise ValueError(f"mu must be > 0 (inf: no traction limit), got {self.mu}")
        if not 0.0 < self.ratio < 1.0 or not self.drag > 0.0:
            raise ValueError(f"ratio must be in (0, 1) and drag > 0, got {self.ratio}, {self.drag}")

    def ground(self, platform: Platform) -> tuple[float, float]:
        """Soft ground's creep c_g and drag k_rr (N·s/m): k_rr = drag × mg/2, c_g = k_rr (1 − s)/s, so that
        steady driving slips at ratio s (traction c_g σ balances the drag k_rr v, σ = s r θ̇, v = (1 − s) r θ̇)."""
        k_rr = self.drag * 0.5 * platform.mass * STANDARD_GRAVITY
        return k_rr * (1.0 - self.ratio) / self.ratio, k_rr

    @classmethod
    def from_config(cls, plant: PlantConfig, duration_s: float, rng: np.random.Generator) -> Traction:
        """From ``[plant] slip_*``: bursts drawn as an alternating renewal process per wheel (exponential
        bursts of mean ``slip_burst_s``, gaps of mean ``slip_burst_s``·(1 − p)/p for a share p of the time),
        over ``duration_s`` (s). Draws from ``rng`` only when bursts are asked for."""
        mu = plant.slip_mu if plant.slip_mu > 0.0 else math.inf
        p = plant.slip_burst_fraction
        if p <= 0.0:
            return cls(mu)
        bursts = []
        for _ in range(2):
            rows, t = [], float(rng.exponential(plant.slip_burst_s * (1.0 - p) / p))
            while t < duration_s:
                d = float(rng.exponential(plant.slip_burst_s))
                rows.append((t, t + d))
                t += d + float(rng.exponential(plant.slip_burst_s * (1.0 - p) / p))
            bursts.append(np.array(rows, dtype=float).reshape(-1, 2))
        return cls(mu, plant.slip_burst_ratio, plant.slip_burst_drag, (bursts[0], bursts[1]))

    def block(self) -> Array:
        """The bursts as the maps' tail: per wheel K × (start, end), both wheels padded to one K with
        never-reached bursts."""
        K = max(len(w) for w in self.bursts)
        out = np.full((2, K, 2), math.inf)
        for i, w in enumerate(self.bursts):
            out[i, :len(w)] = w
        return out.ravel()


_NO_PLAN = np.zeros(0)
_NO_PLAN.setflags(write=False)  # as a plan's coefficients are (one compiled signature)
_NO_TICKS = np.zeros((0, TICK_SIZE))
_NO_WHEELS = np.zeros((0, 8))


class BuiltinPlant:
    """Cart on flat ground, two PI wheel-rate drives, a PID-driven arm joint; the wheels roll without slip
    unless ``traction`` limits their grip (``Traction``: they slide, and the encoders disagree with the ground).
    On a ``terrain`` the cart stands tilted on it (``attitude``, for its cameras and arm); its weight acts at
    the mean ground height under its wheels, whose slope forces (along the heading and in yaw) enter as
    half-step impulses around each step (second order in dt); the planar position moves by the horizontal
    share of the wheels' travel. The arm's gravity stays that of a level cart.

    Starts at rest at ``pose0`` (x, y, φ in W; m, m, rad) with the arm at
    ``theta3_0`` (rad, inside the limits) and zero currents. ``dt`` (s) must
    divide the servo period 1/``motors.servo_rate_hz``.
    """

    def __init__(self, platform: Platform, motors: Motors, arm: Arm, dt: float, pose0: ArrayLike,
                 theta3_0: float, traction: Traction | None = None, terrain: Terrain | None = None) -> None:
        ratio = 1.0 / (motors.servo_rate_hz * dt)
        if not dt > 0.0 or round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"dt = {dt} s must divide the servo period 1/servo_rate_hz = {1 / motors.servo_rate_hz} s")
        lo, hi = (math.radians(a) for a in arm.limits_deg)
        if not lo <= theta3_0 <= hi:
            raise ValueError(f"theta3_0 = {theta3_0} rad is outside the joint limits {arm.limits_deg} deg")
        self._platform, self._motors, self._arm = platform, motors, arm
        pose0 = np.array(pose0, dtype=float).reshape(3)
        self._maps = _maps(platform, motors, arm, float(dt)).copy()
        if traction is not None:
            bursts = traction.block()
            creep, drag = traction.ground(platform)
            self._maps = np.concatenate([self._maps, _traction_maps(platform, motors, float(dt), creep, drag), bursts])
            self._maps[TRACTION], self._maps[MU], self._maps[CREEP], self._maps[DRAG] = 1.0, traction.mu, creep, drag
            self._maps[LOAD] = 0.5 * platform.mass * STANDARD_GRAVITY
            self._maps[BURSTS], self._maps[N_BURSTS] = MAPS_SIZE + N_MODES * TR_MODE, bursts.size // 4
        if terrain is not None:
            self._maps = np.concatenate([self._maps, terrain.waves.ravel()])
            self._maps[TERRAIN] = 1.0
            self._maps[WAVES], self._maps[N_WAVES] = self._maps.size - terrain.waves.size, len(terrain.waves)
        self.terrain = terrain
        self._maps[PHI0] = pose0[2]
        self._S = np.zeros(STATE_SIZE)
        self._S[XA + ARM_ANGLE] = theta3_0
        self._S[XA + ARM_GRAVITY] = gravity_torque(theta3_0, arm.mass, arm.length)
        self._S[POSE:POSE + 3] = pose0
        _observe(self._S)
        self._theta3_0 = float(theta3_0)
        if terrain is not None:
            _ground(self._S, self._maps)
        self._z0 = self._ground_height()

    # ------------------------------------------------------------ stepping

    def advance(self, n: int, wheel_rate_cmd: ArrayLike, theta3_ref: float, theta3_rate_ref: float,
                t_ref: float, plan: Quintic | None = None, every: int = 0, ticks: Array | None = None,
                wheels: WheelPlan | None = None, encoder_resolution: float = 0.0) -> bool:
        """Advance n steps of dt (the ``Plant`` protocol): wheel rates (2,) rad/s held (or tracked along
        ``wheels``), the arm reference θ3_r(t) = theta3_ref + theta3_rate_ref·(t − t_ref) (rad, rad/s, s),
        resampled from ``plan`` at every ``every``-th step after the first, where ``ticks`` rows receive the
        observation, the reference and the wheel rates."""
        w1, w2 = wheel_rate_cmd
        track, gain, deadband = (_NO_WHEELS, 0.0, 0.0) if wheels is None else wheels
        return _advance(self._S, self._maps, int(n), float(w1), float(w2), float(theta3_ref), float(theta3_rate_ref),
                        float(t_ref), _NO_PLAN if plan is None else plan.coefficients, int(every),
                        _NO_TICKS if ticks is None else ticks, track, float(gain), float(deadband),
                        float(encoder_resolution))

    def step(self, wheel_rate_cmd: ArrayLike, theta3_ref: float, theta3_rate_ref: float) -> None:
        """Advance one dt with θ3_r = ``theta3_ref`` held at this step (``advance`` of one step)."""
        self.advance(1, wheel_rate_cmd, theta3_ref, theta3_rate_ref, self.t)

    # ------------------------------------------------------------ state (copies)

    def observe(self) -> Array:
        """(OBS_SIZE,) pose, wheel angles and rates, θ3 and its rate, voltages (``ncsm.plant.interface.OBS_*``)."""
        return self._S[OBS:].copy()

    @property
    def dt(self) -> float:
        """Physics step (s)."""
        return float(self._maps[DT])

    @property
    def steps(self) -> int:
        """Steps taken since the start."""
        return int(self._S[STEP])

    @property
    def t(self) -> float:
        """Simulated time (s)."""
        return self.steps * self._maps[DT]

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

    wall_contact = None  # the wall is the safety check's plane (``ncsm.safety``): the tip passes through it
    tip_depth_mm = None  # ``ncsm.safety`` finds it from the recorded poses and θ3 (exact for this plant's kinematics)

    @property
    def planar(self) -> bool:
        """Whether K is the level frame of ``pose`` (flat ground): a world point's K coordinates follow from it."""
        return self.terrain is None

    def to_body(self, p_W: Array, d_W: Array) -> tuple[Array, Array]:
        """A point p_W (3,) and a direction d_W (3,) of W in K now (tilted on uneven ground)."""
        pose = self.pose
        if self.terrain is not None:
            return self.terrain.to_body(pose, p_W, d_W)
        p, d = np.asarray(p_W, dtype=float), np.asarray(d_W, dtype=float)
        return world_to_cart_point(*pose.tolist(), p), world_to_cart_point(0.0, 0.0, float(pose[2]), d)

    @property
    def attitude(self) -> tuple[float, float, float]:
        """(z, pitch, roll) of K (m, rad, rad; ``ncsm.plant.terrain``): zeros on flat ground."""
        return (0.0, 0.0, 0.0) if self.terrain is None else self.terrain.attitude(self.pose)

    @property
    def tip(self) -> Array:
        """(3,) the true tip A in W (m): the arm's kinematics at θ3 placed at the current pose (tilted on uneven
        ground)."""
        return body_to_world(self.terrain, self.pose, tip_point(self.theta3, self._arm.pivot, self._arm.length))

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
        a, S = self._arm, self._S
        return EnergyLedger(
            electrical_work=float(S[WORK]),
            resistive_loss=float(S[JOULE]),
            friction_loss=float(S[FRICTION]),
            stop_loss=float(S[STOP]),
            kinetic=self._cart_kinetic() + 0.5 * self._maps[INERTIA_ARM] * self.theta3_rate**2,
            magnetic=float(magnetic_energy(self.currents, self._motors)),
            potential=arm_potential_energy(self.theta3, a.mass, a.length) - arm_potential_energy(self._theta3_0, a.mass,
                                                                                                   a.length)
            + self._maps[WEIGHT] * (self._ground_height() - self._z0),
            slip_loss=float(S[SLIP]),
        )

    def _ground_height(self) -> float:
        """z_g (m) of the cart's weight on the terrain (``ncsm.plant.terrain.ground_load``), 0 on flat ground."""
        return 0.0 if self.terrain is None else self.terrain.ground_load(self.pose)[0]

    def _cart_kinetic(self) -> float:
        """Kinetic energy (J) of cart, wheels and rotors: from the wheel rates when they roll, else from
        q̇ = (θ̇1, θ̇2, v, ω) with the generalised mass."""
        if self._maps[TRACTION] == 0.0:
            return float(cart_kinetic_energy(self.wheel_rates, self._platform, self._motors))
        q = self._S[XS + 2:XS + 6]
        return float(0.5 * np.sum(q * q / self._maps[INV_MASS:INV_MASS + 4]))

    @property
    def sliding(self) -> Array:
        """(2,) whether each wheel slides now (bool); both False without slip."""
        return self._S[SLIDING:SLIDING + 2] != 0.0
