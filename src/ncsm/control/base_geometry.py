"""Geometry the base strategies share: the circular arc (paper §4.2) and the 4×2 image Jacobian (§4.1).

All points are in the current cart frame K (x forward, y left, z up), metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ncsm.geometry import world_to_cart_point
from ncsm.jit import kernel
from ncsm.kinematics import arc_step
from ncsm.sensors.camera import CAM_F, CAM_P, CAM_R
from ncsm.smallmat import matmul

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Arc:
    """A circular arc tangent to the current heading.

    radius: signed, + turns left (inf for straight); alpha: heading change (rad);
    length: path length of K's origin along the arc (m, negative = reverse).
    """

    radius: float
    alpha: float
    length: float


def arc_to_target(p_KB: np.ndarray, reach: float) -> Arc:
    """The unique arc after which B lies straight ahead of K at distance ``reach``.

    The cart moves on a circle tangent to its heading, centre (0, R) in K. After
    turning by α its origin is at (R sin α, R(1 − cos α)) with heading α, and we
    require B = origin + reach·(cos α, sin α). Eliminating R gives
        tan(α/2) = y_B / (x_B + reach),   R = (x_B − reach cos α) / sin α,
    (so α = 0, R = ∞ when B is already on the x axis) and the path length R·α.
    """
    xB, yB = float(p_KB[0]), float(p_KB[1])
    alpha = 2.0 * math.atan2(yB, xB + reach)
    if abs(alpha) < 1e-9:
        return Arc(math.inf, 0.0, xB - reach)
    R = (xB - reach * math.cos(alpha)) / math.sin(alpha)
    return Arc(R, alpha, R * alpha)


@kernel
def target_point_rates(p_KB: Array, r: float, b: float) -> Array:
    """∂ṗ_KB/∂θ̇ (3, 2): how a world-fixed point moves in K per unit wheel rate.

    For cart speed v and yaw rate ω, a fixed point moves in K as
    ṗ = (−v + ω y, −ω x, 0), with v = r(θ̇1+θ̇2)/2, ω = −(r/b)(θ̇1−θ̇2).
    """
    x, y = p_KB[0], p_KB[1]
    out = np.zeros((3, 2))
    for i in range(2):  # ∂v/∂θ̇_i = r/2, ∂ω/∂θ̇_i = ∓r/b (left −, right +)
        dv, dw = 0.5 * r, (2 * i - 1) * r / b
        out[0, i] = -dv + dw * y
        out[1, i] = -dw * x
    return out


@kernel
def pinhole_jacobian(cams: Array, j: int, p_K: Array) -> Array:
    """∂(u, v)/∂p_K (2, 3) of camera j's (a ``camera_table`` row) undistorted pinhole at a cart-frame point."""
    R, f = cams[j, CAM_R:CAM_R + 9].reshape(3, 3), cams[j, CAM_F]
    d = p_K - cams[j, CAM_P:CAM_P + 3]
    X = R[0, 0] * d[0] + R[1, 0] * d[1] + R[2, 0] * d[2]
    Y = R[0, 1] * d[0] + R[1, 1] * d[1] + R[2, 1] * d[2]
    Z = R[0, 2] * d[0] + R[1, 2] * d[1] + R[2, 2] * d[2]
    out = np.empty((2, 3))
    for k in range(3):  # (f/Z)[[1, 0, −X/Z], [0, 1, −Y/Z]] · R_KCᵀ
        out[0, k] = (f / Z) * (R[k, 0] - X / Z * R[k, 2])
        out[1, k] = (f / Z) * (R[k, 1] - Y / Z * R[k, 2])
    return out


@kernel
def image_jacobian(cams: Array, p_KB: Array, r: float, b: float) -> Array:
    """The paper's J (2·n_cameras × 2): rates of B's image coordinates per wheel rate.

    Built from the nominal ("prior calibration") cameras (a ``camera_table``) and
    the nominal r, b at the current estimate of B in K.
    """
    rates = target_point_rates(p_KB, r, b)
    J = cams.shape[0]
    out = np.empty((2 * J, 2))
    for j in range(J):
        out[2 * j:2 * j + 2] = matmul(pinhole_jacobian(cams, j, p_KB), rates)
    return out


@kernel
def moved_image(cams: Array, b_uv: Array, p_KB: Array, d1: float, d2: float, r: float, b: float) -> Array:
    """B's images (J, 2) px after the wheels turned by (d1, d2) rad since they were b_uv: first order in the
    image Jacobian J taken midway between B's position p_KB in K then (m) and now (odometry, nominal r, b)."""
    dx, dy, dphi = arc_step(0.0, 0.0, 0.0, d1, d2, r, b)
    p_now = world_to_cart_point(dx, dy, dphi, p_KB)
    J = image_jacobian(cams, 0.5 * (p_now + p_KB), r, b)
    out = np.empty_like(b_uv)
    for j in range(b_uv.shape[0]):
        for i in range(2):
            out[j, i] = b_uv[j, i] + J[2 * j + i, 0] * d1 + J[2 * j + i, 1] * d2
    return out
