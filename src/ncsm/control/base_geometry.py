"""Geometry the base strategies share: the circular arc (paper §4.2) and the 4×2 image Jacobian (§4.1).

All points are in the current cart frame K (x forward, y left, z up), metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ncsm.sensors.camera import CameraModel, to_camera_frame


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


def target_point_rates(p_KB: np.ndarray, r: float, b: float) -> np.ndarray:
    """∂ṗ_KB/∂θ̇ (3, 2): how a world-fixed point moves in K per unit wheel rate.

    For cart speed v and yaw rate ω, a fixed point moves in K as
    ṗ = (−v + ω y, −ω x, 0), with v = r(θ̇1+θ̇2)/2, ω = −(r/b)(θ̇1−θ̇2).
    """
    x, y = float(p_KB[0]), float(p_KB[1])
    d_vw = np.array([[-1.0, y], [0.0, -x], [0.0, 0.0]])  # ∂ṗ/∂(v, ω)
    vw_theta = np.array([[0.5 * r, 0.5 * r], [-r / b, r / b]])  # ∂(v, ω)/∂θ̇
    return d_vw @ vw_theta


def pinhole_jacobian(cam: CameraModel, p_K: np.ndarray) -> np.ndarray:
    """∂(u, v)/∂p_K (2, 3) of an undistorted pinhole at a cart-frame point."""
    X, Y, Z = to_camera_frame(cam, p_K)
    f = cam.focal_px
    d_img_dC = (f / Z) * np.array([[1.0, 0.0, -X / Z], [0.0, 1.0, -Y / Z]])
    return d_img_dC @ cam.R_KC.T


def image_jacobian(cams: tuple[CameraModel, ...], p_KB: np.ndarray, r: float, b: float) -> np.ndarray:
    """The paper's J (2·n_cameras × 2): rates of B's image coordinates per wheel rate.

    Built from the nominal ("prior calibration") cameras and the nominal r, b at
    the current estimate of B in K.
    """
    rates = target_point_rates(p_KB, r, b)
    return np.vstack([pinhole_jacobian(cam, p_KB) @ rates for cam in cams])
