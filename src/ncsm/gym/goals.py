"""The environment's own camera-space model, for the goals: measurements and the nominal model in, images out.

``achieved_goal`` is the tip's image in every camera as the current C predicts it (Γ* fitted to the
samples delivered so far, weighted toward the arm's present angle, ``CameraSpaceEstimator``); before a
fit succeeds (too few arm poses: the arm has not moved yet) it is the nominal pinhole image of the
nominal tip. ``desired_goal`` is B's latest detected image in every camera, the principal point before B
has been seen there. Both in pixels (pixel-centre coordinates). Nothing here reads the plant.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ncsm.belief import Belief
from ncsm.control.camera_models import CameraSpaceEstimator
from ncsm.csm import project as model_image
from ncsm.errors import EstimationError
from ncsm.sensors.camera import project
from ncsm.sensors.vision import VisualSample

Array = NDArray[np.float64]


class CameraSpaceGoals:
    """Goals (2J,) px from the samples added so far (one C per camera, refitted when samples arrive)."""

    def __init__(self, belief: Belief) -> None:
        self._est = CameraSpaceEstimator(belief)
        self._arm = belief.arm
        self._cameras = belief.cameras
        self._principal = np.stack([cam.principal_px for cam in belief.cameras])  # (J, 2) px
        self._b_uv = self._principal.copy()  # B's latest detected image per camera
        self._C: Array | None = None  # (J, 6) the latest successful fit
        self._stale = False  # samples arrived since that fit
        self._last: tuple[float, Array] | None = None  # the latest achieved goal and its θ3

    def add(self, sample: VisualSample) -> None:
        """A delivered sample: its cues go into the estimator, its B (where detected) becomes the desired goal."""
        self._est.add(sample)
        seen = np.all(np.isfinite(sample.target_uv), axis=-1)
        self._b_uv[seen] = sample.target_uv[seen]
        self._stale = True

    def desired(self) -> Array:
        """(2J,) px: B's latest detected image in each camera."""
        return self._b_uv.ravel().copy()

    @property
    def target_seen(self) -> NDArray[np.bool_]:
        """(J,) whether B has been detected in each camera yet (else its desired goal is the principal point)."""
        return ~np.all(self._b_uv == self._principal, axis=-1)

    def achieved(self, theta3: float) -> Array:
        """(2J,) px: the tip's image at the arm angle θ3 (rad, the encoder's) in each camera, through the current
        C (refitted first, toward θ3, if samples arrived since the last fit)."""
        if self._stale:
            self._stale, self._last = False, None
            try:
                self._est.fit(theta3)
                self._C = self._est.C
            except EstimationError:  # not identifiable yet (the arm has barely moved): keep what we had
                pass
        if self._last is None or self._last[0] != theta3:  # the arm parked, no new sample: the same images
            tip = self._arm.tip(theta3)
            if self._C is None:
                uv = np.concatenate([project(cam, tip)[0] for cam in self._cameras])
            else:
                uv = (model_image(self._C, tip) + self._principal).ravel()
            self._last = (theta3, uv)
        return self._last[1].copy()
