"""Dynamics of the 1-DOF arm joint θ3: a geared DC motor swinging a uniform rod.

θ3 = 0 is horizontal forward, positive raises the tip (DESIGN.md §2). The link
is a uniform rod of mass m_a and length L_a about the pivot, driven through
gear ratio N_a by a motor of the ``[motors]`` type:

    J_a θ̈3 = N_a Km i3 + τ_g(θ3),   J_a = m_a L_a²/3 + N_a² J_rotor,
    τ_g(θ3) = −m_a g (L_a/2) cos θ3,
    L di3/dt = V3 − R i3 − Km N_a θ̇3.

The joint has no viscous friction of its own (the back-EMF damps it). The cart
is assumed level and unaccelerated as far as the arm is concerned: the cart's
motion does not load the joint and the arm's reaction does not load the cart.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ncsm.jit import kernel
from ncsm.plant.dynamics import motor_drive_system
from ncsm.scenario import Arm, Motors

Array = NDArray[np.float64]

STANDARD_GRAVITY = 9.80665  # m/s²

# Layout of the arm's augmented state ξ (``arm_system``).
ARM_CURRENT = 0  # A, i3
ARM_RATE = 1  # rad/s, θ̇3
ARM_ANGLE = 2  # rad, θ3
ARM_VOLTAGE = 3  # V, V3 held over the step
ARM_GRAVITY = 4  # N·m, τ_g at the start of the step
ARM_GRAVITY_RATE = 5  # N·m/s, dτ_g/dt at the start of the step (held)


def arm_inertia(arm: Arm, motors: Motors) -> float:
    """Joint-space inertia J_a (kg·m²): rod about its end plus the reflected rotor N_a² J_rotor."""
    return arm.mass * arm.length**2 / 3.0 + arm.gear_ratio**2 * motors.rotor_inertia


@kernel
def gravity_torque(theta3: float, mass: float, length: float) -> float:
    """Gravity torque τ_g (N·m) on the joint of a uniform rod (kg, m) at θ3 (rad); negative lowers the tip."""
    return -mass * STANDARD_GRAVITY * 0.5 * length * math.cos(theta3)


@kernel
def gravity_torque_rate(theta3: float, theta3_rate: float, mass: float, length: float) -> float:
    """dτ_g/dt (N·m/s) at θ3 (rad) moving at θ̇3 (rad/s)."""
    return mass * STANDARD_GRAVITY * 0.5 * length * math.sin(theta3) * theta3_rate


@kernel
def arm_potential_energy(theta3: float, mass: float, length: float) -> float:
    """Gravitational energy (J) of the rod relative to the horizontal, m_a g (L_a/2) sin θ3."""
    return mass * STANDARD_GRAVITY * 0.5 * length * math.sin(theta3)


def arm_system(arm: Arm, motors: Motors) -> Array:
    """Ã (6, 6) of the arm's autonomous augmented system, ξ = (i3, θ̇3, θ3, V3, τ_g, τ̇_g).

    V3 is held over the step (the drive's zero-order hold). Gravity enters as a
    torque input that ramps linearly over the step, τ_g(t_k + s) ≈ τ_g + τ̇_g s
    with both evaluated at the step's start: a first-order hold of the only
    nonlinearity. Its local error is O(dt³) (the neglected term is ½ τ̈_g s²),
    so the arm's trajectory converges as dt², while the stiff linear part stays
    exact. The alternative, relinearising gravity into Ã each step, would need a
    matrix exponential per step for no gain at the step sizes used (the gravity
    torque changes by < 1e-2 N·m per millisecond).
    """
    A, B_V, B_tau = motor_drive_system([[arm_inertia(arm, motors)]], [[0.0]], arm.gear_ratio, motors)
    At = np.zeros((6, 6))
    At[:2, :2] = A
    At[ARM_ANGLE, ARM_RATE] = 1.0
    At[:2, ARM_VOLTAGE] = B_V[:, 0]
    At[:2, ARM_GRAVITY] = B_tau[:, 0]
    At[ARM_GRAVITY, ARM_GRAVITY_RATE] = 1.0
    return At


def locked_arm_system(arm: Arm, motors: Motors) -> Array:
    """Ã (6, 6) of the arm held against a hard stop: θ̈3 = 0 (θ̇3 = 0 at contact), so only the
    current evolves (a locked rotor, L di3/dt = V3 − R i3); the stop carries motor and gravity torque."""
    At = arm_system(arm, motors)
    At[ARM_RATE, :] = 0.0
    return At


def arm_loss_weight(motors: Motors) -> Array:
    """Q (6, 6) on ξ of ``arm_system`` whose form is the Joule power R i3² (W)."""
    Q = np.zeros((6, 6))
    Q[ARM_CURRENT, ARM_CURRENT] = motors.resistance
    return Q
