"""``CSMPolicy``: the CSM maneuver as an expert policy for ``CameraSpaceReachEnv`` (docs/gym.md).

The maneuver cannot be run through the Box action alone: it sends an arm *position* reference along a
quintic plan, it is called between ticks when a frame is delivered, and it skips the ticks its
command promises to hold (``Command.plan``, ``hold_until``). So the policy attaches itself to the env as
its ``CommandSource``: the env hands it, at every controller call, what ``ncsm.sim.simulate`` hands the
controller (time, encoders, newly delivered samples; the nominal model at the start) and executes its
commands exactly. ``policy(observation)`` returns the action that stands for the tick's command (its
wheel rates and arm rate over the action scale), for datasets; ``step`` checks that it gets that action.
"""

from __future__ import annotations

import math

import gymnasium
import numpy as np

from ncsm.belief import Belief
from ncsm.control import make_controller
from ncsm.control.interface import Command, Controller
from ncsm.gym.env import CameraSpaceReachEnv
from ncsm.sensors.vision import Encoders, VisualSample
from ncsm.sim import ControllerFactory


class CSMPolicy:
    """The controller ``[control]`` names (``make_controller``: the CSM maneuver) driving ``env`` exactly.

    Build it on the env (wrapped or not) before ``reset`` or right after it; each ``reset`` starts a fresh
    controller on the episode's nominal model."""

    def __init__(self, env: gymnasium.Env, controller_factory: ControllerFactory = make_controller) -> None:
        unwrapped = env.unwrapped
        if not isinstance(unwrapped, CameraSpaceReachEnv):
            raise TypeError(f"CSMPolicy drives a CameraSpaceReachEnv, not a {type(unwrapped).__name__}")
        self._env = unwrapped
        self._factory = controller_factory
        self._controller: Controller | None = None
        self._held: Command | None = None  # the controller's last command, with its promise
        unwrapped.attach(self)

    def __call__(self, observation: dict) -> np.ndarray:
        """The action (3,) float32 for this tick: the one that stands for the controller's command."""
        return self._env.source_action

    # ------------------------------------------------------------ CommandSource

    def start(self, belief: Belief) -> None:
        self._controller = self._factory(belief)
        self._held = None

    def command(self, t: float, encoders: Encoders, samples: list[VisualSample]) -> Command:
        """The controller's command at this call; inside a hold (no samples, t before ``hold_until``) the held
        command sampled at t without calling the controller, as ``ncsm.sim`` does."""
        assert self._controller is not None
        held = self._held
        if held is not None and not samples and t < held.hold_until:
            q, v, t_ref = held.reference(t)
            return held._replace(t=t_ref, wheel_rates=held.rates(t, encoders), theta3_ref=q, theta3_rate_ref=v,
                                 hold_until=-math.inf, wheels=None)
        self._held = self._controller.update(t, encoders, samples)
        return self._held._replace(hold_until=-math.inf)  # the env calls at every tick: no hold to run

    def diagnostics(self) -> dict:
        controller = self._controller
        return controller.diagnostics() if controller is not None and hasattr(controller, "diagnostics") else {}
