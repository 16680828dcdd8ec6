"""Belief: the nominal model the controller is allowed to know.

``make_belief`` applies the scenario's ``[model]`` errors to the true values
and returns a ``Belief`` built from fresh arrays and numbers only: no object of
the truth (scenario tables, true camera models, the plant) is reachable from
it. The target's position is not part of the belief at all; the controller
learns where B is only from images.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ncsm.geometry import small_rotation
from ncsm.kinematics import arm_points, tip_point
from ncsm.scenario import Control, Scenario
from ncsm.sensors.camera import CameraModel


@dataclass(frozen=True)
class NominalArm:
    """Nominal arm geometry f(Θ): pivot and points in K and the link frame."""

    pivot: np.ndarray  # (3,) m, in K
    length: float  # m
    limits: tuple[float, float]  # rad
    cues_L: np.ndarray  # (M, 3) m, link frame
    _pivot_xz: tuple[float, float] = field(init=False, repr=False, compare=False)  # the pivot's x, z as floats

    def __post_init__(self) -> None:
        # Plain floats for ``theta3_for_height`` and ``reach``, which run at every frame.
        object.__setattr__(self, "_pivot_xz", (float(self.pivot[0]), float(self.pivot[2])))

    def tip(self, theta3: np.ndarray | float) -> np.ndarray:
        """Nominal tip position(s) in K (..., 3)."""
        return tip_point(theta3, self.pivot, self.length)

    def cues(self, theta3: np.ndarray | float) -> np.ndarray:
        """Nominal cue positions in K (..., M, 3)."""
        return arm_points(theta3, self.pivot, self.cues_L)

    def theta3_for_height(self, z: float) -> float:
        """Nominal θ3 (rad) whose tip is at height z (m) in K, clipped to the joint limits (inverse kinematics)."""
        s = (z - self._pivot_xz[1]) / self.length
        lo, hi = self.limits
        return min(max(math.asin(min(max(s, -1.0), 1.0)), lo), hi)

    def reach(self, z: float) -> float:
        """x (m, in K) of the nominal tip when it is at height z (m): the arm plane's reach there (the x of
        ``tip``, pivot + length·cos θ3, in closed form: the strategies ask at every frame)."""
        return self._pivot_xz[0] + math.cos(self.theta3_for_height(z)) * self.length


@dataclass(frozen=True)
class Belief:
    """Everything a controller may use besides measurements."""

    wheel_radius: float  # m, nominal r
    track: float  # m, nominal b
    arm: NominalArm
    cameras: tuple[CameraModel, ...]  # nominal pinhole models (pose, f, principal point)
    camera_names: tuple[str, ...]
    vision_rate_hz: float
    control: Control
    dt_control: float  # s
    time_limit_s: float  # the mission's time limit ([run] duration_s): the robot knows its deadline


def make_belief(scenario: Scenario, rng: np.random.Generator) -> Belief:
    """The nominal model: truth perturbed by ``scenario.model`` with draws from ``rng``.

    Draw order (part of the reproducibility contract): focal sign, then per
    camera the position offset (3) and the rotation angles (3).
    """
    m = scenario.model
    arm = scenario.arm
    nominal_arm = NominalArm(
        pivot=np.array(arm.pivot, dtype=float) + np.array(m.pivot_error, dtype=float),
        length=float(arm.length) * (1.0 + m.arm_length_error),
        limits=(math.radians(arm.limits_deg[0]), math.radians(arm.limits_deg[1])),
        cues_L=np.array(arm.cues, dtype=float) * np.array([1.0 + m.arm_length_error, 1.0, 1.0]),
    )
    focal_scale = 1.0 + m.focal_error * (1.0 if rng.random() < 0.5 else -1.0)
    cams = []
    for cam in scenario.cameras:
        true = CameraModel.from_config(cam)
        dp = rng.uniform(-m.camera_position_error, m.camera_position_error, size=3)
        angles = np.radians(rng.uniform(-m.camera_rotation_error_deg, m.camera_rotation_error_deg, size=3))
        cams.append(
            CameraModel(
                R_KC=small_rotation(angles) @ true.R_KC,
                p_KO=true.p_KO + dp,
                focal_px=true.focal_px * focal_scale,
                principal_px=true.principal_px.copy(),
                resolution=(int(true.resolution[0]), int(true.resolution[1])),
                distortion=(0.0, 0.0),  # the nominal model knows no distortion
            )
        )
    return Belief(
        wheel_radius=scenario.platform.wheel_radius * (1.0 + m.wheel_radius_error),
        track=scenario.platform.track * (1.0 + m.track_error),
        arm=nominal_arm,
        cameras=tuple(cams),
        camera_names=tuple(c.name for c in scenario.cameras),
        vision_rate_hz=scenario.vision.rate_hz,
        control=scenario.control,
        dt_control=1.0 / scenario.control.rate_hz,
        time_limit_s=scenario.run.duration_s,
    )
