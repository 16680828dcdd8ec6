"""What an agent sees and does, as arrays: the observation vector, the goals' distance, the action scale.

Pure functions of measurements (``VisualSample``, ``Encoders``) and of the scenario's configuration;
nothing here reads the plant. The layout of the ``observation`` vector, for J cameras and M cues
(N = M + 1 image points per camera: the cues in the scenario's order, then B):

- ``[0, 2JN)``: the latest sample's points, (x, y) of point n in camera j at 2(jN + n), normalised by
  the image size, x = 2(u + ½)/W − 1, y = 2(v + ½)/H − 1, so the image spans [−1, 1] (u, v in pixel-centre
  coordinates, DESIGN.md §2); 0 where the point was not detected;
- ``[2JN, 3JN)``: the visibility mask, 1 where detected, 0 where not (or before the first sample);
- ``3JN``: θ3 (rad), from the arm's encoder;
- ``3JN + 1``, ``3JN + 2``: the wheel rates θ̇1, θ̇2 (rad/s, left, right), the encoders' differences over
  the last control tick (0 at the start);
- ``3JN + 3``: the age (s) of the latest sample, t − t_taken; before the first one, t.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.control.interface import Command
from ncsm.scenario import Scenario
from ncsm.sensors.vision import VisualSample

Array = NDArray[np.float64]


class ObservationLayout:
    """Where each measurement sits in the ``observation`` vector of J cameras and M cues (module docstring)."""

    def __init__(self, n_cameras: int, n_cues: int) -> None:
        self.n_cameras, self.n_cues = n_cameras, n_cues
        self.n_points = n_cues + 1  # image points per camera: the cues, then B
        n = n_cameras * self.n_points
        self.points = slice(0, 2 * n)
        self.mask = slice(2 * n, 3 * n)
        self.theta3 = 3 * n
        self.wheel_rates = slice(3 * n + 1, 3 * n + 3)
        self.age = 3 * n + 3
        self.size = 3 * n + 4

    def bounds(self) -> tuple[Array, Array]:
        """(low, high) of each entry: the mask in [0, 1], the age non-negative, the rest unbounded."""
        low, high = np.full(self.size, -np.inf), np.full(self.size, np.inf)
        low[self.mask], high[self.mask] = 0.0, 1.0
        low[self.age] = 0.0
        return low, high


def sample_points(layout: ObservationLayout, resolutions: ArrayLike, sample: VisualSample) -> Array:
    """The points and the mask of one sample, the ``observation`` vector's first 3JN entries: each point's
    normalised image coordinates (0 where not detected), then 1 where detected; resolutions (J, 2) are the
    images' (W, H) in px."""
    uv = np.concatenate([sample.cues_uv, sample.target_uv[:, None, :]], axis=1)  # (J, N, 2) px, NaN if missed
    seen = np.all(np.isfinite(uv), axis=-1)
    wh = np.asarray(resolutions, dtype=float)[:, None, :]
    xy = np.where(seen[..., None], 2.0 * (uv + 0.5) / wh - 1.0, 0.0)
    return np.concatenate([xy.ravel(), seen.ravel().astype(float)])


def observation_vector(layout: ObservationLayout, points: Array | None, t: float, t_taken: float, theta3: float,
                       wheel_rates: ArrayLike) -> Array:
    """The ``observation`` vector (layout.size,) at time t (s): the latest sample's ``sample_points`` (None
    before the first sample) and the time it was taken (s), the arm's encoder (rad), the wheel rates (2,) rad/s."""
    out = np.zeros(layout.size)
    if points is not None:
        out[:layout.theta3] = points
    out[layout.theta3] = theta3
    out[layout.wheel_rates] = wheel_rates
    out[layout.age] = t - t_taken if points is not None else t
    return out


def camera_space_distance(achieved_goal: ArrayLike, desired_goal: ArrayLike) -> Array:
    """The largest over the cameras of |achieved_j − desired_j| (px), for goals (..., 2J) of J image points."""
    a, d = np.asarray(achieved_goal, dtype=float), np.asarray(desired_goal, dtype=float)
    diff = (a - d).reshape(*np.broadcast_shapes(a.shape, d.shape)[:-1], -1, 2)
    return np.sqrt(np.square(diff).sum(axis=-1)).max(axis=-1)


@dataclass(frozen=True)
class ActionScale:
    """What an action of 1 means: the drives' no-load rates (rad/s), the fastest set points they can follow.

    A DC drive at its voltage limit V runs at most at V / (Km·N) (back EMF balances the supply), N its gear.
    """

    wheel_rate: float  # rad/s, each wheel
    arm_rate: float  # rad/s, θ̇3

    @classmethod
    def of(cls, scenario: Scenario) -> ActionScale:
        m = scenario.motors
        return cls(wheel_rate=m.voltage_limit / (m.torque_constant * m.gear_ratio),
                   arm_rate=m.voltage_limit / (m.torque_constant * scenario.arm.gear_ratio))

    def rates(self, action: Array) -> tuple[tuple[float, float], float]:
        """Wheel-rate set points (left, right) and the arm's reference rate, rad/s, of an action in [−1, 1]³."""
        return (float(action[0]) * self.wheel_rate, float(action[1]) * self.wheel_rate), float(action[2]) * self.arm_rate

    def action(self, cmd: Command) -> NDArray[np.float32]:
        """The action (3,) float32 that stands for a controller's command: its wheel rates and its arm
        reference's rate over the scale, clipped to [−1, 1]. (The command's arm reference itself, a point of
        a plan, is not in it: an action's reference is the integral of its rates, ``ramp_reference``.)"""
        a = np.array([cmd.wheel_rates[0] / self.wheel_rate, cmd.wheel_rates[1] / self.wheel_rate,
                      cmd.theta3_rate_ref / self.arm_rate])
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def clip_action(action: ArrayLike) -> tuple[Array, int]:
    """An action (3,) as float64 inside [−1, 1]³, and how many of its components were outside (a NaN counts
    and becomes 0). Raises ValueError if it does not have 3 components."""
    a = np.asarray(action, dtype=float).reshape(-1)
    if a.shape != (3,):
        raise ValueError(f"action: expected 3 components (left wheel, right wheel, arm), got shape {np.shape(action)}")
    out, outside = np.zeros(3), 0
    for i, x in enumerate(a.tolist()):
        if abs(x) <= 1.0:
            out[i] = x
        else:  # beyond ±1, or NaN (which stays 0)
            outside += 1
            out[i] = 1.0 if x > 1.0 else -1.0 if x < -1.0 else 0.0
    return out, outside


def ramp_reference(ref: tuple[float, float, float], t: float, limits: tuple[float, float]) -> float:
    """θ3_r at t (rad) of a reference (θ3_r, θ̇3_r, t_ref) ramped along its rate since t_ref, kept within the
    joint limits (so that a rate pushing into a stop does not wind the reference up beyond it)."""
    q, v, t_ref = ref
    lo, hi = limits
    return min(max(q + v * (t - t_ref), lo), hi)
