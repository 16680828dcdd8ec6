"""On-line refinement of the base's image Jacobian (the paper's future work, §5): a safeguarded Broyden update.

The 4×2 image Jacobian J of B's images with respect to the wheel angles is
built from the nominal ("prior calibration") cameras, wheel radius and track
(``image_jacobian``). A strategy inverts only part of it, P J: P (m × 4)
projects a change of B's stacked images onto the error the strategy drives
to zero (the trace normals for servo-trace, the u rows for servo-horizontal;
``BaseStrategy.projection``). Each look-then-move step measures what the base
motion actually did: the wheel turns s (encoders, rad) and the change y of
B's averaged images between the looks before and after it (px). The secant
condition P J s = P y fixes P J along s; Broyden's ("good") rank-one update is
the smallest change that satisfies it, applied in P's rows only (P's rows
are orthonormal, so Pᵀ puts the residual back in image space):

    E ← E + Pᵀ (P y − P (J_nom + E) s) sᵀ / (sᵀ s),     J = J_nom(p_KB) + E.

Only P's rows: the part of y along the traces is large and well measured but
says nothing about the part the strategy inverts, which near the goal is a
small, noisy fraction of it. The correction E is additive on the nominal J of
the current position, so the nominal model's dependence on where B is carries
on between updates; a step that moved B far from where E was learned resets
it. Safeguards, because y is measured through noisy frame averages and a step
may be small:
- a step is used only if the change of the strategy's error it predicts is
  far above the noise of that change (``min_snr`` = 20 times the combined
  standard error of the two looks): in practice the first look-then-move
  steps, from ``fine_px`` down. The last, noise-sized steps would teach ±25 %
  per update (measured), enough to turn a good step into an overshoot;
  they use what the large ones learned;
- the correction is bounded (‖E‖ ≤ ``max_correction``·‖J_nom‖, Frobenius),
  so one bad measurement cannot take J anywhere;
- an update that would make P J nearly singular (condition number above
  ``max_condition_growth`` times the nominal's) is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SecantStep:
    """What one look-then-move step did, for an update: measured, never predicted."""

    s: np.ndarray  # (2,) wheel turns (encoders), rad
    y: np.ndarray  # (2·n_cam,) change of B's averaged images, px
    noise_px: float  # standard error of one coordinate of y (both looks' combined), px
    count_rad: float = 0.0  # the wheel encoders' resolution: s is known to within one count, rad


class SecantJacobian:
    """The refined image Jacobian: nominal J plus a Broyden correction learned from the base's own steps."""

    def __init__(self, min_snr: float = 20.0, max_correction: float = 0.5, max_condition_growth: float = 10.0,
                 reset_distance_m: float = 0.10) -> None:
        self.min_snr = min_snr
        self.max_correction = max_correction
        self.max_condition_growth = max_condition_growth
        self.reset_distance_m = reset_distance_m
        self.E: np.ndarray | None = None  # (2·n_cam, 2) px/rad, None until the first accepted update
        self._where: np.ndarray | None = None  # B's position in K (m) when E was last updated
        self.updates = 0  # accepted updates
        self.refused = 0  # steps not used (too small for their noise, or degenerate)

    def jacobian(self, J_nom: np.ndarray, p_KB: np.ndarray) -> np.ndarray:
        """The refined J (2·n_cam, 2) at B's estimated position p_KB (K, m), given the nominal J there."""
        if self.E is None:
            return J_nom
        assert self._where is not None
        if float(np.linalg.norm(p_KB - self._where)) > self.reset_distance_m:
            self.E, self._where = None, None  # learned elsewhere: the nominal model is the better prior here
            return J_nom
        return J_nom + self.E

    def update(self, J_nom: np.ndarray, p_KB: np.ndarray, step: SecantStep, P: np.ndarray) -> bool:
        """Fold one step into the correction (J_nom, p_KB and P: the nominal J, B's position and the strategy's
        projection where the step started). Returns whether the step was used."""
        J = self.jacobian(J_nom, p_KB)
        s = step.s
        ss = float(s @ s)
        predicted = P @ (J @ s)
        if (ss == 0.0 or float(np.max(np.abs(predicted))) < self.min_snr * step.noise_px
                or float(np.max(np.abs(s))) < self.min_snr * step.count_rad):
            self.refused += 1  # the step's signal (in its images, or in its encoder counts) would be mostly noise
            return False
        E = (J - J_nom) + np.outer(P.T @ (P @ step.y - predicted), s) / ss
        bound = self.max_correction * float(np.linalg.norm(J_nom))
        size = float(np.linalg.norm(E))
        if size > bound:
            E *= bound / size
        if np.linalg.cond(P @ (J_nom + E)) > self.max_condition_growth * np.linalg.cond(P @ J_nom):
            self.refused += 1
            return False
        self.E, self._where = E, np.array(p_KB, dtype=float)
        self.updates += 1
        return True

    @property
    def correction(self) -> float:
        """‖E‖ (Frobenius, px/rad); 0 before the first update."""
        return 0.0 if self.E is None else float(np.linalg.norm(self.E))

