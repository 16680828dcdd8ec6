"""The paper's three base strategies (§4.1 servoing, §4.2 circular arc) as pure error/command laws.

Each strategy sees a ``BaseView`` (B's image in every camera, the tip's
camera-space traces from the current C estimates, B's estimated position in K
and the 4×2 image Jacobian) and returns

* ``error_px``: its camera-space error (the quantity its stop criterion uses),
* ``direction``: wheel-angle increments Δθ (rad, left/right) that, executed
  exactly, would remove the error to first order. The continuous approach
  commands θ̇ = gain·Δθ (then saturated); the look-then-move steps execute Δθ.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np

from ncsm.control.base_geometry import arc_to_target
from ncsm.jit import kernel
from ncsm.kinematics import wheel_rates
from ncsm.smallmat import lstsq, matmul, matvec


class BaseView(NamedTuple):
    """What a base strategy may use at one instant (all belief, no truth), per camera c along the first axis.

    closest[c]: the tip's trace point nearest to B's image (px); delta[c]: the signed shortest distance
    (px, Fig. 2's δ); theta3[c]: the joint angle of that point (rad); row_point[c]: the trace point on
    B's image row (px), NaN where the trace does not span that row.
    """

    b_uv: np.ndarray  # (n_cam, 2) B's image, px
    closest: np.ndarray  # (n_cam, 2) px
    delta: np.ndarray  # (n_cam,) px
    theta3: np.ndarray  # (n_cam,) rad
    row_point: np.ndarray  # (n_cam, 2) px, NaN where absent
    J: np.ndarray  # (2·n_cam, 2) px per rad of wheel angle
    p_KB: np.ndarray  # (3,) B's estimated position in K, m
    reach: float  # m: x of the tip in K when the arm passes through B's estimated height
    wheel_radius: float
    track: float


class BaseStrategy(Protocol):
    name: str
    uses_rows: bool  # whether the strategy needs BaseView.row_point

    def error_px(self, view: BaseView) -> float: ...

    def direction(self, view: BaseView) -> np.ndarray: ...

    def projection(self, view: BaseView) -> np.ndarray:
        """P (m, 2·n_cam): the change of the error the strategy inverts per change of B's stacked images
        (first order, traces fixed); the strategy inverts P J. The Jacobian refinement learns in P's rows."""
        ...


# The laws run at every frame of the approach and every look: compiled, on the view's arrays.


@kernel
def _trace_normals(b_uv: np.ndarray, closest: np.ndarray) -> np.ndarray:
    """``trace_normals`` from B's images and the closest trace points (n_cam, 2), px."""
    n = b_uv.shape[0]
    P = np.zeros((n, 2 * n))
    for c in range(n):
        e0, e1 = b_uv[c, 0] - closest[c, 0], b_uv[c, 1] - closest[c, 1]
        h = max(math.hypot(e0, e1), 1e-12)
        P[c, 2 * c], P[c, 2 * c + 1] = e0 / h, e1 / h
    return P


@kernel
def _row_projection(row_point: np.ndarray) -> np.ndarray:
    """``ServoHorizontal.projection``: per camera the u row where the trace spans B's row, else both rows."""
    n = row_point.shape[0]
    rows = 0
    for c in range(n):
        rows += 1 if math.isfinite(row_point[c, 0]) else 2
    P = np.zeros((rows, 2 * n))
    r = 0
    for c in range(n):
        P[r, 2 * c] = 1.0
        r += 1
        if not math.isfinite(row_point[c, 0]):
            P[r, 2 * c + 1] = 1.0
            r += 1
    return P


@kernel
def _row_offsets(b_uv: np.ndarray, closest: np.ndarray, row_point: np.ndarray) -> np.ndarray:
    """(2·n_cam,) B's images less the trace points ``ServoHorizontal`` measures from: on B's row where the trace
    spans it, else the closest, px."""
    n = b_uv.shape[0]
    e = np.empty(2 * n)
    for c in range(n):
        ref = row_point[c] if math.isfinite(row_point[c, 0]) else closest[c]
        e[2 * c], e[2 * c + 1] = b_uv[c, 0] - ref[0], b_uv[c, 1] - ref[1]
    return e


@kernel
def _row_error(b_uv: np.ndarray, closest: np.ndarray, row_point: np.ndarray) -> float:
    """``ServoHorizontal.error_px``: the largest per-camera |u_B − u_trace(v_B)|, or distance to the closest
    trace point where the trace does not span B's row, px."""
    worst = -math.inf
    for c in range(b_uv.shape[0]):
        if math.isfinite(row_point[c, 0]):
            err = abs(b_uv[c, 0] - row_point[c, 0])
        else:
            err = math.hypot(b_uv[c, 0] - closest[c, 0], b_uv[c, 1] - closest[c, 1])
        worst = max(worst, err)
    return worst


@kernel
def _inverse(P: np.ndarray, J: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Δθ = −(P J)⁺ P e (rad): the wheel turns that remove the projected error P e to first order."""
    return -lstsq(matmul(P, J), matvec(P, e))


@kernel
def _normal_inverse(b_uv: np.ndarray, closest: np.ndarray, J: np.ndarray) -> np.ndarray:
    """``_inverse`` on the trace normals (``_trace_normals``) of the stacked e = B − closest (2·n_cam,), px:
    ``ServoTrace.direction`` in one call."""
    n = b_uv.shape[0]
    e = np.empty(2 * n)
    for c in range(n):
        e[2 * c], e[2 * c + 1] = b_uv[c, 0] - closest[c, 0], b_uv[c, 1] - closest[c, 1]
    return _inverse(_trace_normals(b_uv, closest), J, e)


def trace_normals(view: BaseView) -> np.ndarray:
    """P (n_cam, 2·n_cam) of the trace normals: n_c the unit vector from the closest trace point to B, so
    n_c·(B − closest) = |δ_c|, the distance across the trace."""
    return _trace_normals(view.b_uv, view.closest)


class ServoTrace:
    """Drive δ (shortest distance from B to the tip's trace) to zero in both cameras (§4.1, Fig. 2).

    reduction "normal" (default): project J on the trace normals,
    δ̇_c = n_cᵀ J_c θ̇, and invert the resulting 2×2 matrix. reduction "pinv":
    Δθ = −J⁺ e with e the stacked vectors B − closest point (the 4×2
    pseudo-inverse). The pseudo-inverse also asks B's image not to slide
    *along* the trace, which costs nothing physically; near the goal, where
    forward motion moves B mostly along the nearly vertical traces, that
    compromise removes only ~30 % of δ per look-then-move step (measured),
    against ~100 % for the projection.
    """

    name = "servo-trace"
    uses_rows = False

    def __init__(self, reduction: str = "normal") -> None:
        self.reduction = reduction

    def error_px(self, view: BaseView) -> float:
        return max(map(abs, view.delta.tolist()))

    def projection(self, view: BaseView) -> np.ndarray:
        return trace_normals(view) if self.reduction == "normal" else np.eye(view.b_uv.size)

    def direction(self, view: BaseView) -> np.ndarray:
        if self.reduction == "normal":
            return _normal_inverse(view.b_uv, view.closest, view.J)
        return _inverse(self.projection(view), view.J, (view.b_uv - view.closest).ravel())


class ServoHorizontal:
    """Drive the horizontal image distance between B and the trace (at B's row) to zero (§4.1).

    Where the trace spans B's row, the error is u_B − u_trace(v_B) and only the
    u rows of J are inverted (2×2). Where it does not (B far away, above the
    trace), the error falls back to the vector to the nearest trace point so no
    spurious equilibrium exists off the trace.
    """

    name = "servo-horizontal"
    uses_rows = True

    def error_px(self, view: BaseView) -> float:
        return _row_error(view.b_uv, view.closest, view.row_point)

    def projection(self, view: BaseView) -> np.ndarray:
        return _row_projection(view.row_point)

    def direction(self, view: BaseView) -> np.ndarray:
        return _inverse(self.projection(view), view.J, _row_offsets(view.b_uv, view.closest, view.row_point))


class PureCSM(ServoTrace):
    """Pure CSM for the base (the paper's future work): servo-trace's law, but through a motion model the
    maneuver learns from the images (``ncsm.control.motion.EstimatedMotion``), never the nominal r and b."""

    name = "csm"


class CircularArc:
    """The experimental strategy (§4.2): the unique arc tangent to the heading that puts B on the arm plane
    at the reach B's height requires; Δθ are the wheel turns that drive that arc. Its stop criterion is
    camera-space (δ in both cameras), not the 3-D estimate."""

    name = "arc"
    uses_rows = False

    def error_px(self, view: BaseView) -> float:
        return max(map(abs, view.delta.tolist()))

    def projection(self, view: BaseView) -> np.ndarray:
        return trace_normals(view)  # its error is δ; its direction does not use J

    def direction(self, view: BaseView) -> np.ndarray:
        arc = arc_to_target(view.p_KB, view.reach)
        return wheel_rates(arc.length, arc.alpha, view.wheel_radius, view.track)


def make_strategy(name: str, reduction: str = "normal") -> BaseStrategy:
    """The strategy a ``[control] base`` name selects (``reduction`` applies to servo-trace)."""
    if name == "servo-trace":
        return ServoTrace(reduction)
    if name == "servo-horizontal":
        return ServoHorizontal()
    if name == "arc":
        return CircularArc()
    if name == "csm":
        return PureCSM(reduction)
    raise ValueError(f"unknown base strategy {name!r}")


def saturate(theta_dot: np.ndarray, r: float, b: float, speed: float, yaw_rate: float) -> np.ndarray:
    """Scale wheel rates (keeping their ratio, hence the path's curvature) so |v| ≤ speed, |ω| ≤ yaw_rate."""
    d1, d2 = theta_dot.tolist()  # plain floats: this runs at every frame of the approach
    v = 0.5 * r * (d1 + d2)
    w = -(r / b) * (d1 - d2)
    k = min(1.0, speed / max(abs(v), 1e-12), yaw_rate / max(abs(w), 1e-12))
    return np.array([d1 * k, d2 * k]) if math.isfinite(k) else np.zeros(2)
