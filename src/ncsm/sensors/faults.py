"""Sensor faults (truth side): what a real robot's cameras and encoders do wrong, from ``[faults]``.

``SensorFaults`` sits between the true scene and the samples the controller receives (``VisionSensor``):

* a camera bump: at ``camera_bump_at_s`` one camera's true pose turns by ``camera_bump_deg`` about its
  own image x axis (the view tilts; its nominal pose, the controller's, stays as it was);
* outliers: each detected cue is, with probability ``outlier_rate``, reported at a spurious blob
  uniformly within ``outlier_radius_px`` of it;
* dropped frames: a two-state (Gilbert) chain drops a fraction ``frame_drop`` of the frames in bursts of
  mean length ``frame_drop_burst``; a dropped frame never arrives;
* an occlusion: B is missing from every camera for ``occlusion_s[0] ≤ t < occlusion_s[1]``;
* quantised encoders: every joint reads the nearest whole count of 2π / ``encoder_counts`` (the plant's
  own joint servos run on the true angles; a reading rounded to the nearest count agrees with them on
  average, as a servo on the same encoder would);
* latency jitter: each sample arrives ``U(0, latency_jitter_s)`` later than ``latency_s`` (on the dt
  grid), never before the sample taken before it.

Every draw comes from the run's seed (its own stream, ``fault_rng``), a fixed number per frame for each
fault that is on, so the same seed gives the same faults, and a scenario without faults draws nothing and
runs exactly as before.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Protocol

import numpy as np

from ncsm.plant.interface import encoder_reading, encoder_readings
from ncsm.scenario import Camera, Faults
from ncsm.sensors.camera import CameraModel


class Bumpable(Protocol):
    """An imager whose true cameras can be moved during a run."""

    def move_camera(self, j: int, camera: CameraModel) -> None: ...


def fault_rng(seed: int) -> np.random.Generator:
    """The faults' own generator from the run's seed (the third child of its seed sequence; the model
    errors and the vision noise use the first two, so they are the same with or without faults)."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2])


def bumped_camera(camera: Camera, angle_deg: float) -> CameraModel:
    """``camera`` turned by ``angle_deg`` about its own image x axis (positive: the view tilts up, the
    scene moves down the image by ≈ f·tan(angle))."""
    model = CameraModel.from_config(camera)
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    R_x = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])  # in the camera frame (x right, y down, z ahead)
    return replace(model, R_KC=model.R_KC @ R_x)


def encoder_resolution(counts: int) -> float:
    """rad per count of an encoder of ``counts`` per revolution; 0 (exact) when counts is 0."""
    return 2.0 * math.pi / counts if counts else 0.0


def read_encoder(angle: np.ndarray | float, counts: int) -> np.ndarray | float:
    """What an encoder of ``counts`` per revolution reads for the true angle(s) (rad): the nearest whole
    count (``ncsm.plant.interface.encoder_reading``); the angle itself when counts is 0."""
    if counts == 0:
        return angle
    q = encoder_resolution(counts)
    return encoder_readings(angle, q) if isinstance(angle, np.ndarray) else encoder_reading(float(angle), q)


class SensorFaults:
    """The faults of one run, with their state (the bump done, a burst of dropped frames in progress)."""

    def __init__(self, faults: Faults, cameras: tuple[Camera, ...], dt: float, rng: np.random.Generator) -> None:
        self.config = faults
        self._dt = dt
        self._rng = rng
        self._bump = (bumped_camera(cameras[faults.camera_bump_camera], faults.camera_bump_deg)
                      if faults.camera_bump_deg != 0.0 else None)
        self._dropping = False
        self._last_delivery = -1  # the physics step the previous sample arrives at
        burst = faults.frame_drop_burst
        # Gilbert chain: leave a burst with probability 1/burst; enter one so that the dropped fraction is f.
        self._p_leave = 1.0 / burst
        f = faults.frame_drop
        self._p_enter = min(1.0, f / (burst * (1.0 - f))) if f > 0.0 else 0.0

    def before_frame(self, t: float, imager: Bumpable) -> None:
        """Apply what happens to the cameras themselves by time t (the bump, once)."""
        if self._bump is not None and t >= self.config.camera_bump_at_s:
            imager.move_camera(self.config.camera_bump_camera, self._bump)
            self._bump = None

    def drops_frame(self) -> bool:
        """Whether this frame never arrives (one draw per frame when frame_drop is on)."""
        if self.config.frame_drop <= 0.0:
            return False
        u = float(self._rng.random())
        self._dropping = u >= self._p_leave if self._dropping else u < self._p_enter
        return self._dropping

    def corrupt(self, t: float, cues_uv: np.ndarray, target_uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The detections (n_cam, M, 2) and (n_cam, 2) px as reported: outlier blobs for cues, B occluded."""
        f = self.config
        if f.outlier_rate > 0.0:
            J, M = cues_uv.shape[:2]
            u = self._rng.random((J, M, 3))  # whether, how far (√ for uniform over the disc), which way
            hit = (u[..., 0] < f.outlier_rate) & np.isfinite(cues_uv[..., 0])
            r = f.outlier_radius_px * np.sqrt(u[..., 1])
            offset = np.stack([r * np.cos(2.0 * math.pi * u[..., 2]), r * np.sin(2.0 * math.pi * u[..., 2])], axis=-1)
            cues_uv = np.where(hit[..., None], cues_uv + offset, cues_uv)
        t0, t1 = f.occlusion_s
        if t0 <= t < t1:
            target_uv = np.full_like(target_uv, np.nan)
        return cues_uv, target_uv

    def delivery_step(self, step: int, latency_steps: int) -> int:
        """The physics step at which the sample taken at ``step`` arrives (jittered, in order)."""
        if self.config.latency_jitter_s > 0.0:
            latency_steps += round(float(self._rng.random()) * self.config.latency_jitter_s / self._dt)
        self._last_delivery = max(step + latency_steps, self._last_delivery)
        return self._last_delivery

    def read(self, angle: np.ndarray | float) -> np.ndarray | float:
        """An encoder's reading of a true joint angle (rad)."""
        return read_encoder(angle, self.config.encoder_counts)
