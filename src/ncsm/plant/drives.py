"""The drives' joint-level loops: wheel-rate PI and arm-position PID, as pure float functions.

Both run at ``Motors.servo_rate_hz``; the voltage they return is held until the
next update (zero-order hold). Saturation at ±``Motors.voltage_limit`` with
conditional-integration anti-windup: the integral is frozen while the output is
saturated and the error would drive it further into saturation. Compiled kernels
(``ncsm.jit``): the built-in plant calls them inside its step kernel, the MuJoCo
plant from Python.
"""

from __future__ import annotations

from ncsm.jit import kernel


@kernel
def saturated_pid(
    error: float, rate_error: float, integral: float, kp: float, ki: float, kd: float, period: float, limit: float
) -> tuple[float, float]:
    """Voltage u = sat(kp e + ki ∫e + kd ė) in V and the integral ∫e after this update.

    error e and rate_error ė in the loop's units (rad/s and rad/s² for the
    wheel-rate loop with kd = 0; rad and rad/s for the arm); integral is ∫e dt
    up to the previous update; period (s) is the servo period; limit (V) the supply.
    """
    raw = kp * error + kd * rate_error + ki * integral
    u = min(max(raw, -limit), limit)
    if u == raw or raw * error < 0.0:
        integral += error * period
    return u, integral


@kernel
def wheel_rate_voltage(rate_cmd: float, rate: float, integral: float, kp: float, ki: float, period: float,
                       limit: float) -> tuple[float, float]:
    """Wheel-rate PI: voltage (V) for commanded and measured wheel rates (rad/s), and the new ∫e (rad)."""
    return saturated_pid(rate_cmd - rate, 0.0, integral, kp, ki, 0.0, period, limit)


@kernel
def joint_voltage(theta_ref: float, rate_ref: float, theta: float, rate: float, integral: float, kp: float,
                  ki: float, kd: float, period: float, limit: float) -> tuple[float, float]:
    """Arm PID with reference-rate feedforward: kp(θr − θ) + ki∫(θr − θ) + kd(θ̇r − θ̇), saturated.

    Angles in rad, rates in rad/s; returns the voltage (V) and the new ∫e (rad·s).
    """
    return saturated_pid(theta_ref - theta, rate_ref - rate, integral, kp, ki, kd, period, limit)
