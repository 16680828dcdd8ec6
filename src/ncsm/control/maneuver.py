"""The nonholonomic CSM maneuver (paper §3–4): sweep → approach → look-then-move → probe → engage.

The phases are objects (``ncsm.control.phases``); this class holds the
current one and the memory they share, checks that B stays in view while the
base moves on it, and turns each phase's answer into a ``Command``.

1. sweep: the cart stands while the arm sweeps its range (the "sufficiently
   rich" pre-planned motion) so each camera's C can be estimated.
   identify (pure CSM for the base, ``base = "csm"``, only): a turn in place
   and a straight move, each between two looks, from which the base's motion
   model (r, b) is learned (``ncsm.control.motion``); it keeps learning from
   every look-then-move step.
2. approach: the arm is held out of the way; the base strategy drives the cart
   continuously, θ̇ = gain·Δθ (saturated), on latency-compensated images of B.
3. look (settle) / move (step): below ``fine_px`` the cart stands, averages
   images of B and executes the strategy's correction Δθ as a smooth
   wheel-angle move, through an image Jacobian refined from what each move did
   (``ncsm.control.refinement``); repeated until the stop rule
   (``ncsm.control.stopping``) finds the base converged on evidence.
   probe: once, when the error first falls below ``probe_px``, the arm samples
   the terminal region, then retracts before the last base steps.
4. engage: pure CSM for the arm: θ3* from camera-space coincidence in both
   cameras, a quintic toward it, re-estimation of C with each new sample,
   re-solve, and a smooth upgrade of the plan that never passes θ3*; engaged only if the tip's image
   then meets B's in every camera.
``[control] method = "calibrated"`` (the baseline, ``ncsm.control.calibrated``) runs the same
phases with the nominal cameras and arm in place of the estimated C: no sweep and no probe (there is
nothing to learn), the error is the nominal model's, θ3* its inverse kinematics.
Every sample's cue detections pass ``CueGate`` first (``ncsm.control.gating``): spurious blobs are
rejected; a camera whose cues all jumped alike has moved, and CSM forgets that camera's samples and
sweeps the arm again (``SweepOut.resweep``), then approaches afresh. While B is hidden for more than a
few frames the approaching cart stands and waits (``lost_frames`` bounds the wait), unless one of the arm's
cues is what hides it: the approaching cart then drives on, on odometry, past it, and a standing one has the
arm's rest moved until the cues' images are off B's (``Context.keep_view_clear``).
Ends with status ``engaged`` (the controller's own judgement), ``unconverged``
(the base cannot meet the stop rule, or no coincidence at the end, with why), ``aborted`` or
``lost-target``, each of these three only after the arm has retracted to its rest (``Retract``);
the simulation's time limit gives ``timeout``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ncsm.belief import Belief
from ncsm.control.base_strategies import make_strategy
from ncsm.control.calibrated import NominalCameraModels
from ncsm.control.camera_models import CameraSpaceEstimator
from ncsm.control.gating import CueGate
from ncsm.control.ibvs import IBVSReach
from ncsm.control.interface import Command
from ncsm.control.motion import EstimatedMotion, NominalMotion
from ncsm.control.phases import (
    BACK_OFF_MARGIN_M,
    SWEEP_MARGIN,
    Approach,
    Context,
    IdentifyLook,
    Move,
    Phase,
    Retract,
    SweepOut,
    identification_moves,
)
from ncsm.control.refinement import SecantJacobian
from ncsm.control.stopping import StopRule
from ncsm.errors import EstimationError
from ncsm.sensors.camera import camera_table
from ncsm.sensors.vision import Encoders, VisualSample
from ncsm.trajectory import Quintic, WheelPlan, quintic_at

MAX_RESWEEPS = 2  # sweeps after a camera moved before the maneuver gives up ("aborted")


class CSMManeuver:
    """The complete maneuver with a pluggable base strategy."""

    def __init__(self, belief: Belief) -> None:
        cfg = belief.control
        lo, hi = belief.arm.limits
        rest, sweep_low = hi, lo + SWEEP_MARGIN  # arm "out of the way": raised; the sweep stays off the stop
        calibrated = cfg.method != "csm"  # both baselines see through the nominal cameras and arm
        self.ctx = Context(
            belief=belief,
            strategy=make_strategy(cfg.base, cfg.reduction),
            est=NominalCameraModels(belief) if calibrated else CameraSpaceEstimator(belief),
            cams=camera_table(belief.cameras),
            rest=rest,
            sweep_low=sweep_low,
            arm_plan=Quintic.between(0.0, 0.5 * cfg.sweep_s, rest, 0.0, 0.0, sweep_low),
            motion=EstimatedMotion() if cfg.base == "csm" else NominalMotion(belief.wheel_radius, belief.track),
            refinement=SecantJacobian() if cfg.refine == "secant" else None,
            stop=StopRule(cfg.tolerance_px, cfg.stop_tolerance_mm, cfg.converged_mm),
            gate=CueGate(len(belief.cameras), len(belief.arm.cues_L), cfg.cue_gate_px, cfg.cue_gate_frames),
        )
        self.phase: Phase = SweepOut()
        self.recovers = cfg.method == "csm"  # the baselines have no camera-space models to re-learn
        if calibrated:
            # The baseline learns nothing from the arm: no sweep and no probe; the arm stays raised and the
            # base drives from its first frames of B (after learning r, b first if base = "csm").
            self.ctx.probed = True
            self.ctx.arm_plan = Quintic.between(0.0, 1.0, rest, 0.0, 0.0, rest)
            approach = Approach(IBVSReach.start if cfg.method == "ibvs" else None)
            csm_base = isinstance(self.ctx.motion, EstimatedMotion)
            self.phase = IdentifyLook(0.0, identification_moves(self.ctx), then=approach) if csm_base else approach

    def update(self, t: float, encoders: Encoders, samples: Sequence[VisualSample]) -> Command:
        ctx = self.ctx
        ctx.read_encoders(encoders)
        moved: list[str] = []
        gated = []
        for s in samples:
            s, cameras = ctx.gate.filter(s, lambda s=s: ctx.b_jump(s))
            gated.append(s)
            if cameras:
                moved += [f"{ctx.belief.camera_names[j]} at {since:.2f} s" for j, since in cameras]
                if self.recovers:
                    for j, _ in cameras:
                        ctx.est.forget(j)  # its samples describe the camera before it moved
            ctx.est.add(s)
            if s.sees_target:
                ctx.latest = s
                ctx.missing = 0
            else:
                ctx.missing += 1
        samples = gated
        if isinstance(self.phase, Retract):  # the end is decided: only the arm's retraction remains
            return self._advance(t, encoders, samples)
        if moved and self.recovers:
            if ctx.resweeps >= MAX_RESWEEPS:
                return self._fail(t, encoders, "aborted", f"camera {', '.join(moved)} moved again after "
                                  f"{ctx.resweeps} sweeps")
            recovery = self._recover(t, encoders)
            if recovery is None:
                return self._fail(t, encoders, "aborted", f"camera {', '.join(moved)} moved near the surface "
                                  "before the wheel radius was known: no way to back off")
            self.phase = recovery
        if ctx.missing >= ctx.cfg.lost_frames and self.phase.needs_target:
            return self._fail(t, encoders, "lost-target",
                              f"B not detected in every camera for {ctx.missing} frames ({self.phase.label})")
        try:
            return self._advance(t, encoders, samples)
        except EstimationError as e:  # the models cannot go on: the arm leaves the target first
            return self._fail(t, encoders, "aborted", f"estimation failed at t = {t:.3f} s: {e}")

    def _advance(self, t: float, encoders: Encoders, samples: Sequence[VisualSample]) -> Command:
        """The current phase's step as a Command; a failure ends through ``Retract``."""
        step = self.phase.update(self.ctx, t, encoders, samples)
        if step.status is not None and step.status != "engaged" and not isinstance(self.phase, Retract):
            return self._fail(t, encoders, step.status, step.message)
        self.phase = step.next
        return self._command(t, step.rates, step.status, step.message, step.wheels)

    def _fail(self, t: float, encoders: Encoders, status: str, message: str) -> Command:
        """End with ``status``, once the cart stands and the arm is back at its rest (``Retract``)."""
        self.phase = Retract.start(self.ctx, t, status, message)
        return self._advance(t, encoders, ())

    def _recover(self, t: float, encoders: Encoders) -> Phase | None:
        """After a camera moved: a new sweep, once the cart has backed off straight if the arm's farthest
        reach would come near the surface (None if it cannot: the wheel radius is not known yet)."""
        ctx = self.ctx
        back = ctx.back_off_m()
        if back == 0.0:
            return SweepOut.resweep(ctx, t)
        if not np.isfinite(ctx.motion.r):
            return None
        turn = -(back + BACK_OFF_MARGIN_M) / ctx.motion.r
        return Move.start(ctx, t, encoders, np.array([turn, turn]), lambda t_end: SweepOut.resweep(ctx, t_end),
                          label="back off")

    def _command(self, t: float, rates: np.ndarray | tuple[float, float], status: str | None = None,
                 message: str = "", wheels: WheelPlan | None = None) -> Command:
        plan, phase = self.ctx.arm_plan, self.phase
        q, v, _ = quintic_at(plan.coefficients, t)  # ``plan.evaluate``
        # Positional (t, wheel_rates, θ3_ref, θ̇3_ref, status, phase, plan, hold_until, message, wheels): one a call.
        return Command(t, (float(rates[0]), float(rates[1])), q, v, status, phase.label, plan,
                       phase.hold_until(self.ctx, t), message, wheels)

    def estimates(self) -> dict:
        """The current C estimates (n_cam, 6) and the camera-space error log (lists, appended to as the
        maneuver runs: read them, never write) — O(1), for loggers that look after every call."""
        return {"C": self.ctx.est.C, "log": self.ctx.log}

    def diagnostics(self) -> dict:
        """Read-only summaries for figures and records."""
        ctx = self.ctx
        refinement = ctx.refinement
        return {
            "samples_used": ctx.est.n_samples,
            "log": {k: np.array(v) if k != "phase" else list(v) for k, v in ctx.log.items()},
            "C": ctx.est.C,
            "b_final": ctx.b_avg,
            "theta3_goal": ctx.theta3_goal,
            "fine_steps": ctx.steps,
            "p_KB": ctx.p_KB,
            "focal_px": list(ctx.est.focal_px),
            "jacobian_updates": 0 if refinement is None else refinement.updates,
            "jacobian_correction": 0.0 if refinement is None else refinement.correction,
            "motion_model_m": [ctx.motion.r, ctx.motion.b],  # [wheel radius, track] the base used at the end
            "cue_rejections": ctx.gate.rejections,  # cue detections the gate rejected as spurious
            "resweeps": ctx.resweeps,  # sweeps after a camera moved
            "asides": ctx.asides,  # rests moved to keep the cues' images off B's (``keep_view_clear``)
            "changed_side": ctx.changed_side,  # the arm's side of θ3 = 0 was wrong at the goal (``change_side``)
        }
