"""The six-parameter camera-space kinematics model h*(P, C) of Skaar et al. (paper §3, ref. 3).

For a cart-frame point P = (X, Y, Z) in metres and parameters C = (C1, …, C6),
the camera-space coordinates (x, y) in pixels are

    x = (C1²+C2²−C3²−C4²) X + 2(C2C3+C1C4) Y + 2(C2C4−C1C3) Z + C5
    y = 2(C2C3−C1C4) X + (C1²−C2²+C3²−C4²) Y + 2(C3C4+C1C2) Z + C6.

Geometry. With q = (C1, C2, C3, C4) read as a quaternion (scalar first) and
s = |q|², the 2×3 matrix of the model is s·[r1; r2], where r1, r2 are the first
two columns of the rotation R(q/|q|) written as rows. Comparing with the
pinhole (paper eq. 1–2) shows R plays the role of R_KC (columns: camera x, y
and optical axis z in K): the model is a scaled orthographic ("weak
perspective") camera with scale s ≈ f/Z_r, optical axis r3 = r1 × r2 and
offsets (C5, C6). ``rotation(C)`` returns R and ``initial_from_camera`` builds
the C of a known camera. C and −C's first four entries give the same model.

Camera-space coordinates throughout ``ncsm.csm`` are pixels relative to the
(nominal) principal point: x = (u − cu, v − cv) with (u, v) = (column, row).
The model itself does not care about the origin (C5, C6 absorb it), but
flattening scales image coordinates about it (see ``ncsm.csm.estimation``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.jit import kernel

Array = NDArray[np.float64]


def _coefficients() -> Array:
    """T (4, 4, 3, 3), symmetric in its first two axes, with s·Rᵀ(q) = Σ_kl T[k, l] q_k q_l.

    Rows 0 and 1 of s·Rᵀ are the x and y rows of h* as printed above (paper
    §3, Skaar et al.); row 2 is s times the optical axis r3.
    """
    terms = {  # (row, column): [(coefficient, k, l), ...] for Σ coefficient·C_k·C_l (0-based k, l)
        (0, 0): [(1, 0, 0), (1, 1, 1), (-1, 2, 2), (-1, 3, 3)],
        (0, 1): [(2, 1, 2), (2, 0, 3)],
        (0, 2): [(2, 1, 3), (-2, 0, 2)],
        (1, 0): [(2, 1, 2), (-2, 0, 3)],
        (1, 1): [(1, 0, 0), (-1, 1, 1), (1, 2, 2), (-1, 3, 3)],
        (1, 2): [(2, 2, 3), (2, 0, 1)],
        (2, 0): [(2, 1, 3), (2, 0, 2)],
        (2, 1): [(2, 2, 3), (-2, 0, 1)],
        (2, 2): [(1, 0, 0), (-1, 1, 1), (-1, 2, 2), (1, 3, 3)],
    }
    T = np.zeros((4, 4, 3, 3))
    for (i, j), entries in terms.items():
        for c, k, m in entries:
            T[k, m, i, j] += 0.5 * c
            T[m, k, i, j] += 0.5 * c
    return T


_T = _coefficients()  # a global array: Numba freezes it into the kernels as a constant


@kernel
def srt(C: Array) -> Array:
    """s·Rᵀ (3, 3) of q = C[:4]: rows s·r1, s·r2 (the model matrix A) and s·r3."""
    out = np.zeros((3, 3))
    for k in range(4):
        for m in range(4):
            qq = C[k] * C[m]
            for i in range(3):
                for j in range(3):
                    out[i, j] += _T[k, m, i, j] * qq
    return out


@kernel
def matrix_derivative(C: Array) -> Array:
    """∂A/∂C_k for k = 1…4, shape (4, 2, 3): A is quadratic in q, so ∂A/∂q_k = 2 Σ_l T[k, l] q_l."""
    out = np.zeros((4, 2, 3))
    for k in range(4):
        for m in range(4):
            for i in range(2):
                for j in range(3):
                    out[k, i, j] += 2.0 * _T[k, m, i, j] * C[m]
    return out


@kernel
def project_points(C: Array, P: Array) -> Array:
    """h*(P_i, C) (n, 2), px, of cart-frame points P (n, 3), m, for one C (6,)."""
    A = srt(C)
    out = np.empty((P.shape[0], 2))
    for n in range(P.shape[0]):
        for i in range(2):
            out[n, i] = A[i, 0] * P[n, 0] + A[i, 1] * P[n, 1] + A[i, 2] * P[n, 2] + C[4 + i]
    return out


@kernel
def _srt_many(C: Array) -> Array:
    out = np.empty((C.shape[0], 3, 3))
    for n in range(C.shape[0]):
        out[n] = srt(C[n])
    return out


def _scaled_rotation_T(C: Array) -> Array:
    """s·Rᵀ (..., 3, 3) of q = C[..., :4]: rows s·r1, s·r2, s·r3."""
    C = np.asarray(C, dtype=float)
    batch = C.shape[:-1]
    return _srt_many(np.ascontiguousarray(C.reshape(-1, C.shape[-1]))).reshape(*batch, 3, 3)


def model_matrix(C: ArrayLike) -> Array:
    """The 2×3 matrix A(C) of h*(P, C) = A P + (C5, C6), shape (..., 2, 3), px/m."""
    return _scaled_rotation_T(np.asarray(C, dtype=float))[..., :2, :]


def project(C: ArrayLike, P: ArrayLike) -> Array:
    """Camera-space coordinates h*(P, C) (..., 2) in px of cart-frame points P (..., 3) in m.

    C (..., 6) broadcasts against P's leading axes.
    """
    C = np.asarray(C, dtype=float)
    P = np.asarray(P, dtype=float)
    if C.ndim == 1:  # one C for all points: the kernel
        return project_points(C, np.ascontiguousarray(P.reshape(-1, 3))).reshape(*P.shape[:-1], 2)
    A = model_matrix(C)
    return (P[..., None, :] @ np.swapaxes(A, -1, -2))[..., 0, :] + C[..., 4:6]


@kernel
def _jacobian_C_many(C: Array, P: Array) -> Array:
    out = np.zeros((P.shape[0], 2, 6))
    for n in range(P.shape[0]):
        dA = matrix_derivative(C[n])
        for k in range(4):
            for i in range(2):
                out[n, i, k] = dA[k, i, 0] * P[n, 0] + dA[k, i, 1] * P[n, 1] + dA[k, i, 2] * P[n, 2]
        out[n, 0, 4] = out[n, 1, 5] = 1.0
    return out


def jacobian_C(C: ArrayLike, P: ArrayLike) -> Array:
    """∂h*/∂C (..., 2, 6) at cart-frame points P (..., 3); px per unit of C."""
    C = np.asarray(C, dtype=float)
    P = np.asarray(P, dtype=float)
    batch = np.broadcast_shapes(C.shape[:-1], P.shape[:-1])
    flat_C = np.broadcast_to(C, (*batch, C.shape[-1])).reshape(-1, C.shape[-1])
    flat_P = np.broadcast_to(P, (*batch, 3)).reshape(-1, 3)
    return _jacobian_C_many(np.ascontiguousarray(flat_C), np.ascontiguousarray(flat_P)).reshape(*batch, 2, 6)


def jacobian_P(C: ArrayLike, P: ArrayLike) -> Array:
    """∂h*/∂P (..., 2, 3) in px/m: the model matrix, broadcast to P's leading axes."""
    A = model_matrix(C)
    P = np.asarray(P, dtype=float)
    return np.broadcast_to(A, np.broadcast_shapes(A.shape, (*P.shape[:-1], 2, 3))).copy()


def scale(C: ArrayLike) -> Array:
    """s = C1²+C2²+C3²+C4² (...), px/m: f/Z_r of the equivalent weak-perspective camera."""
    q = np.asarray(C, dtype=float)[..., :4]
    return (q * q).sum(axis=-1)


def rotation(C: ArrayLike) -> Array:
    """R (..., 3, 3) of the unit quaternion q/|q|; the model's R_KC (columns: camera x, y, optical axis in K)."""
    C = np.asarray(C, dtype=float)
    return np.swapaxes(_scaled_rotation_T(C), -1, -2) / scale(C)[..., None, None]


def optical_axis(C: ArrayLike) -> Array:
    """Unit optical axis r3 = r1 × r2 (..., 3) of the model, in K (points from the camera into the scene)."""
    C = np.asarray(C, dtype=float)
    return _scaled_rotation_T(C)[..., 2, :] / scale(C)[..., None]


def quaternion_from_rotation(R: ArrayLike) -> Array:
    """Unit quaternion (w, x, y, z) (4,) with rotation(q) = R, for a proper rotation R (3, 3); w ≥ 0.

    Shepperd's method: the largest of w², x², y², z² is taken from the
    diagonal and the others from off-diagonal sums, which keeps it exact near
    180° rotations.
    """
    return _quaternion(np.ascontiguousarray(R, dtype=float))


def C_from_rotation(R_KC: ArrayLike, s: float, offset: ArrayLike) -> Array:
    """C (6,) of the weak-perspective camera with rotation R_KC, scale s (px/m) and offsets (C5, C6) in px."""
    return _C_from_rotation(np.ascontiguousarray(R_KC, dtype=float), float(s), np.asarray(offset, dtype=float))


@kernel
def _quaternion(R: Array) -> Array:
    """``quaternion_from_rotation`` of a (3, 3) array."""
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    t = r00 + r11 + r22
    q = np.empty(4)
    if t >= max(r00, r11, r22):
        w = 0.5 * (1.0 + t) ** 0.5
        q[0], q[1], q[2], q[3] = w, (r21 - r12) / (4 * w), (r02 - r20) / (4 * w), (r10 - r01) / (4 * w)
    elif r00 >= max(r11, r22):
        v = 0.5 * (1.0 + 2.0 * r00 - t) ** 0.5
        q[0], q[1], q[2], q[3] = (r21 - r12) / (4 * v), v, (r10 + r01) / (4 * v), (r20 + r02) / (4 * v)
    elif r11 >= r22:
        v = 0.5 * (1.0 + 2.0 * r11 - t) ** 0.5
        q[0], q[1], q[2], q[3] = (r02 - r20) / (4 * v), (r10 + r01) / (4 * v), v, (r21 + r12) / (4 * v)
    else:
        v = 0.5 * (1.0 + 2.0 * r22 - t) ** 0.5
        q[0], q[1], q[2], q[3] = (r10 - r01) / (4 * v), (r20 + r02) / (4 * v), (r21 + r12) / (4 * v), v
    return q if q[0] >= 0 else -q


@kernel
def _C_from_rotation(R_KC: Array, s: float, offset: Array) -> Array:
    """``C_from_rotation`` of arrays."""
    C = np.empty(6)
    C[:4] = np.sqrt(s) * _quaternion(R_KC)
    C[4], C[5] = offset[0], offset[1]
    return C


def initial_from_camera(R_KC: ArrayLike, p_KO: ArrayLike, focal_px: float, depth_ref: float) -> Array:
    """C (6,) of a pinhole camera's weak-perspective approximation at depth ``depth_ref``.

    The camera has axes R_KC (columns x right, y down, optical axis, in K),
    optical centre p_KO (m, K) and focal length ``focal_px``. The result
    reproduces the pinhole (paper eq. 1–2, coordinates relative to the
    principal point) exactly at every point whose camera depth is
    ``depth_ref`` (m): x = f·X_C/Z_r. It is the usual start/branch choice for
    ``estimate`` from the nominal camera pose.
    """
    if not depth_ref > 0:
        raise ValueError(f"depth_ref must be > 0, got {depth_ref}")
    R_KC = np.asarray(R_KC, dtype=float)
    s = focal_px / depth_ref
    return C_from_rotation(R_KC, s, -s * (R_KC[:, :2].T @ np.asarray(p_KO, dtype=float)))
