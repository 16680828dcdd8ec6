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
from ncsm.kinematics import wheel_rates
from ncsm.smallmat import lstsq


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


def _stack_projection(blocks: list[np.ndarray]) -> np.ndarray:
    """Per-camera row blocks (k_c, 2) into one block-diagonal P (Σk_c, 2·n_cam)."""
    P = np.zeros((sum(len(b) for b in blocks), 2 * len(blocks)))
    row = 0
    for c, block in enumerate(blocks):
        P[row:row + len(block), 2 * c:2 * c + 2] = block
        row += len(block)
    return P


def trace_normals(view: BaseView) -> np.ndarray:
    """P (n_cam, 2·n_cam) of the trace normals: n_c the unit vector from the closest trace point to B, so
    n_c·(B − closest) = |δ_c|, the distance across the trace."""
    e = view.b_uv - view.closest
    h = np.maximum(np.hypot(e[:, 0], e[:, 1]), 1e-12)
    return _stack_projection([(e[c] / h[c])[None, :] for c in range(len(e))])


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
        return max(abs(d) for d in view.delta.tolist())

    def projection(self, view: BaseView) -> np.ndarray:
        return trace_normals(view) if self.reduction == "normal" else np.eye(view.b_uv.size)

    def direction(self, view: BaseView) -> np.ndarray:
        P = self.projection(view)
        return -lstsq(P @ view.J, P @ (view.b_uv - view.closest).ravel())


class ServoHorizontal:
    """Drive the horizontal image distance between B and the trace (at B's row) to zero (§4.1).

    Where the trace spans B's row, the error is u_B − u_trace(v_B) and only the
    u rows of J are inverted (2×2). Where it does not (B far away, above the
    trace), the error falls back to the vector to the nearest trace point so no
    spurious equilibrium exists off the trace.
    """

    name = "servo-horizontal"
    uses_rows = True

    def _reference(self, view: BaseView) -> np.ndarray:
        """(n_cam, 2) the trace point each camera's error is measured from: on B's row, else the closest."""
        spans = np.isfinite(view.row_point[:, :1])
        return np.where(spans, view.row_point, view.closest)

    def error_px(self, view: BaseView) -> float:
        e = view.b_uv - view.closest
        horizontal = np.isfinite(view.row_point[:, 0])
        return float(np.max(np.where(horizontal, np.abs(view.b_uv[:, 0] - view.row_point[:, 0]), np.hypot(e[:, 0], e[:, 1]))))

    def projection(self, view: BaseView) -> np.ndarray:
        u_row, both = np.array([[1.0, 0.0]]), np.eye(2)
        return _stack_projection([u_row if np.isfinite(p[0]) else both for p in view.row_point])

    def direction(self, view: BaseView) -> np.ndarray:
        P = self.projection(view)
        return -lstsq(P @ view.J, P @ (view.b_uv - self._reference(view)).ravel())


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
        return max(abs(d) for d in view.delta.tolist())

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
    v = 0.5 * r * (theta_dot[0] + theta_dot[1])
    w = -(r / b) * (theta_dot[0] - theta_dot[1])
    k = min(1.0, speed / max(abs(v), 1e-12), yaw_rate / max(abs(w), 1e-12))
    return theta_dot * k if math.isfinite(k) else np.zeros(2)
