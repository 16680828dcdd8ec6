"""Cart dynamics and the DC-motor drive train as linear systems (paper §4).

Coordinates: the wheel angles θ = (θ1 left, θ2 right) in rad; the pose
(x, y, φ) follows from them through the nonholonomic constraints in
``ncsm.kinematics``. Forward speed v = r(θ̇1 + θ̇2)/2, yaw rate
ω = −(r/b)(θ̇1 − θ̇2), b the track (distance between the wheels).

Kinetic energy (derived in docs/dynamics.md; m is the total mass, J the yaw
inertia about K of everything but the wheels' own yaw inertia I2):

    T = ½ m v² + ½ (J + 2 I2) ω² + ½ (I1 + N² J_rotor)(θ̇1² + θ̇2²)
      = ½ θ̇ᵀ M θ̇,

    M = [[m r²/4 + (J + 2I2) r²/b² + I1 + N²J_rotor,  m r²/4 − (J + 2I2) r²/b²],
         [m r²/4 − (J + 2I2) r²/b²,  m r²/4 + (J + 2I2) r²/b² + I1 + N²J_rotor]],

and on flat ground without slip, with the centre of mass on the vertical
through K, the Lagrange–d'Alembert equations are exactly M θ̈ = τ − c θ̇
(constant M, no velocity-product terms). This corrects the paper's printed pair
(§4): there b is evidently the half-track, the diagonal carries an extra m r²
(a wheel mass booked separately) and the I2 term has opposite signs on the two
diagonal entries (a misprint: M must be symmetric with equal diagonals).
The arm's reaction on the cart is neglected.

DC motor per wheel (paper §4, with the gear made explicit):
    V = R i + L di/dt + Km N θ̇,     τ = N Km i.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.kinematics import body_rates
from ncsm.scenario import Motors, Platform

Array = NDArray[np.float64]

# Layout of the wheels' augmented state ξ (``wheel_system``): currents, wheel rates, held voltages.
WHEEL_CURRENTS = slice(0, 2)  # A, (i1, i2)
WHEEL_RATES = slice(2, 4)  # rad/s, (θ̇1, θ̇2)
WHEEL_VOLTAGES = slice(4, 6)  # V, (V1, V2), held over the step


def mass_matrix(platform: Platform, motors: Motors) -> Array:
    """Constant symmetric wheel-space mass matrix M (2, 2) in kg·m², rotor inertia included."""
    r, b, m = platform.wheel_radius, platform.track, platform.mass
    yaw = (platform.yaw_inertia + 2.0 * platform.wheel_yaw_inertia) * r**2 / b**2
    trans = m * r**2 / 4.0
    spin = platform.wheel_inertia + motors.gear_ratio**2 * motors.rotor_inertia
    return np.array([[trans + yaw + spin, trans - yaw], [trans - yaw, trans + yaw + spin]])


def cart_kinetic_energy(theta_dot: ArrayLike, platform: Platform, motors: Motors) -> Array:
    """Kinetic energy (J) of the cart, wheels and wheel rotors at wheel rates θ̇ (..., 2) rad/s.

    Computed from v and ω directly (not from M): ½ m v² + ½ (J + 2 I2) ω² + ½ (I1 + N² J_rotor) Σ θ̇i².
    """
    w = np.asarray(theta_dot, dtype=float)
    v, omega = body_rates(w, platform.wheel_radius, platform.track)
    spin = platform.wheel_inertia + motors.gear_ratio**2 * motors.rotor_inertia
    yaw = platform.yaw_inertia + 2.0 * platform.wheel_yaw_inertia
    return 0.5 * platform.mass * v**2 + 0.5 * yaw * omega**2 + 0.5 * spin * np.sum(w**2, axis=-1)


def magnetic_energy(currents: ArrayLike, motors: Motors) -> Array:
    """Energy (J) stored in the armature inductances: ½ L Σ i² over the last axis (A)."""
    i = np.asarray(currents, dtype=float)
    return 0.5 * motors.inductance * np.sum(i**2, axis=-1)


def motor_drive_system(
    inertia: ArrayLike, damping: ArrayLike, gear_ratio: float, motors: Motors
) -> tuple[Array, Array, Array]:
    """Linear model of n geared DC motors driving coordinates q with mass matrix ``inertia`` (n, n).

    State (i, q̇) of size 2n, inputs V (n, volts) and an external joint torque τ_ext (n, N·m):
        L di/dt = V − R i − Km N q̇,     inertia q̈ = N Km i − damping q̇ + τ_ext.
    Returns (A (2n, 2n), B_V (2n, n), B_tau (2n, n)).
    """
    Mq = np.atleast_2d(np.asarray(inertia, dtype=float))
    C = np.atleast_2d(np.asarray(damping, dtype=float))
    n = Mq.shape[0]
    eye = np.eye(n)
    Minv = np.linalg.inv(Mq)
    R, L, k = motors.resistance, motors.inductance, motors.torque_constant * gear_ratio
    A = np.block([[-(R / L) * eye, -(k / L) * eye], [k * Minv, -Minv @ C]])
    B_V = np.vstack([eye / L, np.zeros((n, n))])
    B_tau = np.vstack([np.zeros((n, n)), Minv])
    return A, B_V, B_tau


def wheel_system(platform: Platform, motors: Motors) -> Array:
    """Ã (6, 6) of the wheels' autonomous augmented system ξ̇ = Ã ξ, ξ = (i1, i2, θ̇1, θ̇2, V1, V2).

    The voltages are held (V̇ = 0) over a step: the zero-order hold of the drives.
    """
    A, B_V, _ = motor_drive_system(
        mass_matrix(platform, motors), platform.wheel_damping * np.eye(2), motors.gear_ratio, motors
    )
    At = np.zeros((6, 6))
    At[:4, :4] = A
    At[:4, 4:] = B_V
    return At


def wheel_loss_weights(platform: Platform, motors: Motors) -> tuple[Array, Array]:
    """Q matrices (6, 6) on ξ of ``wheel_system`` whose forms are the Joule power R Σ i² and
    the friction power c Σ θ̇² (W)."""
    Q_R = np.zeros((6, 6))
    Q_R[WHEEL_CURRENTS, WHEEL_CURRENTS] = motors.resistance * np.eye(2)
    Q_c = np.zeros((6, 6))
    Q_c[WHEEL_RATES, WHEEL_RATES] = platform.wheel_damping * np.eye(2)
    return Q_R, Q_c


# ---------------------------------------------------------------- traction-limited wheels (wheel slip)
#
# With slip the cart's own velocity (v, ω) is free of the wheel rates: generalised velocities
# q̇ = (θ̇1, θ̇2, v, ω) with the diagonal mass matrix diag(Jw, Jw, m, J + 2 I2), Jw = I1 + N² J_rotor.
# Wheel i's contact slips at σ_i = r θ̇i − v_i (its hub moves at v_1 = v − ωb/2 left, v_2 = v + ωb/2 right),
# σ_i = a_i · q̇, and the ground pushes the cart forward there with F_i: generalised force −a_iᵀ F_i (the
# wheel feels −r F_i, the body F_i and its moment). On firm ground a wheel rolls (σ_i = 0, F_i the constraint
# force) or slides (F_i = ±μN against σ_i, a held input over the step). On soft ground (a slip burst) it
# creeps, F_i = c_g σ_i (a compliant contact), and the ground drags its hub back with k_rr·v_i (rolling
# resistance): steady driving then needs traction, and the wheel slips at the ratio s = σ/(r θ̇) with
# c_g = k_rr (1 − s)/s. Both are passive (they only dissipate); beyond μN it slides there too.

TRACTION_CURRENTS = slice(0, 2)  # A, (i1, i2)
TRACTION_RATES = slice(2, 4)  # rad/s, (θ̇1, θ̇2)
TRACTION_BODY = slice(4, 6)  # m/s, rad/s: (v, ω)
TRACTION_VOLTAGES = slice(6, 8)  # V, held
TRACTION_FORCES = slice(8, 10)  # N: the sliding wheels' ground forces F1, F2, held
TRACTION_SIZE = 10


def generalised_mass(platform: Platform, motors: Motors) -> Array:
    """diag(Jw, Jw, m, J + 2 I2) (4, 4) of q̇ = (θ̇1, θ̇2, v, ω), in kg·m² and kg."""
    spin = platform.wheel_inertia + motors.gear_ratio**2 * motors.rotor_inertia
    return np.diag([spin, spin, platform.mass, platform.yaw_inertia + 2.0 * platform.wheel_yaw_inertia])


def contact_rows(platform: Platform) -> Array:
    """(2, 4) a_i with σ_i = a_i · q̇ (m/s): wheel i's contact slip velocity, rim speed less hub speed."""
    r, b = platform.wheel_radius, platform.track
    return np.array([[r, 0.0, -1.0, 0.5 * b], [0.0, r, -1.0, -0.5 * b]])


def hub_rows(platform: Platform) -> Array:
    """(2, 4) h_i with v_i = h_i · q̇ (m/s): the forward speed of wheel i's hub."""
    b = platform.track
    return np.array([[0.0, 0.0, 1.0, -0.5 * b], [0.0, 0.0, 1.0, 0.5 * b]])


def traction_system(platform: Platform, motors: Motors, sliding: tuple[bool, bool], soft: tuple[bool, bool],
                    creep: float, drag: float) -> tuple[Array, Array, Array]:
    """The traction model on ξ = (i1, i2, θ̇1, θ̇2, v, ω, V1, V2, F1, F2) with wheel i sliding (its F_i a held
    input) or gripping, on soft ground (creep ``creep`` = c_g and rolling resistance ``drag`` = k_rr, N·s/m)
    or firm: Ã (10, 10); the gripping wheels' ground forces (2, 10), F = rows · ξ (N; zero rows for sliding
    wheels); and the weight (10, 10) whose form is the power the ground dissipates at gripping contacts and
    soft hubs (W; a sliding contact's F·σ is linear in ξ and booked apart).

    Firm gripping rows A (σ_i = 0): M q̈ = Q − Aᵀ F and A q̈ = 0 give F = (A M⁻¹ Aᵀ)⁻¹ A M⁻¹ Q."""
    M = generalised_mass(platform, motors)
    Minv = np.linalg.inv(M)
    a, h = contact_rows(platform), hub_rows(platform)
    R, L, k, c = motors.resistance, motors.inductance, motors.torque_constant * motors.gear_ratio, platform.wheel_damping
    Q = np.zeros((4, TRACTION_SIZE))  # generalised forces as rows on ξ
    Q[0, 0] = Q[1, 1] = k  # motor torques N Km i
    Q[0, 2] = Q[1, 3] = -c  # rolling/bearing friction
    forces = np.zeros((2, TRACTION_SIZE))
    W = np.zeros((TRACTION_SIZE, TRACTION_SIZE))
    firm = [i for i in range(2) if not sliding[i] and not soft[i]]
    for i in range(2):
        if sliding[i]:
            Q[:, 8 + i] = -a[i]
        elif soft[i]:
            forces[i, 2:6] = creep * a[i]
            Q[:, 2:6] -= np.outer(a[i], forces[i, 2:6])
            W[2:6, 2:6] += creep * np.outer(a[i], a[i])
        if soft[i]:
            Q[:, 2:6] -= drag * np.outer(h[i], h[i])
            W[2:6, 2:6] += drag * np.outer(h[i], h[i])
    if firm:
        A = a[firm]
        forces[firm] = np.linalg.solve(A @ Minv @ A.T, A @ Minv @ Q)
        Q = Q - A.T @ forces[firm]
        sigma = np.zeros((len(firm), TRACTION_SIZE))
        sigma[:, 2:6] = A
        V = sum(np.outer(forces[i], sigma[j]) for j, i in enumerate(firm))
        W += 0.5 * (V + V.T)  # F σ with σ = 0 to rounding: kept so the ledger sees any
    At = np.zeros((TRACTION_SIZE, TRACTION_SIZE))
    At[0:2, 0:2] = -(R / L) * np.eye(2)
    At[0:2, 2:4] = -(k / L) * np.eye(2)
    At[0:2, 6:8] = np.eye(2) / L
    At[2:6] = Minv @ Q
    return At, forces, W


def traction_loss_weights(platform: Platform, motors: Motors) -> tuple[Array, Array]:
    """Q matrices (10, 10) on ξ of ``traction_system`` whose forms are the Joule power R Σ i² and the
    friction power c Σ θ̇² (W)."""
    Q_R = np.zeros((TRACTION_SIZE, TRACTION_SIZE))
    Q_R[TRACTION_CURRENTS, TRACTION_CURRENTS] = motors.resistance * np.eye(2)
    Q_c = np.zeros((TRACTION_SIZE, TRACTION_SIZE))
    Q_c[TRACTION_RATES, TRACTION_RATES] = platform.wheel_damping * np.eye(2)
    return Q_R, Q_c
