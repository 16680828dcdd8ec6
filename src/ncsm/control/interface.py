"""The controller interface: measurements and the nominal model in, commands out.

A controller is built from a ``Belief`` alone and then called with encoder
readings and the visual samples delivered since its last call. It never
receives the plant, the true scenario or the true cameras; ``ncsm.sim`` is the
only place where truth and belief meet, and it passes only these values.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple, Protocol

from ncsm.sensors.vision import Encoders, VisualSample
from ncsm.trajectory import Quintic, WheelPlan


class Command(NamedTuple):
    """What the controller asks of the drives until its next call (immutable).

    wheel_rates: (left, right) rad/s, tracked by the wheel-rate loops.
    theta3_ref, theta3_rate_ref: the arm reference θ3_r at time ``t`` and its
    rate; the drives follow θ3_r(t) = theta3_ref + theta3_rate_ref·(t' − t)
    until the next command, so a smooth plan stays smooth between calls.
    status: None while running; otherwise the controller's own verdict
    ("engaged", "unconverged", "lost-target", "aborted", "finished"), which ends the run;
    message: why, in one line, when the status alone does not say.
    phase: a short label for plots and records.
    plan, hold_until: a promise that lets the loop skip calls that would change
    nothing (paper §3: the reference trajectory is passed to the joint-level
    controller and updated when new visual information arrives). Until
    ``hold_until`` (s), unless samples are delivered, the controller's command
    at every control tick would be these wheel rates with θ3_r, θ̇3_r sampled
    from ``plan`` at that tick (or held as above when ``plan`` is None); the
    loop then samples it itself instead of calling ``update``. The default
    (−inf) promises nothing: ``update`` is called at every tick.
    wheels: with a hold, the wheel rates are not held but tracked: at each tick
    inside it they are ``wheels.rates`` of that tick's encoder readings (a
    look-then-move step's wheel-angle feedback, ``ncsm.trajectory.WheelPlan``).
    """

    t: float
    wheel_rates: tuple[float, float]
    theta3_ref: float
    theta3_rate_ref: float
    status: str | None = None
    phase: str = ""
    plan: Quintic | None = None
    hold_until: float = -math.inf
    message: str = ""
    wheels: WheelPlan | None = None

    def reference(self, t: float) -> tuple[float, float, float]:
        """The arm reference (θ3_r, θ̇3_r, t_ref) this command promises for a control tick at t (s) inside its
        hold, θ3_r(t') = θ3_r + θ̇3_r (t' − t_ref): sampled from ``plan`` at t, or without a plan its own
        reference, ramping from its own time."""
        if self.plan is None:
            return self.theta3_ref, self.theta3_rate_ref, self.t
        q, v, _ = self.plan.evaluate(t)
        return q, v, t

    def rates(self, t: float, encoders: Encoders) -> tuple[float, float]:
        """The wheel-rate commands (rad/s) this command promises for a control tick at t (s) inside its hold,
        from the encoders read there: its own, or tracked along ``wheels``."""
        return self.wheel_rates if self.wheels is None else self.wheels.rates(t, encoders.wheel_angles)


class Controller(Protocol):
    """A control strategy. Construct with ``(belief)``; then call ``update`` at every control tick and
    whenever samples are delivered (the loop may skip ticks inside a Command's hold, see ``Command``)."""

    def update(self, t: float, encoders: Encoders, samples: Sequence[VisualSample]) -> Command:
        """Return the command at time t (s) from the latest encoders and newly delivered samples."""
        ...
