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

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.jit import kernel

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


# Layout of a camera table row (``camera_table``): the fields of a ``CameraModel`` as floats, one row per
# camera, for the compiled kernels (one array argument instead of six per camera).
CAM_R = 0  # 9 entries: R_KC, row-major
CAM_P = 9  # 3 entries: p_KO (m)
CAM_F = 12  # focal length (px)
CAM_C = 13  # 2 entries: principal point (px)
CAM_RES = 15  # 2 entries: width, height (px)
CAM_DIST = 17  # 2 entries: k1, k2
CAM_SIZE = 19


def camera_table(cams: Sequence[CameraModel]) -> Array:
    """(J, CAM_SIZE) the cameras' fields as rows (a fresh array)."""
    table = np.empty((len(cams), CAM_SIZE))
    for j, c in enumerate(cams):
        table[j, CAM_R:CAM_R + 9] = np.asarray(c.R_KC, dtype=float).ravel()
        table[j, CAM_P:CAM_P + 3] = c.p_KO
        table[j, CAM_F] = c.focal_px
        table[j, CAM_C:CAM_C + 2] = c.principal_px
        table[j, CAM_RES:CAM_RES + 2] = c.resolution
        table[j, CAM_DIST:CAM_DIST + 2] = c.distortion
    return table


@kernel
def project_points(cams: Array, j: int, P: Array) -> tuple[Array, NDArray[np.bool_]]:
    """Camera j's (a row of a ``camera_table``) pixel coordinates (n, 2) of cart-frame points P (n, 3) and
    whether each is detected (``project``)."""
    cam = cams[j]
    R, p, f = cam[CAM_R:CAM_R + 9].reshape(3, 3), cam[CAM_P:CAM_P + 3], cam[CAM_F]
    k1, k2 = cam[CAM_DIST], cam[CAM_DIST + 1]
    W, H = cam[CAM_RES], cam[CAM_RES + 1]
    uv = np.empty((P.shape[0], 2))
    seen = np.zeros(P.shape[0], dtype=np.bool_)
    for n in range(P.shape[0]):
        d0, d1, d2 = P[n, 0] - p[0], P[n, 1] - p[1], P[n, 2] - p[2]
        X = R[0, 0] * d0 + R[1, 0] * d1 + R[2, 0] * d2
        Y = R[0, 1] * d0 + R[1, 1] * d1 + R[2, 1] * d2
        Z = R[0, 2] * d0 + R[1, 2] * d1 + R[2, 2] * d2
        if not Z > MIN_DEPTH:
            uv[n, 0] = uv[n, 1] = np.nan
            continue
        xn, yn = X / Z, Y / Z
        rho2 = xn * xn + yn * yn
        dist = 1.0 + k1 * rho2 + k2 * rho2 * rho2
        uv[n, 0] = cam[CAM_C] + f * dist * xn
        uv[n, 1] = cam[CAM_C + 1] + f * dist * yn
        seen[n] = -0.5 <= uv[n, 0] <= W - 0.5 and -0.5 <= uv[n, 1] <= H - 0.5
    return uv, seen


def project(cam: CameraModel, p_K: ArrayLike) -> tuple[Array, NDArray[np.bool_]]:
    """Pixel coordinates (..., 2) of cart-frame points and whether each is detected.

    A point is detected when it is in front of the camera (depth > MIN_DEPTH)
    and its image lies inside [−0.5, W − 0.5] × [−0.5, H − 0.5] (pixel-centre
    coordinates). Coordinates of undetected points are still returned (NaN
    behind the camera) so callers can plot or debug them.
    """
    P = np.asarray(p_K, dtype=float)
    uv, seen = project_points(camera_table([cam]), 0, np.ascontiguousarray(P.reshape(-1, 3)))
    return uv.reshape(*P.shape[:-1], 2), seen.reshape(P.shape[:-1])


def undistort_normalized(cam: CameraModel, uv: ArrayLike, tol: float = 1e-14, max_iterations: int = 500) -> Array:
    """Normalised coordinates (xn, yn) (..., 2) of pixel points, removing radial distortion.

    Fixed-point inversion of d(ρ²) to ``tol`` (normalised units); converges
    for the mild distortion of ordinary lenses (|k1 ρ²| < 0.3). NaN for a pixel
    that no ray images: beyond the fold of a strong barrel distortion, where
    ρ(1 + k1 ρ² + k2 ρ⁴) has passed its maximum (checked by distorting back).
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
    rho2 = np.sum(xn * xn, axis=-1, keepdims=True)
    miss = np.max(np.abs(xn * (1.0 + k1 * rho2 + k2 * rho2 * rho2) - m), axis=-1, keepdims=True) > 1e-9
    return np.where(miss, np.nan, xn)


def back_project(cam: CameraModel, uv: ArrayLike, depth: ArrayLike) -> Array:
    """Cart-frame points (..., 3) on the rays through pixels ``uv`` at camera depth Z (m)."""
    xn = undistort_normalized(cam, uv)
    Z = np.asarray(depth, dtype=float)[..., None]
    p_C = np.concatenate([xn * Z, Z], axis=-1)
    return p_C @ cam.R_KC.T + cam.p_KO
