"""The pinhole camera (paper eq. 1–2) with radial distortion, as a pure function.

A camera is described by ``CameraModel``: R_KC, position p_KO (optical centre
in K), focal length f (px), principal point (px), resolution and radial
distortion (k1, k2). Truth and belief each build their own CameraModel (the
belief's from the nominal, perturbed pose and focal length).

Projection of a cart-frame point p_K:
    p_C = R_KCᵀ (p_K − p_KO),  (xn, yn) = (X/Z, Y/Z),
    d = 1 + k1 ρ² + k2 ρ⁴ with ρ² = xn² + yn²,
    (u, v) = principal + f · d · (xn, yn).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

MIN_DEPTH = 1e-3  # m: points closer than this in front of the lens are not imaged


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics and extrinsics of one camera, all in K and pixels."""

    R_KC: Array
    p_KO: Array
    focal_px: float
    principal_px: Array
    resolution: tuple[int, int]
    distortion: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def from_config(cls, cam) -> CameraModel:  # cam: ncsm.scenario.Camera
        """The camera a scenario's ``[[camera]]`` table describes."""
        return cls(
            R_KC=np.array(cam.R_KC),
            p_KO=np.array(cam.position, dtype=float),
            focal_px=float(cam.focal_px),
            principal_px=np.array(cam.principal_px, dtype=float),
            resolution=tuple(cam.resolution),
            distortion=tuple(cam.distortion),
        )


def to_camera_frame(cam: CameraModel, p_K: ArrayLike) -> Array:
    """Points (..., 3) from K into the camera frame C."""
    return (np.asarray(p_K, dtype=float) - cam.p_KO) @ cam.R_KC


def project(cam: CameraModel, p_K: ArrayLike) -> tuple[Array, NDArray[np.bool_]]:
    """Pixel coordinates (..., 2) of cart-frame points and whether each is detected.

    A point is detected when it is in front of the camera (depth > MIN_DEPTH)
    and its image lies inside [−0.5, W − 0.5] × [−0.5, H − 0.5] (pixel-centre
    coordinates). Coordinates of undetected points are still returned (NaN
    behind the camera) so callers can plot or debug them.
    """
    p_C = to_camera_frame(cam, p_K)
    Z = p_C[..., 2]
    in_front = Z > MIN_DEPTH
    with np.errstate(divide="ignore", invalid="ignore"):
        xn = np.where(in_front, p_C[..., 0] / Z, np.nan)
        yn = np.where(in_front, p_C[..., 1] / Z, np.nan)
    k1, k2 = cam.distortion
    rho2 = xn * xn + yn * yn
    d = 1.0 + k1 * rho2 + k2 * rho2 * rho2
    uv = cam.principal_px + cam.focal_px * np.stack([d * xn, d * yn], axis=-1)
    W, H = cam.resolution
    with np.errstate(invalid="ignore"):
        inside = (uv[..., 0] >= -0.5) & (uv[..., 0] <= W - 0.5) & (uv[..., 1] >= -0.5) & (uv[..., 1] <= H - 0.5)
    return uv, in_front & inside


def undistort_normalized(cam: CameraModel, uv: ArrayLike, tol: float = 1e-14, max_iterations: int = 500) -> Array:
    """Normalised coordinates (xn, yn) (..., 2) of pixel points, removing radial distortion.

    Fixed-point inversion of d(ρ²) to ``tol`` (normalised units); converges
    for the mild distortion of ordinary lenses (|k1 ρ²| < 0.3).
    """
    m = (np.asarray(uv, dtype=float) - cam.principal_px) / cam.focal_px
    k1, k2 = cam.distortion
    if k1 == 0.0 and k2 == 0.0:
        return m
    xn = m.copy()
    for _ in range(max_iterations):
        rho2 = np.sum(xn * xn, axis=-1, keepdims=True)
        new = m / (1.0 + k1 * rho2 + k2 * rho2 * rho2)
        done = np.max(np.abs(new - xn)) < tol
        xn = new
        if done:
            break
    return xn


def back_project(cam: CameraModel, uv: ArrayLike, depth: ArrayLike) -> Array:
    """Cart-frame points (..., 3) on the rays through pixels ``uv`` at camera depth Z (m)."""
    xn = undistort_normalized(cam, uv)
    Z = np.asarray(depth, dtype=float)[..., None]
    p_C = np.concatenate([xn * Z, Z], axis=-1)
    return p_C @ cam.R_KC.T + cam.p_KO
