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
point, see ``ncsm.csm.model``). The tip is the nominal arm's: a point at
``length`` (m) from the joint axis through ``pivot`` (3,) in K, rotating in the
cart's mid-plane, tip(θ3) = pivot + length·(cos θ3, 0, sin θ3)
(``ncsm.kinematics.tip_point``); limits = (θ_min, θ_max) in rad. Its image in
a camera is then h(θ3) = a + b cos θ3 + e sin θ3 (a = A·pivot + c, b and e the
model matrix's x and z columns times length), so values and derivatives along
the trace are exact and cheap.

Closest points are found by a grid search over the limits (GRID points)
followed by a bracketed Newton iteration on θ3 (analytic derivatives), so they
are exact to rounding rather than to the grid; a minimum at a joint limit is
returned as that limit. All of it runs in compiled kernels (``ncsm.jit``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.csm.model import model_matrix, project, srt
from ncsm.errors import EstimationError
from ncsm.jit import kernel
from ncsm.kinematics import tip_point

Array = NDArray[np.float64]

GRID = 256  # coarse search points over the joint range
NEWTON_MAX = 60
THETA_TOL = 1e-13  # rad
LOCATE_CONDITION_LIMIT = 1e8


def _limits(limits: ArrayLike) -> tuple[float, float]:
    lo, hi = (float(v) for v in np.asarray(limits, dtype=float))
    if not lo < hi:
        raise ValueError(f"limits must be (min, max) with min < max, got {limits}")
    return lo, hi


def trace(C: ArrayLike, pivot: ArrayLike, length: float, limits: ArrayLike, num: int = 101) -> tuple[Array, Array]:
    """θ3 (num,) evenly over the limits (rad) and the tip's model images h*(tip(θ3), C) (num, 2), px."""
    lo, hi = _limits(limits)
    theta3 = np.linspace(lo, hi, num)
    return theta3, project(C, tip_point(theta3, pivot, length))


@kernel
def trace_coefficients(Cs: Array, pivot: Array, length: float) -> Array:
    """(J, 3, 2): per camera the rows a, b, e of its tip image h(θ3) = a + b cos θ3 + e sin θ3 (px)."""
    out = np.empty((Cs.shape[0], 3, 2))
    for j in range(Cs.shape[0]):
        A = srt(Cs[j])
        for i in range(2):
            out[j, 0, i] = A[i, 0] * pivot[0] + A[i, 1] * pivot[1] + A[i, 2] * pivot[2] + Cs[j, 4 + i]
            out[j, 1, i] = A[i, 0] * length
            out[j, 2, i] = A[i, 2] * length
    return out


@kernel
def _grid(lo: float, hi: float, g: int) -> float:
    """Point g of GRID evenly over [lo, hi], the ends exact (as numpy.linspace)."""
    return hi if g == GRID - 1 else lo + g * ((hi - lo) / (GRID - 1))


@kernel
def search_grid(lo: float, hi: float) -> Array:
    """(GRID, 3): θ3, cos θ3, sin θ3 at the GRID points over the joint limits [lo, hi] (rad) that ``closest``
    searches first; made once per arm, as the searches run at every frame and the trigonometry would
    cost most of them."""
    out = np.empty((GRID, 3))
    for g in range(GRID):
        th = _grid(lo, hi, g)
        out[g, 0], out[g, 1], out[g, 2] = th, math.cos(th), math.sin(th)
    return out


@kernel
def closest(T: Array, grid: Array, x: Array) -> tuple[float, Array, Array]:
    """θ3 in the limits minimising φ = Σ_j |h_j(θ3) − x_j|² for targets x (J, 2), traces T (J, 3, 2), the
    limits' ``search_grid`` given.

    Returns θ3, the images there (J, 2) and their derivative along θ3 (J, 2). Newton steps on
    ½φ' = Σ (h − x)·h' are kept inside a bracket [left, right] that starts at the grid neighbours of the
    best grid point and shrinks with the sign of φ'; a step that leaves it (or meets φ'' ≤ 0) is
    replaced by bisection, so a minimum at a limit is approached safely.
    """
    J = T.shape[0]
    best, m = math.inf, 0
    for g in range(GRID):
        co, si = grid[g, 1], grid[g, 2]
        phi = 0.0
        for j in range(J):
            for i in range(2):
                r = T[j, 0, i] + T[j, 1, i] * co + T[j, 2, i] * si - x[j, i]
                phi += r * r
        if phi < best:
            best, m = phi, g
    theta = grid[m, 0]
    left = grid[max(m - 1, 0), 0]
    right = grid[min(m + 1, GRID - 1), 0]
    for _ in range(NEWTON_MAX):
        co, si = math.cos(theta), math.sin(theta)
        g1 = gp = 0.0
        for j in range(J):
            for i in range(2):
                r = T[j, 0, i] + T[j, 1, i] * co + T[j, 2, i] * si - x[j, i]
                d1 = -T[j, 1, i] * si + T[j, 2, i] * co
                d2 = -T[j, 1, i] * co - T[j, 2, i] * si
                g1 += r * d1
                gp += d1 * d1 + r * d2
        if g1 > 0:
            right = theta
        elif g1 < 0:
            left = theta
        if g1 == 0:
            new = theta
        else:
            newton = theta - g1 / gp
            new = newton if gp > 0 and left < newton < right else 0.5 * (left + right)
        step = abs(new - theta)
        theta = new
        if step <= THETA_TOL:
            break
    co, si = math.cos(theta), math.sin(theta)
    h = np.empty((J, 2))
    d = np.empty((J, 2))
    for j in range(J):
        for i in range(2):
            h[j, i] = T[j, 0, i] + T[j, 1, i] * co + T[j, 2, i] * si
            d[j, i] = -T[j, 1, i] * si + T[j, 2, i] * co
    return theta, h, d


@kernel
def signed_distance(T: Array, grid: Array, x: Array) -> tuple[float, float]:
    """δ (px) and its θ3 for one camera's trace T (1, 3, 2) and image point x (2,), the limits'
    ``search_grid`` given: ``distance_to_trace``."""
    theta, h, t = closest(T, grid, x.reshape(1, 2))
    o0, o1 = x[0] - h[0, 0], x[1] - h[0, 1]
    cross = t[0, 0] * o1 - t[0, 1] * o0
    return (-1.0 if cross < 0 else 1.0) * math.hypot(o0, o1), theta


@kernel
def _distances(T: Array, grid: Array, x: Array) -> tuple[Array, Array]:
    delta, theta = np.empty(x.shape[0]), np.empty(x.shape[0])
    for n in range(x.shape[0]):
        delta[n], theta[n] = signed_distance(T, grid, x[n])
    return delta, theta


@kernel
def _joints(T: Array, grid: Array, x: Array) -> Array:
    out = np.empty(x.shape[0])
    for n in range(x.shape[0]):
        out[n] = closest(T, grid, x[n])[0]
    return out


def distance_to_trace(C: ArrayLike, pivot: ArrayLike, length: float, limits: ArrayLike,
                      x: ArrayLike) -> tuple[Array, Array]:
    """Signed shortest distance δ (...) in px from image points x (..., 2) to the tip's trace, and its θ3 (...).

    The closest point is sought over the joint limits (rad) only; beyond an
    end of the trace δ is the distance to that end point. Sign: δ > 0 when x
    lies to the right of the trace traversed toward increasing θ3, as seen in
    the image (x right, y down), i.e. when the 2-D cross product
    t × (x − h) = t_x (x − h)_y − t_y (x − h)_x of the tangent t and the offset
    is positive; δ = +|x − h| when that product is zero.
    """
    T = trace_coefficients(np.asarray(C, dtype=float).reshape(1, 6), np.asarray(pivot, dtype=float), float(length))
    x = np.asarray(x, dtype=float)
    delta, theta = _distances(T, search_grid(*_limits(limits)), np.ascontiguousarray(x.reshape(-1, 2)))
    return delta.reshape(x.shape[:-1]), theta.reshape(x.shape[:-1])


def solve_joint(Cs: ArrayLike, pivot: ArrayLike, length: float, limits: ArrayLike, x_targets: ArrayLike) -> Array:
    """θ3 (...) in the limits (rad) that best puts the tip on the targets' images in all cameras.

    Cs (J, 6): one C per camera; x_targets (..., J, 2): the target's image
    in each camera, px. Least squares over cameras: minimises
    Σ_j |h*(tip(θ3), C_j) − x_j|² (paper §3, CSM terminal condition).
    """
    Cs = np.ascontiguousarray(np.atleast_2d(np.asarray(Cs, dtype=float)))
    T = trace_coefficients(Cs, np.asarray(pivot, dtype=float), float(length))
    x = np.asarray(x_targets, dtype=float)
    J = len(Cs)
    out = _joints(T, search_grid(*_limits(limits)), np.ascontiguousarray(x.reshape(-1, J, 2)))
    return out.reshape(x.shape[:-2]) if x.ndim > 2 else out[0]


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
