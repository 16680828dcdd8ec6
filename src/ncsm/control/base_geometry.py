"""Geometry the base strategies share: the circular arc (paper §4.2) and the 4×2 image Jacobian (§4.1).

All points are in the current cart frame K (x forward, y left, z up), metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ncsm.jit import kernel
from ncsm.sensors.camera import CameraArrays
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
def pinhole_jacobian(cams: CameraArrays, j: int, p_K: Array) -> Array:
    """∂(u, v)/∂p_K (2, 3) of camera j's undistorted pinhole at a cart-frame point."""
    R, f = cams.R_KC[j], cams.focal_px[j]
    d = p_K - cams.p_KO[j]
    X = R[0, 0] * d[0] + R[1, 0] * d[1] + R[2, 0] * d[2]
    Y = R[0, 1] * d[0] + R[1, 1] * d[1] + R[2, 1] * d[2]
    Z = R[0, 2] * d[0] + R[1, 2] * d[1] + R[2, 2] * d[2]
    out = np.empty((2, 3))
    for k in range(3):  # (f/Z)[[1, 0, −X/Z], [0, 1, −Y/Z]] · R_KCᵀ
        out[0, k] = (f / Z) * (R[k, 0] - X / Z * R[k, 2])
        out[1, k] = (f / Z) * (R[k, 1] - Y / Z * R[k, 2])
    return out


@kernel
def image_jacobian(cams: CameraArrays, p_KB: Array, r: float, b: float) -> Array:
    """The paper's J (2·n_cameras × 2): rates of B's image coordinates per wheel rate.

    Built from the nominal ("prior calibration") cameras and the nominal r, b at
    the current estimate of B in K.
    """
    rates = target_point_rates(p_KB, r, b)
    J = cams.focal_px.shape[0]
    out = np.empty((2 * J, 2))
    for j in range(J):
        out[2 * j:2 * j + 2] = matmul(pinhole_jacobian(cams, j, p_KB), rates)
    return out
