"""Rotations, frames and the target frame (DESIGN.md §2).

Frame names follow the monogram convention: ``R_KC`` rotates camera-frame
vectors into the cart frame K, ``p_KA`` is point A expressed in K, ``X_WK`` is
the pose of K in the world W. All angles in radians, lengths in metres.
Functions are vectorised over a leading batch axis where that is natural.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.jit import kernel

Array = NDArray[np.float64]

UP = np.array([0.0, 0.0, 1.0])


def rot_x(angle: ArrayLike) -> Array:
    """Rotation matrices about x, shape (..., 3, 3)."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(angle: ArrayLike) -> Array:
    """Rotation matrices about y, shape (..., 3, 3)."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(angle: ArrayLike) -> Array:
    """Rotation matrices about z, shape (..., 3, 3)."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def look_at_rotation(position: ArrayLike, look_at: ArrayLike) -> Array:
    """R_KC of a camera at ``position`` whose optical axis points at ``look_at``.

    Camera frame C: z along the optical axis, x right in the image, y down
    (DESIGN.md §2); the image x axis is kept horizontal (no roll). Columns of the
    result are C's axes expressed in K. Raises ValueError if the two points
    coincide or the axis is vertical (the roll is then undefined).
    """
    z = np.asarray(look_at, dtype=float) - np.asarray(position, dtype=float)
    n = np.linalg.norm(z)
    if n < 1e-12:
        raise ValueError("look_at equals position")
    z = z / n
    x = np.cross(z, UP)
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise ValueError("optical axis is vertical; roll undefined")
    x = x / nx
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


# A camera looking along the cart's +x with image x to the right (−y_K) and
# image y down (−z_K): the reference orientation for ``rotation_deg``.
R_K_FORWARD_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def yaw_pitch_roll_rotation(yaw: float, pitch: float, roll: float) -> Array:
    """R_KC from yaw (about z_K, left positive), pitch (down positive) and roll
    (about the optical axis), applied to a camera looking along +x_K."""
    return rot_z(yaw) @ rot_y(pitch) @ R_K_FORWARD_CAMERA @ rot_z(roll)


def small_rotation(angles: ArrayLike) -> Array:
    """R = Rz(c) Ry(b) Rx(a) for angles (a, b, c) about x, y, z."""
    a, b, c = np.asarray(angles, dtype=float)
    return rot_z(c) @ rot_y(b) @ rot_x(a)


@kernel
def _cart_to_world(pose: Array, p_K: Array) -> Array:
    out = np.empty_like(p_K)
    for n in range(p_K.shape[0]):
        c, s = math.cos(pose[n, 2]), math.sin(pose[n, 2])
        out[n, 0] = pose[n, 0] + c * p_K[n, 0] - s * p_K[n, 1]
        out[n, 1] = pose[n, 1] + s * p_K[n, 0] + c * p_K[n, 1]
        out[n, 2] = p_K[n, 2]
    return out


@kernel
def world_to_cart_point(x: float, y: float, phi: float, p_W: Array) -> Array:
    """One point p_W (3,) in W expressed in K of the cart pose (x, y, φ); (0, 0, φ) rotates a direction."""
    c, s = math.cos(phi), math.sin(phi)
    dx, dy = p_W[0] - x, p_W[1] - y
    return np.array([c * dx + s * dy, -s * dx + c * dy, p_W[2]])


@kernel
def _world_to_cart(pose: Array, p_W: Array) -> Array:
    out = np.empty_like(p_W)
    for n in range(p_W.shape[0]):
        out[n] = world_to_cart_point(pose[n, 0], pose[n, 1], pose[n, 2], p_W[n])
    return out


def pairwise(kernel_fn, pose: ArrayLike, p: ArrayLike) -> Array:
    """``kernel_fn(poses (n, 3), points (n, 3)) -> (n, 3)`` over broadcast batches of poses (..., 3) and points
    (..., 3), as contiguous rows."""
    pose, p = np.asarray(pose, dtype=float), np.asarray(p, dtype=float)
    batch = np.broadcast_shapes(pose.shape[:-1], p.shape[:-1])
    flat_pose = np.ascontiguousarray(np.broadcast_to(pose, (*batch, 3)).reshape(-1, 3))
    flat_p = np.ascontiguousarray(np.broadcast_to(p, (*batch, 3)).reshape(-1, 3))
    return kernel_fn(flat_pose, flat_p).reshape(*batch, 3)


def cart_to_world(pose: ArrayLike, p_K: ArrayLike) -> Array:
    """Points in K (..., 3) to W for cart pose(s) (x, y, phi) of shape (..., 3)."""
    return pairwise(_cart_to_world, pose, p_K)


def world_to_cart(pose: ArrayLike, p_W: ArrayLike) -> Array:
    """Points in W (..., 3) to K for cart pose(s) (x, y, phi); inverse of cart_to_world."""
    return pairwise(_world_to_cart, pose, p_W)


def target_frame(normal_W: ArrayLike) -> Array:
    """Rows (n, t1, t2) of the target frame at B (DESIGN.md §2).

    n is the unit outward normal, t1 = z_W × n normalised (horizontal tangent),
    t2 = n × t1 (vertical tangent). Requires a non-vertical normal.
    """
    n = np.asarray(normal_W, dtype=float)
    n = n / np.linalg.norm(n)
    t1 = np.cross(UP, n)
    t1 = t1 / np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    return np.stack([n, t1, t2])

