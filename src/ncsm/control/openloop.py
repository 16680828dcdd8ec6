"""A scripted open-loop drive: the placeholder base strategy until the CSM maneuver lands.

It does not look at the images: it sweeps the arm through its range (the
"sufficiently rich" pre-planned motion of paper §3), then drives a fixed
S-shaped path at the cruise speed and stops. Useful to exercise the plant,
sensors and recorder end to end; it does not engage the target.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ncsm.belief import Belief
from ncsm.control.interface import Command
from ncsm.kinematics import wheel_rates
from ncsm.sensors.vision import Encoders, VisualSample


class OpenLoopController:
    """Arm sweep (``sweep_s``), then a drive of ``drive_s`` with a sinusoidal yaw rate."""

    def __init__(self, belief: Belief, sweep_s: float = 4.0, drive_s: float = 8.0) -> None:
        self._b = belief
        self._sweep_s = sweep_s
        self._drive_s = drive_s
        self.samples_seen = 0

    def update(self, t: float, encoders: Encoders, samples: Sequence[VisualSample]) -> Command:
        self.samples_seen += len(samples)
        lo, hi = self._b.arm.limits
        if t < self._sweep_s:
            # One cosine sweep hi → lo → hi (the arm starts raised, out of the way):
            # a smooth reference with zero rate at both ends.
            w = 2.0 * math.pi / self._sweep_s
            mid, amp = 0.5 * (lo + hi), 0.5 * (hi - lo)
            ref = mid + amp * math.cos(w * t)
            rate = -amp * w * math.sin(w * t)
            return Command(t, (0.0, 0.0), ref, rate, phase="sweep")
        if t < self._sweep_s + self._drive_s:
            tau = t - self._sweep_s
            v = self._b.control.speed * min(1.0, tau / 1.0)
            omega = 0.25 * math.sin(2.0 * math.pi * tau / self._drive_s)
            w1, w2 = wheel_rates(v, omega, self._b.wheel_radius, self._b.track)
            return Command(t, (float(w1), float(w2)), hi, 0.0, phase="drive")
        return Command(t, (0.0, 0.0), hi, 0.0, status="finished", phase="stop")
