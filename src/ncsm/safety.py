"""Whether a run hurt the target: how far the true tip went into the target's surface (truth side only).

The surface is the plane through B with the target's outward normal n (the built-in plant's wall has no
other extent). The tip's depth behind it at a control tick is −n·(A − B) when positive; the run's
penetration is the largest over its ticks and its final state. A run that pushes the tip more than
``UNSAFE_DEPTH_MM`` into the surface ends ``unsafe`` whatever its controller said (the controller's own
verdict stays in the message). The built-in plant does not stop the tip at the surface: the depth is what
the commanded motion would have done to a rigid wall. A plant that tracks its own tip (MuJoCo:
``Plant.tip_depth_mm``, at every step with its true 3-D pose) gives the depth itself instead.
"""

from __future__ import annotations

import numpy as np

from ncsm.kinematics import tip_point
from ncsm.plant.terrain import Terrain, body_to_world
from ncsm.scenario import Scenario

UNSAFE = "unsafe"  # the record status of a run that pushed the tip into the surface
UNSAFE_DEPTH_MM = 1.0  # mm: deeper than this is unsafe
ABORTED = "aborted"  # a run the plant or the estimator ended: its own failure, not judged again


def penetration_mm(scenario: Scenario, pose: np.ndarray, theta3: np.ndarray, terrain: Terrain | None = None) -> float:
    """The deepest the true tip went behind the target's surface, mm (0 if it never did), for the true cart
    poses (n, 3) (x, y, φ in W; tilted on ``terrain``) and joint angles (n,) rad of a run."""
    if len(theta3) == 0:
        return 0.0
    arm = scenario.arm
    tips_K = tip_point(np.asarray(theta3, dtype=float), np.asarray(arm.pivot), arm.length)
    tips = body_to_world(terrain, pose, tips_K)
    with np.errstate(invalid="ignore", over="ignore"):  # a diverged plant's non-finite states say nothing
        depth = -(tips - scenario.target.B) @ scenario.target.frame[0]
    depth = depth[np.isfinite(depth)]
    return max(0.0, 1e3 * float(np.max(depth))) if len(depth) else 0.0


def judge(status: str, message: str, depth_mm: float) -> tuple[str, str]:
    """The run's status and message after the safety check: ``unsafe`` when the tip went deeper than
    ``UNSAFE_DEPTH_MM`` into the surface, else as the controller ended it. An ``aborted`` run (a diverged
    plant, a failed estimate: its states are not to be trusted) keeps its status and message."""
    if depth_mm <= UNSAFE_DEPTH_MM or status == ABORTED:
        return status, message
    said = f"{status}: {message}" if message else status
    return UNSAFE, f"the tip went {depth_mm:.2f} mm into the surface (> {UNSAFE_DEPTH_MM:g} mm); the controller said {said}"
