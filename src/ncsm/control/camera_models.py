"""The controller's camera-space estimator: samples in, one flattened C per camera out.

This is the stateful wrapper a controller keeps around the compiled functions
of ``ncsm.csm``. Each delivered sample's cue images are stored, per camera, as
their contribution to the moments of Γ* (``ncsm.csm.Moments``: unit weight,
positions from the nominal arm at the sample's θ3, relative to the nominal
pivot), so a refit weighted toward any terminal θ3 is one weighted sum over the
samples and an O(1) solve, however many samples have arrived. It answers the
questions the maneuver asks in pixel coordinates: the trace point nearest to B,
B's position in K, and the θ3 that puts the tip on B in every camera.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ncsm.belief import Belief
from ncsm.control.base_strategies import TracePoint
from ncsm.csm import CSMFit, Flatten, Moments, estimate_focal, estimate_moments, initial_from_camera
from ncsm.csm.estimation import moments
from ncsm.csm.model import srt
from ncsm.csm.targeting import closest, signed_distance, trace_coefficients
from ncsm.csm.weights import weights_by_proximity
from ncsm.errors import EstimationError
from ncsm.jit import kernel
from ncsm.kinematics import link_points
from ncsm.sensors.camera import to_camera_frame
from ncsm.sensors.vision import VisualSample
from ncsm.smallmat import tmatvec

Array = NDArray[np.float64]

WEIGHT_FLOOR = 1e-3  # every sample keeps at least this weight: far samples still pin the model's scale
ROW_GRID = 64  # coarse points over the joint range when looking for the trace point on B's row


@kernel
def _sample_moments(theta3: float, pivot: Array, cues_L: Array, x: Array, out: Array, lo: Array,
                    hi: Array) -> Array:
    """Per camera, the unit-weight moments (6·10,) of one sample's detected cues into ``out`` (J, 60);
    the box [lo, hi] (J, 3) grows to hold them. x (J, M, 2): images, NaN where missed. Returns the count
    of detected cues per camera (J,)."""
    P = link_points(theta3, pivot, cues_L)
    J, M = x.shape[0], x.shape[1]
    counts = np.zeros(J)
    Pj, xj = np.empty((M, 3)), np.empty((M, 2))
    for j in range(J):
        n = 0
        for m in range(M):
            if np.isfinite(x[j, m, 0]) and np.isfinite(x[j, m, 1]):
                Pj[n], xj[n] = P[m], x[j, m]
                for k in range(3):
                    lo[j, k] = min(lo[j, k], P[m, k])
                    hi[j, k] = max(hi[j, k], P[m, k])
                n += 1
        counts[j] = n
        W = np.zeros((n, 3))
        W[:, 0] = 1.0
        W[:, 2] = 1.0
        out[j] = moments(Pj[:n], xj[:n], W).ravel()
    return counts


@kernel
def _row_point(T: Array, lo: float, hi: float, y: float) -> tuple[bool, float]:
    """The first θ3 (from the lower limit) where the trace T (1, 3, 2) crosses image row y, refined by
    bisection to 1e-14 rad; found False when the trace does not span that row."""
    a, b, e = T[0, 0, 1], T[0, 1, 1], T[0, 2, 1]
    step = (hi - lo) / (ROW_GRID - 1)
    prev = a + b * math.cos(lo) + e * math.sin(lo) - y
    for g in range(1, ROW_GRID):
        t1 = lo + g * step
        cur = a + b * math.cos(t1) + e * math.sin(t1) - y
        if np.sign(prev) != np.sign(cur):
            left, right, f_left = t1 - step, t1, prev
            while right - left > 1e-14:
                mid = 0.5 * (left + right)
                f_mid = a + b * math.cos(mid) + e * math.sin(mid) - y
                if f_mid == 0.0:
                    return True, mid
                if np.sign(f_mid) == np.sign(f_left):
                    left, f_left = mid, f_mid
                else:
                    right = mid
            return True, 0.5 * (left + right)
        prev = cur
    return False, 0.0


@kernel
def _locate(Cs: Array, depth_ref: Array, reference: Array, x: Array) -> tuple[bool, Array]:
    """B in K (3,) from its images x (J, 2) through the flattened models (``CameraSpaceEstimator.locate``)."""
    J = Cs.shape[0]
    M = np.empty((2 * J, 3))
    y = np.empty(2 * J)
    for j in range(J):
        S = srt(Cs[j])
        s = Cs[j, 0] ** 2 + Cs[j, 1] ** 2 + Cs[j, 2] ** 2 + Cs[j, 3] ** 2
        r3 = S[2] / s
        Zr = depth_ref[j]
        r3_ref = r3[0] * reference[j, 0] + r3[1] * reference[j, 1] + r3[2] * reference[j, 2]
        for i in range(2):
            for k in range(3):
                M[2 * j + i, k] = Zr * S[i, k] - x[j, i] * r3[k]
            y[2 * j + i] = x[j, i] * (Zr - r3_ref) - Zr * Cs[j, 4 + i]
    U, sv, Vt = np.linalg.svd(M, full_matrices=False)
    if sv[-1] <= 1e-9 * sv[0]:
        return False, np.zeros(3)
    return True, tmatvec(Vt, tmatvec(U, y) / sv)  # the least-squares solution V Σ⁻¹ Uᵀ y


class CameraSpaceEstimator:
    """Samples and per-camera CSM fits, all from the belief's nominal arm and cameras."""

    def __init__(self, belief: Belief, width_deg: float | None = None) -> None:
        self.b = belief
        self.width = math.radians(width_deg if width_deg is not None else belief.control.terminal_width_deg)
        self.limits = belief.arm.limits
        n_cam = len(belief.cameras)
        self._principal = np.stack([cam.principal_px for cam in belief.cameras])  # (n_cam, 2)
        self._origin = belief.arm.pivot.copy()  # positions are stored relative to it (well-conditioned sums)
        self._pivot_rel = np.zeros(3)
        self._cues_L = np.ascontiguousarray(belief.arm.cues_L)
        self._n = 0
        self._theta3 = np.empty(256)
        self._Q = np.empty((n_cam, 256, 60))  # per camera and sample: unit-weight moments
        self._counts = np.empty((n_cam, 256))  # detected cues
        self._lo = np.full((n_cam, 3), np.inf)
        self._hi = np.full((n_cam, 3), -np.inf)
        self.fits: list[CSMFit] | None = None
        self._traces: Array | None = None  # (n_cam, 3, 2) tip-image coefficients of the current fits
        self.focal_px = [cam.focal_px for cam in belief.cameras]  # f0 for flattening; refined from data

    @property
    def n_samples(self) -> int:
        return self._n

    @property
    def C(self) -> np.ndarray | None:
        """(n_cam, 6) current C of every camera, or None before the first fit."""
        return None if self.fits is None else np.stack([f.C for f in self.fits])

    def add(self, sample: VisualSample) -> None:
        """Store a sample's arm angle (encoder) and cue images."""
        n = self._n
        if n == len(self._theta3):  # grow by doubling
            self._theta3 = np.concatenate([self._theta3, np.empty(n)])
            self._Q = np.concatenate([self._Q, np.empty_like(self._Q)], axis=1)
            self._counts = np.concatenate([self._counts, np.empty_like(self._counts)], axis=1)
        th = float(sample.encoders.theta3)
        self._theta3[n] = th
        x = np.ascontiguousarray(sample.cues_uv - self._principal[:, None, :])
        self._counts[:, n] = _sample_moments(th, self._pivot_rel, self._cues_L, x, self._Q[:, n], self._lo, self._hi)
        self._n = n + 1

    def tip(self, theta3: np.ndarray | float) -> np.ndarray:
        return self.b.arm.tip(theta3)

    def _moments(self, c: int, theta3_terminal: float | None) -> Moments:
        """Camera c's samples weighted toward θ3_terminal (Gaussian, floor WEIGHT_FLOOR; uniform if None)."""
        n = self._n
        if theta3_terminal is None:
            w = np.ones(n)
        else:
            w = np.maximum(weights_by_proximity(self._theta3[:n], theta3_terminal, self.width), WEIGHT_FLOOR)
        M = (w @ self._Q[c, :n]).reshape(6, 10)
        return Moments(M=M, n_positive=int(self._counts[c, :n].sum()), lo=self._lo[c], hi=self._hi[c],
                       origin=self._origin)

    def _reference(self, theta3_terminal: float | None) -> np.ndarray:
        """The flattening reference: the nominal tip at the terminal θ3 (mid-range if None)."""
        lo, hi = self.limits
        return self.tip(0.5 * (lo + hi) if theta3_terminal is None else theta3_terminal)

    def _initial(self, c: int, ref: np.ndarray) -> np.ndarray:
        """Branch choice: the previous fit, or the nominal camera's weak perspective at the reference."""
        if self.fits is not None:
            return self.fits[c].C
        cam = self.b.cameras[c]
        return initial_from_camera(cam.R_KC, cam.p_KO, cam.focal_px, float(to_camera_frame(cam, ref)[2]))

    def fit(self, theta3_terminal: float | None) -> None:
        """Refit every camera's C (paper Γ*), weighted toward ``theta3_terminal`` and flattened at the tip there."""
        ref = self._reference(theta3_terminal)
        self.fits = [estimate_moments(self._moments(c, theta3_terminal), initial=self._initial(c, ref),
                                      flatten=Flatten(focal_px=self.focal_px[c], reference=ref))
                     for c in range(len(self.b.cameras))]
        self._traces = trace_coefficients(self.C, self.b.arm.pivot, self.b.arm.length)

    def calibrate_focal(self, theta3_terminal: float | None) -> None:
        """Replace each camera's f0 by the focal length the samples' perspective implies (``estimate_focal``).

        Uses every sample with uniform weight (the widest depth spread); the
        nominal f is only the starting bracket. Does nothing with
        ``[control] focal = "nominal"``. Removes the nominal focal
        error's effect on flattening instead of living with it.
        """
        if self.b.control.focal == "nominal":
            return
        ref = self._reference(theta3_terminal)
        for c in range(len(self.b.cameras)):
            self.focal_px[c] = estimate_focal(self._moments(c, None), self._initial(c, ref), ref,
                                              self.b.cameras[c].focal_px).focal_px

    # ------------------------------------------------------------ questions in pixels

    def predict_tip(self, c: int, theta3: np.ndarray | float) -> np.ndarray:
        """Model image (px) of the nominal tip at θ3 in camera c."""
        assert self._traces is not None
        T = self._traces[c]
        return T[0] + np.multiply.outer(np.cos(theta3), T[1]) + np.multiply.outer(np.sin(theta3), T[2]) \
            + self._principal[c]

    def trace_point(self, c: int, b_uv: np.ndarray, with_row: bool) -> TracePoint:
        """Fig. 2's δ for B's image ``b_uv`` (px) in camera c and, if ``with_row``, the trace point on B's row."""
        assert self._traces is not None
        T = self._traces[c:c + 1]
        x = b_uv - self._principal[c]
        lo, hi = self.limits
        delta, theta = signed_distance(T, lo, hi, x)
        row = None
        if with_row:
            found, th_row = _row_point(T, lo, hi, x[1])
            row = self.predict_tip(c, th_row) if found else None
        return TracePoint(self.predict_tip(c, theta), float(delta), float(theta), row)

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
        depth = np.array([f.flattening.depth_ref for f in self.fits])
        ref = np.stack([f.flattening.reference for f in self.fits])
        ok, p = _locate(self.C, depth, ref, np.ascontiguousarray(b_uv - self._principal))
        if not ok:
            raise EstimationError("the camera models do not triangulate B")
        return p

    def solve_joint(self, b_uv: np.ndarray) -> float:
        """θ3 that best puts the tip on B's image in all cameras (least squares over cameras)."""
        assert self._traces is not None
        lo, hi = self.limits
        return float(closest(self._traces, lo, hi, np.ascontiguousarray(b_uv - self._principal))[0])

    def theta3_for_height(self, z: float) -> float:
        """Nominal θ3 whose tip is at height z (m), clipped to the joint limits."""
        s = (z - self.b.arm.pivot[2]) / self.b.arm.length
        lo, hi = self.limits
        return min(max(math.asin(min(max(s, -1.0), 1.0)), lo), hi)

    def reach(self, p_KB: np.ndarray) -> float:
        """x (m, in K) of the nominal tip when it is at B's estimated height (the arm plane's reach)."""
        th = self.theta3_for_height(float(p_KB[2]))
        return float(self.tip(th)[0])
