"""The maneuver's phases (paper §3–4), each a small object with its own state.

A phase's ``update`` sees the maneuver's shared memory (``Context``: the
camera-space models, the refined Jacobian, the stop rule, B's latest image)
and one controller call's measurements, and returns a ``Step``: the wheel-rate
command, the phase that follows (itself while it lasts) and, when the maneuver
ends, its status and message. ``hold_until`` says until when the phase's
command stays valid without a new sample (``Command.hold_until``).

    SweepOut → SweepBack → [IdentifyLook ⇄ Move: pure CSM only] → Approach → Look ⇄ Move
                       [first look, arm on the wrong side of θ3 = 0: Move (back off) → Swing → Approach]
                                        ↓ (once)
                           ProbeReach → ProbeSweep → ProbeRetract → Look ⇄ Move → Engage
    any phase that fails → Retract (the arm back to its rest) → the status

The baselines (``ncsm.control.calibrated``, ``ncsm.control.ibvs``) start at Approach and never probe;
IBVS hands over from the approach to its own phases (IBVSReach → IBVSServo → IBVSLook ⇄ Move).
Labels (``Command.phase``, records, plots): sweep, identify, approach, settle (a look), step (a move),
back off (straight away from the wall: before a new sweep, or before the arm changes side), swing (the
arm changes side of θ3 = 0 while the cart stands), probe, engage, retract; ibvs (the IBVS baseline after
its approach).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np

from ncsm.belief import Belief
from ncsm.control.base_geometry import image_jacobian, moved_image, target_point_rates
from ncsm.control.base_strategies import BaseStrategy, BaseView, saturate
from ncsm.control.calibrated import NominalCameraModels
from ncsm.control.camera_models import CameraSpaceEstimator
from ncsm.control.gating import CueGate
from ncsm.control.motion import EstimatedMotion, MotionModel
from ncsm.control.refinement import SecantJacobian, SecantStep
from ncsm.control.stopping import Evidence, StopRule, Verdict, standard_error
from ncsm.jit import kernel
from ncsm.scenario import Control
from ncsm.sensors.vision import Encoders, VisualSample
from ncsm.trajectory import Quintic, WheelPlan

SETTLE_S = 0.15  # s the wheels get to come to rest before frames are averaged
SWEEP_MARGIN = math.radians(1.0)  # rad the sweep keeps from the lower joint limit
WHEEL_ANGLE_GAIN = 8.0  # 1/s: feedback on the wheel-angle plan during a look-then-move step
NO_RATES = (0.0, 0.0)
RESOLVED = 2.0  # a look stops averaging early once its error exceeds this many times its resolution
REST_CLEARANCE_M = 0.02  # m the arm's low rest keeps the tip short of its reach at θ3* (below the pivot)
PROBE_MARGIN_M = 0.002  # m the probe's tip keeps from the surface beyond the base's remaining error
ENGAGE_RESERVE_S = 8.0  # s kept for the engagement when deciding whether another step fits in the time limit
BACK_OFF_MARGIN_M = 0.05  # m backed off beyond what passing θ3 = 0 needs (the model errors, the surface's slant)
ASIDE_MARGIN_DEG = 1.0  # deg a goal θ3* may lie on the far side of θ3 = 0 from the arm's rest (``wrong_side``)
SWEEP_CLEARANCE_M = 0.03  # m a new sweep keeps the farthest reach of the tip short of B's depth (≈ 3× its error)
COINCIDENCE_FACTOR = 5.0  # the end's tip-to-B image distance may be this many times the last look's error (measured ≤ 1.9×)
BLIND_FRAMES = 3  # frames without B the approach bridges on odometry; beyond, the cart stands until B is back
CLEAR_STEP_DEG = 0.5  # deg between the rests ``keep_view_clear`` considers
MAX_ASIDES = 4  # rests ``keep_view_clear`` may choose in one run (each must clear B; a bound, not a budget)


@kernel
def _welford(mean: np.ndarray, m2: np.ndarray, x: np.ndarray, n: int) -> None:
    """Welford's update of a running mean and sum of squared deviations (n_cam, 2), in place, by the n-th
    frame x (a kernel: it runs at every frame of a look)."""
    for c in range(x.shape[0]):
        for i in range(x.shape[1]):
            d = x[c, i] - mean[c, i]
            mean[c, i] += d / n
            m2[c, i] += d * (x[c, i] - mean[c, i])


class FrameAverage:
    """Running mean and scatter of B's images over the frames of one look (Welford's update: O(1) a frame)."""

    def __init__(self) -> None:
        self.n = 0
        self._mean: np.ndarray | None = None
        self._m2: np.ndarray | None = None

    def add(self, b_uv: np.ndarray) -> None:
        """One frame's image of B (n_cam, 2), px."""
        self.n += 1
        if self._mean is None:
            self._mean, self._m2 = b_uv.astype(float), np.zeros_like(b_uv, dtype=float)
            return
        _welford(self._mean, self._m2, b_uv, self.n)

    @property
    def mean(self) -> np.ndarray:
        """(n_cam, 2) the frames' mean, px."""
        assert self._mean is not None
        return self._mean.copy()

    @property
    def max_std(self) -> float:
        """The largest sample standard deviation (ddof 1) over the image coordinates, px (needs n ≥ 2)."""
        assert self._m2 is not None and self.n >= 2
        return math.sqrt(max(self._m2.ravel().tolist()) / (self.n - 1))  # (plain floats: at every frame)

    @property
    def standard_error(self) -> float:
        """Standard error of the mean's worst coordinate, px (0 with fewer than two frames)."""
        return standard_error(self.max_std, self.n) if self.n >= 2 else 0.0


@dataclass
class Context:
    """The maneuver's memory, shared by its phases (belief and estimates only, never truth)."""

    belief: Belief
    strategy: BaseStrategy
    est: CameraSpaceEstimator | NominalCameraModels  # CSM's estimated models, or the calibrated baseline's
    cams: np.ndarray  # the nominal cameras' table (``camera_table``), for the image Jacobian
    rest: float  # rad: the arm "out of the way" (raised; below θ3* for a B below the pivot: ``stand_aside``)
    sweep_low: float  # rad: the sweep's far end, off the hard stop
    arm_plan: Quintic
    motion: MotionModel  # the wheel radius and track as believed: nominal, or learned (pure CSM)
    refinement: SecantJacobian | None
    stop: StopRule
    gate: CueGate  # rejects spurious cue detections, notices a camera that moved
    latest: VisualSample | None = None  # the last sample that saw B in every camera
    missing: int = 0  # consecutive samples without B in some camera
    p_KB: np.ndarray | None = None  # B's estimated position in K, m
    theta3_goal: float | None = None
    b_avg: np.ndarray | None = None  # the last look's averaged image of B (n_cam, 2), px
    last_error: float | None = None  # the last look's error, px
    steps: int = 0  # look-then-move steps taken
    step_scale: float = 1.0  # fraction of the strategy's Δθ a move executes (``next_step_scale``)
    probed: bool = False  # the terminal probe has been done (drives when the stop rule may engage)
    aside: bool = False  # the arm's rest has been chosen for B's side of θ3 = 0 (``stand_aside``)
    below: bool = False  # and it is below θ3* (B below the pivot), not raised above it
    asides: int = 0  # rests chosen to keep the cues' images off B's (``keep_view_clear``)
    side_checked: bool = False  # the side has been checked at the goal (``change_side``: once)
    changed_side: bool = False  # and it was wrong: the cart backed off and the arm swung over
    resweeps: int = 0  # sweeps after a camera moved
    theta3_count: float = 0.0  # rad: the arm encoder's resolution as its readings show it (0 until a step is seen)
    wheel_count: float = 0.0  # rad: the wheel encoders' resolution, likewise
    _read: tuple[float, float, float] = (math.nan, math.nan, math.nan)  # the previous readings: wheels, θ3
    log: dict[str, list] = field(default_factory=lambda: {"t": [], "error_px": [], "delta": [], "phase": []})

    @property
    def cfg(self) -> Control:
        return self.belief.control

    def read_encoders(self, enc: Encoders) -> None:
        """Learn the encoders' resolution from their readings: the smallest change between two of them (a
        counter changes by whole counts; exact readings by less than any tolerance)."""
        # Plain floats: this runs at every controller call.
        w1, w2 = enc.wheel_angles.tolist()
        r1, r2, r3 = self._read
        self._read = (w1, w2, enc.theta3)
        if w1 != r1 or w2 != r2:  # a wheel moved (or the first reading): its change may be the smallest yet
            self.wheel_count = _smallest_step(_smallest_step(self.wheel_count, abs(w1 - r1)), abs(w2 - r2))
        if enc.theta3 != r3:
            self.theta3_count = _smallest_step(self.theta3_count, abs(enc.theta3 - r3))

    def arm_tolerance(self) -> float:
        """How close θ3 must come to its goal (rad): ``engage_tolerance_deg``, or one count of the encoder if
        that is coarser (a reading cannot be closer than that)."""
        return max(math.radians(self.cfg.engage_tolerance_deg), self.theta3_count)

    def model_jacobian(self, p_KB: np.ndarray) -> np.ndarray:
        """J at B's position p_KB (K, m) from the nominal cameras and the motion model, before refinement."""
        return image_jacobian(self.cams, p_KB, self.motion.r, self.motion.b)

    def view(self, b_uv: np.ndarray) -> BaseView:
        """What the strategy sees for B's image ``b_uv`` (n_cam, 2): traces from C, the refined J."""
        p_KB, closest, delta, theta, row = self.est.perceive(b_uv, self.strategy.uses_rows)
        J = self.model_jacobian(p_KB)
        if self.refinement is not None:
            J = self.refinement.jacobian(J, p_KB)
        m = self.motion
        return BaseView(b_uv, closest, delta, theta, row, J, p_KB, self.belief.arm.reach(float(p_KB[2])), m.r, m.b)

    def record(self, t: float, label: str, delta: np.ndarray, error_px: float) -> None:
        """Log one evaluation: the per-camera errors (px: δ, or IBVS's |e|) and the strategy's error."""
        self.log["t"].append(t)
        self.log["error_px"].append(error_px)
        self.log["delta"].append(delta)
        self.log["phase"].append(label)

    def refit(self, width: float | None = None) -> None:
        """Re-estimate C, weighted toward the terminal joint angle (the goal, else B's height) with a bell of
        ``width`` (rad; None: ``terminal_width_deg``)."""
        theta_terminal = self.theta3_goal
        if theta_terminal is None and self.p_KB is not None:
            theta_terminal = self.belief.arm.theta3_for_height(float(self.p_KB[2]))
        self.est.fit(theta_terminal, width)

    def engage_width(self) -> float:
        """The weighting's width while the arm engages (rad, ``engage_width_deg``): by then the probe has put
        samples near θ3*, and a narrow bell lets them decide the local layout of the arm that a wider fit
        must compromise on (a nominal arm-length error stretches the cues along the link, not across it)."""
        return math.radians(self.cfg.engage_width_deg)

    def judge(self, t: float, look_s: float, evidence: Evidence) -> Verdict:
        """The stop rule's verdict on a look that took ``look_s`` (s), with the deadline: when another look
        and move and the engagement would not fit before the time limit, the error now is judged at once."""
        verdict = self.stop.decide(evidence)
        reserve = 2.0 * look_s + ENGAGE_RESERVE_S
        if verdict.kind == "continue" and t + reserve > self.belief.time_limit_s:
            verdict = self.stop.final(evidence, f"no time for another step ({self.belief.time_limit_s - t:.1f} s "
                                                f"left of duration_s, {reserve:.1f} s needed)")
        return verdict

    def out_of_steps(self, error_px: float) -> str | None:
        """Why no further look-then-move step may be taken (``max_fine_steps`` spent), or None."""
        if self.steps < self.cfg.max_fine_steps:
            return None
        return f"{self.cfg.max_fine_steps} look-then-move steps (max_fine_steps) left {error_px:.4f} px"

    def stand_aside(self, t: float) -> None:
        """Once B is located (the cart still far): a B below the pivot (θ3* < 0) must be engaged from below,
        since on the way down from the raised rest the tip passes θ3 = 0, its farthest reach, which at the
        final pose lies L(1 − cos θ3*) beyond B (2 mm at −5°). The arm's rest becomes ``probe_deg[0]``
        below the estimated θ3* (more if the tip would stand less than ``REST_CLEARANCE_M`` short of its
        reach at θ3*: the base's steps are not done), reached now, so the probe, its retraction and the
        engagement all come from below and the tip's reach only grows toward B. Chosen metres out, this can
        be wrong where the cart's attitude changes on the way (uneven ground): ``wrong_side`` checks it
        again at the goal."""
        if self.aside or self.p_KB is None:
            return
        self.aside = True
        goal = self.belief.arm.theta3_for_height(float(self.p_KB[2]))
        if goal < 0.0:
            self.rest, self.below = self.rest_for(goal), True
            self.arm_plan = self.arm_plan.replan(t, self.rest, 0.5, self.cfg.arm_rate)

    def rest_for(self, goal: float) -> float:
        """The arm's rest (rad) for a goal θ3* (rad): raised for θ3* ≥ 0, else below it (``stand_aside``)."""
        if goal >= 0.0:
            return self.belief.arm.limits[1]
        below = max(math.radians(self.cfg.probe_deg[0]),
                    probe_clearance_angle(goal, -1.0, self.belief.arm.length, REST_CLEARANCE_M))
        return max(self.sweep_low, goal - below)

    def wrong_side(self, goal: float) -> bool:
        """Whether the arm rests on the side of θ3 = 0 that a goal θ3* (rad) is ``ASIDE_MARGIN_DEG`` or more
        away from: the probe and the engagement would then pass the tip's farthest reach."""
        margin = math.radians(ASIDE_MARGIN_DEG)
        return goal > margin if self.below else goal < -margin

    def rest_range(self) -> tuple[float, float]:
        """The rests (rad, [low, high]) on the arm's side of θ3* that keep the probe's and the engagement's
        approach from that side (``stand_aside``): raised, at least ``probe_deg[0]`` above the goal and with
        the tip ``REST_CLEARANCE_M`` short of its reach at the goal; below, at or under ``rest_for``. The
        goal is the latest θ3*, else the one for B's estimated height. Empty (low > high) if no rest fits."""
        lo, hi = self.belief.arm.limits
        assert self.p_KB is not None
        goal = self.theta3_goal if self.theta3_goal is not None else self.belief.arm.theta3_for_height(
            float(self.p_KB[2]))
        if self.below:
            return self.sweep_low, self.rest_for(min(goal, 0.0))
        above = max(math.radians(self.cfg.probe_deg[0]),
                    probe_clearance_angle(goal, 1.0, self.belief.arm.length, REST_CLEARANCE_M))
        return max(goal + above, lo), hi

    def cue_gap(self, enc: Encoders) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """How near (px) a cue's image comes to where B's is now (the latest sighting moved by the wheel
        turns since) in any camera, with the cues' images now (n_cam, M, 2) (their tracks in ``gate``; the
        model's where a cue has none), the model's (``est.cue_images``) and B's (n_cam, 2); +inf before B is
        located."""
        if self.latest is None or self.p_KB is None:
            return math.inf, np.empty(0), np.empty(0), np.empty(0)
        model = self.est.cue_images(np.array([enc.theta3]))[0]
        tracked = self.gate.predict(enc.theta3)
        now = np.where(np.isfinite(tracked), tracked, model)
        b = self.compensated_target(self.latest, enc)
        return float(_least_gap(now[None], b)[0]), now, model, b

    def behind_arm(self, enc: Encoders) -> bool:
        """Whether B's image is where the arm's cues would hide it (``cue_gap`` below ``cue_clearance_px``)."""
        return self.cue_gap(enc)[0] < self.cfg.cue_clearance_px

    def keep_view_clear(self, t: float, enc: Encoders) -> bool:
        """Uncover B when a cue of the resting arm hides it from a standing cart: a cue's image within
        ``cue_clearance_px`` of B's (``cue_gap``) in some camera moves the rest, within ``rest_range``, to
        the nearest one where every cue's image keeps that far from B's in every camera, else to the one
        farthest from B's if that is farther than now. The cues' images at a rest are their images now moved
        by the model's change between the two joint angles (``est.cue_images``). Whether the arm was sent to
        a new rest; the wait for B (``missing``) starts again when it was."""
        at_rest = self.arm_plan.done(t) and abs(self.arm_plan.goal - self.rest) < 1e-9  # not probing, not IBVS
        if self.asides >= MAX_ASIDES or not at_rest:
            return False
        clearance = self.cfg.cue_clearance_px
        gap, now, model, b = self.cue_gap(enc)
        if gap >= clearance:
            return False
        low, high = self.rest_range()
        if low > high:
            return False
        candidates = np.linspace(low, high, max(2, math.ceil((high - low) / math.radians(CLEAR_STEP_DEG)) + 1))
        gaps = _least_gap(now[None] + self.est.cue_images(candidates) - model[None], b)
        if (clear := np.flatnonzero(gaps >= clearance)).size:
            choice = clear[np.argmin(np.abs(candidates[clear] - self.rest))]
        elif gaps.max() > gap:
            choice = int(np.argmax(gaps))
        else:
            return False
        self.rest = float(candidates[choice])
        self.arm_plan = self.arm_plan.replan(t, self.rest, 0.5, self.cfg.arm_rate)
        self.asides += 1
        self.missing = 0
        return True

    def aim(self, b: np.ndarray, width: float | None = None) -> None:
        """θ3* for B's image ``b`` (px, per camera), with C re-fitted at it (``refit`` with ``width``): solve,
        re-fit weighted and flattened at the new goal, solve again. The fit depends on where it is centred: judged at a goal
        left over from before the last base steps, the trace near B can be off by a tenth of a pixel."""
        self.theta3_goal = self.est.solve_joint(b)
        self.refit(width)
        self.theta3_goal = self.est.solve_joint(b)

    def compensated_target(self, sample: VisualSample, enc: Encoders) -> np.ndarray:
        """B's image now, from a sample taken ``latency`` ago and the wheel turns since (first order in J)."""
        (w1, w2), (s1, s2) = enc.wheel_angles.tolist(), sample.encoders.wheel_angles.tolist()
        d1, d2 = w1 - s1, w2 - s2
        if self.p_KB is None or (d1 == 0.0 and d2 == 0.0):
            return sample.target_uv
        m = self.motion
        return moved_image(self.cams, sample.target_uv, self.p_KB, d1, d2, m.r, m.b)

    def b_jump(self, sample: VisualSample) -> np.ndarray | None:
        """B's image in ``sample`` less where its last sighting and the wheel turns since put it (n_cam, 2) px;
        None before B is located or when the sample does not see it."""
        if not sample.sees_target or self.latest is None or self.p_KB is None:
            return None
        return sample.target_uv - self.compensated_target(self.latest, sample.encoders)

    def back_off_m(self) -> float:
        """How far (m) the cart must back off before the arm may sweep through θ3 = 0, its farthest reach:
        until the nominal tip there stays ``SWEEP_CLEARANCE_M`` short of B's estimated depth in K; 0 if it
        already does (or B is not located yet: the cart is still where it started)."""
        if self.p_KB is None:
            return 0.0
        short = float(self.p_KB[0]) - float(self.belief.arm.tip(0.0)[0])
        return max(0.0, SWEEP_CLEARANCE_M - short)

    def correction_mm(self, view: BaseView, d_theta: np.ndarray) -> np.ndarray:
        """|B's displacement in K| (x, y), mm, that the wheel turns d_theta (rad) would make (first order)."""
        m = self.motion
        return 1e3 * np.abs(target_point_rates(view.p_KB, m.r, m.b)[:2] @ d_theta)


class Step(NamedTuple):
    """A phase's answer to one controller call."""

    rates: tuple[float, float] | np.ndarray  # wheel-rate command, rad/s
    next: Phase
    status: str | None = None  # set when the maneuver ends
    message: str = ""
    wheels: WheelPlan | None = None  # the rates track this plan at the ticks of the hold (``Command.wheels``)


class Phase(Protocol):
    label: str
    needs_target: bool  # B must stay in view (the base moves on it); the arm may hide it otherwise

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step: ...

    def hold_until(self, ctx: Context, t: float) -> float: ...


def _least_gap(cues: np.ndarray, b_uv: np.ndarray) -> np.ndarray:
    """(n,) px: for each of n arm poses, the least distance between a cue's image (n, n_cam, M, 2) and B's
    (n_cam, 2) over cameras and cues (+inf where no cue has an image)."""
    gap = np.hypot(*np.moveaxis(cues - b_uv[None, :, None, :], -1, 0))
    return np.min(np.where(np.isfinite(gap), gap, np.inf), axis=(1, 2))


def _smallest_step(count: float, step: float) -> float:
    """The smaller of ``count`` (0: none seen yet) and ``step`` if it is a change (> 0; NaN: no reading yet)."""
    return step if step > 0.0 and (count == 0.0 or step < count) else count


def _plan_end(ctx: Context) -> float:
    return ctx.arm_plan.t0 + ctx.arm_plan.T


def _until_arm_arrives(ctx: Context, t: float) -> float:
    """``hold_until`` of a phase that waits for the arm's plan: its end, then every call (−inf)."""
    return _plan_end(ctx) if not ctx.arm_plan.done(t) else -math.inf


def _last_taken(samples: Sequence[VisualSample]) -> float:
    return samples[-1].t_taken if samples else -math.inf


# ---------------------------------------------------------------- sweep: the "sufficiently rich" arm motion


class SweepOut:
    """The cart stands while the arm sweeps down its range (C gets samples over θ3); B's frames are averaged.
    ``again``: a sweep after a camera moved (``resweep``), which resumes with the approach."""

    label, needs_target = "sweep", False

    def __init__(self, again: bool = False) -> None:
        self.frames = FrameAverage()
        self.again = again

    @classmethod
    def resweep(cls, ctx: Context, t: float) -> SweepOut:
        """After a camera moved (its samples forgotten) and the cart, if need be, backed off (``back_off_m``):
        the cart stands, the arm sweeps from where it is down to the sweep's far end and back to its rest.
        The probe, the stop rule's history and the refined J start again."""
        ctx.arm_plan = Quintic.between(t, 0.5 * ctx.cfg.sweep_s, ctx.arm_plan.evaluate(t)[0], 0.0, 0.0,
                                       ctx.sweep_low)
        ctx.probed = False
        ctx.theta3_goal = None
        ctx.stop.reset()
        if ctx.refinement is not None:
            ctx.refinement = SecantJacobian()
        ctx.resweeps += 1
        return cls(again=True)

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        _add_target_frames(self.frames, samples)
        if ctx.arm_plan.done(t):
            ctx.arm_plan = Quintic.between(t, 0.5 * ctx.cfg.sweep_s, ctx.sweep_low, 0.0, 0.0, ctx.rest)
            return SweepBack(self.frames, self.again).update(ctx, t, enc, ())
        return Step(NO_RATES, self)

    def hold_until(self, ctx: Context, t: float) -> float:
        return _plan_end(ctx)


class SweepBack:
    """The arm sweeps back up; when the last sample of the sweep is in, C is fitted and B located."""

    label, needs_target = "sweep", False

    def __init__(self, frames: FrameAverage, again: bool = False) -> None:
        self.frames = frames
        self.again = again

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        _add_target_frames(self.frames, samples)
        if _last_taken(samples) < _plan_end(ctx):
            return Step(NO_RATES, self)
        if not self.frames.n:
            return Step(NO_RATES, self, "lost-target", "B was not seen in every camera during the sweep")
        b = self.frames.mean
        est = ctx.est
        est.fit(None)
        est.calibrate_focal(None)
        est.fit(None)
        ctx.p_KB = est.locate(b)
        ctx.refit()
        ctx.p_KB = est.locate(b)
        if isinstance(ctx.motion, EstimatedMotion) and not self.again:
            return Step(NO_RATES, IdentifyLook(t, identification_moves(ctx)))
        return Step(NO_RATES, Approach())

    def hold_until(self, ctx: Context, t: float) -> float:
        return math.inf  # decided on samples only


def _add_target_frames(frames: FrameAverage, samples: Sequence[VisualSample], since: float = -math.inf) -> None:
    """Add B's image from every sample taken at or after ``since`` (s) that saw it in every camera."""
    for s in samples:
        if s.t_taken >= since and s.sees_target:
            frames.add(s.target_uv)


# ---------------------------------------------------------------- approach: continuous servoing


class Approach:
    """The base strategy drives the cart continuously, θ̇ = gain·Δθ (saturated), on latency-compensated
    images of B, re-evaluated at each frame; below ``fine_px`` the cart stops for a look."""

    label, needs_target = "approach", True

    def __init__(self, then: Callable[[Context, float], Phase] | None = None) -> None:
        self.rates = np.zeros(2)
        self.then = then  # what follows below fine_px (default: a look; IBVS: its own servo)

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        if ctx.latest is None or not samples:
            return Step(self.rates, self)
        # B hidden for longer than odometry bridges: the cart waits for it, unless a cue of the arm is what
        # hides it; the cart then drives on, on odometry, until B's image has passed the cue (it is the cart's
        # motion that brought B behind the arm, and standing would keep it there).
        if ctx.missing >= BLIND_FRAMES and not ctx.behind_arm(enc):
            self.rates = np.zeros(2)
            return Step(NO_RATES, self)
        view = ctx.view(ctx.compensated_target(ctx.latest, enc))
        ctx.p_KB = view.p_KB
        ctx.stand_aside(t)
        error = ctx.strategy.error_px(view)
        ctx.record(t, self.label, view.delta, error)
        if error < ctx.cfg.fine_px:
            return Step(NO_RATES, Look(t) if self.then is None else self.then(ctx, t))
        m = ctx.motion
        self.rates = saturate(ctx.cfg.gain * ctx.strategy.direction(view), m.r, m.b, ctx.cfg.speed,
                              ctx.cfg.yaw_rate)
        return Step(self.rates, self)

    def hold_until(self, ctx: Context, t: float) -> float:
        return math.inf


class Swing:
    """The arm moves to its rest on the other side of θ3 = 0 while the cart stands (it passes its farthest
    reach: ``change_side``); then ``then(t)``."""

    label, needs_target = "swing", False

    def __init__(self, then: Callable[[float], Phase]) -> None:
        self.then = then

    @classmethod
    def start(cls, ctx: Context, t: float, then: Callable[[float], Phase]) -> Swing:
        ctx.arm_plan = ctx.arm_plan.replan(t, ctx.rest, 0.5, ctx.cfg.arm_rate)
        return cls(then)

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        if not ctx.arm_plan.done(t):
            return Step(NO_RATES, self)
        return Step(NO_RATES, self.then(t))

    def hold_until(self, ctx: Context, t: float) -> float:
        return _until_arm_arrives(ctx, t)


def change_side(ctx: Context, t: float, enc: Encoders, goal: float) -> Phase | None:
    """At the first look after the approach, once: if the arm rests on the wrong side of θ3* (``wrong_side``; its side was chosen
    metres out, where B's height in K could differ), the cart backs off straight until the arm may pass
    θ3 = 0 (``back_off_m``), stands while the arm swings to the rest for θ3*, and approaches again. None if
    the side is right, was already changed, or the wheel radius is not known (nothing to back off with)."""
    if ctx.side_checked:
        return None
    ctx.side_checked = True
    if not ctx.wrong_side(goal):
        return None
    back = ctx.back_off_m()
    if back > 0.0 and not math.isfinite(ctx.motion.r):
        return None
    ctx.rest, ctx.below = ctx.rest_for(goal), goal < 0.0
    ctx.changed_side = True
    if back == 0.0:
        return Swing.start(ctx, t, Look)
    turn = -(back + BACK_OFF_MARGIN_M) / ctx.motion.r
    return Move.start(ctx, t, enc, np.array([turn, turn]), lambda t_end: Swing.start(ctx, t_end, lambda _: Approach()),
                      label="back off")


# ---------------------------------------------------------------- look-then-move


@dataclass(frozen=True)
class Before:
    """The look a move started from, kept to measure what the move did (the Jacobian's secant)."""

    b_uv: np.ndarray  # (n_cam, 2) averaged image of B, px
    standard_error: float  # px
    p_KB: np.ndarray  # B's estimated position in K, m
    P: np.ndarray  # the strategy's projection of image changes (``BaseStrategy.projection``)
    wheel_angles: np.ndarray  # (2,) encoders at the start of the move, rad
    delta: np.ndarray  # (n_cam,) the signed per-camera errors (δ), px


def next_step_scale(scale: float, before: np.ndarray, now: np.ndarray) -> float:
    """The fraction of the strategy's Δθ the next move executes, from what the last one (at ``scale``) did to
    the signed errors: ρ = now·before/|before|² is the part of the error it left along its direction
    (negative after an overshoot), so s/(1 − ρ) would have removed it exactly (a secant along the step,
    which the Jacobian's refinement refuses when the step is small against the noise). Halved when the
    step did not help (ρ ≥ 1); within [0.25, 1]."""
    rho = float(now @ before) / max(float(before @ before), 1e-300)
    if rho >= 1.0:
        return max(0.25, 0.5 * scale)
    return min(1.0, max(0.25, scale / (1.0 - rho)))


class Look:
    """The cart stands; after ``SETTLE_S`` B's frames are averaged (more of them near the goal, until their
    standard error is below ``precision_px``), then the stop rule and the strategy decide: another move,
    the probe, the engagement, or the end."""

    label, needs_target = "settle", True

    def __init__(self, t: float, before: Before | None = None) -> None:
        self.t0 = t
        self.before = before
        self.frames = FrameAverage()
        self.extended = False  # averaging on to precision: the error looked unresolvable with fewer frames
        self.vouch = 0  # frames the stop rule needs to vouch for the error (``max_vouch_frames`` at most)
        self.vouch_t: float | None = None  # when the look began averaging on to vouch

    def _frames_needed(self, ctx: Context) -> int:
        """Frames to average for this look: few while far, until the standard error is below ``precision_px``
        near the goal (or when the error is within the resolution of fewer frames)."""
        cfg, n = ctx.cfg, self.frames.n
        # Before the probe a look only chooses between another step and the probe: few frames do.
        near = self.extended or (ctx.last_error is not None and ctx.last_error < 10.0 * cfg.tolerance_px)
        if n < cfg.average_frames or not (near and ctx.probed):
            return cfg.average_frames
        needed = min(max(math.ceil((self.frames.max_std / cfg.precision_px) ** 2), cfg.average_frames),
                     cfg.max_average_frames)
        if n < needed and not self.extended and self._resolved(ctx):
            return n  # the error already stands well clear of what these frames resolve: step now
        return max(needed, self.vouch)

    def _frames_to_vouch(self, ctx: Context, t: float, view: BaseView, error: float, resolution: float) -> int:
        """Frames after which this look's error + resolution would map inside ``stop_tolerance_mm`` (the
        resolution falls as 1/√n), at most ``max_vouch_frames`` and what arrives (at this look's frame rate)
        while the deadline still leaves time for another step and the engagement; 0 if these frames already
        vouch for it or the error itself is too large (a step, not frames, is what it needs)."""
        evidence = Evidence(error, resolution, ctx.correction_mm(view, ctx.strategy.direction(view)))
        room = ctx.stop.vouched_px(evidence) - error
        if room <= 0.0 or resolution <= room:
            return 0
        n = self.frames.n
        rate = n / max(t - self.t0 - SETTLE_S, 1e-9)
        # Room left after what the deadline keeps for another step: two looks like this one so far, and the
        # engagement (``Context.judge``).
        spare = ctx.belief.time_limit_s - t - (2.0 * (t - self.t0) + ENGAGE_RESERVE_S)
        return min(math.ceil(n * (resolution / room) ** 2), ctx.cfg.max_vouch_frames, n + max(int(rate * spare), 0))

    def _resolved(self, ctx: Context) -> bool:
        """Whether B's image so far puts the error above ``RESOLVED`` times this look's resolution: the
        next step's size is then known to within ≈ 1/RESOLVED of itself, and more frames would change little."""
        error = ctx.strategy.error_px(ctx.view(self.frames.mean))
        return error >= RESOLVED * ctx.stop.resolution(self.frames.standard_error)

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        _add_target_frames(self.frames, samples, since=self.t0 + SETTLE_S)
        if ctx.missing >= BLIND_FRAMES:
            ctx.keep_view_clear(t, enc)  # the standing cart's B may be behind the resting arm's cues
        if self.frames.n < self._frames_needed(ctx):
            return Step(NO_RATES, self)
        cfg = ctx.cfg
        b = self.frames.mean
        se = self.frames.standard_error
        if ctx.probed:
            ctx.aim(b)  # the goal follows B as the base steps: the fit is centred where the tip will go
        else:
            ctx.refit()
        view = ctx.view(b)
        error = ctx.strategy.error_px(view)
        resolution = ctx.stop.resolution(se)
        if ctx.probed and error <= resolution:
            # Not resolvable with these frames; if more would resolve finer, or the stop rule needs a finer
            # resolution to vouch for the error, average on before judging.
            self.extended = True
            self.vouch = max(self.vouch, self._frames_to_vouch(ctx, t, view, error, resolution))
            if self.vouch > self.frames.n and self.vouch_t is None:
                self.vouch_t = t
            if self._frames_needed(ctx) > self.frames.n:
                return Step(NO_RATES, self)
        ctx.b_avg = b
        ctx.p_KB = view.p_KB
        if self.before is not None:
            ctx.motion.add(enc.wheel_angles - self.before.wheel_angles, self.before.p_KB, view.p_KB)
        if self._learn(ctx, b, se, enc):
            view = ctx.view(b)  # the refined J changed: the strategy's correction with it
        ctx.record(t, self.label, view.delta, error)
        ctx.last_error = error
        d_theta = ctx.strategy.direction(view)
        evidence = Evidence(error, resolution, ctx.correction_mm(view, d_theta))
        # The deadline reserves room for an ordinary look: the next one need not vouch as long as this one.
        look_s = (t if self.vouch_t is None else self.vouch_t) - self.t0
        verdict = ctx.judge(t, look_s, evidence) if ctx.probed else ctx.stop.decide(evidence)
        if not ctx.probed:
            # The first look near the goal checks the arm's side, before a step brings the cart nearer.
            if not ctx.side_checked and (swing := change_side(ctx, t, enc, ctx.est.solve_joint(b))) is not None:
                return Step(NO_RATES, swing)
            if error < cfg.probe_px or verdict.kind != "continue":
                return Step(NO_RATES, ProbeReach.start(ctx, t, b, float(evidence.correction_mm[0])))
        elif verdict.kind == "converged":
            return Step(NO_RATES, Engage.start(ctx, t))
        elif verdict.kind == "unconverged":
            return Step(NO_RATES, self, "unconverged", f"base stopped at t = {t:.2f} s: {verdict.reason}")
        if (why := ctx.out_of_steps(error)) is not None:
            return Step(NO_RATES, self, "unconverged", why)
        ctx.steps += 1
        if self.before is not None:
            ctx.step_scale = next_step_scale(ctx.step_scale, self.before.delta, view.delta)
        before = Before(b, se, view.p_KB, ctx.strategy.projection(view), enc.wheel_angles.copy(), view.delta.copy())
        move = Move.start(ctx, t, enc, ctx.step_scale * d_theta, lambda t_end: Look(t_end, before))
        return move.update(ctx, t, enc, samples)

    def _learn(self, ctx: Context, b: np.ndarray, se: float, enc: Encoders) -> bool:
        """Fold what the last move did to B's images into the refined Jacobian; whether it changed."""
        before = self.before
        if ctx.refinement is None or before is None:
            return False
        step = SecantStep(s=enc.wheel_angles - before.wheel_angles, y=(b - before.b_uv).ravel(),
                          noise_px=math.hypot(before.standard_error, se),  # of a difference of two means
                          count_rad=ctx.wheel_count)
        return ctx.refinement.update(ctx.model_jacobian(before.p_KB), before.p_KB, step, before.P)

    def hold_until(self, ctx: Context, t: float) -> float:
        return math.inf


class Move:
    """A base move by wheel-angle increments Δθ: a rest-to-rest quintic per wheel, tracked with wheel-angle
    feedback from the encoders at every control tick (``tracked_rates``); at rest, ``then(t)`` is the next
    phase. Until the plans end, the feedback is a promise (``WheelPlan``) the loop keeps between samples."""

    needs_target = True

    def __init__(self, plans: tuple[Quintic, Quintic], then: Callable[[float], Phase], label: str = "step") -> None:
        self.then = then
        self.label = label
        self.coefficients = np.stack([p.coefficients for p in plans])  # (2, 8), ``tracked_rates``
        self.end = plans[0].t0 + plans[0].T  # s: both plans share their start and duration

    @classmethod
    def start(cls, ctx: Context, t: float, enc: Encoders, d_theta: np.ndarray, then: Callable[[float], Phase],
              T: float | None = None, label: str = "step") -> Move:
        """The move Δθ (rad) from the encoders now; duration T (s), by default from the speed limit (a
        quintic's peak rate is 1.875·Δθ/T) through the motion model's wheel radius."""
        if T is None:
            T = cls.duration(ctx, d_theta)
        th = enc.wheel_angles
        return cls(tuple(Quintic.between(t, T, th[i], 0.0, 0.0, th[i] + d_theta[i]) for i in range(2)), then, label)

    @staticmethod
    def duration(ctx: Context, d_theta: np.ndarray) -> float:
        """The move's duration (s) from the speed limit (a rest-to-rest quintic peaks at 1.875·Δθ/T) through
        the motion model's wheel radius; at least 0.4 s."""
        v_max = ctx.cfg.speed / ctx.motion.r
        return max(0.4, 1.875 * float(np.max(np.abs(d_theta))) / (0.25 * v_max))

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        # Within one count of a quantised encoder the error is unknown: no feedback inside it.
        wheels = WheelPlan(self.coefficients, WHEEL_ANGLE_GAIN, ctx.wheel_count)
        rates = wheels.rates(t, enc.wheel_angles)
        if t >= self.end and abs(rates[0]) < 1e-3 and abs(rates[1]) < 1e-3:
            return Step(NO_RATES, self.then(t))
        return Step(rates, self, wheels=wheels)

    def hold_until(self, ctx: Context, t: float) -> float:
        return self.end if t < self.end else -math.inf  # after the plans' end, each tick checks for rest


# ---------------------------------------------------------------- pure CSM for the base: identification

IDENTIFY_MOVE_S = 1.5  # s per identification move (the wheel radius is not known yet to derive it)


def identification_moves(ctx: Context) -> list[np.ndarray]:
    """The moves (wheel turns, rad) that excite both motion parameters: a turn in place toward B (it keeps B
    in view), then a straight move toward it."""
    turn, forward = ctx.cfg.identify_rad
    side = 1.0 if ctx.p_KB is None or ctx.p_KB[1] >= 0.0 else -1.0  # B on the left (y > 0): turn left
    return [np.array([-side * turn, side * turn]), np.array([forward, forward])]


class IdentifyLook:
    """Pure CSM for the base: the cart stands, B's image is averaged and located; what the last move did to
    B's position teaches the motion model; then the next identification move, or the approach."""

    label, needs_target = "identify", True

    def __init__(self, t: float, moves: list[np.ndarray], wheel_angles: np.ndarray | None = None,
                 p_before: np.ndarray | None = None, then: Approach | None = None) -> None:
        self.t0 = t
        self.moves = moves
        self.then = then  # the approach that follows (default: the CSM maneuver's)
        self.wheel_angles = wheel_angles  # encoders at the start of the last move
        self.p_before = p_before  # B's position in K before it
        self.frames = FrameAverage()

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        _add_target_frames(self.frames, samples, since=self.t0 + SETTLE_S)
        if ctx.missing >= BLIND_FRAMES:
            ctx.keep_view_clear(t, enc)  # as a look's (``Look``)
        if self.frames.n < ctx.cfg.average_frames:
            return Step(NO_RATES, self)
        p = ctx.est.locate(self.frames.mean)
        ctx.p_KB = p
        if self.p_before is not None:
            assert self.wheel_angles is not None
            ctx.motion.add(enc.wheel_angles - self.wheel_angles, self.p_before, p)
        if not self.moves:
            if not ctx.motion.known:
                return Step(NO_RATES, self, "aborted", f"identification moves left r, b undetermined at t = {t:.2f} s")
            return Step(NO_RATES, self.then or Approach())
        first, rest = self.moves[0], self.moves[1:]
        start = enc.wheel_angles.copy()
        move = Move.start(ctx, t, enc, first, lambda t_end: IdentifyLook(t_end, rest, start, p, self.then),
                          T=IDENTIFY_MOVE_S, label=self.label)
        return move.update(ctx, t, enc, samples)

    def hold_until(self, ctx: Context, t: float) -> float:
        return math.inf


# ---------------------------------------------------------------- the probe: samples at the terminus


def probe_clearance_angle(goal: float, side: float, length: float, clearance_m: float) -> float:
    """How far (rad) beside θ3* = ``goal`` on ``side`` (+1: above) the tip's reach is ``clearance_m`` short
    of its reach at θ3*: L(cos θ3* − cos(θ3* + side·Δ)) = clearance, θ3* + side·Δ on that side of θ3 = 0
    (the tip stops that far from the surface even if the base is that much too close)."""
    c = math.cos(goal) - clearance_m / length
    return max(0.0, math.acos(max(-1.0, min(1.0, c))) - side * goal)


class ProbeReach:
    """Once, near the goal: the arm moves to just beside the estimated θ3* (pure CSM: samples near the
    terminus get the weight)."""

    label, needs_target = "probe", False

    def __init__(self, last: float) -> None:
        self.last = last  # rad: where the slow pass will end

    @classmethod
    def start(cls, ctx: Context, t: float, b: np.ndarray, base_error_mm: float) -> ProbeReach:
        """The probe toward θ3* from B's image ``b``, while the base may still be ``base_error_mm`` (the last
        look's correction along x_K) short of or past its goal."""
        goal = ctx.est.solve_joint(b)
        ctx.theta3_goal = goal
        # From the arm's side of θ3* (``stand_aside`` put it below a B below the pivot): the tip never
        # passes θ3 = 0, its farthest reach, near the surface.
        side = 1.0 if ctx.rest >= goal else -1.0
        near, far = (math.radians(d) for d in ctx.cfg.probe_deg[::-1])
        clearance = 1e-3 * base_error_mm + PROBE_MARGIN_M
        near = max(near, probe_clearance_angle(goal, side, ctx.belief.arm.length, clearance))
        lo, hi = ctx.belief.arm.limits
        first, last = (min(max(goal + side * d, lo), hi) for d in (max(far, near + math.radians(3.0)), near))
        ctx.arm_plan = ctx.arm_plan.replan(t, first, 0.3, ctx.cfg.arm_rate)
        return cls(last)

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        if not ctx.arm_plan.done(t):
            return Step(NO_RATES, self)
        # A slow pass toward the terminus: ~1 frame per 0.15° of θ3.
        q = ctx.arm_plan.goal
        T = max(1.0, abs(self.last - q) / math.radians(4.5))
        ctx.arm_plan = Quintic.between(t, T, q, 0.0, 0.0, self.last)
        return Step(NO_RATES, ProbeSweep())

    def hold_until(self, ctx: Context, t: float) -> float:
        return _until_arm_arrives(ctx, t)


class ProbeSweep:
    """The slow pass; when its last sample is in, the focal lengths are re-calibrated and the arm retracts
    (it would hide B and sits millimetres from the surface) before the last base steps."""

    label, needs_target = "probe", False

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        if _last_taken(samples) < _plan_end(ctx):
            return Step(NO_RATES, self)
        ctx.probed = True
        ctx.est.calibrate_focal(ctx.theta3_goal)
        ctx.arm_plan = ctx.arm_plan.replan(t, ctx.rest, 0.3, ctx.cfg.arm_rate)
        ctx.stop.reset()  # the models changed: the looks before the probe are not comparable
        return ProbeRetract().update(ctx, t, enc, ())

    def hold_until(self, ctx: Context, t: float) -> float:
        return _plan_end(ctx) if not ctx.arm_plan.done(t) else math.inf


class ProbeRetract:
    """The arm returns to rest; then the looks resume."""

    label, needs_target = "probe", False

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        if not ctx.arm_plan.done(t):
            return Step(NO_RATES, self)
        ctx.missing = 0  # frames hidden by the probing arm do not count
        return Step(NO_RATES, Look(t))

    def hold_until(self, ctx: Context, t: float) -> float:
        return _until_arm_arrives(ctx, t)


# ---------------------------------------------------------------- engagement: pure CSM for the arm


class Engage:
    """θ3* from camera-space coincidence in both cameras, a quintic toward it, re-estimation of C with each
    new sample (weighted toward θ3*), re-solve, and a smooth upgrade of the plan; engaged when the arm has
    arrived and the goal stopped moving."""

    label, needs_target = "engage", False

    def __init__(self) -> None:
        self.goal_change = math.inf

    @classmethod
    def start(cls, ctx: Context, t: float) -> Engage:
        assert ctx.b_avg is not None
        ctx.aim(ctx.b_avg, ctx.engage_width())
        ctx.arm_plan = ctx.arm_plan.replan(t, ctx.theta3_goal, 0.5, ctx.cfg.arm_rate)
        return cls()

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        assert ctx.b_avg is not None and ctx.theta3_goal is not None
        if samples:
            ctx.refit(ctx.engage_width())
            goal = ctx.est.solve_joint(ctx.b_avg)
            self.goal_change = abs(goal - ctx.theta3_goal)
            ctx.theta3_goal = goal
            ctx.arm_plan = ctx.arm_plan.replan(t, goal, 0.0, ctx.cfg.arm_rate)
        tol = ctx.arm_tolerance()
        if not (ctx.arm_plan.done(t) and abs(enc.theta3 - ctx.theta3_goal) <= tol and self.goal_change < tol):
            return Step(NO_RATES, self)
        # Engaged only if the tip's image meets B's in every camera where the arm stands (the models may have
        # changed since the last look judged the base): no closer than the looks could resolve, with margin.
        d = ctx.est.coincidence_px(ctx.b_avg, enc.theta3, tol)
        bound = COINCIDENCE_FACTOR * max(ctx.cfg.tolerance_px, ctx.last_error or 0.0)
        if d is not None and d.max() > bound:
            c = int(np.argmax(d))
            return Step(NO_RATES, self, "unconverged", f"no camera-space coincidence at the end: the tip's image is "
                        f"{d[c]:.3f} px from B's in camera {ctx.belief.camera_names[c]} (> {bound:.3f} px, "
                        f"{COINCIDENCE_FACTOR:g} × the last look's error or tolerance_px)")
        return Step(NO_RATES, self, "engaged")

    def hold_until(self, ctx: Context, t: float) -> float:
        return _until_arm_arrives(ctx, t)


# ---------------------------------------------------------------- the end of a maneuver that failed


class Retract:
    """A maneuver that cannot go on (``aborted``, ``unconverged``, ``lost-target``) leaves the target safe: the
    cart stands and the arm returns to its rest, on the side of θ3* where the tip's reach only shrinks; then
    the maneuver ends with the status it was given."""

    label, needs_target = "retract", False

    def __init__(self, status: str, message: str) -> None:
        self.status, self.message = status, message

    @classmethod
    def start(cls, ctx: Context, t: float, status: str, message: str) -> Retract:
        ctx.arm_plan = ctx.arm_plan.replan(t, ctx.rest, 0.3, ctx.cfg.arm_rate)
        return cls(status, message)

    def update(self, ctx: Context, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Step:
        if not ctx.arm_plan.done(t):
            return Step(NO_RATES, self)
        return Step(NO_RATES, self, self.status, self.message)

    def hold_until(self, ctx: Context, t: float) -> float:
        return _until_arm_arrives(ctx, t)
