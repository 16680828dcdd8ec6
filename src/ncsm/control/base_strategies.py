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
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ncsm.control.base_geometry import arc_to_target
from ncsm.kinematics import wheel_rates


@dataclass(frozen=True)
class TracePoint:
    """The trace point associated with B's image in one camera.

    closest: the trace point nearest to B's image (px); delta: signed shortest
    distance (px, Fig. 2's δ); theta3: joint angle of that point (rad);
    row_point: the trace point on B's image row, or None when the trace does not
    span that row.
    """

    closest: np.ndarray
    delta: float
    theta3: float
    row_point: np.ndarray | None


@dataclass(frozen=True)
class BaseView:
    """What a base strategy may use at one instant (all belief, no truth)."""

    b_uv: np.ndarray  # (n_cam, 2) B's image, px
    traces: tuple[TracePoint, ...]  # per camera
    J: np.ndarray  # (2·n_cam, 2) px per rad of wheel angle
    p_KB: np.ndarray  # (3,) B's estimated position in K, m
    reach: float  # m: x of the tip in K when the arm passes through B's estimated height
    wheel_radius: float
    track: float


class BaseStrategy(Protocol):
    name: str
    uses_rows: bool  # whether the strategy needs TracePoint.row_point

    def error_px(self, view: BaseView) -> float: ...

    def direction(self, view: BaseView) -> np.ndarray: ...


def _trace_errors(view: BaseView) -> np.ndarray:
    """(2·n_cam,) image vectors from the closest trace points to B."""
    return np.concatenate([view.b_uv[c] - tp.closest for c, tp in enumerate(view.traces)])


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
        return max(abs(tp.delta) for tp in view.traces)

    def direction(self, view: BaseView) -> np.ndarray:
        e = _trace_errors(view)
        if self.reduction == "normal":
            rows, deltas = [], []
            for c, tp in enumerate(view.traces):
                d = view.b_uv[c] - tp.closest
                n = d / max(np.linalg.norm(d), 1e-12)
                rows.append(n @ view.J[2 * c : 2 * c + 2])
                deltas.append(n @ d)
            return -np.linalg.lstsq(np.array(rows), np.array(deltas), rcond=None)[0]
        return -np.linalg.pinv(view.J) @ e


class ServoHorizontal:
    """Drive the horizontal image distance between B and the trace (at B's row) to zero (§4.1).

    Where the trace spans B's row, the error is u_B − u_trace(v_B) and only the
    u rows of J are inverted (2×2). Where it does not (B far away, above the
    trace), the error falls back to the vector to the nearest trace point so no
    spurious equilibrium exists off the trace.
    """

    name = "servo-horizontal"
    uses_rows = True

    def _errors(self, view: BaseView) -> list[tuple[int, np.ndarray, bool]]:
        out = []
        for c, tp in enumerate(view.traces):
            if tp.row_point is not None:
                out.append((c, np.array([view.b_uv[c, 0] - tp.row_point[0], 0.0]), True))
            else:
                out.append((c, view.b_uv[c] - tp.closest, False))
        return out

    def error_px(self, view: BaseView) -> float:
        return max(float(np.linalg.norm(e)) for _, e, _ in self._errors(view))

    def direction(self, view: BaseView) -> np.ndarray:
        rows, rhs = [], []
        for c, e, horizontal in self._errors(view):
            Jc = view.J[2 * c : 2 * c + 2]
            if horizontal:
                rows.append(Jc[0])
                rhs.append(e[0])
            else:
                rows += [Jc[0], Jc[1]]
                rhs += [e[0], e[1]]
        return -np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]


class CircularArc:
    """The experimental strategy (§4.2): the unique arc tangent to the heading that puts B on the arm plane
    at the reach B's height requires; Δθ are the wheel turns that drive that arc. Its stop criterion is
    camera-space (δ in both cameras), not the 3-D estimate."""

    name = "arc"
    uses_rows = False

    def error_px(self, view: BaseView) -> float:
        return max(abs(tp.delta) for tp in view.traces)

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
    raise ValueError(f"unknown base strategy {name!r}")


def saturate(theta_dot: np.ndarray, r: float, b: float, speed: float, yaw_rate: float) -> np.ndarray:
    """Scale wheel rates (keeping their ratio, hence the path's curvature) so |v| ≤ speed, |ω| ≤ yaw_rate."""
    v = 0.5 * r * (theta_dot[0] + theta_dot[1])
    w = -(r / b) * (theta_dot[0] - theta_dot[1])
    k = min(1.0, speed / max(abs(v), 1e-12), yaw_rate / max(abs(w), 1e-12))
    return theta_dot * k if math.isfinite(k) else np.zeros(2)
