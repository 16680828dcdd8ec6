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

import math
from collections.abc import Callable

import numpy as np

from ncsm.jit import kernel
from ncsm.sensors.vision import VisualSample

BASE_RAD = 0.005  # rad: the least θ3 between the two sightings a slope is taken from (≈ 1.5 px of cue motion)


# One row of a track (per camera and cue): the anchor sighting, the newest, the rate in θ3.
ANCHOR_U, ANCHOR_V, ANCHOR_THETA, NEWEST_U, NEWEST_V, NEWEST_THETA, SLOPE_U, SLOPE_V = range(8)


@kernel
def _step(uv: np.ndarray, theta3: float, tracks: np.ndarray, rejected: np.ndarray, gate_px: float,
          reset_frames: int, moved: np.ndarray, judge_moves: bool, reject: np.ndarray, candidate: np.ndarray,
          common: np.ndarray) -> tuple[bool, int]:
    """Fold one sample's cue images uv (J, M, 2) into the tracks (J, M, 8) and rejection counts (J, M), in
    place, cameras ``moved`` (J,) restarting their tracks; the detections rejected go to ``reject`` (J, M)
    and their number is returned. With ``judge_moves``: if some camera's every seen cue (≥ 2) is beyond the
    gate with one common displacement, nothing is updated and False comes back with those cameras in
    ``candidate`` (J,) and their displacement in ``common`` (J, 2), for the caller to decide whether they
    moved. (Outputs in place: this runs at every frame.)"""
    J, M = uv.shape[0], uv.shape[1]
    offset = np.empty((J, M, 2))
    far = np.zeros((J, M), dtype=np.bool_)
    candidate[:] = False
    common[:] = np.nan
    reject[:] = False
    for j in range(J):
        n_seen = 0
        all_far = True
        for m in range(M):
            t = tracks[j, m]
            offset[j, m, 0] = uv[j, m, 0] - (t[NEWEST_U] + t[SLOPE_U] * (theta3 - t[NEWEST_THETA]))
            offset[j, m, 1] = uv[j, m, 1] - (t[NEWEST_V] + t[SLOPE_V] * (theta3 - t[NEWEST_THETA]))
            if math.isfinite(uv[j, m, 0]):
                n_seen += 1
                far[j, m] = math.hypot(offset[j, m, 0], offset[j, m, 1]) > gate_px  # no history (NaN): False
                all_far = all_far and far[j, m]
        if n_seen < 2 or not all_far or not judge_moves:
            continue
        d = np.empty((n_seen, 2))
        k = 0
        for m in range(M):
            if math.isfinite(uv[j, m, 0]):
                d[k] = offset[j, m]
                k += 1
        c0, c1 = np.median(d[:, 0]), np.median(d[:, 1])
        coherent = True
        for k in range(n_seen):
            coherent = coherent and math.hypot(d[k, 0] - c0, d[k, 1] - c1) <= gate_px
        candidate[j] = coherent
        common[j, 0], common[j, 1] = c0, c1
    if candidate.any():
        return False, 0
    n_reject = 0
    for j in range(J):
        for m in range(M):
            if not math.isfinite(uv[j, m, 0]):
                rejected[j, m] = 0
                continue
            restart = False
            if far[j, m]:
                rejected[j, m] += 1
                restart = moved[j] or rejected[j, m] >= reset_frames
                if not restart:
                    reject[j, m] = True
                    n_reject += 1
                    continue
            rejected[j, m] = 0
            t = tracks[j, m]
            # The rate is re-taken, and the sighting becomes the anchor, once it is BASE_RAD from the anchor
            # (or there is none); a restart (the track moves by its jump) keeps the rate: the arm may be moving.
            d_theta = theta3 - t[ANCHOR_THETA]
            if restart or not abs(d_theta) < BASE_RAD:
                if not restart and math.isfinite(d_theta):
                    t[SLOPE_U] = (uv[j, m, 0] - t[ANCHOR_U]) / d_theta
                    t[SLOPE_V] = (uv[j, m, 1] - t[ANCHOR_V]) / d_theta
                t[ANCHOR_U], t[ANCHOR_V], t[ANCHOR_THETA] = uv[j, m, 0], uv[j, m, 1], theta3
            t[NEWEST_U], t[NEWEST_V], t[NEWEST_THETA] = uv[j, m, 0], uv[j, m, 1], theta3
    return True, n_reject


class CueGate:
    """Per camera and cue: the anchor and newest accepted images, the rate in θ3, the rejections since."""

    def __init__(self, n_cameras: int, n_cues: int, gate_px: float, reset_frames: int) -> None:
        self.gate_px = gate_px
        self.reset_frames = reset_frames
        self._tracks = np.full((n_cameras, n_cues, 8), np.nan)  # rows: ANCHOR_U … SLOPE_V
        self._tracks[..., SLOPE_U:] = 0.0  # px/rad: a cue stands until it is seen to move
        self._rejected = np.zeros((n_cameras, n_cues), dtype=np.int64)  # consecutive rejections
        self._none_moved = np.zeros(n_cameras, dtype=np.bool_)
        self._reject = np.zeros((n_cameras, n_cues), dtype=np.bool_)  # ``_step``'s outputs
        self._candidate = np.zeros(n_cameras, dtype=np.bool_)
        self._common = np.zeros((n_cameras, 2))
        self.rejections = 0  # detections rejected so far

    def predict(self, theta3: float) -> np.ndarray:
        """(n_cam, n_cues, 2) where each cue should be at θ3 (NaN where no history)."""
        t = self._tracks
        return t[..., NEWEST_U:NEWEST_THETA] + t[..., SLOPE_U:] * (theta3 - t[..., NEWEST_THETA])[..., None]

    def filter(self, sample: VisualSample, b_jump: Callable[[], np.ndarray | None] = lambda: None,
               ) -> tuple[VisualSample, list[tuple[int, float]]]:
        """The sample with rejected cue detections set to NaN, and the cameras that moved (index, time s).

        b_jump() (n_cam, 2) px: B's image in this sample less where the controller expected it (None when it
        has no expectation); asked for only when some camera's cues all jumped alike."""
        uv = sample.cues_uv
        theta3 = float(sample.encoders.theta3)
        args = (uv, theta3, self._tracks, self._rejected, self.gate_px, self.reset_frames)
        outputs = (self._reject, self._candidate, self._common)
        done, n_reject = _step(*args, self._none_moved, True, *outputs)
        report = []
        if not done:  # some camera's cues all jumped alike: it moved if B jumped with them
            jump, candidate, common = b_jump(), self._candidate.copy(), self._common.copy()
            moved = np.zeros_like(candidate)
            for j in np.flatnonzero(candidate):
                moved[j] = jump is not None and bool(np.isfinite(jump[j]).all()) and (
                    math.hypot(*(jump[j] - common[j])) <= max(self.gate_px, 0.2 * math.hypot(*common[j])))
            report = [(int(j), sample.t_taken) for j in np.flatnonzero(moved)]
            _, n_reject = _step(*args, moved, False, *outputs)
        if n_reject == 0:
            return sample, report
        self.rejections += n_reject
        return sample._replace(cues_uv=np.where(self._reject[..., None], np.nan, uv)), report
