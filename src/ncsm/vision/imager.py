"""The rendering imager: true scene → 8-bit frames (built-in renderer) → OpenCV detector → image points.

``RenderedImager`` implements ``ncsm.sensors.vision.Imager`` on the truth side
(``[vision] mode = "rendered"``): for every true camera it renders the frame of
the true cue centres and target from the true geometry, then detects the
features in it. ``noise_px`` plays no part: the centroid noise comes from the
pixel noise. ``dropout`` leaves a feature out of the frame (as if occluded), so
the detector has to find it missing.

The detector's gates never come from the truth: each camera keeps a track of
its own past detections (``Tracking``: constant velocity per frame). A cue not
seen in a frame coasts with the mean motion of the cues that were (the arm moves
them together) and its gate widens; the cues are searched afresh by their chain
geometry when none has been seen for more than ``max_coast`` frames, the target
by its appearance alone likewise. The first frame is therefore always
geometric: in the default rig the arm starts raised, where the cues' image is a
clean chain.

``frame_source``: frames from elsewhere instead of the built-in renderer, e.g.
``MujocoPlant.render_grey`` (camera index → (H, W) uint8): the same detector and
tracking then run on MuJoCo's offscreen frames; ``dropout`` does not apply there.

``scene``: a realistic scene (``ncsm.vision.scene``) behind the features. The
built-in renderer draws its background, lights the marker as the wall at B and
applies the exposure drift and vignetting; frames from ``frame_source`` (which
draws the scene itself) get the same exposure, vignetting and ``pixel_noise``.
Frame k is taken at t = k / ``rate_hz`` (the exposure's clock).

Perspective: with ``correct_perspective`` each cue's centroid is moved to the
projected centre of its sphere (``correct_sphere_offsets``), the silhouette
half-angle taken from the blob's own measured radius — no depth from the truth.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ncsm.scenario import Camera, Vision
from ncsm.sensors.camera import CameraModel
from ncsm.vision.detect import (
    DEFAULT_CONFIG,
    Detection,
    DetectorConfig,
    correct_sphere_offsets,
    detect,
    sphere_half_angle_from_size,
)
from ncsm.vision.render import Exposure, NoiseField, VisionError, expose, render_frame
from ncsm.vision.scene import CUE_LEVEL, Scene, SceneRenderer


@dataclass(frozen=True)
class Frame:
    """One camera's rendered frame and what the detector found in it."""

    image: NDArray[np.uint8]  # (H, W) grey levels
    detection: Detection
    cues_uv: np.ndarray  # (M, 2) px, what ``measure`` reported (perspective-corrected if enabled), NaN where missed


@dataclass(frozen=True)
class Tracking:
    """How ``RenderedImager`` gates the detector with its own past detections (px, frames)."""

    gate_px: float = 10.0  # gate of a cue seen in the previous frame (under half the closest cue spacing)
    gate_growth_px: float = 4.0  # added per frame a cue has gone unseen
    max_gate_px: float = 40.0  # largest cue gate
    max_coast: int = 5  # frames without a sighting after which a feature is searched afresh


@dataclass(frozen=True)
class _Track:
    """One camera's memory of its past detections: the cues then the target (rows), NaN where never seen."""

    uv: np.ndarray  # (M + 1, 2) px: the last detection, or where an unseen feature has coasted to
    velocity: np.ndarray  # (M + 1, 2) px per frame
    age: np.ndarray  # (M + 1,) frames since last detected (0: in the latest frame)
    radius: np.ndarray | None = None  # (M,) px, each cue's image radius when last seen (NaN: not seen; None: none)


class RenderedImager:
    """Rendered frames + detection for every true camera; see the module docstring."""

    def __init__(
        self,
        cameras: tuple[Camera, ...],
        vision: Vision,
        rng: np.random.Generator,
        config: DetectorConfig = DEFAULT_CONFIG,
        tracking: Tracking = Tracking(),
        correct_perspective: bool = True,
        frame_source: Callable[[int], np.ndarray] | None = None,
        scene: Scene | None = None,
    ) -> None:
        self._cams = tuple(CameraModel.from_config(c) for c in cameras)
        self._vision = vision
        self._rng = rng
        self._config = config
        self._correct = correct_perspective
        self._tracking = tracking
        self._source = frame_source
        self._tracks: list[_Track | None] = [None] * len(self._cams)
        self._last: tuple[Frame, ...] = ()
        self._views = None if scene is None else tuple(SceneRenderer(cam, scene) for cam in self._cams)
        self._exposure = Exposure() if scene is None else Exposure(cue=CUE_LEVEL, ring=scene.ring_level, dot=scene.dot_level)
        self._count = 0  # frames taken
        self._noise: list[NoiseField | None] = [None] * len(self._cams)  # each camera's, drawn at its first frame

    def move_camera(self, j: int, camera: CameraModel) -> None:
        """Camera j's true pose changes (a bump, ``ncsm.sensors.faults``): later frames are drawn from it."""
        self._cams = (*self._cams[:j], camera, *self._cams[j + 1:])

    @property
    def last_frames(self) -> tuple[Frame, ...]:
        """The frames of the latest ``measure`` call, one per camera (empty before the first)."""
        return self._last

    def measure(self, cues_K: np.ndarray, B_K: np.ndarray, normal_K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Detected cue images (n_cameras, M, 2) and target images (n_cameras, 2), px; NaN where missed.

        cues_K (M, 3) and B_K (3,) are the true cue centres and target in K (m);
        normal_K (3,) is the wall's normal at B in K (the marker's orientation).
        """
        cues_K = np.asarray(cues_K, dtype=float)
        if cues_K.ndim != 2 or cues_K.shape[1] != 3:
            raise VisionError(f"cues_K must have shape (M, 3), got {cues_K.shape}")
        M = len(cues_K)
        v = self._vision
        # Fixed draw order per frame: the dropout draws for every camera, then each camera's noise (its field at its
        # first frame, then the field's offset).
        dropped = self._rng.random(size=(len(self._cams), M + 1)) < v.dropout
        t = self._count / v.rate_hz
        self._count += 1
        frames = []
        for k, cam in enumerate(self._cams):
            view = None if self._views is None else self._views[k]
            response = None if view is None else view.response(t)
            field = self._noise_field(k, cam)
            if self._source is not None:
                image = self._source(k)  # e.g. MuJoCo's offscreen frame of camera k; dropout does not apply
                if view is not None:  # the scene is in the frame; the sensor's exposure, vignetting and noise are not
                    image = expose(image.astype(np.float32), v.pixel_noise, self._rng, response, field)
            else:
                image = render_frame(
                    cam,
                    cues_K[~dropped[k, :M]],
                    v.cue_radius,
                    None if dropped[k, M] else B_K,
                    normal_K,
                    v.target_radius,
                    v.blur_px,
                    v.pixel_noise,
                    self._rng,
                    self._exposure,
                    background=None if view is None else view.background(B_K, normal_K),
                    response=response,
                    noise_field=field,
                )
            track = self._tracks[k]
            pred_cues, gates, pred_target = _predict(track, M, self._tracking)
            radii = None if track is None or track.radius is None else track.radius
            detection = detect(image, M, pred_cues, pred_target, self._config, gates, radii)
            cues_uv = detection.cues_uv
            if self._correct:
                cues_uv = correct_sphere_offsets(
                    cam, cues_uv, sphere_half_angle_from_size(cam, cues_uv, detection.cues_radius_px)
                )
            self._tracks[k] = _update(track, detection, pred_cues is not None, pred_target is not None)
            frames.append(Frame(image=image, detection=detection, cues_uv=cues_uv))
        self._last = tuple(frames)
        return np.stack([f.cues_uv for f in frames]), np.stack([f.detection.target_uv for f in frames])

    def _noise_field(self, k: int, cam: CameraModel) -> NoiseField | None:
        """Camera k's pixel noise field (None without pixel noise), drawn from the run's stream at its first frame."""
        if self._noise[k] is None and self._vision.pixel_noise > 0.0:
            W, H = cam.resolution
            self._noise[k] = NoiseField((H, W), self._vision.pixel_noise, self._rng)
        return self._noise[k]


def _predict(track: _Track | None, M: int, tracking: Tracking) -> tuple[np.ndarray | None, np.ndarray, np.ndarray | None]:
    """Predicted cues (M, 2) or None (associate geometrically), their gates (M,) px, and the target (2,) or None."""
    gates = np.full(M, tracking.gate_px)
    if track is None:
        return None, gates, None
    guess = track.uv + track.velocity
    cues_lost = np.isnan(track.uv[:M]).any() or np.all(track.age[:M] > tracking.max_coast)
    gates = np.minimum(tracking.gate_px + tracking.gate_growth_px * track.age[:M], tracking.max_gate_px)
    target_lost = np.isnan(track.uv[M]).any() or track.age[M] > tracking.max_coast
    return (None if cues_lost else guess[:M]), gates, (None if target_lost else guess[M])


def _update(track: _Track | None, detection: Detection, gated: bool, target_gated: bool) -> _Track:
    """The track after a frame (constant velocity per frame).

    Seen features: position = detection, velocity = its step from the previous
    estimate. Unseen cues coast with the mean velocity of the cues seen in this
    and the previous frame (the arm moves them together), or their own if none,
    and a cue seen again after coasting takes that mean too (its step from where
    it coasted to is the coasting's error); an unseen target coasts with its own.
    Cues associated geometrically (``gated`` False) restart, and so does a target
    searched for without a prediction (``target_gated`` False): its old estimate
    had coasted on, and a step from it to a new sighting is no velocity
    (default-sweep trial 100 on the realistic scene took one of 2000 px, and its
    prediction, and with it the search window, ran off to 1e75 px). Each cue's
    radius when last seen is kept: the next sighting must be of a like size
    (``detect``'s ``cue_radii_px``).
    """
    found = np.vstack([detection.cues_uv, detection.target_uv[None, :]])
    n = len(found)
    if track is None:
        track = _Track(uv=np.full((n, 2), np.nan), velocity=np.zeros((n, 2)), age=np.zeros(n, dtype=int))
    uv, velocity, age = track.uv.copy(), track.velocity.copy(), track.age.copy()
    if not gated:
        uv[:-1], velocity[:-1], age[:-1] = np.nan, 0.0, 0
    if not target_gated:
        uv[-1], velocity[-1], age[-1] = np.nan, 0.0, 0
    seen = np.all(np.isfinite(found), axis=1)
    stepped = seen & np.all(np.isfinite(uv), axis=1)
    velocity[stepped] = found[stepped] - uv[stepped]
    velocity[seen & ~stepped] = 0.0
    cue_steps = stepped[:-1] & (age[:-1] == 0)  # seen in consecutive frames: a step, not a coasting error
    if cue_steps.any():
        velocity[:-1][~cue_steps] = velocity[:-1][cue_steps].mean(axis=0)
    uv[~seen] += velocity[~seen]
    uv[seen] = found[seen]
    age[seen] = 0
    age[~seen] += 1
    radius = np.full(n - 1, np.nan) if track.radius is None or not gated else track.radius.copy()
    radius[seen[:-1]] = detection.cues_radius_px[seen[:-1]]
    return _Track(uv=uv, velocity=velocity, age=age, radius=radius)
