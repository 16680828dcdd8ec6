"""``CameraSpaceReachEnv``: one ncsm maneuver as a Gymnasium goal environment (docs/gym.md).

One step is one control tick (1/``control.rate_hz``). The environment is the truth side: it owns a
``ncsm.sim.Simulation`` and drives it exactly as ``ncsm.sim.simulate`` does, the agent in the
controller's place. What the agent gets is made of measurements only (``VisualSample``s, ``Encoders``) and
of the nominal model (``Belief``); the truth (the tip's error, ``error_mm``) goes into ``info`` for
evaluation only.

The simulation calls its controller at every tick and whenever a frame is delivered between ticks. An
action holds until the next tick: the wheel-rate set points and the arm's reference rate it gives are
kept through the between-tick calls, and the arm's reference θ3_r is ramped along that rate from where
the last one left it. A ``CommandSource`` attached with ``attach`` (the expert, ``ncsm.gym.CSMPolicy``)
answers every one of those calls itself, with its exact ``Command``: the side channel that makes a run
through the env the very run ``ncsm run`` makes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any, ClassVar, Protocol

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit

from ncsm.belief import Belief, make_belief
from ncsm.control.interface import Command
from ncsm.errors import EstimationError, ScenarioError, echo_name
from ncsm.experiments.spec import check_ranges, trial_scenario, trial_seed_sequence, with_fields
from ncsm.gym.goals import CameraSpaceGoals
from ncsm.gym.spaces import (
    ActionScale,
    ObservationLayout,
    camera_space_distance,
    clip_action,
    observation_vector,
    ramp_reference,
    sample_points,
)
from ncsm.record import engagement_error_m, result_record
from ncsm.scenario import Scenario, load_scenario
from ncsm.sensors.vision import Encoders, VisualSample
from ncsm.sim import ControllerInput, PlantDivergedError, SimResult, Simulation, seed_streams

ENV_ID = "ncsm/CameraSpaceReach-v0"
SUCCESS_PX = 1.0  # px: default success radius in camera space (≈ 1 mm at the 1 m the cameras see B from)
REST_RAD_S = 0.01  # rad/s: an agent's run is engaged once successful with every encoder rate below this
TIMEOUT = "timeout"


class CommandSource(Protocol):
    """A controller in the loop: the side channel through which an expert drives the env exactly.

    It is handed what ``ncsm.sim.simulate`` hands a controller, no more: the nominal model at the start of
    each episode and, at every controller call of the simulation (each tick, each frame delivered between
    ticks), the time, the encoders and the samples delivered since its last call."""

    def start(self, belief: Belief) -> None:
        """A new episode with this nominal model."""
        ...

    def command(self, t: float, encoders: Encoders, samples: list[VisualSample]) -> Command:
        """The command from t (s) on; its ``hold_until`` must be −inf (the env calls at every tick). May raise
        EstimationError (the episode then ends ``aborted``, as ``ncsm run`` ends it)."""
        ...

    def diagnostics(self) -> dict:
        """What the controller reports, for the episode's record (``samples_used``)."""
        ...


def scenario_template(scenario: str | os.PathLike | Scenario | None, overrides: Mapping[str, Any]) -> Scenario:
    """The template a sweep would use: a scenario file (ranges allowed), a ``Scenario`` or None (the default),
    with ``overrides`` = {table: {field: value}} applied as the file's own tables would be. Raises the
    ScenarioError ``ncsm run`` (or ``ncsm sweep``, for ranges) reports for the same content."""
    if scenario is None:
        template = Scenario()
    elif isinstance(scenario, Scenario):
        template = scenario
    elif isinstance(scenario, str | os.PathLike):
        template = load_scenario(scenario, allow_ranges=True)
    else:
        got = echo_name(type(scenario).__name__)
        raise ScenarioError(f"scenario: expected a TOML file's path, a Scenario or None, got {got}")
    if overrides:
        template = with_fields(template, overrides)
    check_ranges(template)
    return template


class CameraSpaceReachEnv(gymnasium.Env):
    """Put the arm's tip on B with a cart, an arm and two uncalibrated cameras (docs/gym.md).

    ``scenario``: a scenario file (its ranges are drawn per episode, like a sweep's), a ``Scenario`` or None;
    ``overrides``: tables of fields, ``control={"base": "arc"}``; ``success_px``: the camera-space distance
    (px, largest over the cameras) below which ``info["is_success"]``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 100}  # fps: the instance's tick rate

    def __init__(self, scenario: str | os.PathLike | Scenario | None = None, render_mode: str | None = None,
                 success_px: float = SUCCESS_PX, **overrides: Any) -> None:
        self.template = sc = scenario_template(scenario, overrides)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode: {render_mode!r} is not one of {self.metadata['render_modes']}")
        if not success_px > 0.0:
            raise ValueError(f"success_px: must be positive, got {success_px!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": sc.control.rate_hz}
        self.success_px = float(success_px)
        self.layout = ObservationLayout(len(sc.cameras), len(sc.arm.cues))
        self.scale = ActionScale.of(sc)
        self._resolutions = np.array([cam.resolution for cam in sc.cameras], dtype=float)
        self._limits = (math.radians(sc.arm.limits_deg[0]), math.radians(sc.arm.limits_deg[1]))
        self._control_every = round(1.0 / (sc.control.rate_hz * sc.run.dt))  # physics steps a tick (as ncsm.sim)
        self._n_steps = round(sc.run.duration_s / sc.run.dt)
        self.max_episode_steps = math.ceil(self._n_steps / self._control_every)  # the ticks before the time limit
        low, high = self.layout.bounds()
        goal = spaces.Box(-np.inf, np.inf, (2 * len(sc.cameras),), np.float64)
        self.observation_space = spaces.Dict({"observation": spaces.Box(low, high, dtype=np.float64),
                                              "achieved_goal": goal, "desired_goal": goal})
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self._source: CommandSource | None = None
        self._sim: Simulation | None = None

    # ------------------------------------------------------------ the Gymnasium API

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start trial ``seed`` of the template's sweep (base seed ``[run] seed``): the same start, nominal model
        and image noise as that trial of ``ncsm sweep``. Without a seed, the trial is drawn from the env's
        generator."""
        super().reset(seed=seed)
        self.trial = seed if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self.scenario = sc = trial_scenario(self.template, trial_seed_sequence(self.template.run.seed, self.trial))
        self._B_W, self._target_frame = sc.target.B, sc.target.frame  # for info's true error (evaluation only)
        rng_model, rng_vision = seed_streams(sc.run.seed)  # as simulate: the belief, then the simulation
        self.belief = make_belief(sc, rng_model)
        self._sim = Simulation(sc, rng_vision)
        self._goals = CameraSpaceGoals(self.belief)
        self._latest: tuple[np.ndarray | None, float] = (None, 0.0)  # the latest sample's points, its time taken
        self._missing = 0  # consecutive samples without B in some camera
        self._status: str | None = None
        self._message = ""
        self._clipped_total = 0
        self._steps = 0
        call = self._sim.next_call()
        assert call is not None  # the start is always a controller call
        self._take(call[2])
        t, enc, _ = call
        self._ref = (enc.theta3, 0.0, t)  # an agent's arm reference: where the arm starts, at rest
        self._previous = enc
        self._rates = np.zeros(3)  # θ̇1, θ̇2, θ̇3 (rad/s) over the last tick, from the encoders
        self._call = call
        if self._source is not None:
            self._source.start(self.belief)
            self._ask(call)
        obs = self._observation()
        return obs, self._info(float(camera_space_distance(obs["achieved_goal"], obs["desired_goal"])), 0)

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        """One control tick under ``action`` (clipped into the box; with a source attached, the source's command
        instead, ``action`` being the one that stands for it): (observation, reward, terminated, truncated, info)."""
        if self._sim is None or self._status is not None:
            raise gymnasium.error.ResetNeeded("the episode has ended (or not begun): call reset()")
        a, clipped = clip_action(action)
        self._clipped_total += clipped
        self._steps += 1
        if self._source is not None:
            cmd = self._pending
            if not np.array_equal(np.asarray(action, dtype=np.float32), self._pending_action):
                raise ValueError("action: this env is driven by its attached command source (CSMPolicy); step() takes "
                                 "the action that source's policy returned for this tick")
        else:
            cmd = self._command(a)
        self._sim.apply(cmd)
        self._advance(cmd)
        obs = self._observation()
        distance = float(camera_space_distance(obs["achieved_goal"], obs["desired_goal"]))
        if self._status is None and self._source is None:
            self._judge(distance)
        if self._status is None and self._sim.step >= self._n_steps:
            self._status = TIMEOUT
        info = self._info(distance, clipped)
        return obs, -distance, self._status not in (None, TIMEOUT), self._status == TIMEOUT, info

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """−(camera-space distance), px: the largest over the cameras of the tip's predicted image's distance
        to B's image; vectorised over leading axes of the goals (GoalEnv)."""
        return -camera_space_distance(achieved_goal, desired_goal)

    def render(self) -> np.ndarray | None:
        """An RGB frame (H, W, 3) uint8 of what the cameras see now (``ncsm.gym.render``), or None without
        ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array" or self._sim is None:
            return None
        from ncsm.gym.render import camera_frames  # OpenCV only when frames are asked for

        obs = self._observation()
        return camera_frames(self.scenario, self._sim.plant.pose, self._sim.plant.theta3, obs["achieved_goal"],
                             obs["desired_goal"], self._goals.target_seen, f"t = {self._call[0]:.2f} s  {self._status or ''}")

    # ------------------------------------------------------------ the side channel

    def attach(self, source: CommandSource | None) -> None:
        """Let ``source`` answer every controller call from now on (None: the actions again). Only between
        episodes or right after ``reset``: a controller must see an episode from its start."""
        if self._sim is not None and self._steps > 0 and self._status is None:
            raise RuntimeError("attach: an episode is under way; attach before reset() or right after it")
        self._source = source
        if source is not None and self._sim is not None and self._status is None:
            source.start(self.belief)
            self._ask(self._call)

    @property
    def source_action(self) -> np.ndarray:
        """The action (3,) float32 that stands for the attached source's command at this tick (``step`` wants it)."""
        return self._pending_action.copy()

    def result(self) -> SimResult:
        """The simulation's result so far (the episode's status and message; the source's diagnostics)."""
        assert self._sim is not None
        diagnostics = self._source.diagnostics() if self._source is not None else {}
        return self._sim.result(self.belief, self._status or TIMEOUT, self._message, diagnostics)

    # ------------------------------------------------------------ inside a step

    def _command(self, a: np.ndarray) -> Command:
        """An action's command at this tick: wheel rates held, the arm reference ramped from the last one."""
        t = self._call[0]
        wheel_rates, arm_rate = self.scale.rates(a)
        self._ref = (ramp_reference(self._ref, t, self._limits), arm_rate, t)
        return Command(t, wheel_rates, self._ref[0], arm_rate, phase="agent")

    def _advance(self, cmd: Command) -> None:
        """Run the simulation to the next tick; the calls between ticks get ``cmd`` again or the source's answer."""
        sim = self._sim
        assert sim is not None
        while True:
            try:
                call = sim.next_call()
            except PlantDivergedError as e:
                self._end("aborted", str(e))
                return
            if call is None:
                self._end(TIMEOUT, "")
                return
            self._take(call[2])
            self._call = call
            if sim.step % self._control_every == 0:
                break
            if self._source is not None:  # a frame delivered between ticks: the controller's call (ncsm.sim)
                answer = self._ask(call)
                if answer is None:
                    return
                cmd = answer
            sim.apply(cmd)
        t, enc, _ = call
        dt = t - self._previous.t
        self._rates = np.array([*(enc.wheel_angles - self._previous.wheel_angles), enc.theta3 - self._previous.theta3]) / dt
        self._previous = enc
        if self._source is not None:
            self._ask(call)

    def _ask(self, call: ControllerInput) -> Command | None:
        """The source's command for a call (kept for ``step``), or None once its answer ended the episode."""
        assert self._source is not None and self._sim is not None
        try:
            cmd = self._source.command(*call)
        except EstimationError as e:  # as simulate: the controller cannot go on, the run ends with a record
            self._end("aborted", f"estimation failed at t = {call[0]:.3f} s: {e}")
            return None
        self._pending, self._pending_action = cmd, self.scale.action(cmd)
        if cmd.status is not None:
            self._sim.apply(cmd)
            self._end(cmd.status, cmd.message)
            return None
        return cmd

    def _take(self, samples: list[VisualSample]) -> None:
        """Delivered samples: into the env's C, the count of frames without B, the observation's latest points."""
        for s in samples:
            self._goals.add(s)
            self._missing = 0 if s.sees_target else self._missing + 1
        if samples:
            self._latest = (sample_points(self.layout, self._resolutions, samples[-1]), samples[-1].t_taken)

    def _end(self, status: str, message: str) -> None:
        self._status, self._message = status, message

    def _judge(self, distance: float) -> None:
        """An agent's run ends like the maneuver's: engaged (successful at rest: camera-space ``distance`` px
        below ``success_px``, every encoder rate below REST_RAD_S) or lost (B out of view for
        ``control.lost_frames`` frames)."""
        if self._missing >= self.scenario.control.lost_frames:
            self._end("lost-target", f"B not detected in every camera for {self._missing} frames")
        elif distance < self.success_px and np.all(np.abs(self._rates) < REST_RAD_S):
            self._end("engaged", "")

    def _observation(self) -> dict:
        t, enc, _ = self._call
        points, t_taken = self._latest
        return {
            "observation": observation_vector(self.layout, points, t, t_taken, enc.theta3, self._rates[:2]),
            "achieved_goal": self._goals.achieved(enc.theta3),
            "desired_goal": self._goals.desired(),
        }

    def _info(self, distance: float, clipped: int) -> dict:
        assert self._sim is not None
        e = engagement_error_m(self._sim.plant.tip, self._B_W, self._target_frame) * 1e3  # the truth: evaluation only
        info = {
            "is_success": distance < self.success_px,
            "distance_px": distance,
            "error_mm": {"normal": float(e[0]), "tangent_h": float(e[1]), "tangent_v": float(e[2]),
                         "norm": float(np.linalg.norm(e))},
            "t": float(self._call[0]),
            "status": self._status,
            "clipped": clipped,
            "clipped_total": self._clipped_total,
            "trial": self.trial,
        }
        if self._status is not None:
            info["record"] = result_record(self.result())
            info["status"] = info["record"]["status"]  # as judged: "unsafe" when the tip went into the surface
        return info


def make_env(scenario: str | os.PathLike | Scenario | None = None, render_mode: str | None = None,
             success_px: float = SUCCESS_PX, **overrides: Any) -> gymnasium.Env:
    """The registered entry point: the env under a ``TimeLimit`` of the scenario's ``[run] duration_s``."""
    env = CameraSpaceReachEnv(scenario, render_mode, success_px, **overrides)
    return TimeLimit(env, env.max_episode_steps)
