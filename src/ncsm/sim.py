"""The time loop: plant → sensors → controller → plant, on the physics grid, jumping between events.

``Simulation`` is the truth side of a run (the plant, the true cameras, the
target and the clock) with a step API; ``simulate`` drives it with a
controller built from the belief. They are the only place where truth and
belief meet, and only measurements cross: ``Encoders`` and ``VisualSample``s go
to the controller, a ``Command`` comes back.

Time runs in physics steps of ``run.dt``. Events, in this order at a step:
  1. a frame is taken when due (the first step at or after k/rate_hz); its sample
     is queued for ``latency_s``;
  2. samples whose processing has finished are delivered;
  3. at each control tick (every 1/control.rate_hz) and whenever samples were
     delivered, the controller is called with the encoders and those samples,
     and its Command holds until its next call (θ3_r extrapolated along its rate).
Between events the plant advances in one call (one compiled kernel for the
built-in plant). The state at every control tick is recorded.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ncsm.belief import Belief, make_belief
from ncsm.control import make_controller
from ncsm.control.interface import Command, Controller
from ncsm.errors import EstimationError, NcsmError
from ncsm.plant import Plant, make_plant
from ncsm.scenario import Scenario
from ncsm.sensors.vision import Encoders, IdealImager, Imager, VisionSensor, VisualSample

DIVERGED_M = 1e6  # m: a pose this far out (or non-finite) means the plant's integration has blown up


class PlantDivergedError(NcsmError, ArithmeticError):
    """The plant's state became non-finite or absurdly large: the physics (or its parameters) broke."""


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


class _TickRecorder:
    """The state at every control tick, in arrays that grow by doubling (no preallocation by duration)."""

    def __init__(self) -> None:
        # Columns: t, pose (3), wheel rates (2), wheel-rate command (2), θ3, θ3_r, voltages (3).
        self._rows = np.empty((1024, 13))
        self.n = 0

    def add(self, t: float, plant: Plant, cmd: Command) -> None:
        if self.n == len(self._rows):
            self._rows = np.concatenate([self._rows, np.empty_like(self._rows)])
        row = self._rows[self.n]
        row[0] = t
        row[1:4] = plant.pose
        row[4:6] = plant.wheel_rates
        row[6:8] = cmd.wheel_rates
        row[8] = plant.theta3
        row[9] = cmd.theta3_ref + cmd.theta3_rate_ref * (t - cmd.t)
        row[10:13] = plant.voltages
        self.n += 1

    def columns(self) -> dict[str, np.ndarray]:
        r = self._rows[: self.n]
        return {"t": r[:, 0], "pose": r[:, 1:4], "wheel_rates": r[:, 4:6], "wheel_rate_cmd": r[:, 6:8],
                "theta3": r[:, 8], "theta3_ref": r[:, 9], "voltages": r[:, 10:13]}


ControllerInput = tuple[float, Encoders, list[VisualSample]]


class Simulation:
    """The truth side of one run with a step API: ``next_call`` advances to the next instant the controller
    runs and returns what it may see there; ``apply`` hands its Command back to the plant.

    ``on_frame(t, imager)`` is called after each frame is taken (to save rendered pictures, say; it must
    not alter the imager).
    """

    def __init__(self, scenario: Scenario, rng_vision: np.random.Generator,
                 on_frame: Callable[[float, Imager], None] | None = None) -> None:
        self.scenario = scenario
        self.dt = dt = scenario.run.dt
        theta3_0 = math.radians(scenario.arm.limits_deg[1])  # start with the arm raised, out of the way
        self.plant = make_plant(scenario, dt, scenario.start_pose, theta3_0)
        self.imager = make_imager(scenario, self.plant, rng_vision)
        self.vision = VisionSensor(self.imager, scenario.arm, scenario.vision, scenario.target, dt)
        self._on_frame = on_frame
        self.n_steps = round(scenario.run.duration_s / dt)
        self._control_every = round(1.0 / (scenario.control.rate_hz * dt))
        self.step = 0
        self._processed = False  # whether the events of ``step`` have been handled
        self._tick = False
        self.cmd: Command | None = None
        self.samples: list[VisualSample] = []
        self.phases: list[tuple[float, str]] = []
        self._recorder = _TickRecorder()

    @property
    def t(self) -> float:
        """Simulated time (s)."""
        return self.step * self.dt

    @property
    def ticks(self) -> int:
        """Control ticks recorded so far."""
        return self._recorder.n

    def next_call(self) -> ControllerInput | None:
        """Advance the plant to the next controller call and return (t, encoders, newly delivered samples);
        None once the time limit has been handled. Raises PlantDivergedError if the physics blew up."""
        while True:
            if self._processed:
                if self.step >= self.n_steps:
                    return None
                ce = self._control_every
                target = min((self.step // ce + 1) * ce, self.vision.next_event_step(), self.n_steps)
                cmd = self.cmd
                assert cmd is not None
                self.plant.advance(target - self.step, cmd.wheel_rates, cmd.theta3_ref, cmd.theta3_rate_ref, cmd.t)
                self.step = target
                self._check_finite()
            self._processed = True
            t = self.t
            if self.vision.capture_due(self.step):
                self.vision.capture(self.step, self.plant.pose, self.plant.wheel_angles, self.plant.theta3)
                if self._on_frame is not None:
                    self._on_frame(t, self.imager)
            delivered = self.vision.deliver(self.step)
            self._tick = self.step % self._control_every == 0
            if self._tick or delivered or self.cmd is None:
                self.samples.extend(delivered)
                return t, Encoders(t=t, wheel_angles=self.plant.wheel_angles, theta3=self.plant.theta3), delivered

    def apply(self, cmd: Command) -> None:
        """The controller's answer to the last ``next_call``: held until the next call."""
        self.cmd = cmd
        if not self.phases or self.phases[-1][1] != cmd.phase:
            self.phases.append((self.t, cmd.phase))
        if self._tick:
            self._recorder.add(self.t, self.plant, cmd)

    def _check_finite(self) -> None:
        pose = self.plant.pose
        if not (np.all(np.isfinite(pose)) and math.isfinite(self.plant.theta3) and np.all(np.abs(pose) < DIVERGED_M)):
            raise PlantDivergedError(f"plant diverged at t = {self.t:.3f} s: its state is non-finite or beyond {DIVERGED_M:g} m")

    def result(self, belief: Belief, status: str, message: str, diagnostics: dict) -> SimResult:
        """The immutable result of the run so far."""
        plant = self.plant
        cols = {k: _frozen(v) for k, v in self._recorder.columns().items()}
        final = FinalState(pose=_frozen(plant.pose), wheel_angles=_frozen(plant.wheel_angles),
                           theta3=float(plant.theta3), tip=_frozen(plant.tip))
        return SimResult(scenario=self.scenario, belief=belief, status=status, message=message, time_s=self.t,
                         phases=tuple(self.phases), samples=tuple(self.samples), final=final,
                         diagnostics=diagnostics, **cols)


ControllerFactory = Callable[[Belief], Controller]


def simulate(
    scenario: Scenario,
    controller_factory: ControllerFactory = make_controller,
    progress: Callable[[float], None] | None = None,
    on_frame: Callable[[float, Imager], None] | None = None,
) -> SimResult:
    """Run one maneuver of ``scenario`` and return its immutable result.

    ``progress(t)`` is called every 100 control ticks; ``on_frame(t, imager)`` after each frame is taken.
    """
    rng_model, rng_vision = seed_streams(scenario.run.seed)
    belief = make_belief(scenario, rng_model)
    controller = controller_factory(belief)
    sim = Simulation(scenario, rng_vision, on_frame)
    status, message = "timeout", ""
    next_progress = 100
    try:
        while (call := sim.next_call()) is not None:
            t = call[0]
            try:
                cmd = controller.update(*call)
            except EstimationError as e:  # the controller cannot go on: end the run, keep the record
                status, message = "aborted", f"estimation failed at t = {t:.3f} s: {e}"
                break
            sim.apply(cmd)
            if progress is not None and sim.ticks >= next_progress:
                progress(t)
                next_progress += 100
            if cmd.status is not None:
                status = cmd.status
                break
    except PlantDivergedError as e:
        status, message = "aborted", str(e)
    diagnostics = controller.diagnostics() if hasattr(controller, "diagnostics") else {}
    return sim.result(belief, status, message, diagnostics)
