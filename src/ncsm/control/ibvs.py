"""The IBVS baseline (``[control] method = "ibvs"``): image-based visual servoing of the cart and the arm.

The features are the tip's and B's image points in every camera; the error is
e = s_tip − s_B (2·n_cam, px) and the command q̇ = −λ(‖e‖) L⁺ e for the joint
rates q = (θ_left, θ_right, θ3) (rad/s), Chaumette & Hutchinson's law with
ViSP's adaptive gain. L is the interaction matrix of the cart and the arm
(docs/baselines.md):

    L = [ −J_B  |  J_tip ],   J_B = ∂s_B/∂θ_wheels (the paper's 4×2 image Jacobian),
                             J_tip = Π(p_tip) · ∂p_tip/∂θ3,

built, as IBVS does, from the nominal cameras (pose and f: Π is each camera's
pinhole Jacobian ∂(u, v)/∂p_K), the nominal wheel radius and track, B's
nominal depth (triangulated through the nominal cameras) and the nominal arm.
The cameras ride on the cart, so the tip's images depend on θ3 only and B's on
the cart's motion only. No camera-space model is estimated; at convergence
(e = 0 in two cameras) the tip is on B whatever L's errors, which only shape
the path.

The tip carries no cue: its image is the centroid of its cues' images plus
the cue-to-tip offset the nominal cameras predict for the nominal arm at the
encoder's θ3 (``tip_images``; an affine map from the cues' link-plane
coordinates errs by ≈ 1 px at the default mast, perspective over the link).
That offset is where the nominal model's errors reach IBVS's precision (ViSP:
sub-millimetre IBVS needs the extrinsics from calibration). What IBVS meets
in practice:

* the tip is out of the images at the start (arm raised, cues off the far
  targets' rows): a coarse approach with the nominal model first (the
  calibrated baseline's ``Approach``), then the arm is raised to just above
  the nominal θ3* (``probe_deg[1]`` beside it) before servoing;
* the arm can hide B near closure: B's last image stands in; while B is
  hidden the wheels stop (the remembered image is exact while the cart
  stands) and the arm alone servos; a look-then-move step of the wheels moves
  the remembered image by odometry. In rendered frames the cues' blobs hide B
  from the moment the tip is beside it, so the base cannot finish aligning and
  the run ends in ``timeout`` (docs/baselines.md);
* noise: a continuous servo never reads an error below the frames' scatter,
  so below ``ibvs_fine_px`` it becomes look-then-move (averaged e, full steps
  −L⁺ē) with the maneuver's stop rule.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ncsm.control.base_geometry import image_jacobian, moved_image, pinhole_jacobian, target_point_rates
from ncsm.control.base_strategies import saturate
from ncsm.control.phases import NO_RATES, SETTLE_S, Context, FrameAverage, Move, Step
from ncsm.control.stopping import Evidence
from ncsm.sensors.camera import CameraModel, project
from ncsm.sensors.vision import Encoders, VisualSample
from ncsm.trajectory import Quintic


def tip_images(cams: Sequence[CameraModel], cues_uv: np.ndarray, cues_K: np.ndarray, tip_K: np.ndarray) -> np.ndarray:
    """The tip's image (n_cam, 2) px in every camera: the centroid of its cues' measured images ``cues_uv``
    (n_cam, M, 2) plus the offset from the cues' centroid to the tip that the cameras ``cams`` predict for
    the cue and tip positions ``cues_K`` (M, 3) and ``tip_K`` (3,) in K (the nominal arm at the encoder's
    θ3). Exact when the cameras and arm are; NaN where a cue is missing."""
    out = np.empty((len(cams), 2))
    for c, cam in enumerate(cams):
        predicted = project(cam, np.vstack([cues_K, tip_K]))[0]
        out[c] = cues_uv[c].mean(axis=0) + predicted[-1] - predicted[:-1].mean(axis=0)
    return out


def interaction_matrix(cams: np.ndarray, p_KB: np.ndarray, tip_K: np.ndarray, dtip_dtheta3: np.ndarray,
                       r: float, b: float) -> np.ndarray:
    """L (2·n_cam, 3): ∂(s_tip − s_B)/∂(θ_left, θ_right, θ3), px per rad, from the cameras' table ``cams``
    (``camera_table``), B at p_KB and the tip at tip_K in K (m), ∂p_tip/∂θ3 (m/rad) and the wheel radius and
    track (m)."""
    n_cam = cams.shape[0]
    L = np.empty((2 * n_cam, 3))
    L[:, :2] = -image_jacobian(cams, p_KB, r, b)
    for j in range(n_cam):
        L[2 * j:2 * j + 2, 2] = pinhole_jacobian(cams, j, tip_K) @ dtip_dtheta3
    return L


def adaptive_gain(error_px: float, gain: tuple[float, float, float]) -> float:
    """ViSP's adaptive gain λ(x) = λ∞ + (λ0 − λ∞)·exp(−|λ'0|·x / |λ0 − λ∞|), 1/s, for ‖e‖ = x px, with
    ``gain`` = (λ0 at x = 0, λ∞ far away, |λ'0| the slope at 0 in 1/(s·px))."""
    at_zero, far, slope = gain
    span = at_zero - far
    if span == 0.0:
        return far
    return far + span * math.exp(-slope * error_px / abs(span))


class Features:
    """The IBVS features of each frame, with B's last image standing in (moved by odometry when the wheels
    turn) while the arm hides it. ``error`` is e = s_tip − s_B (n_cam, 2) px, None when the tip is not
    measurable. Starts from the last sample that saw B."""

    def __init__(self, ctx: Context, enc: Encoders) -> None:
        assert ctx.latest is not None
        self.b_uv = ctx.compensated_target(ctx.latest, enc)  # B's image (n_cam, 2) px, as of ``wheels``
        self.wheels = enc.wheel_angles.copy()
        self.hidden = 0  # consecutive frames B was not seen in every camera

    def error(self, ctx: Context, sample: VisualSample, enc: Encoders) -> np.ndarray | None:
        if sample.sees_target:
            self.b_uv, self.wheels, self.hidden = ctx.compensated_target(sample, enc), enc.wheel_angles.copy(), 0
        else:
            self.hidden += 1
            d1, d2 = (enc.wheel_angles - self.wheels).tolist()
            if d1 or d2:
                m = ctx.motion
                self.b_uv = moved_image(ctx.cams, self.b_uv, ctx.est.locate(self.b_uv), d1, d2, m.r, m.b)
                self.wheels = enc.wheel_angles.copy()
        if not np.all(np.isfinite(sample.cues_uv)):
            return None
        arm, theta3 = ctx.belief.arm, sample.encoders.theta3
        return tip_images(ctx.belief.cameras, sample.cues_uv, arm.cues(theta3), arm.tip(theta3)) - self.b_uv


def _tip_rate(ctx: Context, theta3: float) -> np.ndarray:
    """∂p_tip/∂θ3 (3,) m/rad of the nominal arm at θ3, in K."""
    return ctx.belief.arm.length * np.array([-math.sin(theta3), 0.0, math.cos(theta3)])


def _jacobian(ctx: Context, b_uv: np.ndarray, theta3: float) -> np.ndarray:
    """L at B's image ``b_uv`` (its nominal triangulation) and the nominal arm at θ3."""
    m = ctx.motion
    return interaction_matrix(ctx.cams, ctx.est.locate(b_uv), ctx.belief.arm.tip(theta3), _tip_rate(ctx, theta3),
                              m.r, m.b)


def _relative_mm(ctx: Context, b_uv: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """|tip − B displacement| (along x_K, across it) mm that the joint increments dq (rad) would make."""
    m = ctx.motion
    d = _tip_rate(ctx, ctx.arm_plan.goal) * dq[2] - target_point_rates(ctx.est.locate(b_uv), m.r, m.b) @ dq[:2]
    return 1e3 * np.array([abs(d[0]), math.hypot(d[1], d[2])])


class IBVSReach:
    """The cart stands; the arm rises to the side of the nominal θ3* away from θ3 = 0 (``probe_deg[1]``), so
    the tip is beside B in the images, off the surface."""

    label, needs_target = "ibvs", True

    @classmethod
    def start(cls, ctx: Context, t: float) -> IBVSReach:
        assert ctx.latest is not None
        goal = ctx.est.solve_joint(ctx.latest.target_uv)
        side = 1.0 if goal >= 0.0 else -1.0
        lo, hi = ctx.belief.arm.limits
        start = min(max(goal + side * math.radians(ctx.cfg.probe_deg[1]), lo), hi)
        ctx.arm_plan = ctx.arm_plan.replan(t, start, 0.3, ctx.cfg.arm_rate)
        return cls()

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        if not ctx.arm_plan.done(t) or not samples:
            return Step(NO_RATES, self)
        return Step(NO_RATES, IBVSServo(Features(ctx, enc)))

    def hold_until(self, ctx: Context, t: float) -> float:
        return ctx.arm_plan.t0 + ctx.arm_plan.T if not ctx.arm_plan.done(t) else -math.inf


class IBVSServo:
    """Continuous IBVS of the cart and the arm together, q̇ = −λ(‖e‖) L⁺ e at every frame (wheel rates
    saturated like the approach's, the arm's rate to ``arm_rate``); below ``ibvs_fine_px`` look-then-move."""

    label, needs_target = "ibvs", False  # the arm may hide B: ``Features`` remembers it

    def __init__(self, features: Features) -> None:
        self.features = features
        self.rates = np.zeros(2)
        self.tipless = 0  # consecutive frames without every cue of the tip in every camera

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        cfg = ctx.cfg
        if not samples:
            return Step(self.rates, self)
        e = self.features.error(ctx, samples[-1], enc)
        if e is None:  # the tip's cues are not all in view: stand and wait for them (bounded)
            self.tipless += 1
            self.rates = np.zeros(2)
            if self.tipless >= cfg.lost_frames:
                return Step(NO_RATES, self, "lost-target", f"the tip's cues not in every camera for {self.tipless} frames")
            return Step(self.rates, self)
        self.tipless = 0
        error = float(np.max(np.hypot(e[:, 0], e[:, 1])))
        ctx.record(t, self.label, np.hypot(e[:, 0], e[:, 1]), error)
        if error < cfg.ibvs_fine_px:
            self.rates = np.zeros(2)
            ctx.arm_plan = ctx.arm_plan.replan(t, enc.theta3, 0.2, cfg.arm_rate)
            return Step(NO_RATES, IBVSLook(t, self.features))
        L = _jacobian(ctx, self.features.b_uv, enc.theta3)
        gain = adaptive_gain(error, cfg.ibvs_gain)
        m = ctx.motion
        if self.features.hidden:
            # B is hidden (the arm near closure): its remembered image is exact only while the cart stands,
            # so the wheels stop and the arm alone servos, on L's θ3 column.
            q_dot = np.array([0.0, 0.0, -gain * float(L[:, 2] @ e.ravel()) / float(L[:, 2] @ L[:, 2])])
        else:
            q_dot = -gain * np.linalg.pinv(L) @ e.ravel()
        self.rates = saturate(q_dot[:2], m.r, m.b, cfg.speed, cfg.yaw_rate)
        arm_rate = max(-cfg.arm_rate, min(cfg.arm_rate, float(q_dot[2])))
        horizon = 2.0 / ctx.belief.vision_rate_hz  # the arm's reference ramps toward where this rate leads
        q_ref = ctx.arm_plan.evaluate(t)[0]
        lo, hi = ctx.belief.arm.limits
        ctx.arm_plan = ctx.arm_plan.replan(t, min(max(q_ref + arm_rate * horizon, lo), hi), horizon, cfg.arm_rate)
        return Step(self.rates, self)

    def hold_until(self, ctx: Context, t: float) -> float:
        return math.inf


class IBVSLook:
    """Cart and arm stand; e is averaged over frames until its standard error is below ``precision_px``;
    then the stop rule decides: engaged (the tip is on B), or a full step Δq = −L⁺ē of wheels and arm."""

    label, needs_target = "ibvs", False

    def __init__(self, t: float, features: Features) -> None:
        self.t0 = t
        self.frames = FrameAverage()
        self.features = features

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        cfg = ctx.cfg
        if not ctx.arm_plan.done(t):
            return Step(NO_RATES, self)
        for s in samples:
            e = self.features.error(ctx, s, enc)
            if e is not None and s.t_taken >= max(self.t0, ctx.arm_plan.t0 + ctx.arm_plan.T) + SETTLE_S:
                self.frames.add(e)
        n = self.frames.n
        if n < cfg.average_frames or (n < cfg.max_average_frames and self.frames.standard_error > cfg.precision_px):
            return Step(NO_RATES, self)
        e = self.frames.mean
        error = float(np.max(np.hypot(e[:, 0], e[:, 1])))
        ctx.record(t, self.label, np.hypot(e[:, 0], e[:, 1]), error)
        L = _jacobian(ctx, self.features.b_uv, enc.theta3)
        dq = -np.linalg.pinv(L) @ e.ravel()
        evidence = Evidence(error, ctx.stop.resolution(self.frames.standard_error),
                            _relative_mm(ctx, self.features.b_uv, dq))
        verdict = ctx.judge(t, t - self.t0, evidence)
        if verdict.kind == "converged":
            return Step(NO_RATES, self, "engaged")
        if verdict.kind == "unconverged":
            return Step(NO_RATES, self, "unconverged", f"IBVS stopped at t = {t:.2f} s: {verdict.reason}")
        if (why := ctx.out_of_steps(error)) is not None:
            return Step(NO_RATES, self, "unconverged", why)
        ctx.steps += 1
        T = max(Move.duration(ctx, dq[:2]), 1.875 * abs(float(dq[2])) / cfg.arm_rate)
        ctx.arm_plan = Quintic.between(t, T, enc.theta3, 0.0, 0.0, enc.theta3 + float(dq[2]))
        then = lambda t_end: IBVSLook(t_end, self.features)  # noqa: E731
        return Move.start(ctx, t, enc, dq[:2], then, T=T, label=self.label).update(ctx, t, enc, samples)

    def hold_until(self, ctx: Context, t: float) -> float:
        return math.inf
