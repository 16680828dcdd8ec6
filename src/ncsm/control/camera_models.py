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
from ncsm.csm import Moments, estimate_focal, initial_from_camera
from ncsm.csm.estimation import (
    _MESSAGES,
    CONDITION_LIMIT,
    N_MU,
    NOT_IDENTIFIABLE,
    OK,
    W_XX,
    W_YY,
    WX_X,
    WX_Y,
    XWX,
    _depth_state,
    _optical_axis,
    _solve,
    _uncentre,
    moments,
)
from ncsm.csm.model import srt
from ncsm.csm.targeting import closest, search_grid, signed_distance, trace_coefficients
from ncsm.csm.weights import proximity_weight
from ncsm.errors import EstimationError
from ncsm.jit import kernel
from ncsm.kinematics import link_points
from ncsm.sensors.camera import to_camera_frame
from ncsm.sensors.vision import VisualSample
from ncsm.smallmat import solve_normal

Array = NDArray[np.float64]

WEIGHT_FLOOR = 1e-3  # every sample keeps at least this weight: far samples still pin the model's scale
ROW_GRID = 64  # coarse points over the joint range when looking for the trace point on B's row
# A stored row: the 40 distinct numbers of a unit-weight sample's moments (6, 10). With W = I the W_yy row
# equals the W_xx row and the W_xy row is zero, exactly (``moments``): kept are the rows W_xx, (W x)_x,
# (W x)_y and xᵀW x, so a refit streams two thirds of the memory (its weighted sum is the largest part).
ROW_SIZE = 4 * N_MU
_KEPT = (W_XX, WX_X, WX_Y, XWX)  # the moment rows a stored row holds, in order


@kernel
def _expand(row: Array) -> Array:
    """The moments (6, 10) of a stored row (ROW_SIZE,) (a sum of unit-weight samples' rows)."""
    M = np.zeros((6, N_MU))
    for a in range(N_MU):
        M[W_XX, a] = M[W_YY, a] = row[a]
        M[WX_X, a], M[WX_Y, a], M[XWX, a] = row[N_MU + a], row[2 * N_MU + a], row[3 * N_MU + a]
    return M


@kernel
def _add_sample(n: int, theta3: float, uv: Array, principal: Array, pivot: Array, cues_L: Array, theta3_all: Array,
                Q: Array, counts: Array, lo: Array, hi: Array) -> int:
    """Store a sample after the n rows held: per camera the unit-weight moments of its detected cues (their
    ROW_SIZE distinct numbers, ``_expand``) and their count, in a row of Q (J, ·, ROW_SIZE) and counts (J, ·)
    for its θ3; the boxes [lo, hi] (J, 3) grow
    to hold them. uv (J, M, 2): the cue images (px), NaN where missed; positions relative to the pivot
    given (the moments' origin). Returns the rows held now.

    A sample at exactly the θ3 of the last row (the arm parked on its stop while the cart moves) shares
    that row's cue positions and every weight of it, so its moments add into that row: fits stay exact
    and cost in proportion to the distinct arm poses, not to the frames."""
    row = n - 1 if n > 0 and theta3_all[n - 1] == theta3 else n
    if row == n:
        theta3_all[n] = theta3
        Q[:, n] = 0.0
        counts[:, n] = 0
    P = link_points(theta3, pivot, cues_L)
    J, M = uv.shape[0], uv.shape[1]
    Pj, xj = np.empty((M, 3)), np.empty((M, 2))
    for j in range(J):
        k = 0
        for m in range(M):
            if np.isfinite(uv[j, m, 0]) and np.isfinite(uv[j, m, 1]):
                Pj[k], xj[k] = P[m], uv[j, m] - principal[j]
                for i in range(3):
                    lo[j, i] = min(lo[j, i], P[m, i])
                    hi[j, i] = max(hi[j, i], P[m, i])
                k += 1
        counts[j, row] += k
        W = np.zeros((k, 3))
        W[:, 0] = 1.0
        W[:, 2] = 1.0
        Mj = moments(Pj[:k], xj[:k], W)
        for r in range(4):
            for a in range(N_MU):
                Q[j, row, r * N_MU + a] += Mj[_KEPT[r], a]
    return row + 1


@kernel
def _refit(Q: Array, counts: Array, theta3: Array, n: int, theta3_terminal: float, width: float, lo: Array,
           hi: Array, origin: Array, f0: Array, reference: Array, pivot: Array, length: float, warm: bool,
           C: Array, depth_ref: Array, u: Array, axes: Array, traces: Array) -> tuple[Array, Array]:
    """Every camera's flattened fit from its first n per-sample moments Q (J, ·, ROW_SIZE), weighted toward
    θ3_terminal (Gaussian of ``width`` rad, floor WEIGHT_FLOOR; uniform when NaN): ``estimate_moments``
    for J cameras in one call, warm-started (if ``warm``) from the flattening states in u (J, 4) and on
    the branches of ``axes`` (J, 3).

    When every camera fits, C (J, 6), depth_ref (J,), u, axes and traces (J, 3, 2) are updated in place;
    returns the status (J,) and error payload (J, 2) of each camera."""
    J = Q.shape[0]
    w = np.empty(n)
    for i in range(n):
        w[i] = 1.0 if np.isnan(theta3_terminal) else max(proximity_weight(theta3[i], theta3_terminal, width),
                                                         WEIGHT_FLOOR)
    status = np.zeros(J, dtype=np.int64)
    payload = np.zeros((J, 2))
    C_new, depth_new, u_new = np.zeros((J, 6)), np.zeros(J), np.zeros((J, 4))
    empty2, empty3 = np.zeros((0, 2)), np.zeros((0, 3))
    ref = reference - origin
    for j in range(J):
        M = np.zeros(ROW_SIZE)
        n_pos = 0
        for i in range(n):
            n_pos += counts[j, i]
            for k in range(ROW_SIZE):
                M[k] += w[i] * Q[j, i, k]
        Mj = _expand(M)
        out = _solve(Mj, n_pos, lo[j], hi[j], axes[j], True, True, f0[j], ref, 1e-10, 100, empty3, empty2, empty3, 0,
                     1.0, u[j], warm)
        status[j] = out[0]
        payload[j] = out[1]
        if out[0] != OK:
            continue
        Cc, N6, c, u_new[j] = out[2], out[3], out[4], out[10]
        C_new[j], condition, _ = _uncentre(Cc, N6, c, origin)
        if not condition <= CONDITION_LIMIT:
            status[j], payload[j, 0] = NOT_IDENTIFIABLE, condition
            continue
        depth_new[j] = _depth_state(u_new[j], c, ref)[2]
    if np.all(status == OK):
        C[:], depth_ref[:], u[:] = C_new, depth_new, u_new
        for j in range(J):
            axes[j] = _optical_axis(C_new[j])
        traces[:] = trace_coefficients(C_new, pivot, length)
    return status, payload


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
def _perceive(T: Array, Cs: Array, depth_ref: Array, reference: Array, x: Array, principal: Array, grid: Array,
              with_rows: bool) -> tuple[bool, Array]:
    """``CameraSpaceEstimator.perceive`` for traces T (J, 3, 2), fits Cs (J, 6) flattened to depths Z_r (J,)
    at ``reference`` and B's images x (J, 2) relative to the principal points (J, 2); the joint limits'
    ``search_grid``. Its answers come packed in one array (3 + 6J,): p_KB, closest (J, 2), δ (J,), θ3 (J,),
    the row points (J, 2) (one array to hand back to Python instead of five: this runs at every frame)."""
    J = T.shape[0]
    out = np.empty(3 + 6 * J)
    ok, p_KB = _locate(Cs, depth_ref, reference, x)
    out[:3] = p_KB
    lo, hi = grid[0, 0], grid[-1, 0]
    c0, d0, t0, r0 = 3, 3 + 2 * J, 3 + 3 * J, 3 + 4 * J  # where closest, δ, θ3 and the row points start
    out[r0:] = np.nan
    for j in range(J):
        Tj = T[j:j + 1]
        delta, theta = signed_distance(Tj, grid, x[j])
        out[d0 + j], out[t0 + j] = delta, theta
        tip = _tip_image(Tj, theta)
        out[c0 + 2 * j], out[c0 + 2 * j + 1] = tip[0] + principal[j, 0], tip[1] + principal[j, 1]
        if with_rows:
            found, th_row = _row_point(Tj, lo, hi, x[j, 1])
            if found:
                tip = _tip_image(Tj, th_row)
                out[r0 + 2 * j], out[r0 + 2 * j + 1] = tip[0] + principal[j, 0], tip[1] + principal[j, 1]
    return ok, out


@kernel
def _solve_joint(T: Array, grid: Array, x: Array) -> float:
    """``closest``'s θ3 (rad) alone, for traces T (J, 3, 2) and B's images x (J, 2) relative to the principal
    points (``CameraSpaceEstimator.solve_joint``: at every frame of the engagement)."""
    return closest(T, grid, x)[0]


@kernel
def _tip_image(T: Array, theta3: float) -> Array:
    """The tip's model image (2,) at θ3 for one camera's trace T (1, 3, 2), relative to the principal point."""
    return T[0, 0] + T[0, 1] * math.cos(theta3) + T[0, 2] * math.sin(theta3)


@kernel
def _locate(Cs: Array, depth_ref: Array, reference: Array, x: Array) -> tuple[bool, Array]:
    """B in K (3,) from its images x (J, 2) through models flattened at one reference (3,) to depths Z_r (J,)
    (``CameraSpaceEstimator.locate``)."""
    J = Cs.shape[0]
    M = np.empty((2 * J, 3))
    y = np.empty(2 * J)
    for j in range(J):
        S = srt(Cs[j])
        s = Cs[j, 0] ** 2 + Cs[j, 1] ** 2 + Cs[j, 2] ** 2 + Cs[j, 3] ** 2
        r3 = S[2] / s
        Zr = depth_ref[j]
        r3_ref = r3[0] * reference[0] + r3[1] * reference[1] + r3[2] * reference[2]
        for i in range(2):
            for k in range(3):
                M[2 * j + i, k] = Zr * S[i, k] - x[j, i] * r3[k]
            y[2 * j + i] = x[j, i] * (Zr - r3_ref) - Zr * Cs[j, 4 + i]
    return solve_normal(M, y, 1e-9)


class CameraSpaceEstimator:
    """Samples and per-camera CSM fits, all from the belief's nominal arm and cameras."""

    def __init__(self, belief: Belief, width_deg: float | None = None) -> None:
        self.b = belief
        self.width = math.radians(width_deg if width_deg is not None else belief.control.terminal_width_deg)
        self.limits = belief.arm.limits
        self._grid = search_grid(*self.limits)  # the trace searches' first points (``closest``)
        n_cam = len(belief.cameras)
        self._principal = np.stack([cam.principal_px for cam in belief.cameras])  # (n_cam, 2)
        self._origin = belief.arm.pivot.copy()  # positions are stored relative to it (well-conditioned sums)
        self._pivot_rel = np.zeros(3)
        self._cues_L = np.ascontiguousarray(belief.arm.cues_L)
        self._n = 0  # rows of per-sample moments held (one per distinct arm pose in a row)
        self._samples = 0
        self._theta3 = np.empty(256)
        self._Q = np.empty((n_cam, 256, ROW_SIZE))  # per camera and sample: unit-weight moments (``_expand``)
        self._counts = np.empty((n_cam, 256), dtype=np.int64)  # detected cues
        self._lo = np.full((n_cam, 3), np.inf)
        self._hi = np.full((n_cam, 3), -np.inf)
        # The current fits (``fit`` updates them in place): C (n_cam, 6), Z_r (n_cam,) of the reference, its
        # flattening state u (n_cam, 4) and the tip-image coefficients of the traces (n_cam, 3, 2).
        self._fitted = False
        self._fit_C = np.zeros((n_cam, 6))
        self._depth_ref = np.zeros(n_cam)
        self._u = np.zeros((n_cam, 4))
        self._reference = np.zeros(3)
        self._fit_traces = np.zeros((n_cam, 3, 2))
        # The branch of every fit: the nominal cameras' optical axes, then the previous fits'.
        self._axes = np.stack([np.asarray(cam.R_KC, dtype=float)[:, 2] for cam in belief.cameras])
        self.focal_px = np.array([cam.focal_px for cam in belief.cameras], dtype=float)  # f0, refined from data

    @property
    def n_samples(self) -> int:
        return self._samples

    @property
    def C(self) -> np.ndarray | None:
        """(n_cam, 6) current C of every camera, or None before the first fit."""
        return self._fit_C.copy() if self._fitted else None

    @property
    def _C(self) -> Array | None:
        return self._fit_C if self._fitted else None

    @property
    def _traces(self) -> Array | None:
        return self._fit_traces if self._fitted else None

    def add(self, sample: VisualSample) -> None:
        """Store a sample's arm angle (encoder) and cue images."""
        n = self._n
        if n == len(self._theta3):  # grow by doubling
            self._theta3 = np.concatenate([self._theta3, np.empty(n)])
            self._Q = np.concatenate([self._Q, np.empty_like(self._Q)], axis=1)
            self._counts = np.concatenate([self._counts, np.empty_like(self._counts)], axis=1)
        self._n = _add_sample(n, sample.encoders.theta3, sample.cues_uv, self._principal, self._pivot_rel,
                              self._cues_L, self._theta3, self._Q, self._counts, self._lo, self._hi)
        self._samples += 1

    def forget(self, c: int) -> None:
        """Drop every sample of camera c (its pose changed: they describe another camera). Its C is refitted
        from the samples that come after (a new sweep); until then the last fit stands as the warm start."""
        self._Q[c, :self._n] = 0.0
        self._counts[c, :self._n] = 0
        self._lo[c], self._hi[c] = np.inf, -np.inf

    def tip(self, theta3: np.ndarray | float) -> np.ndarray:
        return self.b.arm.tip(theta3)

    def _moments(self, c: int) -> Moments:
        """Camera c's samples with uniform weight."""
        n = self._n
        return Moments(M=_expand(self._Q[c, :n].sum(axis=0)), n_positive=int(self._counts[c, :n].sum()),
                       lo=self._lo[c], hi=self._hi[c], origin=self._origin)

    def _reference_at(self, theta3_terminal: float | None) -> np.ndarray:
        """The flattening reference: the nominal tip at the terminal θ3 (mid-range if None)."""
        lo, hi = self.limits
        return self.tip(0.5 * (lo + hi) if theta3_terminal is None else theta3_terminal)

    def _initial(self, c: int, ref: np.ndarray) -> np.ndarray:
        """Branch choice: the previous fit, or the nominal camera's weak perspective at the reference."""
        if self._C is not None:
            return self._C[c]
        cam = self.b.cameras[c]
        return initial_from_camera(cam.R_KC, cam.p_KO, cam.focal_px, float(to_camera_frame(cam, ref)[2]))

    def fit(self, theta3_terminal: float | None, width: float | None = None) -> None:
        """Refit every camera's C (paper Γ*), weighted toward ``theta3_terminal`` by a bell of ``width`` (rad;
        None: the estimator's, ``terminal_width_deg``) and flattened at the tip there.

        Warm-started from the previous fits (their flattening states), which a refit after a few more
        samples barely moves. Raises EstimationError naming the camera that cannot be fitted."""
        ref = self._reference_at(theta3_terminal)
        arm = self.b.arm
        status, payload = _refit(self._Q, self._counts, self._theta3, self._n,
                                 math.nan if theta3_terminal is None else theta3_terminal,
                                 self.width if width is None else width, self._lo,
                                 self._hi, self._origin, self.focal_px, ref, arm.pivot, arm.length, self._fitted,
                                 self._fit_C, self._depth_ref, self._u, self._axes, self._fit_traces)
        for c in range(len(status)):
            if status[c] != OK:
                raise EstimationError(f"camera {self.b.camera_names[c]}: " + _MESSAGES[status[c]].format(*payload[c]))
        self._fitted = True
        self._reference = ref

    def calibrate_focal(self, theta3_terminal: float | None) -> None:
        """Replace each camera's f0 by the focal length the samples' perspective implies (``estimate_focal``).

        Uses every sample with uniform weight (the widest depth spread); the
        nominal f is only the starting bracket. Does nothing with
        ``[control] focal = "nominal"``. Removes the nominal focal
        error's effect on flattening instead of living with it.
        """
        if self.b.control.focal == "nominal":
            return
        ref = self._reference_at(theta3_terminal)
        for c in range(len(self.b.cameras)):
            self.focal_px[c] = estimate_focal(self._moments(c), self._initial(c, ref), ref,
                                              self.b.cameras[c].focal_px).focal_px

    # ------------------------------------------------------------ questions in pixels

    def perceive(self, b_uv: np.ndarray, with_rows: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                                     np.ndarray]:
        """From B's image ``b_uv`` (n_cam, 2) px: B's position in K (``locate``), and per camera the tip's trace
        point nearest to it (n_cam, 2) px, Fig. 2's δ (n_cam,) px and its θ3 (n_cam,) rad, and, if
        ``with_rows``, the trace point on B's image row (n_cam, 2) px (NaN where the trace does not span
        it, or not asked for)."""
        assert self._traces is not None and self._C is not None
        ok, out = _perceive(self._traces, self._C, self._depth_ref, self._reference,
                            np.ascontiguousarray(b_uv - self._principal), self._principal, self._grid, with_rows)
        if not ok:
            raise EstimationError("the camera models do not triangulate B")
        J = len(self._principal)
        return out[:3], out[3:3 + 2 * J].reshape(J, 2), out[3 + 2 * J:3 + 3 * J], out[3 + 3 * J:3 + 4 * J], \
            out[3 + 4 * J:].reshape(J, 2)

    def locate(self, b_uv: np.ndarray) -> np.ndarray:
        """B's position in K (m) from its image in every camera (px), through the flattened models.

        A flattened fit is the weak-perspective image at depth Z_r of the point
        P_ref; the pinhole it stands for images P at x = Z_r·h*(P, C)/Z(P) with
        Z(P) = Z_r + r3·(P − P_ref). That relation is linear in P:
        (Z_r A − x r3ᵀ) P = x (Z_r − r3·P_ref) − Z_r (C5, C6), two rows per
        camera, solved by least squares. Unlike the affine ``ncsm.csm.locate``,
        it stays right for a target metres deeper than the samples.
        """
        assert self._C is not None
        ok, p = _locate(self._C, self._depth_ref, self._reference, np.ascontiguousarray(b_uv - self._principal))
        if not ok:
            raise EstimationError("the camera models do not triangulate B")
        return p

    def cue_images(self, theta3: np.ndarray) -> np.ndarray:
        """(n, n_cam, M, 2) px: the nominal cues' model images at the joint angles ``theta3`` (n,) rad, through
        each camera's flattened C as the pinhole it stands for (``locate``): x = Z_r·h*(P, C)/Z(P)."""
        assert self._C is not None
        P = self.b.arm.cues(np.asarray(theta3, dtype=float))  # (n, M, 3) m in K
        out = np.empty((P.shape[0], len(self._C), P.shape[1], 2))
        for j, C in enumerate(self._C):
            S = srt(C)
            depth = self._depth_ref[j] + (P - self._reference) @ (S[2] / float(C[:4] @ C[:4]))
            out[:, j] = self._depth_ref[j] * (P @ S[:2].T + C[4:6]) / depth[..., None] + self._principal[j]
        return out

    def coincidence_px(self, b_uv: np.ndarray, theta3: float, slack: float) -> np.ndarray:
        """(n_cam,) px: per camera, how near the tip's model image comes to B's image ``b_uv`` for a θ3 within
        ``slack`` (rad) of ``theta3`` (an encoder reads the arm within a count): the distance to that stretch
        of the trace, as a chord (its sag over a count, ≈ L·slack²/2, is below a micrometre)."""
        assert self._traces is not None
        T = self._traces
        a, e = (T[:, 0] + T[:, 1] * math.cos(q) + T[:, 2] * math.sin(q) for q in (theta3 - slack, theta3 + slack))
        b, d = b_uv - self._principal, e - a
        s = np.clip(np.sum((b - a) * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-300), 0.0, 1.0)
        return np.hypot(*(b - a - s[:, None] * d).T)

    def solve_joint(self, b_uv: np.ndarray) -> float:
        """θ3 that best puts the tip on B's image in all cameras (least squares over cameras)."""
        assert self._traces is not None
        return _solve_joint(self._traces, self._grid, np.ascontiguousarray(b_uv - self._principal))
