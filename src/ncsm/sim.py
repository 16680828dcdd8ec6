"""The time loop: plant → sensors → controller → plant, with fixed steps and vision events.

``simulate`` is the only place where truth (plant, true cameras, target) and
belief (the controller and its nominal model) meet. Each physics step of
``run.dt``:
  1. if a frame is due, the vision sensor images the true state (samples are
     queued for ``latency_s``);
  2. at each control tick (every 1/control.rate_hz) and whenever a sample
     finishes processing, the controller is called with the encoders and the
     newly delivered samples, and returns a Command;
  3. the drives track the command (θ3_r extrapolated along its rate) for one dt.
The recorder keeps the state at every control tick in preallocated arrays.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ncsm.belief import Belief, make_belief
from ncsm.control import make_controller
from ncsm.control.interface import Command, Controller
from ncsm.errors import EstimationError
from ncsm.plant import Plant, make_plant
from ncsm.scenario import Scenario
from ncsm.sensors.vision import Encoders, IdealImager, Imager, VisionSensor, VisualSample


@dataclass(frozen=True)
class FinalState:
    """The plant's true state at the end of the run."""

    pose: np.ndarray  # (3,) x, y, phi in W
    wheel_angles: np.ndarray  # (2,) rad
    theta3: float  # rad
    tip: np.ndarray  # (3,) true tip in W


@dataclass(frozen=True)
class SimResult:
    """Immutable outcome of one run. Plotting and records only read it."""

    scenario: Scenario
    belief: Belief
    status: str
    message: str  # why the run ended, when the status alone does not say
    time_s: float
    t: np.ndarray  # (n,) s, control ticks
    pose: np.ndarray  # (n, 3) true
    wheel_rates: np.ndarray  # (n, 2) true, rad/s
    wheel_rate_cmd: np.ndarray  # (n, 2) rad/s
    theta3: np.ndarray  # (n,) true, rad
    theta3_ref: np.ndarray  # (n,) rad
    voltages: np.ndarray  # (n, 3) V
    phases: tuple[tuple[float, str], ...]  # (start time, phase label) at each change
    samples: tuple[VisualSample, ...]
    final: FinalState
    diagnostics: dict  # whatever the controller reports (read-only use)


def make_imager(scenario: Scenario, plant: Plant, rng: np.random.Generator) -> Imager:
    """The imager ``[vision] mode`` selects: ideal projection, or frames + detection. In rendered mode the
    frames come from the plant's own cameras when it has them (MuJoCo), else from ncsm's renderer."""
    if scenario.vision.mode == "ideal":
        return IdealImager(scenario.cameras, scenario.vision, rng)
    from ncsm.vision import RenderedImager  # OpenCV only when asked for

    render = getattr(plant, "render_grey", None)
    # The arm's rod is left out of MuJoCo's frames, as ncsm's renderer draws only cues and marker: the
    # default cue below the rod is partly hidden by it from the mast cameras (docs/mujoco.md).
    source = None if render is None else (lambda k: render(k, link=False))
    return RenderedImager(scenario.cameras, scenario.vision, rng, frame_source=source)


def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only copy, so results cannot be altered after the run."""
    a = np.array(a)
    a.setflags(write=False)
    return a


def seed_streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent generators (model errors, vision noise) from the run's seed."""
    model_ss, vision_ss = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(model_ss), np.random.default_rng(vision_ss)


ControllerFactory = Callable[[Belief], Controller]


def simulate(
    scenario: Scenario,
    controller_factory: ControllerFactory = make_controller,
    progress: Callable[[float], None] | None = None,
    on_frame: Callable[[float, Imager], None] | None = None,
) -> SimResult:
    """Run one maneuver of ``scenario`` and return its immutable result.

    ``progress(t)`` is called every 100 control ticks; ``on_frame(t, imager)`` after each frame is taken
    (to save rendered pictures, say; it must not alter the imager).
    """
    rng_model, rng_vision = seed_streams(scenario.run.seed)
    belief = make_belief(scenario, rng_model)
    controller = controller_factory(belief)

    dt = scenario.run.dt
    theta3_0 = math.radians(scenario.arm.limits_deg[1])  # start with the arm raised, out of the way
    plant = make_plant(scenario, dt, scenario.start_pose, theta3_0)
    imager = make_imager(scenario, plant, rng_vision)
    vision = VisionSensor(imager, scenario.arm, scenario.vision, scenario.target, dt)

    n_steps = round(scenario.run.duration_s / dt)
    control_every = round(1.0 / (scenario.control.rate_hz * dt))
    n_rec = n_steps // control_every + 2
    rec_t = np.empty(n_rec)
    rec_pose = np.empty((n_rec, 3))
    rec_w = np.empty((n_rec, 2))
    rec_wcmd = np.empty((n_rec, 2))
    rec_th = np.empty(n_rec)
    rec_thr = np.empty(n_rec)
    rec_v = np.empty((n_rec, 3))
    k = 0
    phases: list[tuple[float, str]] = []
    samples: list[VisualSample] = []
    cmd: Command | None = None
    status, message = "timeout", ""
    step = 0
    while step <= n_steps:
        t = step * dt
        if vision.capture_due(step):
            vision.capture(step, plant.pose, plant.wheel_angles, plant.theta3)
            if on_frame is not None:
                on_frame(t, imager)
        delivered = vision.deliver(step)
        tick = step % control_every == 0
        if tick or delivered or cmd is None:
            samples.extend(delivered)
            enc = Encoders(t=t, wheel_angles=plant.wheel_angles.copy(), theta3=plant.theta3)
            try:
                cmd = controller.update(t, enc, delivered)
            except EstimationError as e:  # the controller cannot go on: end the run, keep the record
                status, message = "aborted", f"estimation failed at t = {t:.3f} s: {e}"
                break
            if not phases or phases[-1][1] != cmd.phase:
                phases.append((t, cmd.phase))
        ref = cmd.theta3_ref + cmd.theta3_rate_ref * (t - cmd.t)
        if tick:
            rec_t[k] = t
            rec_pose[k] = plant.pose
            rec_w[k] = plant.wheel_rates
            rec_wcmd[k] = cmd.wheel_rates
            rec_th[k] = plant.theta3
            rec_thr[k] = ref
            rec_v[k] = plant.voltages
            k += 1
            if progress is not None and k % 100 == 0:
                progress(t)
        if cmd.status is not None:
            status = cmd.status
            break
        if step == n_steps:
            break
        plant.step(np.asarray(cmd.wheel_rates, dtype=float), ref, cmd.theta3_rate_ref)
        step += 1

    final = FinalState(
        pose=_frozen(plant.pose),
        wheel_angles=_frozen(plant.wheel_angles),
        theta3=float(plant.theta3),
        tip=_frozen(plant.tip),
    )
    diagnostics = controller.diagnostics() if hasattr(controller, "diagnostics") else {}
    return SimResult(
        scenario=scenario,
        belief=belief,
        status=status,
        message=message,
        time_s=step * dt,
        t=_frozen(rec_t[:k]),
        pose=_frozen(rec_pose[:k]),
        wheel_rates=_frozen(rec_w[:k]),
        wheel_rate_cmd=_frozen(rec_wcmd[:k]),
        theta3=_frozen(rec_th[:k]),
        theta3_ref=_frozen(rec_thr[:k]),
        voltages=_frozen(rec_v[:k]),
        phases=tuple(phases),
        samples=tuple(samples),
        final=final,
        diagnostics=diagnostics,
    )
