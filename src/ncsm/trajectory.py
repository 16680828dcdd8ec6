"""Smooth joint reference trajectories θ3_r(t) and their on-line upgrade (paper §3).

A plan is a quintic in time from a start state (θ, θ̇, θ̈) to a goal at rest.
When new visual information changes the goal, ``Quintic.replan`` starts a new
quintic from the *current reference state* of the old one, so θ3_r, its rate
and its acceleration stay continuous through every upgrade.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ncsm.jit import kernel

MIN_PLAN_S = 0.01  # s: the shortest re-plan (10 physics steps at the default dt; shorter ones overflow in T⁻⁵)


@kernel
def quintic_at(c: NDArray[np.float64], t: float) -> tuple[float, float, float]:
    """(θ, θ̇, θ̈) at time t of the plan with coefficients c = (t0, T, a0, …, a5), clamped to [t0, t0 + T]."""
    tau = min(max(t - c[0], 0.0), c[1])
    a0, a1, a2, a3, a4, a5 = c[2], c[3], c[4], c[5], c[6], c[7]
    q = a0 + tau * (a1 + tau * (a2 + tau * (a3 + tau * (a4 + tau * a5))))
    v = a1 + tau * (2 * a2 + tau * (3 * a3 + tau * (4 * a4 + tau * 5 * a5)))
    acc = 2 * a2 + tau * (6 * a3 + tau * (12 * a4 + tau * 20 * a5))
    return q, v, acc


@kernel
def tracked_rates(c: NDArray[np.float64], t: float, w1: float, w2: float, gain: float,
                  deadband: float) -> tuple[float, float]:
    """Wheel-rate commands (rad/s) at time t that track the wheel-angle plans c (2, 8) (``quintic_at``) from
    the encoder readings w1, w2 (rad): θ̇_i = v_i(t) + gain·(q_i(t) − w_i), the feedback left out while
    |q_i − w_i| ≤ deadband (within a count of a quantised encoder the error is unknown: no hunting)."""
    q1, v1, _ = quintic_at(c[0], t)
    q2, v2, _ = quintic_at(c[1], t)
    e1, e2 = q1 - w1, q2 - w2
    return v1 + (gain * e1 if abs(e1) > deadband else 0.0), v2 + (gain * e2 if abs(e2) > deadband else 0.0)


class WheelPlan(NamedTuple):
    """A base move's promise to the loop (``ncsm.control.Command.wheels``): until the command's
    ``hold_until``, the wheel-rate command at each control tick is ``tracked_rates`` of these plans from
    that tick's encoder readings, so the loop (or the plant, in one compiled call) runs the feedback."""

    coefficients: NDArray[np.float64]  # (2, 8): the left and right wheel-angle quintics' (t0, T, a0, …, a5)
    gain: float  # 1/s
    deadband: float  # rad

    def rates(self, t: float, wheel_angles: NDArray[np.float64]) -> tuple[float, float]:
        """The wheel-rate commands (rad/s) at t from the encoders' wheel angles (2,) rad."""
        w1, w2 = wheel_angles.tolist()
        return tracked_rates(self.coefficients, t, w1, w2, self.gain, self.deadband)


@dataclass(frozen=True)
class Quintic:
    """θ(t) = Σ a_k τ^k, τ = t − t0 ∈ [0, T]; held at the goal after T."""

    t0: float
    T: float
    a: tuple[float, float, float, float, float, float]
    coefficients: NDArray[np.float64] = field(init=False, repr=False, compare=False)  # (t0, T, a0, …, a5)

    def __post_init__(self) -> None:
        c = np.array([self.t0, self.T, *self.a], dtype=float)
        c.setflags(write=False)
        object.__setattr__(self, "coefficients", c)

    @classmethod
    def between(cls, t0: float, T: float, q0: float, v0: float, acc0: float, q1: float) -> Quintic:
        """From (q0, v0, acc0) at t0 to (q1, 0, 0) at t0 + T (T > 0)."""
        h = q1 - q0
        a3 = (20 * h - (12 * v0) * T - (3 * acc0) * T**2) / (2 * T**3)
        a4 = (-30 * h + (16 * v0) * T + (3 * acc0) * T**2) / (2 * T**4)
        a5 = (12 * h - (6 * v0) * T - acc0 * T**2) / (2 * T**5)
        return cls(t0, T, (q0, v0, 0.5 * acc0, a3, a4, a5))

    @property
    def goal(self) -> float:
        return self.evaluate(self.t0 + self.T)[0]

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """(θ, θ̇, θ̈) at time t (clamped to the plan's interval)."""
        return quintic_at(self.coefficients, t)

    def done(self, t: float) -> bool:
        return t >= self.t0 + self.T

    def replan(self, t: float, goal: float, min_duration: float, max_rate: float) -> Quintic:
        """A new plan from this plan's state at t to ``goal``, continuous to the second derivative.

        The duration keeps the remaining time of the old plan but is at least
        ``min_duration`` and long enough that the peak rate stays below
        ``max_rate`` (a rest-to-rest quintic peaks at 1.875·|Δθ|/T).
        """
        if t >= self.t0 + self.T and goal == self.goal:
            return self  # ended on this very goal: a new plan would only chase the end's rounding residue
        q, v, acc = self.evaluate(t)
        remaining = max(self.t0 + self.T - t, 0.0)
        T = max(remaining, min_duration, 1.875 * abs(goal - q) / max_rate + abs(v) / max_rate)
        # Never past the goal: a plan still moving toward a goal that came nearer would overshoot it
        # (into the surface, at the engagement) if it took its time; it stops in time instead, unless that
        # takes less than MIN_PLAN_S (then it passes by at most about |θ̇|·MIN_PLAN_S).
        T = max(min(T, no_overshoot_duration(goal - q, v, acc)), MIN_PLAN_S)
        return Quintic.between(t, T, q, v, acc, goal)


def no_overshoot_duration(h: float, v0: float, acc0: float) -> float:
    """The longest duration T (s) of a quintic from (0, v0, acc0) to (h, 0, 0) that does not pass h; inf when
    every duration is safe, or none is (h = 0 while moving: the plan's rule decides). A quintic that passes h
    arrives at it from beyond, with the third derivative 6(60h − 24 v0 T − 3 acc0 T²)/T³ of the wrong sign
    at the end; T up to that polynomial's positive root leaves no overshoot (``tests/test_maneuver.py``
    samples it)."""
    if h == 0.0:
        return math.inf
    s = 1.0 if h > 0.0 else -1.0
    H, V, A = abs(h), s * v0, s * acc0  # the goal ahead (H > 0)
    disc = 576.0 * V * V + 720.0 * A * H
    if disc < 0.0:
        return math.inf
    den = 24.0 * V + math.sqrt(disc)  # the root 120 H / den of 3A T² + 24 V T − 60 H, free of cancellation
    return 120.0 * H / den if den > 0.0 else math.inf

