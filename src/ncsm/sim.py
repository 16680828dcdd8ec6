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
from dataclasses import dataclass, replace

import numpy as np

from ncsm.belief import Belief, make_belief
from ncsm.control import make_controller
from ncsm.control.interface import Command, Controller
from ncsm.errors import EstimationError, NcsmError
from ncsm.feasibility import INFEASIBLE, feasibility
from ncsm.plant import Plant, make_plant
from ncsm.plant.interface import (
    DIVERGED_M,
    OBS_POSE,
    OBS_SIZE,
    OBS_THETA3,
    OBS_VOLTAGES,
    OBS_WHEEL_ANGLES,
    OBS_WHEEL_RATES,
    TICK_OBS,
    TICK_RATE_REF,
    TICK_REF,
    TICK_SIZE,
    TICK_T,
    TICK_WHEEL_RATES,
    WallContact,
)
from ncsm.safety import judge, penetration_mm
from ncsm.scenario import Scenario
from ncsm.sensors.faults import SensorFaults, encoder_resolution, fault_rng
from ncsm.sensors.vision import Encoders, IdealImager, Imager, VisionSensor, VisualSample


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
    penetration_mm: float = 0.0  # deepest the true tip went into the target's surface (``ncsm.safety``)
    wall_contact: WallContact | None = None  # the arm's contact with the wall, by a plant that models it (MuJoCo)


def make_imager(scenario: Scenario, plant: Plant, rng: np.random.Generator) -> Imager:
    """The imager ``[vision] mode`` selects: ideal projection, or frames + detection. In rendered mode the
    frames come from the plant's own cameras when it has them (MuJoCo), else from ncsm's renderer."""
    if scenario.vision.mode == "ideal":
        return IdealImager(scenario.cameras, scenario.vision, rng)
    from ncsm.vision import DEFAULT_CONFIG, RenderedImager, build_scene, chain_span_radii  # OpenCV only when asked for

    render = getattr(plant, "render_grey", None)
    # The arm's rod is left out of MuJoCo's frames, as ncsm's renderer draws only cues and marker: the
    # default cue below the rod is partly hidden by it from the mast cameras (docs/mujoco.md).
    source = None if render is None else (lambda k: render(k, link=False))
    scene = None if scenario.vision.scene == "uniform" else build_scene(float(scenario.target.B[2]), scenario.run.seed)
    # The detector knows the cues' design (their layout on the link and size), as a robot's vision would.
    config = replace(DEFAULT_CONFIG, chain_max_span_radii=chain_span_radii(scenario.arm.cues, scenario.vision.cue_radius))
    return RenderedImager(scenario.cameras, scenario.vision, rng, config, frame_source=source, scene=scene)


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
    """The state at every control tick, in arrays that grow by doubling (no preallocation by duration).

    A row is a plant tick row (``ncsm.plant.interface.TICK_*``: time, observation, reference, wheel-rate
    command), so the plant writes held ticks straight into it (``window``)."""

    def __init__(self) -> None:
        self._rows = np.empty((1024, TICK_SIZE))
        self.n = 0

    def window(self, k: int) -> np.ndarray:
        """Room for the next k rows: a view the plant fills (its TICK_* columns); ``commit`` then adds them."""
        while self.n + k > len(self._rows):
            self._rows = np.concatenate([self._rows, np.empty_like(self._rows)])
        return self._rows[self.n:self.n + k]

    def commit(self, k: int) -> None:
        """The k rows of the last ``window``, filled."""
        self.n += k

    def add(self, t: float, obs: np.ndarray, wheel_rates: tuple[float, float], theta3_ref: float) -> None:
        """One row: the time (s), the observation, the arm reference (rad) and the wheel-rate commands (rad/s)."""
        if self.n == len(self._rows):
            self.window(1)
        row = self._rows[self.n]
        row[TICK_T] = t
        row[TICK_OBS:TICK_OBS + OBS_SIZE] = obs
        row[TICK_REF] = theta3_ref
        row[TICK_WHEEL_RATES], row[TICK_WHEEL_RATES + 1] = wheel_rates
        self.n += 1

    def columns(self, start: int = 0) -> dict[str, np.ndarray]:
        """The rows from ``start`` on, as SimResult's columns (views)."""
        r = self._rows[start: self.n]
        obs = r[:, TICK_OBS:TICK_OBS + OBS_SIZE]
        return {"t": r[:, TICK_T], "pose": obs[:, OBS_POSE], "wheel_rates": obs[:, OBS_WHEEL_RATES],
                "wheel_rate_cmd": r[:, TICK_WHEEL_RATES:TICK_WHEEL_RATES + 2], "theta3": obs[:, OBS_THETA3],
                "theta3_ref": r[:, TICK_REF], "voltages": obs[:, OBS_VOLTAGES]}


ControllerInput = tuple[float, Encoders, list[VisualSample]]
Observer = Callable[[ControllerInput, Command, dict[str, np.ndarray]], None]
"""Sees a run as it goes (a bag writer): after each controller call, its input, its Command and the control
ticks recorded since the last call (SimResult's columns, views: copy what is kept). It must not alter them."""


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
        f = scenario.faults
        self.faults = SensorFaults(f, scenario.cameras, dt, fault_rng(scenario.run.seed)) if f.any else None
        self.vision = VisionSensor(self.imager, scenario.arm, scenario.vision, scenario.target, dt, self.faults,
                                   None if self.plant.planar else self.plant.to_body)
        self._on_frame = on_frame
        self.n_steps = round(scenario.run.duration_s / dt)
        self._control_every = round(1.0 / (scenario.control.rate_hz * dt))
        self.step = 0
        self._processed = False  # whether the events of ``step`` have been handled
        self._tick = False
        self.cmd: Command | None = None
        self._ref = (0.0, 0.0, 0.0)  # the arm reference in force: θ3_ref (rad), θ̇3_ref (rad/s), its time (s)
        self._rates = (0.0, 0.0)  # the wheel-rate set points in force (rad/s)
        self._encoder_resolution = encoder_resolution(f.encoder_counts)  # rad per count (0: exact)
        self.samples: list[VisualSample] = []
        self.phases: list[tuple[float, str]] = []
        self._recorder = _TickRecorder()
        self._obs = self.plant.observe()

    @property
    def t(self) -> float:
        """Simulated time (s)."""
        return self.step * self.dt

    @property
    def ticks(self) -> int:
        """Control ticks recorded so far."""
        return self._recorder.n

    def tick_columns(self, start: int) -> dict[str, np.ndarray]:
        """The control ticks recorded from tick ``start`` on (SimResult's columns; views, valid until the next step)."""
        return self._recorder.columns(start)

    def next_call(self) -> ControllerInput | None:
        """Advance the plant to the next controller call and return (t, encoders, newly delivered samples);
        None once the time limit has been handled. Raises PlantDivergedError if the physics blew up."""
        vision, plant, ce, dt = self.vision, self.plant, self._control_every, self.dt
        while True:
            if self._processed:
                if self.step >= self.n_steps:
                    return None
                self._advance_window()
            self._processed = True
            step = self.step
            t = step * dt
            obs = self._obs = plant.observe()
            if vision.next_capture_step == step:
                vision.capture(step, obs[OBS_POSE], obs[OBS_WHEEL_ANGLES], obs[OBS_THETA3])
                if self._on_frame is not None:
                    self._on_frame(t, self.imager)
            delivered = vision.deliver(step)
            tick = self._tick = step % ce == 0
            cmd = self.cmd
            if cmd is not None and not delivered and t < cmd.hold_until:  # the controller's promise (Command)
                if tick:  # what the controller would send at this tick
                    q, v, t_ref = self._ref = cmd.reference(t)
                    if cmd.wheels is not None:
                        self._rates = cmd.rates(t, self._encoders(t, obs))
                    self._recorder.add(t, obs, self._rates, q + v * (t - t_ref))
                continue
            if tick or delivered or cmd is None:
                if delivered:
                    self.samples.extend(delivered)
                return t, self._encoders(t, obs), delivered

    def _encoders(self, t: float, obs: np.ndarray) -> Encoders:
        """The joint encoders' readings now (whole counts under ``[faults] encoder_counts``)."""
        if self.faults is None:
            return Encoders(t, obs[OBS_WHEEL_ANGLES], float(obs[OBS_THETA3]))
        wheels, theta3 = self.faults.read(np.array(obs[OBS_WHEEL_ANGLES])), float(self.faults.read(float(obs[OBS_THETA3])))
        return Encoders(t, wheels, theta3)

    def _advance_window(self) -> None:
        """Advance the plant to the next step with an event: the next control tick, frame, delivery or the time
        limit; while the command holds, its ticks are run inside the plant (``Plant.advance``) up to the end
        of the hold."""
        step, ce, dt, cmd, n_steps = self.step, self._control_every, self.dt, self.cmd, self.n_steps
        assert cmd is not None
        end = (step // ce + 1) * ce  # the next tick
        hold_until = cmd.hold_until
        holding = step * dt < hold_until
        if holding:  # the first tick at or after the hold's end
            end = n_steps if math.isinf(hold_until) else max(end, ce * math.ceil(hold_until / (ce * dt)))
            while end - ce > step and (end - ce) * dt >= hold_until:
                end -= ce
            while end < n_steps and end * dt < hold_until:
                end += ce
        target = min(end, self.vision.next_event_step, n_steps)
        self.step = target
        if not holding:
            ok = self.plant.advance(target - step, self._rates, *self._ref, encoder_resolution=self._encoder_resolution)
            rows = None
        else:
            n_ticks = (target - 1) // ce - step // ce  # ticks strictly inside the window
            rows = self._recorder.window(n_ticks) if n_ticks else None
            ok = self.plant.advance(target - step, self._rates, *self._ref, plan=cmd.plan, every=ce, ticks=rows,
                                    wheels=cmd.wheels, encoder_resolution=self._encoder_resolution)
        if not ok:
            raise PlantDivergedError(f"plant diverged before t = {self.t:.3f} s: its state is non-finite, beyond "
                                     f"{DIVERGED_M:g} m, or the physics engine found it unstable")
        if rows is not None:
            self._recorder.commit(len(rows))
            last = rows[-1].tolist()  # plain floats
            if cmd.plan is not None:
                self._ref = (last[TICK_REF], last[TICK_RATE_REF], last[TICK_T])
            if cmd.wheels is not None:
                self._rates = (last[TICK_WHEEL_RATES], last[TICK_WHEEL_RATES + 1])

    def apply(self, cmd: Command) -> None:
        """The controller's answer to the last ``next_call``: held until the next call."""
        self.cmd = cmd
        self._ref = (cmd.theta3_ref, cmd.theta3_rate_ref, cmd.t)  # θ3_r(t) = θ3_ref + θ̇3_ref (t − t_ref)
        self._rates = cmd.wheel_rates
        if not self.phases or self.phases[-1][1] != cmd.phase:
            self.phases.append((self.t, cmd.phase))
        if self._tick:
            self._recorder.add(self.t, self._obs, cmd.wheel_rates, cmd.theta3_ref)

    def result(self, belief: Belief, status: str, message: str, diagnostics: dict) -> SimResult:
        """The immutable result of the run so far."""
        plant = self.plant
        cols = {k: _frozen(v) for k, v in self._recorder.columns().items()}
        final = FinalState(pose=_frozen(plant.pose), wheel_angles=_frozen(plant.wheel_angles),
                           theta3=float(plant.theta3), tip=_frozen(plant.tip))
        depth = plant.tip_depth_mm
        if depth is None:
            depth = penetration_mm(self.scenario, np.vstack([cols["pose"], final.pose]),
                                   np.append(cols["theta3"], final.theta3), plant.terrain)
        status, message = judge(status, message, depth)
        return SimResult(scenario=self.scenario, belief=belief, status=status, message=message, time_s=self.t,
                         phases=tuple(self.phases), samples=tuple(self.samples), final=final,
                         diagnostics=diagnostics, penetration_mm=depth,
                         wall_contact=plant.wall_contact, **cols)


ControllerFactory = Callable[[Belief], Controller]


def simulate(
    scenario: Scenario,
    controller_factory: ControllerFactory = make_controller,
    progress: Callable[[float], None] | None = None,
    on_frame: Callable[[float, Imager], None] | None = None,
    observer: Observer | None = None,
) -> SimResult:
    """Run one maneuver of ``scenario`` and return its immutable result.

    ``progress(t)`` is called every 100 control ticks; ``on_frame(t, imager)`` after each frame is taken;
    ``observer`` after each controller call (``Observer``). None of them changes the run.
    A scenario whose true cameras miss B or the arm's trace at the start (``ncsm.feasibility``) ends at once
    with the status "infeasible".
    """
    rng_model, rng_vision = seed_streams(scenario.run.seed)
    belief = make_belief(scenario, rng_model)
    controller = controller_factory(belief)
    sim = Simulation(scenario, rng_vision, on_frame)
    view = feasibility(scenario)
    if not view.feasible:  # the draw cannot see its task: its own status at t = 0, the controller never runs
        return sim.result(belief, INFEASIBLE, view.message, {})
    status, message = "timeout", ""
    next_progress = 100
    observed = 0  # ticks already shown to the observer
    try:
        while (call := sim.next_call()) is not None:
            t = call[0]
            try:
                cmd = controller.update(*call)
            except EstimationError as e:  # the controller cannot go on: end the run, keep the record
                status, message = "aborted", f"estimation failed at t = {t:.3f} s: {e}"
                break
            sim.apply(cmd)
            if observer is not None:
                observer(call, cmd, sim.tick_columns(observed))
                observed = sim.ticks
            if progress is not None and sim.ticks >= next_progress:
                progress(t)
                next_progress += 100
            if cmd.status is not None:
                status, message = cmd.status, cmd.message
                break
    except PlantDivergedError as e:
        status, message = "aborted", str(e)
    diagnostics = controller.diagnostics() if hasattr(controller, "diagnostics") else {}
    return sim.result(belief, status, message, diagnostics)
