"""When the base stops: on evidence from its own frames, not on a fixed pixel threshold.

After each look (B's image averaged over standing frames) the maneuver knows
its camera-space error e (px, the strategy's measure), the resolution of that
look (``z_sigma`` times the standard error of the averaged image, measured from
the frames' own scatter), and what the error means physically: the base
displacement (B's displacement in K, x ≈ along the target normal at the goal,
y ≈ across it, mm) that the strategy's correction would produce, through the
refined image Jacobian. The base has converged when

* e is below ``tolerance_px`` and maps to less than ``converged_mm`` (small
  enough whatever the noise: along the cameras' depth a pixel is worth several
  times more millimetres than across it), or
* e is below what the frames can resolve, or further steps stopped improving
  it (the best error did not fall by ``improvement`` over ``stall_looks``
  looks), *and* the error that remains now maps to less than
  ``stop_tolerance_mm`` (normal, tangent).

Before a look's error is judged within its resolution, the maneuver makes
sure the look could vouch for it: if the largest error the look allows (error
+ resolution) maps over that tolerance, it averages on (``vouched_px``), so
that a look that reads a true 0.2 px as 0.08 px (a 3σ draw) has the frames to
see it.

When the frames cannot resolve an error larger than that tolerance, the base
cannot converge and the run ends with status ``unconverged`` and a message
saying why. A stall above it is not the end: the steps go on (their size
adapted by the maneuver) until ``max_fine_steps`` is exhausted, which also
ends ``unconverged``. When the mission's time limit leaves no room for another
look-then-move step and the engagement (``final``), the error now is judged
the same way, at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Evidence:
    """One look's evidence."""

    error_px: float  # the strategy's camera-space error
    resolution_px: float  # errors below this are not distinguishable from 0 by this look's frames
    correction_mm: np.ndarray  # (2,) |B's displacement in K| the strategy's correction would make: (x, y), mm

    def remaining_mm(self, error_px: float) -> np.ndarray:
        """(x, y) mm an error of ``error_px`` in the direction of this look's correction maps to (linear)."""
        if self.error_px <= 0.0:
            return np.zeros(2)
        return self.correction_mm * (error_px / self.error_px)


@dataclass(frozen=True)
class Verdict:
    """What the stop rule concluded from a look."""

    kind: str  # "continue", "converged" or "unconverged"
    reason: str  # one line, for the record's message and logs


CONTINUE = Verdict("continue", "")


class StopRule:
    """The base's stop criterion, with its memory of the looks since it was last reset."""

    def __init__(self, tolerance_px: float, stop_tolerance_mm: tuple[float, float],
                 converged_mm: tuple[float, float] = (0.05, 0.05), z_sigma: float = 2.5, stall_looks: int = 2,
                 improvement: float = 0.8) -> None:
        self.tolerance_px = tolerance_px
        self.limit_mm = np.array(stop_tolerance_mm, dtype=float)
        self.converged_mm = np.array(converged_mm, dtype=float)
        self.z_sigma = z_sigma
        self.stall_looks = stall_looks
        self.improvement = improvement
        self.reset()

    def reset(self) -> None:
        """Forget the history (the camera-space models changed, e.g. after the arm's probe)."""
        self.best: Evidence | None = None
        self.since_best = 0

    def resolution(self, standard_error_px: float) -> float:
        """The smallest error a look with this standard error of B's averaged image resolves, px."""
        return self.z_sigma * standard_error_px

    def decide(self, look: Evidence) -> Verdict:
        """The verdict after one look (updates the history)."""
        if self.best is None or look.error_px < self.improvement * self.best.error_px:
            self.best, self.since_best = look, 0
        else:
            self.since_best += 1
            if look.error_px < self.best.error_px:
                self.best = look  # a small improvement: keep the better look, the stall count runs on
        if look.error_px < self.tolerance_px:
            mm = look.remaining_mm(look.error_px)
            if bool(np.all(mm <= self.converged_mm)):
                return Verdict("converged", f"camera-space error {look.error_px:.4f} px < tolerance_px, "
                                            f"{_shown(mm)} <= converged_mm")
        if look.error_px <= look.resolution_px:
            return self._judge(look, max(look.error_px, look.resolution_px),
                               f"error {look.error_px:.4f} px within the frames' resolution {look.resolution_px:.4f} px")
        if self.since_best >= self.stall_looks:
            # Judged where the cart is now, not at the best look: a stall may have left it worse off.
            verdict = self._judge(look, look.error_px, f"no improvement in {self.since_best} steps (best "
                                  f"{self.best.error_px:.4f} px, now {look.error_px:.4f} px)")
            if verdict.kind == "converged":
                return verdict
            self.since_best = 0  # not good enough yet: more steps (bounded by max_fine_steps and the deadline)
        return CONTINUE

    def vouched_px(self, look: Evidence) -> float:
        """The largest error (px) in this look's direction that maps inside ``stop_tolerance_mm``."""
        per_px = look.remaining_mm(1.0)
        return min((lim / k for lim, k in zip(self.limit_mm, per_px, strict=True) if k > 0.0), default=math.inf)

    def final(self, look: Evidence, why: str) -> Verdict:
        """The verdict when no further step can be afforded (the deadline): the error now, judged physically."""
        return self._judge(look, max(look.error_px, look.resolution_px), why)

    def _judge(self, look: Evidence, error_px: float, why: str) -> Verdict:
        mm = look.remaining_mm(error_px)
        shown = _shown(mm)
        limit = f"{self.limit_mm[0]:g} / {self.limit_mm[1]:g} mm"
        if bool(np.all(mm <= self.limit_mm)):
            return Verdict("converged", f"{why}; maps to {shown} <= stop_tolerance_mm {limit}")
        return Verdict("unconverged", f"{why}, but that maps to {shown} > stop_tolerance_mm {limit}")


def _shown(mm: np.ndarray) -> str:
    return f"{mm[0]:.3f} / {mm[1]:.3f} mm (normal / tangent)"


def standard_error(max_std_px: float, n: int) -> float:
    """Standard error of a mean of n frames with sample standard deviation ``max_std_px``, px. One frame
    shows no scatter: 0, so the rule then relies on ``tolerance_px`` and the stall test (never stops early)."""
    return max_std_px / math.sqrt(n) if n >= 2 else 0.0
