"""The calibrated baseline (``[control] method = "calibrated"``): trust the nominal model, estimate nothing.

Where CSM estimates each camera's C from the arm's samples, this method believes
the prior calibration: B is triangulated from its images through the nominal
pinhole cameras (nominal pose, focal length, principal point, distortion), the
arm's trace is the nominal arm seen by the same nominal cameras, and θ3* is the
nominal arm's inverse kinematics at the triangulated B's height. It offers the
interface the maneuver's phases use of ``CameraSpaceEstimator`` (perceive,
locate, solve_joint, reach, …), so the base strategies, the look-then-move
steps, the stop rule and the engagement are the same code for both methods:
only the model of the cameras differs. The miss it drives to zero is the
nominal 3-D miss of the trace, as the nominal cameras image it (δ px).

Every error of the nominal model (camera pose, focal length, arm length and
pivot) therefore goes straight into the engagement error: that is the point of
the baseline (docs/baselines.md).
"""

from __future__ import annotations

import math

import numpy as np

from ncsm.belief import Belief
from ncsm.errors import EstimationError
from ncsm.sensors.camera import project, undistort_normalized
from ncsm.sensors.vision import VisualSample

TRACE_STEP = math.radians(0.01)  # rad between the points of the nominal trace's image polyline (sag ≪ 1 µm)


class NominalCameraModels:
    """The nominal cameras and arm, behind the estimator's interface (no state but a sample count)."""

    def __init__(self, belief: Belief) -> None:
        self.b = belief
        self.limits = belief.arm.limits
        lo, hi = self.limits
        self._theta = np.linspace(lo, hi, max(2, math.ceil((hi - lo) / TRACE_STEP) + 1))
        tips = belief.arm.tip(self._theta)
        self._traces = np.stack([project(cam, tips)[0] for cam in belief.cameras])  # (n_cam, n, 2) px
        self._samples = 0

    # ---------------------------------------------------------------- the estimator's interface

    @property
    def n_samples(self) -> int:
        return self._samples

    @property
    def C(self) -> None:
        return None  # nothing is estimated

    @property
    def focal_px(self) -> tuple[float, ...]:
        return tuple(cam.focal_px for cam in self.b.cameras)

    def add(self, sample: VisualSample) -> None:
        """Samples teach this method nothing; they are only counted (the record's ``samples_used``)."""
        self._samples += 1

    def fit(self, theta3_terminal: float | None, width: float | None = None) -> None:
        """Nothing to fit: the models are the prior calibration."""

    def calibrate_focal(self, theta3_terminal: float | None) -> None:
        """Nothing to calibrate: the focal lengths are the nominal ones."""

    def locate(self, b_uv: np.ndarray) -> np.ndarray:
        """B's position in K (m): the point nearest, in least squares, to the nominal cameras' rays through
        its images ``b_uv`` (n_cam, 2) px."""
        A, y = np.zeros((3, 3)), np.zeros(3)
        for cam, uv in zip(self.b.cameras, b_uv, strict=True):
            xn = undistort_normalized(cam, uv)
            if not np.all(np.isfinite(xn)):
                raise EstimationError("B's image is beyond a nominal camera's distortion fold")
            d = cam.R_KC @ np.array([xn[0], xn[1], 1.0])
            d /= np.linalg.norm(d)
            Q = np.eye(3) - np.outer(d, d)  # projects onto the plane normal to the ray
            A += Q
            y += Q @ cam.p_KO
        if np.linalg.cond(A) > 1e12:
            raise EstimationError("the nominal cameras' rays to B are parallel")
        return np.linalg.solve(A, y)

    def perceive(self, b_uv: np.ndarray, with_rows: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                     np.ndarray, np.ndarray]:
        """As ``CameraSpaceEstimator.perceive``, with the nominal trace: B's triangulated position, and per
        camera the nominal trace's point nearest B's image (px), Fig. 2's δ (px, signed like the estimator's:
        + on the side of the trace's left normal), its θ3, and the trace point on B's row if asked."""
        n_cam = len(self.b.cameras)
        closest, delta, theta = np.empty((n_cam, 2)), np.empty(n_cam), np.empty(n_cam)
        row = np.full((n_cam, 2), np.nan)
        for c in range(n_cam):
            closest[c], delta[c], theta[c] = _nearest_on_polyline(self._traces[c], self._theta, b_uv[c])
            if with_rows:
                row[c] = _on_row(self._traces[c], b_uv[c, 1])
        return self.locate(b_uv), closest, delta, theta, row

    def cue_images(self, theta3: np.ndarray) -> np.ndarray:
        """(n, n_cam, M, 2) px: the nominal cues' images at the joint angles ``theta3`` (n,) rad in the nominal
        cameras (``CameraSpaceEstimator.cue_images``)."""
        P = self.b.arm.cues(np.asarray(theta3, dtype=float))
        return np.stack([project(cam, P)[0] for cam in self.b.cameras], axis=1)

    def coincidence_px(self, b_uv: np.ndarray, theta3: float, slack: float) -> None:
        """None: this method has no camera-space criterion to check at the end. Its θ3* is the nominal arm's
        inverse kinematics, and its nominal cameras need not agree with each other (with a 1° camera error the
        nominal tip's image lies ≈ 12 px from B's in one of them while the method is sure it is there)."""
        return None

    def solve_joint(self, b_uv: np.ndarray) -> float:
        """θ3* by the nominal arm's inverse kinematics at the triangulated B's height."""
        return self.b.arm.theta3_for_height(float(self.locate(b_uv)[2]))


def _nearest_on_polyline(points: np.ndarray, theta: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The point of the polyline ``points`` (n, 2) nearest to q (2,), the signed distance to it (+ on the
    left of the direction of increasing θ) and its θ (linear between vertices)."""
    a, d = points[:-1], np.diff(points, axis=0)
    s = np.clip(np.einsum("ij,ij->i", q - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0.0, 1.0)
    foot = a + s[:, None] * d
    i = int(np.argmin(np.einsum("ij,ij->i", q - foot, q - foot)))
    e = q - foot[i]
    side = math.copysign(1.0, d[i, 0] * e[1] - d[i, 1] * e[0])
    return foot[i], side * math.hypot(e[0], e[1]), float(theta[i] + s[i] * (theta[i + 1] - theta[i]))


def _on_row(points: np.ndarray, v: float) -> np.ndarray:
    """The polyline's first point on image row v (px), NaN where it does not span that row."""
    w = points[:, 1] - v
    cross = np.nonzero(np.signbit(w[:-1]) != np.signbit(w[1:]))[0]
    if not len(cross):
        return np.full(2, np.nan)
    i = int(cross[0])
    s = w[i] / (w[i] - w[i + 1])
    return points[i] + s * (points[i + 1] - points[i])
