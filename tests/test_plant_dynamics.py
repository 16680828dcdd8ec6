"""Cart mass matrix, motor model and the exact discretisation (ncsm.plant.dynamics, .discretize)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad_vec
from scipy.linalg import expm

from ncsm.plant.arm import ARM_ANGLE, ARM_RATE, arm_system
from ncsm.plant.discretize import exact_step
from ncsm.plant.dynamics import (
    cart_kinetic_energy,
    mass_matrix,
    motor_drive_system,
    wheel_system,
)
from ncsm.scenario import Arm, Motors, Platform

positive = st.floats(min_value=1e-3, max_value=1e2, allow_nan=False, allow_infinity=False)
rate = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False, allow_infinity=False)


@st.composite
def platforms(draw: st.DrawFn) -> tuple[Platform, Motors]:
    p = Platform(
        wheel_radius=draw(st.floats(0.02, 0.5)),
        track=draw(st.floats(0.1, 2.0)),
        mass=draw(positive),
        yaw_inertia=draw(positive),
        wheel_inertia=draw(st.floats(1e-5, 1.0)),
        wheel_yaw_inertia=draw(st.floats(1e-5, 1.0)),
    )
    m = Motors(gear_ratio=draw(st.floats(1.0, 200.0)), rotor_inertia=draw(st.floats(0.0, 1e-3)))
    return p, m


@settings(max_examples=200, deadline=None)
@given(platforms(), rate, rate)
def test_mass_matrix_is_spd_and_its_form_is_the_lagrangian_kinetic_energy(pm, w1, w2):
    p, m = pm
    M = mass_matrix(p, m)
    assert np.array_equal(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > 0.0)
    w = np.array([w1, w2])
    T_direct = cart_kinetic_energy(w, p, m)  # ½ m v² + ½ (J + 2 I2) ω² + ½ (I1 + N² Jr) Σθ̇²
    # Rounding bound of the quadratic form: its terms cancel when the yaw inertia dwarfs the mass and θ̇1 ≈ θ̇2
    # (hypothesis found a 5e-11 relative difference there, 16 600 J of terms summing to 0.019 J).
    scale = 0.5 * np.abs(w) @ np.abs(M) @ np.abs(w)
    assert 0.5 * w @ M @ w == pytest.approx(float(T_direct), rel=1e-12, abs=1e-14 * scale + 1e-12)


def test_mass_matrix_eigenvectors_are_the_drive_and_turn_modes():
    """Equal wheel rates see m r²/2 + I1 + N²Jr; opposite rates see 2(J + 2I2) r²/b² + I1 + N²Jr."""
    p, m = Platform(), Motors()
    M = mass_matrix(p, m)
    r, b = p.wheel_radius, p.track
    spin = p.wheel_inertia + m.gear_ratio**2 * m.rotor_inertia
    drive, turn = np.array([1.0, 1.0]) / np.sqrt(2), np.array([1.0, -1.0]) / np.sqrt(2)
    assert drive @ M @ drive == pytest.approx(p.mass * r**2 / 2 + spin, rel=1e-12)
    yaw = p.yaw_inertia + 2 * p.wheel_yaw_inertia
    assert turn @ M @ turn == pytest.approx(2 * yaw * r**2 / b**2 + spin, rel=1e-12)
    assert drive @ M @ turn == pytest.approx(0.0, abs=1e-15)


def test_papers_printed_equations_are_ours_with_half_track_an_extra_mr2_and_a_sign_misprint():
    """The claim of docs/dynamics.md, checked on numbers (paper §4, the printed pair)."""
    p, m0 = Platform(), Motors(rotor_inertia=0.0)
    m, J, I1, I2, r = p.mass, p.yaw_inertia, p.wheel_inertia, p.wheel_yaw_inertia, p.wheel_radius

    def printed(b: float, sign22: float) -> np.ndarray:
        d = m * r**2 / 4 + J * r**2 / (4 * b**2) + m * r**2 + I1
        off = m * r**2 / 4 - J * r**2 / (4 * b**2) - I2 * r**2 / (2 * b**2)
        return np.array([[d + I2 * r**2 / (2 * b**2), off], [off, d + sign22 * I2 * r**2 / (2 * b**2)]])

    as_printed = printed(p.track, -1.0)
    assert as_printed[0, 0] != as_printed[1, 1]  # equal wheels, yet unequal diagonals: not a valid M
    corrected = printed(p.track / 2, +1.0) - m * r**2 * np.eye(2)
    np.testing.assert_allclose(corrected, mass_matrix(p, m0), rtol=1e-12)


def test_motor_steady_state_speed_and_stall_torque():
    """V = R i + Km N θ̇ and τ = N Km i at equilibrium: θ̇ = N Km V / ((N Km)² + R c)."""
    p, m = Platform(), Motors()
    A, B_V, _ = motor_drive_system(mass_matrix(p, m), p.wheel_damping * np.eye(2), m.gear_ratio, m)
    V = np.array([12.0, -6.0])
    x = np.linalg.solve(A, -B_V @ V)  # (i1, i2, θ̇1, θ̇2)
    k = m.gear_ratio * m.torque_constant
    np.testing.assert_allclose(x[2:], k * V / (k**2 + m.resistance * p.wheel_damping), rtol=1e-12)
    np.testing.assert_allclose(k * x[:2], p.wheel_damping * x[2:], rtol=1e-12)  # motor torque = friction torque


def test_exact_step_matches_quadrature_of_the_matrix_exponential():
    """transition, ∫e^{As} and the Van Loan quadratic form against direct numerical quadrature."""
    A = wheel_system(Platform(), Motors())
    dt = 1e-3
    Q = np.diag([1.0, 2.0, 3.0, 4.0, 0.5, 0.0])
    es = exact_step(A, dt, [Q])
    np.testing.assert_allclose(es.transition, expm(A * dt), rtol=1e-12, atol=1e-14)
    integral, _ = quad_vec(lambda s: expm(A * s), 0.0, dt, epsabs=1e-16, epsrel=1e-12)
    np.testing.assert_allclose(es.integral, integral, rtol=1e-9, atol=1e-16)
    quad, _ = quad_vec(lambda s: expm(A.T * s) @ Q @ expm(A * s), 0.0, dt, epsabs=1e-16, epsrel=1e-12)
    np.testing.assert_allclose(es.quadratic[0], quad, rtol=1e-8, atol=1e-14)


def test_arm_gravity_ramp_is_integrated_exactly():
    """With no current and no voltage, a ramp torque τ_g + τ̇_g s gives θ̇ = (τ_g s + τ̇_g s²/2)/J_a exactly."""
    arm, m = Arm(), Motors(inductance=1.0e9)  # huge L: the current stays zero within the step
    A = arm_system(arm, m)
    J_a = arm.mass * arm.length**2 / 3 + arm.gear_ratio**2 * m.rotor_inertia
    dt, tau, tau_dot = 0.01, -2.0, 3.0
    xi = np.array([0.0, 0.0, 0.0, 0.0, tau, tau_dot])
    out = exact_step(A, dt).transition @ xi
    assert out[ARM_RATE] == pytest.approx((tau * dt + tau_dot * dt**2 / 2) / J_a, rel=1e-9)
    assert out[ARM_ANGLE] == pytest.approx((tau * dt**2 / 2 + tau_dot * dt**3 / 6) / J_a, rel=1e-9)
