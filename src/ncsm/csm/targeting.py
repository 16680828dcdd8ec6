"""Camera-space targeting with estimated models: the tip's trace, δ, the arm angle, the target's location.

``trace`` samples the camera-space trace of the tip over the joint range
(paper §4.1, Fig. 1–2). ``distance_to_trace`` gives the paper's error signal δ
(Fig. 2): the shortest distance from an image point (the target B) to the
trace, with the joint angle of the closest point. ``solve_joint`` gives the
θ3 whose tip image best matches the targets in all cameras (the arm's CSM
terminal angle) and ``locate`` the cart-frame point whose model images best
match given images (used to estimate B's position, e.g. for the paper's arc
strategy, §4.2, or as the flattening reference).

Image coordinates are camera-space coordinates (px, relative to the principal
point, see ``ncsm.csm.model``); f_tip is the nominal forward kinematics of the
tip, a callable mapping θ3 (...) in rad to cart-frame points (..., 3) in m,
e.g. ``lambda t: tip_point(t, pivot, length)``; limits = (θ_min, θ_max) in rad.

Closest points are found by a grid search over the limits (GRID points)
followed by a bracketed Newton iteration on θ3 (central-difference
derivatives of the model image, step FD_STEP), so they are exact to rounding
rather than to the grid; a minimum at a joint limit is returned as that
limit.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.csm.model import model_matrix, project
from ncsm.errors import EstimationError

Array = NDArray[np.float64]
TipFunction = Callable[[Array], Array]

GRID = 256  # coarse search points over the joint range
FD_STEP = 1e-4  # rad, for the first and second derivatives of the image along the trace
NEWTON_MAX = 60
THETA_TOL = 1e-13  # rad
LOCATE_CONDITION_LIMIT = 1e8


def _limits(limits: ArrayLike) -> tuple[float, float]:
    lo, hi = (float(v) for v in np.asarray(limits, dtype=float))
    if not lo < hi:
        raise ValueError(f"limits must be (min, max) with min < max, got {limits}")
    return lo, hi


def trace(C: ArrayLike, f_tip: TipFunction, limits: ArrayLike, num: int = 101) -> tuple[Array, Array]:
    """θ3 (num,) evenly over the limits (rad) and the tip's model images h*(f_tip(θ3), C) (num, 2), px."""
    lo, hi = _limits(limits)
    theta3 = np.linspace(lo, hi, num)
    return theta3, project(C, f_tip(theta3))


def _images(Cs: Array, f_tip: TipFunction, theta3: Array) -> Array:
    """Model images (..., J, 2) of the tip at θ3 (...) in the J cameras Cs (J, 6)."""
    return project(Cs, np.asarray(f_tip(theta3), dtype=float)[..., None, :])


def _local(Cs: Array, f_tip: TipFunction, theta3: Array) -> tuple[Array, Array, Array]:
    """Images (..., J, 2) at θ3 (...) and their first and second derivatives along θ3 (central differences)."""
    steps = FD_STEP * np.array([-1.0, 0.0, 1.0]).reshape((3,) + (1,) * theta3.ndim)
    h_m, h_0, h_p = _images(Cs, f_tip, theta3 + steps)
    return h_0, (h_p - h_m) / (2 * FD_STEP), (h_p - 2 * h_0 + h_m) / FD_STEP**2


def _closest(Cs: Array, f_tip: TipFunction, limits: tuple[float, float], x: Array) -> tuple[Array, Array, Array]:
    """θ3 (...) in the limits minimising φ = Σ_j |h*(f_tip(θ3), C_j) − x_j|² for targets x (..., J, 2).

    Returns θ3, the images at θ3 (..., J, 2) and their derivative along θ3
    (..., J, 2). Newton steps on ½φ' = Σ (h − x)·h' are kept inside a bracket
    [left, right] that starts at the grid neighbours of the best grid point and
    shrinks with the sign of φ'; a step that leaves it (or meets φ'' ≤ 0)
    is replaced by bisection, so a minimum at a limit is approached safely.
    """
    lo, hi = limits
    grid = np.linspace(lo, hi, GRID)
    h_grid = _images(Cs, f_tip, grid)  # (GRID, J, 2)
    m = np.argmin(np.sum((x[..., None, :, :] - h_grid) ** 2, axis=(-1, -2)), axis=-1)
    theta = grid[m]
    left, right = grid[np.maximum(m - 1, 0)], grid[np.minimum(m + 1, GRID - 1)]
    for _ in range(NEWTON_MAX):
        h, d1, d2 = _local(Cs, f_tip, theta)
        r = h - x
        g = np.sum(r * d1, axis=(-1, -2))
        gp = np.sum(d1 * d1 + r * d2, axis=(-1, -2))
        right = np.where(g > 0, theta, right)
        left = np.where(g < 0, theta, left)
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = theta - g / gp
        inside = (gp > 0) & (newton > left) & (newton < right)
        new = np.where(g == 0, theta, np.where(inside, newton, 0.5 * (left + right)))
        step = np.max(np.abs(new - theta), initial=0.0)
        theta = new
        if step <= THETA_TOL:
            break
    h, d1, _ = _local(Cs, f_tip, theta)
    return theta, h, d1


def distance_to_trace(C: ArrayLike, f_tip: TipFunction, limits: ArrayLike, x: ArrayLike) -> tuple[Array, Array]:
    """Signed shortest distance δ (...) in px from image points x (..., 2) to the tip's trace, and its θ3 (...).

    The closest point is sought over the joint limits (rad) only; beyond an
    end of the trace δ is the distance to that end point. Sign: δ > 0 when x
    lies to the right of the trace traversed toward increasing θ3, as seen in
    the image (x right, y down), i.e. when the 2-D cross product
    t × (x − h) = t_x (x − h)_y − t_y (x − h)_x of the tangent t and the offset
    is positive; δ = +|x − h| when that product is zero.
    """
    C = np.asarray(C, dtype=float)
    x = np.asarray(x, dtype=float)
    theta, h, t = _closest(C[None, :], f_tip, _limits(limits), x[..., None, :])
    off = x - h[..., 0, :]
    cross = t[..., 0, 0] * off[..., 1] - t[..., 0, 1] * off[..., 0]
    return np.where(cross < 0, -1.0, 1.0) * np.hypot(off[..., 0], off[..., 1]), theta


def solve_joint(Cs: ArrayLike, f_tip: TipFunction, limits: ArrayLike, x_targets: ArrayLike) -> Array:
    """θ3 (...) in the limits (rad) that best puts the tip on the targets' images in all cameras.

    Cs (J, 6): one C per camera; x_targets (..., J, 2): the target's image
    in each camera, px. Least squares over cameras: minimises
    Σ_j |h*(f_tip(θ3), C_j) − x_j|² (paper §3, CSM terminal condition).
    """
    Cs = np.atleast_2d(np.asarray(Cs, dtype=float))
    return _closest(Cs, f_tip, _limits(limits), np.asarray(x_targets, dtype=float))[0]


def locate(Cs: ArrayLike, x: ArrayLike) -> Array:
    """Cart-frame point(s) (..., 3), m, whose model images best match x (..., J, 2) in the J ≥ 2 cameras Cs (J, 6).

    Linear least squares (the model is affine in P): minimises
    Σ_j |A(C_j) P + c_j − x_j|². Raises EstimationError when the cameras do
    not triangulate (fewer than two, or parallel viewing directions).
    """
    Cs = np.atleast_2d(np.asarray(Cs, dtype=float))
    x = np.asarray(x, dtype=float)
    M = model_matrix(Cs).reshape(-1, 3)  # (2J, 3)
    sv = np.linalg.svd(M, compute_uv=False)
    if len(Cs) < 2 or not sv[0] <= LOCATE_CONDITION_LIMIT * sv[-1]:
        raise EstimationError(f"{len(Cs)} camera model(s) with singular values {sv} do not triangulate a point")
    rhs = (x - Cs[:, 4:6]).reshape(*x.shape[:-2], -1)  # (..., 2J)
    return rhs @ np.linalg.pinv(M).T
