"""Control strategies. ``make_controller`` builds the one a scenario's ``[control]`` names."""

from __future__ import annotations

from ncsm.belief import Belief
from ncsm.control.interface import Command, Controller
from ncsm.control.maneuver import CSMManeuver
from ncsm.control.openloop import OpenLoopController
from ncsm.errors import ScenarioError

BASE_STRATEGIES = {
    "servo-trace": CSMManeuver,
    "servo-horizontal": CSMManeuver,
    "arc": CSMManeuver,
    "csm": CSMManeuver,
    "open-loop": OpenLoopController,
}


def make_controller(belief: Belief) -> Controller:
    """The controller for ``belief.control.base``; ScenarioError if it is not available."""
    name = belief.control.base
    if name not in BASE_STRATEGIES:
        raise ScenarioError(
            f"control.base: strategy {name!r} is not available yet (available: {', '.join(BASE_STRATEGIES)})"
        )
    return BASE_STRATEGIES[name](belief)


__all__ = ["BASE_STRATEGIES", "Command", "Controller", "make_controller"]
