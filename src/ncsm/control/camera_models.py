"""The controller's camera-space estimator: samples in, one flattened C per camera out.

This is the stateful wrapper a controller keeps around the pure functions of
``ncsm.csm``: it stores (θ3, cue images) pairs from the delivered samples,
fits each camera's C weighted toward the terminal θ3 and flattened at the
nominal tip there, and answers the questions the maneuver asks in pixel
coordinates: the trace point nearest to B, B's position in K, and the θ3 that
puts the tip on B in every camera.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from ncsm.belief import Belief
from ncsm.control.base_strategies import TracePoint
from ncsm.csm import (
    CSMFit,
    Flatten,
    distance_to_trace,
    estimate,
    estimate_focal,
    initial_from_camera,
    project,
    solve_joint,
)
from ncsm.csm.model import model_matrix, optical_axis
from ncsm.errors import EstimationError
from ncsm.sensors.camera import to_camera_frame
from ncsm.sensors.vision import VisualSample


class CameraSpaceEstimator:
    """Samples and per-camera CSM fits, all from the belief's nominal arm and cameras."""

    def __init__(self, belief: Belief, width_deg: float | None = None) -> None:
        self.b = belief
        self.width = math.radians(width_deg if width_deg is not None else belief.control.terminal_width_deg)
        self.limits = belief.arm.limits
        self._principal = np.stack([cam.principal_px for cam in belief.cameras])  # (n_cam, 2)
        self._theta3: list[float] = []
        self._x: list[np.ndarray] = []  # each (n_cam, M, 2), relative to the principal point
        self.fits: list[CSMFit] | None = None
        self.focal_px = [cam.focal_px for cam in belief.cameras]  # f0 for flattening; refined from data

    @property
    def n_samples(self) -> int:
        return len(self._theta3)

    @property
    def C(self) -> np.ndarray | None:
        """(n_cam, 6) current C of every camera, or None before the first fit."""
        return None if self.fits is None else np.stack([f.C for f in self.fits])

    def add(self, sample: VisualSample) -> None:
        """Store a sample's arm angle (encoder) and cue images."""
        self._theta3.append(sample.encoders.theta3)
        self._x.append(sample.cues_uv - self._principal[:, None, :])

    def tip(self, theta3: np.ndarray | float) -> np.ndarray:
        return self.b.arm.tip(theta3)

    def _problem(self, c: int, theta3_terminal: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Camera c's samples: cue positions P (n, 3), images x (n, 2), weights (n,), flattening reference (3,).

        Weights: Gaussian in θ3 around the terminal θ3 (floor 1e-3), uniform if None.
        Reference: the nominal tip at the terminal θ3 (mid-range if None).
        """
        lo, hi = self.limits
        th = np.array(self._theta3)
        P = self.b.arm.cues(th)  # (N, M, 3)
        if theta3_terminal is None:
            w = np.ones_like(th)
        else:
            w = np.maximum(np.exp(-0.5 * ((th - theta3_terminal) / self.width) ** 2), 1e-3)
        w = np.repeat(w, P.shape[1])
        P = P.reshape(-1, 3)
        x = np.stack([xi[c] for xi in self._x]).reshape(-1, 2)
        ok = np.all(np.isfinite(x), axis=1)
        ref = self.tip(0.5 * (lo + hi) if theta3_terminal is None else theta3_terminal)
        return P[ok], x[ok], w[ok], ref

    def _initial(self, c: int, ref: np.ndarray) -> np.ndarray:
        """Branch choice: the previous fit, or the nominal camera's weak perspective at the reference."""
        if self.fits is not None:
            return self.fits[c].C
        cam = self.b.cameras[c]
        return initial_from_camera(cam.R_KC, cam.p_KO, cam.focal_px, float(to_camera_frame(cam, ref)[2]))

    def fit(self, theta3_terminal: float | None) -> None:
        """Refit every camera's C (paper Γ*), weighted toward ``theta3_terminal`` and flattened at the tip there."""
        fits = []
        for c in range(len(self.b.cameras)):
            P, x, w, ref = self._problem(c, theta3_terminal)
            fits.append(estimate(P, x, weights=w, initial=self._initial(c, ref),
                                 flatten=Flatten(focal_px=self.focal_px[c], reference=ref)))
        self.fits = fits

    def calibrate_focal(self, theta3_terminal: float | None) -> None:
        """Replace each camera's f0 by the focal length the samples' perspective implies (``estimate_focal``).

        Uses every sample with uniform weight (the widest depth spread); the
        nominal f is only the starting bracket. Does nothing with
        ``[control] focal = "nominal"``. Removes the nominal focal
        error's effect on flattening instead of living with it.
        """
        if self.b.control.focal == "nominal":
            return
        for c in range(len(self.b.cameras)):
            P, x, _, ref = self._problem(c, theta3_terminal)
            self.focal_px[c] = estimate_focal(P, x, self._initial(c, ref), ref, self.b.cameras[c].focal_px).focal_px

    # ------------------------------------------------------------ questions in pixels

    def predict_tip(self, c: int, theta3: np.ndarray | float) -> np.ndarray:
        """Model image (px) of the nominal tip at θ3 in camera c."""
        assert self.fits is not None
        return project(self.fits[c].C, self.tip(theta3)) + self._principal[c]

    def trace_point(self, c: int, b_uv: np.ndarray, with_row: bool) -> TracePoint:
        """Fig. 2's δ for B's image ``b_uv`` (px) in camera c and, if ``with_row``, the trace point on B's row."""
        assert self.fits is not None
        C = self.fits[c].C
        x = b_uv - self._principal[c]
        delta, theta = distance_to_trace(C, self.tip, self.limits, x)
        closest = self.predict_tip(c, float(theta))
        return TracePoint(closest, float(delta), float(theta), self._row_point(C, x[1], c) if with_row else None)

    def _row_point(self, C: np.ndarray, y: float, c: int) -> np.ndarray | None:
        lo, hi = self.limits
        grid = np.linspace(lo, hi, 64)
        dy = project(C, self.tip(grid))[:, 1] - y
        k = np.flatnonzero(np.sign(dy[:-1]) != np.sign(dy[1:]))
        if len(k) == 0:
            return None
        th = brentq(lambda t: float(project(C, self.tip(t))[1] - y), grid[k[0]], grid[k[0] + 1], xtol=1e-14)
        return self.predict_tip(c, th)

    def locate(self, b_uv: np.ndarray) -> np.ndarray:
        """B's position in K (m) from its image in every camera (px), through the flattened models.

        A flattened fit is the weak-perspective image at depth Z_r of the point
        P_ref; the pinhole it stands for images P at x = Z_r·h*(P, C)/Z(P) with
        Z(P) = Z_r + r3·(P − P_ref). That relation is linear in P:
        (Z_r A − x r3ᵀ) P = x (Z_r − r3·P_ref) − Z_r (C5, C6), two rows per
        camera, solved by least squares. Unlike the affine ``ncsm.csm.locate``,
        it stays right for a target metres deeper than the samples.
        """
        assert self.fits is not None
        rows, rhs = [], []
        for c, fit in enumerate(self.fits):
            x = b_uv[c] - self._principal[c]
            fl = fit.flattening
            Zr, Pref = fl.depth_ref, fl.reference
            r3 = optical_axis(fit.C)
            A = model_matrix(fit.C)
            rows.append(Zr * A - np.outer(x, r3))
            rhs.append(x * (Zr - r3 @ Pref) - Zr * fit.C[4:6])
        M, y = np.vstack(rows), np.concatenate(rhs)
        sv = np.linalg.svd(M, compute_uv=False)
        if sv[-1] <= 1e-9 * sv[0]:
            raise EstimationError("the camera models do not triangulate B")
        return np.linalg.lstsq(M, y, rcond=None)[0]

    def solve_joint(self, b_uv: np.ndarray) -> float:
        """θ3 that best puts the tip on B's image in all cameras (least squares over cameras)."""
        assert self.fits is not None
        x = b_uv - self._principal
        return float(solve_joint(self.C, self.tip, self.limits, x))

    def theta3_for_height(self, z: float) -> float:
        """Nominal θ3 whose tip is at height z (m), clipped to the joint limits."""
        s = (z - self.b.arm.pivot[2]) / self.b.arm.length
        lo, hi = self.limits
        return min(max(math.asin(min(max(s, -1.0), 1.0)), lo), hi)

    def reach(self, p_KB: np.ndarray) -> float:
        """x (m, in K) of the nominal tip when it is at B's estimated height (the arm plane's reach)."""
        th = self.theta3_for_height(float(p_KB[2]))
        return float(self.tip(th)[0])
