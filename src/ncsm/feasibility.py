"""Whether a scenario's platform can see its task at the start: a property of the draw, not of the method.

CSM needs, in every camera, the target B and the arm's cues (the samples it estimates C from, and the trace
the base must bring B onto). A drawn platform whose cameras miss either cannot engage whatever the method
does, so a run of it ends at t = 0 with the status ``INFEASIBLE`` and a message naming what is not in view.
This is a pure function of the TRUE scenario (cameras, arm, target, start pose): the controller never sees it.

What is checked, with the true geometry: B is within the arm's reach (its height differs from the pivot's by
less than the arm's length, so some θ3* in the joint range puts the tip at B's height, flat ground), and in
each true camera at the start pose, B is detected (in front of the lens and inside the image,
``ncsm.sensors.camera.project``) and so is every cue at every joint angle of the *terminal* trace: θ3* ±
``TERMINAL_WINDOW_DEG`` within the joint range, sampled every ``STEP_DEG``. That is the part of the trace B is
brought onto and the probe samples (``[control] probe_deg`` reaches 6° from θ3* by default); the rest of the
joint range is swept once at the start, and cues missed there only make fewer samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ncsm.geometry import world_to_cart
from ncsm.kinematics import arm_points
from ncsm.plant import make_terrain
from ncsm.scenario import Scenario
from ncsm.sensors.camera import CameraModel, project

INFEASIBLE = "infeasible"  # the record status of a draw that fails ``feasibility``
TERMINAL_WINDOW_DEG = 8.0  # the terminal trace: θ3* ± this (the default probe reaches 6° from θ3*; 2° to spare)
STEP_DEG = 0.5  # joint-angle spacing of the trace samples (the trace is smooth between them)


@dataclass(frozen=True)
class Feasibility:
    """What is not in view at the start (one line each; empty when the draw is feasible)."""

    problems: tuple[str, ...]

    @property
    def feasible(self) -> bool:
        return not self.problems

    @property
    def message(self) -> str:
        """One line for the record: empty when feasible."""
        return "" if self.feasible else "infeasible draw: " + "; ".join(self.problems)


def feasibility(scenario: Scenario) -> Feasibility:
    """Whether B is within the arm's reach and B and the cues' terminal trace are in every true camera's image
    at the start."""
    arm = scenario.arm
    B_W = scenario.target.B
    terrain = make_terrain(scenario)  # on uneven ground the cart starts tilted: B where its cameras see it
    B_K = (world_to_cart(scenario.start_pose, B_W) if terrain is None
           else terrain.to_body(scenario.start_pose, B_W, scenario.target.frame[0])[0])
    rise = (B_K[2] - arm.pivot[2]) / arm.length
    lo, hi = np.radians(arm.limits_deg)
    if not -1.0 <= rise <= 1.0 or not lo <= math.asin(rise) <= hi:
        return Feasibility(problems=(f"B at height {B_W[2]:.3f} m is out of the arm's reach (pivot at "
                                     f"{arm.pivot[2]:.3f} m, length {arm.length:.3f} m, joint range "
                                     f"[{arm.limits_deg[0]:g}°, {arm.limits_deg[1]:g}°])",))
    theta_star = math.asin(rise)
    window = math.radians(TERMINAL_WINDOW_DEG)
    a, b = max(lo, theta_star - window), min(hi, theta_star + window)
    theta = np.linspace(a, b, max(2, math.ceil(math.degrees(b - a) / STEP_DEG) + 1))
    cues_K = arm_points(theta, arm.pivot, np.asarray(arm.cues, dtype=float))  # (angles, cues, 3)
    problems = []
    for j, cam in enumerate(scenario.cameras):
        model = CameraModel.from_config(cam)
        name = f"camera[{j}] ({cam.name})"
        uv, seen = project(model, B_K)
        if not seen:
            where = "behind the camera" if not np.isfinite(uv).all() else f"at (u, v) = ({uv[0]:.0f}, {uv[1]:.0f}) px"
            problems.append(f"B not in {name}'s image at the start ({where})")
        _, cue_seen = project(model, cues_K)
        missed = ~cue_seen.all(axis=1)
        if missed.any():
            angles = np.degrees(theta[missed])
            problems.append(f"arm cues not in {name}'s image at θ3 from {angles.min():.1f}° to {angles.max():.1f}° "
                            f"(terminal trace θ3* = {math.degrees(theta_star):.1f}° ± {TERMINAL_WINDOW_DEG:g}°)")
    return Feasibility(problems=tuple(problems))
