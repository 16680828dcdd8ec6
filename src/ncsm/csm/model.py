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


_T = _coefficients()


def _scaled_rotation_T(C: Array) -> Array:
    """s·Rᵀ (..., 3, 3) of q = C[..., :4]: rows s·r1, s·r2, s·r3."""
    q = C[..., :4]
    batch = q.shape[:-1]
    return ((q[..., :, None] * q[..., None, :]).reshape(*batch, 16) @ _T.reshape(16, 9)).reshape(*batch, 3, 3)


def model_matrix(C: ArrayLike) -> Array:
    """The 2×3 matrix A(C) of h*(P, C) = A P + (C5, C6), shape (..., 2, 3), px/m."""
    return _scaled_rotation_T(np.asarray(C, dtype=float))[..., :2, :]


def _derivative_operator(basis: Array) -> Array:
    """D (4, 4·2·k) with ∂(A(C)·basis)/∂C_k = (C[:4] @ D).reshape(4, 2, k)[k], for a basis (3, k).

    A is quadratic in q, so ∂A/∂q_k = 2 Σ_l T[k, l] q_l is linear in q.
    """
    return 2.0 * np.einsum("lkij,jb->lkib", _T[:, :, :2, :], basis).reshape(4, -1)


_D = _derivative_operator(np.eye(3))


def _matrix_derivative(C: Array) -> Array:
    """∂A/∂C_k for k = 1…4, shape (..., 4, 2, 3)."""
    q = C[..., :4]
    return (q @ _D).reshape(*q.shape[:-1], 4, 2, 3)


def project(C: ArrayLike, P: ArrayLike) -> Array:
    """Camera-space coordinates h*(P, C) (..., 2) in px of cart-frame points P (..., 3) in m.

    C (..., 6) broadcasts against P's leading axes.
    """
    C = np.asarray(C, dtype=float)
    P = np.asarray(P, dtype=float)
    A = model_matrix(C)
    if A.ndim == 2:  # one C for all points: a single matrix product
        return P @ A.T + C[4:6]
    return (P[..., None, :] @ np.swapaxes(A, -1, -2))[..., 0, :] + C[..., 4:6]


def jacobian_C(C: ArrayLike, P: ArrayLike) -> Array:
    """∂h*/∂C (..., 2, 6) at cart-frame points P (..., 3); px per unit of C."""
    C = np.asarray(C, dtype=float)
    P = np.asarray(P, dtype=float)
    dq = np.einsum("...kij,...j->...ik", _matrix_derivative(C), P)
    shape = dq.shape[:-2]
    return np.concatenate([dq, np.broadcast_to(np.eye(2), (*shape, 2, 2))], axis=-1)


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
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    t = r00 + r11 + r22
    if t >= max(r00, r11, r22):
        w = 0.5 * (1.0 + t) ** 0.5
        q = [w, (r21 - r12) / (4 * w), (r02 - r20) / (4 * w), (r10 - r01) / (4 * w)]
    elif r00 >= max(r11, r22):
        v = 0.5 * (1.0 + 2.0 * r00 - t) ** 0.5
        q = [(r21 - r12) / (4 * v), v, (r10 + r01) / (4 * v), (r20 + r02) / (4 * v)]
    elif r11 >= r22:
        v = 0.5 * (1.0 + 2.0 * r11 - t) ** 0.5
        q = [(r02 - r20) / (4 * v), (r10 + r01) / (4 * v), v, (r21 + r12) / (4 * v)]
    else:
        v = 0.5 * (1.0 + 2.0 * r22 - t) ** 0.5
        q = [(r10 - r01) / (4 * v), (r20 + r02) / (4 * v), (r21 + r12) / (4 * v), v]
    q = np.array(q)
    return q if q[0] >= 0 else -q


def C_from_rotation(R_KC: ArrayLike, s: float, offset: ArrayLike) -> Array:
    """C (6,) of the weak-perspective camera with rotation R_KC, scale s (px/m) and offsets (C5, C6) in px."""
    return np.concatenate([np.sqrt(s) * quaternion_from_rotation(R_KC), np.asarray(offset, dtype=float)])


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
