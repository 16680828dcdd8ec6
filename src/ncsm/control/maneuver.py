"""The nonholonomic CSM maneuver (paper §3–4): sweep → approach → look-then-move → engage.

Phases (``Command.phase``):
1. ``sweep``: the cart stands while the arm sweeps its range (the
   "sufficiently rich" pre-planned motion) so each camera's C can be estimated.
2. ``approach``: the arm is held out of the way; the base strategy drives the
   cart continuously, θ̇ = gain·Δθ (saturated), on latency-compensated images of B.
3. ``settle``/``step``: below ``fine_px`` the cart stands, averages images
   of B (more of them near the goal, until their standard error, measured
   from their own scatter, is below ``precision_px``) and executes the
   strategy's correction Δθ as a smooth wheel-angle move; repeated until the
   camera-space error is below ``tolerance_px`` in every camera (B on the
   tip's trace in both cameras).
   ``probe``: once, when the error first falls below ``probe_px``, the arm
   moves to just beside the estimated θ3* and sweeps slowly toward it, so
   the C models get samples at the terminus, then retracts (out of B's way)
   before the last base steps.
4. ``engage``: pure CSM for the arm: θ3* from camera-space coincidence in both
   cameras, a quintic θ3_r(t) toward it, re-estimation of C with each new
   sample (weighted toward θ3*), re-solve, and a smooth upgrade of the plan.
Ends with status ``engaged`` (the controller's own judgement), ``aborted`` or
``lost-target``; the simulation's time limit gives ``timeout``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ncsm.belief import Belief
from ncsm.control.base_geometry import image_jacobian, moved_image
from ncsm.control.base_strategies import BaseView, make_strategy, saturate
from ncsm.control.camera_models import CameraSpaceEstimator
from ncsm.control.interface import Command
from ncsm.sensors.camera import camera_table
from ncsm.sensors.vision import Encoders, VisualSample
from ncsm.trajectory import Quintic

SETTLE_S = 0.15  # s the wheels get to come to rest before frames are averaged
SWEEP_MARGIN = math.radians(1.0)  # rad the sweep keeps from the lower joint limit
WHEEL_ANGLE_GAIN = 8.0  # 1/s: feedback on the wheel-angle plan during a look-then-move step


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
        d = b_uv - self._mean
        self._mean = self._mean + d / self.n
        self._m2 = self._m2 + d * (b_uv - self._mean)

    @property
    def mean(self) -> np.ndarray:
        """(n_cam, 2) the frames' mean, px."""
        assert self._mean is not None
        return self._mean.copy()

    @property
    def max_std(self) -> float:
        """The largest sample standard deviation (ddof 1) over the image coordinates, px (needs n ≥ 2)."""
        assert self._m2 is not None and self.n >= 2
        return math.sqrt(float(self._m2.max()) / (self.n - 1))


class CSMManeuver:
    """The complete maneuver with a pluggable base strategy."""

    def __init__(self, belief: Belief) -> None:
        self.b = belief
        self.cfg = belief.control
        self.strategy = make_strategy(self.cfg.base, self.cfg.reduction)
        self.est = CameraSpaceEstimator(belief)
        self.cams = camera_table(belief.cameras)  # the nominal cameras, for the image Jacobian
        lo, hi = belief.arm.limits
        self.rest = hi  # arm "out of the way": raised
        self.sweep_low = lo + SWEEP_MARGIN  # stay off the hard stop
        self.phase = "sweep"
        self.arm_plan = self._sweep_plan(0.0)
        self.sweep_returning = False
        self.latest: VisualSample | None = None
        self.missing = 0
        self.p_KB: np.ndarray | None = None
        self.theta3_goal: float | None = None
        self.b_avg: np.ndarray | None = None
        self.frames = FrameAverage()
        self.t_phase = 0.0
        self.wheel_plan: tuple[Quintic, Quintic] | None = None
        self.steps = 0
        self.goal_change = math.inf
        self.last_error: float | None = None
        self.rates = np.zeros(2)  # wheel-rate command of the approach, rad/s
        self.probed = False
        self.probe_last = 0.0
        self.probe_sweeping = False
        self.log: dict[str, list] = {"t": [], "error_px": [], "delta": [], "phase": []}

    # ------------------------------------------------------------ helpers

    def _sweep_plan(self, t: float) -> Quintic:
        return Quintic.between(t, 0.5 * self.cfg.sweep_s, self.rest, 0.0, 0.0, self.sweep_low)

    def _command(self, t: float, rates: np.ndarray | tuple[float, float], status: str | None = None) -> Command:
        q, v, _ = self.arm_plan.evaluate(t)
        return Command(t, (float(rates[0]), float(rates[1])), q, v, status=status, phase=self.phase,
                       plan=self.arm_plan, hold_until=self._hold_until(t))

    def _hold_until(self, t: float) -> float:
        """Until when this call's command holds (``Command``): the next decision needs a sample, the end of
        the arm's current plan, or (look-then-move steps, the end of an engagement) every tick."""
        plan_end = self.arm_plan.t0 + self.arm_plan.T
        if self.phase in ("approach", "settle"):
            return math.inf  # decided on samples only
        if self.phase == "sweep":
            return math.inf if self.sweep_returning else plan_end
        if self.phase == "probe":
            if not self.arm_plan.done(t):
                return plan_end
            return math.inf if not self.probed else -math.inf
        if self.phase == "engage" and not self.arm_plan.done(t):
            return plan_end
        return -math.inf  # step: wheel-angle feedback from the encoders at every tick

    def _view(self, b_uv: np.ndarray) -> BaseView:
        p_KB, closest, delta, theta, row = self.est.perceive(b_uv, self.strategy.uses_rows)
        J = image_jacobian(self.cams, p_KB, self.b.wheel_radius, self.b.track)
        return BaseView(b_uv, closest, delta, theta, row, J, p_KB, self.est.reach(p_KB), self.b.wheel_radius,
                        self.b.track)

    def _compensated_target(self, sample: VisualSample, enc: Encoders) -> np.ndarray:
        """B's image now, from a sample taken ``latency`` ago and the wheel turns since (first order in J)."""
        d1, d2 = (enc.wheel_angles - sample.encoders.wheel_angles).tolist()
        if self.p_KB is None or (d1 == 0.0 and d2 == 0.0):
            return sample.target_uv
        return moved_image(self.cams, sample.target_uv, self.p_KB, d1, d2, self.b.wheel_radius, self.b.track)

    def _record(self, t: float, view: BaseView, error_px: float) -> None:
        self.log["t"].append(t)
        self.log["error_px"].append(error_px)
        self.log["delta"].append(view.delta)
        self.log["phase"].append(self.phase)

    def _refit(self) -> None:
        theta_terminal = self.theta3_goal
        if theta_terminal is None and self.p_KB is not None:
            theta_terminal = self.est.theta3_for_height(self.p_KB[2])
        self.est.fit(theta_terminal)

    # ------------------------------------------------------------ the control law

    def update(self, t: float, encoders: Encoders, samples: Sequence[VisualSample]) -> Command:
        for s in samples:
            self.est.add(s)
            if s.sees_target:
                self.latest = s
                self.missing = 0
            else:
                self.missing += 1
        # B must stay in view while the base moves on it; the arm may hide it while probing or engaging.
        if self.missing >= self.cfg.lost_frames and self.phase in ("approach", "settle", "step"):
            return self._command(t, (0.0, 0.0), status="lost-target")
        handler = getattr(self, f"_phase_{self.phase}")
        return handler(t, encoders, samples)

    def _enter(self, phase: str, t: float) -> None:
        if phase == "settle" and self.phase == "probe":
            self.missing = 0  # frames hidden by the probing arm do not count
        self.phase = phase
        self.t_phase = t
        self.frames = FrameAverage()

    def _phase_sweep(self, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Command:
        if self.arm_plan.done(t) and not self.sweep_returning:
            self.arm_plan = Quintic.between(t, 0.5 * self.cfg.sweep_s, self.sweep_low, 0.0, 0.0, self.rest)
            self.sweep_returning = True
        # The cart stands: every frame of B is the same view; average them for the first location.
        for s in samples:
            if s.sees_target:
                self.frames.add(s.target_uv)
        last_taken = samples[-1].t_taken if samples else -math.inf
        sweep_end = self.arm_plan.t0 + self.arm_plan.T
        if self.sweep_returning and last_taken >= sweep_end:
            if not self.frames.n:
                return self._command(t, (0.0, 0.0), status="lost-target")
            b = self.frames.mean
            self.est.fit(None)
            self.est.calibrate_focal(None)
            self.est.fit(None)
            self.p_KB = self.est.locate(b)
            self._refit()
            self.p_KB = self.est.locate(b)
            self._enter("approach", t)
        return self._command(t, (0.0, 0.0))

    def _phase_approach(self, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Command:
        # The law is re-evaluated when a frame arrives (vision rate); the rates are held in between.
        if self.latest is None or not samples:
            return self._command(t, self.rates)
        b = self._compensated_target(self.latest, enc)
        view = self._view(b)
        self.p_KB = view.p_KB
        error = self.strategy.error_px(view)
        self._record(t, view, error)
        if error < self.cfg.fine_px:
            self.rates = np.zeros(2)
            self._enter("settle", t)
            return self._command(t, self.rates)
        self.rates = saturate(self.cfg.gain * self.strategy.direction(view), self.b.wheel_radius, self.b.track,
                              self.cfg.speed, self.cfg.yaw_rate)
        return self._command(t, self.rates)

    def _frames_needed(self) -> int:
        """Frames to average for this look: few while far, until the standard error is small near the goal."""
        n = self.frames.n
        near = self.last_error is not None and self.last_error < 10.0 * self.cfg.tolerance_px
        if n < self.cfg.average_frames or not near:
            return self.cfg.average_frames
        sigma = self.frames.max_std
        needed = math.ceil((sigma / self.cfg.precision_px) ** 2)
        return min(max(needed, self.cfg.average_frames), self.cfg.max_average_frames)

    def _phase_settle(self, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Command:
        for s in samples:
            if s.t_taken >= self.t_phase + SETTLE_S and s.sees_target:
                self.frames.add(s.target_uv)
        if self.frames.n < self._frames_needed():
            return self._command(t, (0.0, 0.0))
        b = self.frames.mean
        self.b_avg = b
        self._refit()
        view = self._view(b)
        self.p_KB = view.p_KB
        error = self.strategy.error_px(view)
        self._record(t, view, error)
        self.last_error = error
        if not self.probed and error < self.cfg.probe_px:
            self._start_probe(t, b)
            return self._command(t, (0.0, 0.0))
        if self.probed and error < self.cfg.tolerance_px:
            self._start_engage(t)
            return self._command(t, (0.0, 0.0))
        if self.steps >= self.cfg.max_fine_steps:
            return self._command(t, (0.0, 0.0), status="aborted")
        self.steps += 1
        d_theta = self.strategy.direction(view)
        # A rest-to-rest quintic per wheel; duration from the speed limits (peak rate 1.875·Δθ/T).
        v_max = self.cfg.speed / self.b.wheel_radius
        T = max(0.4, 1.875 * float(np.max(np.abs(d_theta))) / (0.25 * v_max))
        th = enc.wheel_angles
        self.wheel_plan = tuple(Quintic.between(t, T, th[i], 0.0, 0.0, th[i] + d_theta[i]) for i in range(2))
        self._enter("step", t)
        return self._phase_step(t, enc, samples)

    def _start_probe(self, t: float, b: np.ndarray) -> None:
        """Send the arm near the terminus to sample it (pure CSM: samples near θ3* get the weight)."""
        goal = self.est.solve_joint(b)
        self.theta3_goal = goal
        side = 1.0 if goal >= 0.0 else -1.0  # approach from the side away from θ3 = 0 (the tip's farthest reach)
        lo, hi = self.b.arm.limits
        first, last = (min(max(goal + side * math.radians(d), lo), hi) for d in self.cfg.probe_deg)
        self.arm_plan = self.arm_plan.replan(t, first, 0.3, self.cfg.arm_rate)
        self.probe_last = last
        self.probe_sweeping = False
        self._enter("probe", t)

    def _phase_probe(self, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Command:
        if not self.arm_plan.done(t):
            return self._command(t, (0.0, 0.0))
        if not self.probe_sweeping:
            # A slow pass toward the terminus: ~1 frame per 0.15° of θ3.
            q = self.arm_plan.goal
            T = max(1.0, abs(self.probe_last - q) / math.radians(4.5) * 1.0)
            self.arm_plan = Quintic.between(t, T, q, 0.0, 0.0, self.probe_last)
            self.probe_sweeping = True
            return self._command(t, (0.0, 0.0))
        last_taken = samples[-1].t_taken if samples else -math.inf
        if not self.probed and last_taken >= self.arm_plan.t0 + self.arm_plan.T:
            # Samples at the terminus are in; retract the arm (it would hide B and sits millimetres
            # from the surface) before the last base steps.
            self.probed = True
            self.est.calibrate_focal(self.theta3_goal)
            self.arm_plan = self.arm_plan.replan(t, self.rest, 0.3, self.cfg.arm_rate)
        if self.probed and self.arm_plan.done(t):
            self._enter("settle", t)
        return self._command(t, (0.0, 0.0))

    def _phase_step(self, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Command:
        assert self.wheel_plan is not None
        rates = np.empty(2)
        for i, plan in enumerate(self.wheel_plan):
            q, v, _ = plan.evaluate(t)
            rates[i] = v + WHEEL_ANGLE_GAIN * (q - enc.wheel_angles[i])
        if self.wheel_plan[0].done(t) and np.all(np.abs(rates) < 1e-3):
            self._enter("settle", t)
            return self._command(t, (0.0, 0.0))
        return self._command(t, rates)

    def _start_engage(self, t: float) -> None:
        assert self.b_avg is not None
        self.theta3_goal = self.est.solve_joint(self.b_avg)
        self._refit()
        self.theta3_goal = self.est.solve_joint(self.b_avg)
        self.arm_plan = self.arm_plan.replan(t, self.theta3_goal, 0.5, self.cfg.arm_rate)
        self._enter("engage", t)

    def _phase_engage(self, t: float, enc: Encoders, samples: Sequence[VisualSample]) -> Command:
        assert self.b_avg is not None and self.theta3_goal is not None
        if samples:
            # Pure CSM: new samples near the terminus refine C; re-solve; upgrade the plan smoothly.
            self._refit()
            goal = self.est.solve_joint(self.b_avg)
            self.goal_change = abs(goal - self.theta3_goal)
            self.theta3_goal = goal
            self.arm_plan = self.arm_plan.replan(t, goal, 0.0, self.cfg.arm_rate)
        tol = math.radians(self.cfg.engage_tolerance_deg)
        if self.arm_plan.done(t) and abs(enc.theta3 - self.theta3_goal) < tol and self.goal_change < tol:
            return self._command(t, (0.0, 0.0), status="engaged")
        return self._command(t, (0.0, 0.0))

    # ------------------------------------------------------------ outputs

    def diagnostics(self) -> dict:
        """Read-only summaries for figures and records."""
        return {
            "samples_used": self.est.n_samples,
            "log": {k: np.array(v) if k != "phase" else list(v) for k, v in self.log.items()},
            "C": self.est.C,
            "b_final": self.b_avg,
            "theta3_goal": self.theta3_goal,
            "fine_steps": self.steps,
            "p_KB": self.p_KB,
            "focal_px": list(self.est.focal_px),
        }

