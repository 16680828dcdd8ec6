"""Pure kinematics of the cart and the arm, shared by truth (plant) and belief (controllers).

Cart (paper §4, nonholonomic constraints; wheel 1 left, wheel 2 right):
    ẋ = r cos φ (θ̇1 + θ̇2)/2,   ẏ = r sin φ (θ̇1 + θ̇2)/2,   φ̇ = −(r/b)(θ̇1 − θ̇2).
Arm: a link rotating about the y_K axis through ``pivot``; θ3 = 0 points along
+x_K, positive θ3 raises the tip. Link frame L: x along the link, y = y_K,
z perpendicular in the mid-plane (up at θ3 = 0).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.jit import kernel

Array = NDArray[np.float64]


def body_rates(theta_dot: ArrayLike, r: float, b: float) -> tuple[Array, Array]:
    """Forward speed v (m/s) and yaw rate ω (rad/s) from wheel rates (..., 2) in rad/s."""
    w = np.asarray(theta_dot, dtype=float)
    return r * 0.5 * (w[..., 0] + w[..., 1]), -(r / b) * (w[..., 0] - w[..., 1])


def wheel_rates(v: ArrayLike, omega: ArrayLike, r: float, b: float) -> Array:
    """Wheel rates (..., 2) in rad/s for forward speed v and yaw rate ω; inverse of body_rates."""
    if isinstance(v, float) and isinstance(omega, float):  # one pair (a controller's command): no stacking
        return np.array(((v - 0.5 * b * omega) / r, (v + 0.5 * b * omega) / r))
    v, omega = np.asarray(v, dtype=float), np.asarray(omega, dtype=float)
    return np.stack([(v - 0.5 * b * omega) / r, (v + 0.5 * b * omega) / r], axis=-1)


def pose_derivative(pose: ArrayLike, theta_dot: ArrayLike, r: float, b: float) -> Array:
    """(ẋ, ẏ, φ̇) in W of a cart at ``pose`` (x, y, φ) with wheel rates θ̇ (rad/s)."""
    pose = np.asarray(pose, dtype=float)
    v, omega = body_rates(theta_dot, r, b)
    return np.stack([v * np.cos(pose[..., 2]), v * np.sin(pose[..., 2]), omega], axis=-1)


@kernel
def arc_step(x: float, y: float, phi: float, d1: float, d2: float, r: float, b: float) -> tuple[float, float, float]:
    """Pose (x, y, φ) after the wheels turn by (d1, d2) rad at a constant ratio: the exact circular arc.

    The cart moves along an arc of length s = r(Δθ1 + Δθ2)/2 while turning by Δφ = −(r/b)(Δθ1 − Δθ2)
    (the paper's constraints integrated at a constant wheel-rate ratio); the chord is s·sin(Δφ/2)/(Δφ/2)
    along the mean heading, which keeps the straight-line limit exact.
    """
    ds = 0.5 * r * (d1 + d2)
    dphi = -(r / b) * (d1 - d2)
    half = 0.5 * dphi
    chord = ds if half == 0.0 else ds * (math.sin(half) / half)
    mid = phi + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), phi + dphi


@kernel
def _advance_poses(poses: Array, d_theta: Array, r: float, b: float) -> Array:
    out = np.empty_like(poses)
    for i in range(poses.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = arc_step(poses[i, 0], poses[i, 1], poses[i, 2], d_theta[i, 0], d_theta[i, 1], r, b)
    return out


def advance_pose(pose: ArrayLike, d_theta: ArrayLike, r: float, b: float) -> Array:
    """Pose(s) (..., 3) after the wheels turn by d_theta (..., 2) rad at a constant ratio (``arc_step``)."""
    pose, d_theta = np.asarray(pose, dtype=float), np.asarray(d_theta, dtype=float)
    batch = np.broadcast_shapes(pose.shape[:-1], d_theta.shape[:-1])
    flat = _advance_poses(np.broadcast_to(pose, (*batch, 3)).reshape(-1, 3).copy(),
                          np.broadcast_to(d_theta, (*batch, 2)).reshape(-1, 2).copy(), float(r), float(b))
    return flat.reshape(*batch, 3)


def turning_radius(theta_dot: ArrayLike, r: float, b: float) -> Array:
    """Signed radius (m) of the circle driven at wheel rates θ̇; + turns left, inf when straight."""
    v, omega = body_rates(theta_dot, r, b)
    with np.errstate(divide="ignore"):
        return np.where(omega == 0.0, np.inf, v / np.where(omega == 0.0, 1.0, omega))


def link_rotation(theta3: ArrayLike) -> Array:
    """R_KL (..., 3, 3): link axes in K. Rotation about y_K by −θ3 so that +θ3 raises the tip."""
    t = np.asarray(theta3, dtype=float)
    c, s = np.cos(t), np.sin(t)
    o, z = np.ones_like(t), np.zeros_like(t)
    return np.stack([np.stack([c, z, -s], -1), np.stack([z, o, z], -1), np.stack([s, z, c], -1)], -2)


@kernel
def link_points(theta3: float, pivot: Array, p_L: Array) -> Array:
    """Cart-frame positions (M, 3) of link-frame points p_L (M, 3) at one joint angle θ3 (rad):
    pivot + R_KL(θ3) p_L with R_KL the rotation about y_K by −θ3 (``link_rotation``)."""
    c, s = math.cos(theta3), math.sin(theta3)
    out = np.empty((p_L.shape[0], 3))
    for m in range(p_L.shape[0]):
        out[m, 0] = pivot[0] + c * p_L[m, 0] - s * p_L[m, 2]
        out[m, 1] = pivot[1] + p_L[m, 1]
        out[m, 2] = pivot[2] + s * p_L[m, 0] + c * p_L[m, 2]
    return out


@kernel
def _arm_points_many(theta3: Array, pivot: Array, p_L: Array) -> Array:
    out = np.empty((theta3.shape[0], p_L.shape[0], 3))
    for n in range(theta3.shape[0]):
        out[n] = link_points(theta3[n], pivot, p_L)
    return out


def arm_points(theta3: ArrayLike, pivot: ArrayLike, p_L: ArrayLike) -> Array:
    """Cart-frame positions f(Θ) of link-frame points p_L (M, 3) at joint angles θ3 (...).

    Returns shape (..., M, 3). The tip is p_L = (length, 0, 0).
    """
    t = np.asarray(theta3, dtype=float)
    p_L = np.ascontiguousarray(p_L, dtype=float).reshape(-1, 3)
    out = _arm_points_many(np.ascontiguousarray(t.reshape(-1)), np.asarray(pivot, dtype=float), p_L)
    return out.reshape(*t.shape, p_L.shape[0], 3)


def tip_point(theta3: ArrayLike, pivot: ArrayLike, length: float) -> Array:
    """Cart-frame tip position (..., 3) at joint angle(s) θ3: pivot + length·(cos θ3, 0, sin θ3).

    ``arm_points`` of the link point (length, 0, 0).
    """
    tip_L = np.array([[float(length), 0.0, 0.0]])
    if np.ndim(theta3) == 0:  # one angle (the controllers' case, every frame): no batch reshapes
        return link_points(float(theta3), np.asarray(pivot, dtype=float), tip_L)[0]
    return arm_points(theta3, pivot, tip_L)[..., 0, :]
