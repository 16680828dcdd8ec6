"""Visual samples and encoders: what the controller measures.

A ``VisionSensor`` (truth side) takes frames at the times k / rate_hz
(snapped to the physics grid), has an ``Imager`` turn the true scene into
detected image points with the *true* cameras (``IdealImager``: exact
projection + Gaussian centroid noise + dropout; a rendering imager draws
frames and detects blobs), and holds each sample until
``t_taken + latency_s``. A sample carries the encoder readings (wheel angles,
θ3) taken at the same instant, so the estimator pairs each image with the
joint state that produced it (paper §3: X(t_i) with Θ(t_i)).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ncsm.geometry import world_to_cart_point
from ncsm.jit import kernel
from ncsm.kinematics import link_points
from ncsm.scenario import Arm, Camera, Target, Vision
from ncsm.sensors.camera import CameraArrays, CameraModel, camera_arrays, project_points


@dataclass(frozen=True)
class Encoders:
    """Joint encoder readings at time t (exact; quantisation is not modelled)."""

    t: float  # s
    wheel_angles: np.ndarray  # (2,) rad, left, right
    theta3: float  # rad


@dataclass(frozen=True)
class VisualSample:
    """One frame from every camera, delivered ``latency`` after it was taken.

    cues_uv: (n_cameras, n_cues, 2) px, NaN where a cue was not detected.
    target_uv: (n_cameras, 2) px, NaN where B was not detected.
    """

    t_taken: float
    t_delivered: float
    cues_uv: np.ndarray
    target_uv: np.ndarray
    encoders: Encoders


class Imager(Protocol):
    """What turns the true scene at one instant into detected image points (truth side)."""

    def measure(self, cues_K: np.ndarray, B_K: np.ndarray, normal_K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Detected cue images (n_cameras, n_cues, 2) and target images (n_cameras, 2), px; NaN where missed.

        cues_K (n_cues, 3) and B_K (3,) are the true cue centres and target in K, m; normal_K (3,) is the
        target surface's outward normal in K (the marker's orientation, for imagers that draw it).
        """
        ...


@kernel
def _corrupt(uv: np.ndarray, seen: np.ndarray, noise: np.ndarray, draw: np.ndarray, sigma: float,
             dropout: float) -> np.ndarray:
    """uv + σ·noise where seen and not dropped (draw < dropout), NaN elsewhere; shapes (J, n, 2), (J, n)."""
    out = np.empty_like(uv)
    for j in range(uv.shape[0]):
        for n in range(uv.shape[1]):
            keep = seen[j, n] and not draw[j, n] < dropout
            for i in range(2):
                out[j, n, i] = uv[j, n, i] + sigma * noise[j, n, i] if keep else np.nan
    return out


@kernel
def _image(cams: CameraArrays, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free pixel coordinates (J, n, 2) and detection mask (J, n) of points P (n, 3) in K."""
    J = cams.focal_px.shape[0]
    uv = np.empty((J, P.shape[0], 2))
    seen = np.empty((J, P.shape[0]), dtype=np.bool_)
    for j in range(J):
        uv[j], seen[j] = project_points(cams, j, P)
    return uv, seen


class IdealImager:
    """Exact pinhole projection of the true points + Gaussian centroid noise + dropout."""

    def __init__(self, cameras: tuple[Camera, ...], vision: Vision, rng: np.random.Generator) -> None:
        self._cams = camera_arrays([CameraModel.from_config(c) for c in cameras])
        self._noise = vision.noise_px
        self._dropout = vision.dropout
        self._rng = rng

    def image(self, p_K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free pixel coordinates (n_cameras, ..., 2) and detection mask of cart-frame points."""
        P = np.asarray(p_K, dtype=float)
        uv, seen = _image(self._cams, np.ascontiguousarray(P.reshape(-1, 3)))
        J = uv.shape[0]
        return uv.reshape(J, *P.shape[:-1], 2), seen.reshape(J, *P.shape[:-1])

    def measure(self, cues_K: np.ndarray, B_K: np.ndarray, normal_K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        P = np.empty((len(cues_K) + 1, 3))
        P[:-1], P[-1] = cues_K, B_K
        uv, seen = _image(self._cams, P)
        # Fixed draw order (cue noise, cue dropout, target noise, target dropout; whole arrays) keeps runs
        # reproducible.
        J, M = uv.shape[0], len(cues_K)
        rng = self._rng
        cues = _corrupt(uv[:, :M], seen[:, :M], rng.standard_normal((J, M, 2)), rng.random((J, M)), self._noise,
                        self._dropout)
        target = _corrupt(uv[:, M:], seen[:, M:], rng.standard_normal((J, 1, 2)), rng.random((J, 1)), self._noise,
                          self._dropout)
        return cues, target[:, 0]


class VisionSensor:
    """Frame timing, latency queue and encoder pairing around an ``Imager``. Owned by the simulation."""

    def __init__(self, imager: Imager, arm: Arm, vision: Vision, target: Target, dt: float) -> None:
        self._imager = imager
        self._pivot = np.array(arm.pivot, dtype=float)
        self._cues_L = np.array(arm.cues, dtype=float)
        self._target_W = target.B
        normal = np.array(target.normal, dtype=float)
        self._normal_W = normal / np.linalg.norm(normal)
        self._latency_steps = round(vision.latency_s / dt)
        self._dt = dt
        self._frame_period = 1.0 / vision.rate_hz
        self._frame = 0
        self._queue: deque[tuple[int, VisualSample]] = deque()

    def _next_capture_step(self) -> int:
        """The physics step of the next frame: the first step at or after k/rate_hz."""
        return math.ceil(self._frame * self._frame_period / self._dt - 1e-9)

    def capture_due(self, step: int) -> bool:
        """Whether a frame is taken at physics step ``step``."""
        return step == self._next_capture_step()

    def next_event_step(self) -> int:
        """The next physics step at which a frame is taken or a sample is delivered (the loop may jump there)."""
        delivery = self._queue[0][0] if self._queue else math.inf
        return int(min(self._next_capture_step(), delivery))

    def capture(self, step: int, pose: np.ndarray, wheel_angles: np.ndarray, theta3: float) -> None:
        """Take the frame of physics step ``step`` from the true state and queue it."""
        t = step * self._dt
        cues_K = link_points(float(theta3), self._pivot, self._cues_L)
        x, y, phi = pose
        B_K = world_to_cart_point(x, y, phi, self._target_W)
        normal_K = world_to_cart_point(0.0, 0.0, phi, self._normal_W)
        cues_uv, target_uv = self._imager.measure(cues_K, B_K, normal_K)
        enc = Encoders(t=t, wheel_angles=np.array(wheel_angles, dtype=float), theta3=float(theta3))
        sample = VisualSample(
            t_taken=t, t_delivered=t + self._latency_steps * self._dt, cues_uv=cues_uv, target_uv=target_uv, encoders=enc
        )
        self._queue.append((step + self._latency_steps, sample))
        self._frame += 1

    def deliver(self, step: int) -> list[VisualSample]:
        """Samples whose processing finishes at or before physics step ``step``, oldest first."""
        out = []
        while self._queue and self._queue[0][0] <= step:
            out.append(self._queue.popleft()[1])
        return out
