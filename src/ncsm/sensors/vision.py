"""Visual samples and encoders: what the controller measures.

A ``VisionSensor`` (truth side) takes frames at the times k / rate_hz
(snapped to the physics grid), has an ``Imager`` turn the true scene into
detected image points with the *true* cameras (``IdealImager``: exact
projection + Gaussian centroid noise + dropout; a rendering imager draws
frames and detects blobs), and holds each sample until
``t_taken + latency_s``. ``[faults]`` (``ncsm.sensors.faults``) may bump a
camera, drop frames, add outlier blobs, hide B, quantise the encoders and
jitter the latency on the way. A sample carries the encoder readings (wheel angles,
θ3) taken at the same instant, so the estimator pairs each image with the
joint state that produced it (paper §3: X(t_i) with Θ(t_i)).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import NamedTuple, Protocol

import numpy as np

from ncsm.geometry import world_to_cart_point
from ncsm.jit import kernel
from ncsm.kinematics import link_points
from ncsm.scenario import Arm, Camera, Target, Vision
from ncsm.sensors.camera import CAM_F, CAM_P, CAM_R, CameraModel, camera_table, project_points
from ncsm.sensors.faults import SensorFaults

OCCLUSION_OVERLAP_PX = 1.0  # px: a cue's image disc hides B's marker when they overlap by more (both imagers)


class Encoders(NamedTuple):
    """Joint encoder readings at time t (exact unless ``[faults] encoder_counts``). Immutable (a named
    tuple: cheap to make, as one is made for every controller call)."""

    t: float  # s
    wheel_angles: np.ndarray  # (2,) rad, left, right
    theta3: float  # rad


class VisualSample(NamedTuple):
    """One frame from every camera, delivered ``latency`` after it was taken (immutable).

    cues_uv: (n_cameras, n_cues, 2) px, NaN where a cue was not detected.
    target_uv: (n_cameras, 2) px, NaN where B was not detected.
    sees_target: whether B was detected in every camera (``sees``).
    """

    t_taken: float
    t_delivered: float
    cues_uv: np.ndarray
    target_uv: np.ndarray
    encoders: Encoders
    sees_target: bool


def sees(target_uv: np.ndarray) -> bool:
    """Whether every coordinate of B's images is finite (a sum is NaN as soon as one coordinate is; summed as
    Python floats, which costs a quarter of NumPy's reduction on a few numbers)."""
    return math.isfinite(sum(target_uv.ravel().tolist()))


class Imager(Protocol):
    """What turns the true scene at one instant into detected image points (truth side)."""

    def measure(self, cues_K: np.ndarray, B_K: np.ndarray, normal_K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Detected cue images (n_cameras, n_cues, 2) and target images (n_cameras, 2), px; NaN where missed.

        cues_K (n_cues, 3) and B_K (3,) are the true cue centres and target in K, m; normal_K (3,) is the
        target surface's outward normal in K (the marker's orientation, for imagers that draw it).
        """
        ...

    def move_camera(self, j: int, camera: CameraModel) -> None:
        """Camera j's true pose changes from now on (a bump, ``ncsm.sensors.faults``)."""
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
def _image(cams: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free pixel coordinates (J, n, 2) and detection mask (J, n) of points P (n, 3) in K for the
    cameras of a ``camera_table``."""
    J = cams.shape[0]
    uv = np.empty((J, P.shape[0], 2))
    seen = np.empty((J, P.shape[0]), dtype=np.bool_)
    for j in range(J):
        uv[j], seen[j] = project_points(cams, j, P)
    return uv, seen


class NoiseBlocks:
    """Standard normal and uniform draws from a generator, drawn a block at a time and handed out in order
    (a generator call per frame would cost more than the frame). Deterministic for a seed: each block is
    refilled by one call when it runs out."""

    BLOCK = 4096

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._normal = rng.standard_normal(self.BLOCK)
        self._uniform = rng.random(self.BLOCK)
        self._i = self._j = 0

    def take(self, n_normal: int, n_uniform: int) -> tuple[np.ndarray, np.ndarray]:
        """The next n_normal standard normals and n_uniform uniforms on [0, 1) (views)."""
        if self._i + n_normal > len(self._normal):
            self._normal = self._rng.standard_normal(max(self.BLOCK, n_normal))
            self._i = 0
        if self._j + n_uniform > len(self._uniform):
            self._uniform = self._rng.random(max(self.BLOCK, n_uniform))
            self._j = 0
        z, u = self._normal[self._i:self._i + n_normal], self._uniform[self._j:self._j + n_uniform]
        self._i += n_normal
        self._j += n_uniform
        return z, u


class IdealImager:
    """Exact pinhole projection of the true points + Gaussian centroid noise + dropout; with ``arm_occludes``
    B is missing in a camera where a cue's image disc overlaps the marker's (``_hide_target``)."""

    def __init__(self, cameras: tuple[Camera, ...], vision: Vision, rng: np.random.Generator) -> None:
        self._cams = camera_table([CameraModel.from_config(c) for c in cameras])
        self._noise = vision.noise_px
        self._dropout = vision.dropout
        # Radii of the discs that may hide B (m); a zero cue radius leaves B always in view.
        self._radii = (vision.cue_radius if vision.arm_occludes else 0.0, vision.target_radius)
        self._draws = NoiseBlocks(rng)

    def move_camera(self, j: int, camera: CameraModel) -> None:
        """Camera j's true pose changes (a bump, ``ncsm.sensors.faults``): later frames are taken with it."""
        self._cams = self._cams.copy()
        self._cams[j] = camera_table([camera])[0]

    def image(self, p_K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free pixel coordinates (n_cameras, ..., 2) and detection mask of cart-frame points."""
        P = np.asarray(p_K, dtype=float)
        uv, seen = _image(self._cams, np.ascontiguousarray(P.reshape(-1, 3)))
        J = uv.shape[0]
        return uv.reshape(J, *P.shape[:-1], 2), seen.reshape(J, *P.shape[:-1])

    def measure(self, cues_K: np.ndarray, B_K: np.ndarray, normal_K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z, u = self._take(len(cues_K))
        return _measure(self._cams, cues_K, B_K, z, u, self._noise, self._dropout, *self._radii)

    def measure_pose(self, pose: np.ndarray, theta3: float, pivot: np.ndarray, cues_L: np.ndarray,
                     B_W: np.ndarray, normal_W: np.ndarray, scene: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``measure`` of the scene at a planar pose (``_scene``'s arguments, its rows filled into ``scene``):
        both in one kernel call (``VisionSensor`` on flat ground, at every frame)."""
        z, u = self._take(len(cues_L))
        return _measure_pose(pose, theta3, pivot, cues_L, B_W, normal_W, scene, self._cams, z, u, self._noise,
                             self._dropout, *self._radii)

    def _take(self, n_cues: int) -> tuple[np.ndarray, np.ndarray]:
        """A frame's draws: the noise, then the dropout draws, per camera and point (the cues, then B)."""
        J = self._cams.shape[0]
        return self._draws.take(2 * J * (n_cues + 1), J * (n_cues + 1))


@kernel
def _hide_target(cams: np.ndarray, P: np.ndarray, uv: np.ndarray, seen: np.ndarray, cue_radius: float,
                 target_radius: float) -> None:
    """Mark B (the last of the points P (M + 1, 3) in K, images uv (J, M + 1, 2)) unseen in every camera where
    a cue nearer the camera has an image disc overlapping B's by more than ``OCCLUSION_OVERLAP_PX``: the
    discs' radii are f·radius/depth (a sphere's outline, and the marker's as if seen face on: its largest)."""
    M = P.shape[0] - 1
    for j in range(cams.shape[0]):
        cam = cams[j]
        R, p, f = cam[CAM_R:CAM_R + 9].reshape(3, 3), cam[CAM_P:CAM_P + 3], cam[CAM_F]
        depth = np.empty(M + 1)
        for n in range(M + 1):
            depth[n] = R[0, 2] * (P[n, 0] - p[0]) + R[1, 2] * (P[n, 1] - p[1]) + R[2, 2] * (P[n, 2] - p[2])
        for m in range(M):
            if not (seen[j, M] and 0.0 < depth[m] < depth[M]):
                continue
            reach = f * (cue_radius / depth[m] + target_radius / depth[M]) - OCCLUSION_OVERLAP_PX
            if math.hypot(uv[j, m, 0] - uv[j, M, 0], uv[j, m, 1] - uv[j, M, 1]) < reach:
                seen[j, M] = False


@kernel
def _measure(cams: np.ndarray, cues_K: np.ndarray, B_K: np.ndarray, z: np.ndarray, u: np.ndarray, sigma: float,
             dropout: float, cue_radius: float, target_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """``IdealImager.measure`` with its draws given (z: 2 standard normals, u: 1 uniform per camera and
    point, the cues' and then B's): the cues' images (J, M, 2) and B's (J, 2), σ·z added, NaN where not
    seen (outside the image, or behind a cue: ``_hide_target``) or dropped (two contiguous arrays: the gate
    and the estimator read them at every frame)."""
    J, M = cams.shape[0], cues_K.shape[0]
    P = np.empty((M + 1, 3))
    P[:M], P[M] = cues_K, B_K
    uv, seen = _image(cams, P)
    if cue_radius > 0.0:
        _hide_target(cams, P, uv, seen, cue_radius, target_radius)
    out = _corrupt(uv, seen, z.reshape(J, M + 1, 2), u.reshape(J, M + 1), sigma, dropout)
    return out[:, :M].copy(), out[:, M].copy()


@kernel
def _scene(pose: np.ndarray, theta3: float, pivot: np.ndarray, cues_L: np.ndarray, B_W: np.ndarray,
           normal_W: np.ndarray, out: np.ndarray) -> None:
    """What the cameras see, in K, into the rows of ``out`` (M + 2, 3): the cue centres, B and the surface
    normal (m; in place: this runs at every frame)."""
    M = cues_L.shape[0]
    out[:M] = link_points(theta3, pivot, cues_L)
    out[M] = world_to_cart_point(pose[0], pose[1], pose[2], B_W)
    out[M + 1] = world_to_cart_point(0.0, 0.0, pose[2], normal_W)


@kernel
def _measure_pose(pose: np.ndarray, theta3: float, pivot: np.ndarray, cues_L: np.ndarray, B_W: np.ndarray,
                  normal_W: np.ndarray, scene: np.ndarray, cams: np.ndarray, z: np.ndarray, u: np.ndarray,
                  sigma: float, dropout: float, cue_radius: float, target_radius: float,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``_scene`` into ``scene``, then ``_measure`` of it: ``IdealImager.measure_pose``."""
    _scene(pose, theta3, pivot, cues_L, B_W, normal_W, scene)
    M = cues_L.shape[0]
    return _measure(cams, scene[:M], scene[M], z, u, sigma, dropout, cue_radius, target_radius)


BodyFrame = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""A world point and direction (3,) in K now, by the plant's true 3-D pose (``Plant.to_body``)."""


class VisionSensor:
    """Frame timing, latency queue and encoder pairing around an ``Imager``. Owned by the simulation."""

    def __init__(self, imager: Imager, arm: Arm, vision: Vision, target: Target, dt: float,
                 faults: SensorFaults | None = None, body: BodyFrame | None = None) -> None:
        self._imager = imager
        self._faults = faults
        self._body = body  # where K pitches and rolls (uneven ground, MuJoCo), the cameras and arm do with it
        self._pivot = np.array(arm.pivot, dtype=float)
        self._cues_L = np.array(arm.cues, dtype=float)
        self._target_W = target.B
        normal = np.array(target.normal, dtype=float)
        self._normal_W = normal / np.linalg.norm(normal)
        self._latency_steps = round(vision.latency_s / dt)
        self._dt = dt
        self._frame_period = 1.0 / vision.rate_hz
        self._frame = 0
        self.next_capture_step = 0  # the physics step of the next frame: the first step at or after k/rate_hz
        self._queue: deque[tuple[int, VisualSample]] = deque()
        # The scene of the frame being taken (``_scene`` fills it): its rows as the imager reads them.
        self._scene = np.empty((len(self._cues_L) + 2, 3))
        self._scene_rows = (self._scene[:-2], self._scene[-2], self._scene[-1])
        # The ideal imager on flat ground makes the scene and its images in one kernel call.
        self._in_one_call = body is None and isinstance(imager, IdealImager)

    @property
    def next_event_step(self) -> int:
        """The next physics step at which a frame is taken or a sample is delivered (the loop may jump there)."""
        return min(self.next_capture_step, self._queue[0][0]) if self._queue else self.next_capture_step

    def capture(self, step: int, pose: np.ndarray, wheel_angles: np.ndarray, theta3: float) -> None:
        """Take the frame of physics step ``step`` from the true state (the planar pose (3,); on uneven ground
        the cart's tilt follows from it) and queue it. The sample keeps ``wheel_angles`` (the encoders' true
        wheel angles, rad) as given: the caller must not alter that array afterwards."""
        dt = self._dt
        t = step * dt
        self._frame += 1
        self.next_capture_step = math.ceil(self._frame * self._frame_period / dt - 1e-9)
        faults = self._faults
        if faults is not None:
            faults.before_frame(t, self._imager)
            if faults.drops_frame():
                return
        theta3 = float(theta3)
        scene = self._scene
        if self._in_one_call:
            cues_uv, target_uv = self._imager.measure_pose(pose, theta3, self._pivot, self._cues_L, self._target_W,
                                                           self._normal_W, scene)
        else:
            _scene(pose, theta3, self._pivot, self._cues_L, self._target_W, self._normal_W, scene)
            if self._body is not None:
                scene[-2], scene[-1] = self._body(self._target_W, self._normal_W)
            cues_uv, target_uv = self._imager.measure(*self._scene_rows)
        wheels = wheel_angles  # kept as given (the loop's fresh observation: no one alters it)
        arrives = step + self._latency_steps
        if faults is not None:
            cues_uv, target_uv = faults.corrupt(t, cues_uv, target_uv)
            wheels, theta3 = faults.read(wheels), faults.read(theta3)
            arrives = faults.delivery_step(step, self._latency_steps)
        # Positional: a frame is made 30 times a simulated second (t_taken, t_delivered, cues, B, encoders, sees).
        sample = VisualSample(t, t + (arrives - step) * dt, cues_uv, target_uv, Encoders(t, wheels, float(theta3)),
                              sees(target_uv))
        self._queue.append((arrives, sample))

    def deliver(self, step: int) -> list[VisualSample]:
        """Samples whose processing finishes at or before physics step ``step``, oldest first."""
        out = []
        while self._queue and self._queue[0][0] <= step:
            out.append(self._queue.popleft()[1])
        return out
