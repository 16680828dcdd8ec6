"""The controller's own check of each cue detection before it reaches the camera-space models.

Each camera's cues move smoothly with θ3 (the cameras ride on the cart with the arm's pivot), so a cue's
newest accepted image and its rate in θ3 predict the next within a pixel. The rate (px/rad) is taken
between accepted sightings at least ``BASE_RAD`` apart in θ3 (closer ones would turn the noise into a
slope), and kept while the arm moves less than that; it starts at 0. ``CueGate`` rejects a
detection farther than ``gate_px`` from that prediction: a spurious blob near the cue, a mis-association.
A cue rejected ``reset_frames`` times in a row is taken as it is seen (its track moves there, keeping its
rate in θ3), so a rejected first sighting cannot lock a cue out.

A camera that moved (a bump on its mount) shifts everything it sees alike: in the frame it happens,
every detected cue of that camera (at least two) is far from its prediction with one common displacement
(within ``gate_px`` of their median), and B's image jumped by the same displacement from where the last
sighting of B and the wheel turns since put it (``filter``'s ``b_jump``, within ``gate_px`` or a fifth of
it). ``filter`` reports such a camera with the time of that frame and moves its cue tracks by the
displacement, so the maneuver can forget that camera's samples and sweep the arm again. Outliers are
independent per cue, and a gap in the frames while the arm moves leaves B where it was: neither looks
like that.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ncsm.sensors.vision import VisualSample

BASE_RAD = 0.005  # rad: the least θ3 between the two sightings a slope is taken from (≈ 1.5 px of cue motion)


class CueGate:
    """Per camera and cue: the last two accepted images and their θ3, and the rejections since."""

    def __init__(self, n_cameras: int, n_cues: int, gate_px: float, reset_frames: int) -> None:
        self.gate_px = gate_px
        self.reset_frames = reset_frames
        shape = (n_cameras, n_cues)
        self._uv = np.full((2, *shape, 2), np.nan)  # [anchor, newest] accepted images, px
        self._theta = np.full((2, *shape), np.nan)  # their θ3 readings, rad
        self._slope = np.zeros((*shape, 2))  # px/rad, between the last two anchors
        self._rejected = np.zeros(shape, dtype=int)  # consecutive rejections
        self.rejections = 0  # detections rejected so far

    def predict(self, theta3: float) -> np.ndarray:
        """(n_cam, n_cues, 2) where each cue should be at θ3 (NaN where no history)."""
        return self._uv[1] + self._slope * (theta3 - self._theta[1])[..., None]

    def filter(self, sample: VisualSample, b_jump: Callable[[], np.ndarray | None] = lambda: None,
               ) -> tuple[VisualSample, list[tuple[int, float]]]:
        """The sample with rejected cue detections set to NaN, and the cameras that moved (index, time s).

        b_jump() (n_cam, 2) px: B's image in this sample less where the controller expected it (None when it
        has no expectation); asked for only when some camera's cues all jumped alike."""
        uv = sample.cues_uv
        theta3 = sample.encoders.theta3
        seen = np.isfinite(uv[..., 0])
        offset = uv - self.predict(theta3)
        far = seen & (np.hypot(offset[..., 0], offset[..., 1]) > self.gate_px)  # NaN history: not far
        moved = self._moved_cameras(far, seen, offset, b_jump)
        self._rejected = np.where(far, self._rejected + 1, 0)
        restart = far & (self._rejected >= self.reset_frames)
        for j in moved:
            restart[j] = seen[j]
        accept = seen & (~far | restart)
        reject = seen & ~accept
        self.rejections += int(reject.sum())
        # The rate is re-taken, and the sighting becomes the anchor, once it is BASE_RAD from the anchor (or
        # there is none: a first sighting or a restart, which keeps the rate: the arm may be moving).
        d_theta = theta3 - self._theta[0]
        anchor = accept & (restart | ~(np.abs(d_theta) < BASE_RAD))  # NaN anchor: a new one
        rated = anchor & ~restart & np.isfinite(d_theta)
        rate = (uv - self._uv[0]) / np.where(rated, d_theta, 1.0)[..., None]
        self._slope = np.where(rated[..., None], rate, self._slope)
        self._uv[0] = np.where(anchor[..., None], uv, self._uv[0])
        self._theta[0] = np.where(anchor, theta3, self._theta[0])
        self._uv[1] = np.where(accept[..., None], uv, self._uv[1])
        self._theta[1] = np.where(accept, theta3, self._theta[1])
        self._rejected[restart] = 0
        report = [(j, sample.t_taken) for j in moved]
        if not reject.any():
            return sample, report
        return sample._replace(cues_uv=np.where(reject[..., None], np.nan, uv)), report

    def _moved_cameras(self, far: np.ndarray, seen: np.ndarray, offset: np.ndarray,
                       b_jump: Callable[[], np.ndarray | None]) -> list[int]:
        """Cameras whose every seen cue (≥ 2) is far with one common displacement that B's jump matches."""
        out = []
        jump = None
        for j in range(far.shape[0]):
            if seen[j].sum() < 2 or not np.all(far[j][seen[j]]):
                continue
            d = offset[j][seen[j]]
            common = np.median(d, axis=0)
            if not np.all(np.hypot(*(d - common).T) <= self.gate_px):
                continue
            jump = b_jump() if jump is None else jump
            if jump is None or not np.isfinite(jump[j]).all():
                continue
            if np.hypot(*(jump[j] - common)) <= max(self.gate_px, 0.2 * float(np.hypot(*common))):
                out.append(j)
        return out
