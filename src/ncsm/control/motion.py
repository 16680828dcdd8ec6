"""The base's motion model as the controller believes it: the wheel radius r and track b.

Every strategy but one takes them from the nominal model (``NominalMotion``).
Pure CSM for the base (``[control] base = "csm"``, the paper's future work)
does not use the nominal r and b at all: ``EstimatedMotion`` learns them from
how B's estimated position in K (from the camera-space models) responds to
the wheel rotations the encoders measured, and keeps learning with every
look-then-move step.

For wheel turns s = (s1, s2) (rad, left/right) a world-fixed point p in K
moves, to first order about the midpoint p̄ of its two positions,

    Δx = −α (s1 + s2)/2 + β (s2 − s1) ȳ,     Δy = −β (s2 − s1) x̄,

with α = r and β = r/b (``target_point_rates``). That is linear in (α, β):
each stand-still pair of looks adds two rows to a least-squares problem.
The midpoint makes a straight move exact and a turn in place by φ exact to
(2 tan(φ/2) − φ)/φ (0.2 % at 0.15 rad).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np


class MotionModel(Protocol):
    known: bool  # r and b are determined

    @property
    def r(self) -> float:
        """Wheel radius, m (the scale of p_KB as the camera-space models locate B)."""
        ...

    @property
    def b(self) -> float:
        """Track, m."""
        ...

    def add(self, s: np.ndarray, p_before: np.ndarray, p_after: np.ndarray) -> None:
        """What wheel turns s (rad) did to B's estimated position in K (m)."""
        ...


class NominalMotion:
    """The nominal ("prior calibration") r and b, fixed."""

    known = True

    def __init__(self, r: float, b: float) -> None:
        self._r, self._b = r, b

    @property
    def r(self) -> float:
        return self._r

    @property
    def b(self) -> float:
        return self._b

    def add(self, s: np.ndarray, p_before: np.ndarray, p_after: np.ndarray) -> None:
        return None  # the nominal model does not learn


class EstimatedMotion:
    """r and b by least squares over every measured move (normal equations, O(1) per move)."""

    def __init__(self) -> None:
        self._normal = np.zeros((2, 2))  # Σ aᵀa over the rows a = ∂Δp/∂(α, β)
        self._rhs = np.zeros(2)
        self._alpha = self._beta = float("nan")

    @property
    def known(self) -> bool:
        """Both parameters are determined (a straight and a turning move have been seen)."""
        return bool(np.isfinite(self._alpha) and np.isfinite(self._beta))

    @property
    def r(self) -> float:
        return self._alpha

    @property
    def b(self) -> float:
        return self._alpha / self._beta

    def add(self, s: np.ndarray, p_before: np.ndarray, p_after: np.ndarray) -> None:
        mean, diff = 0.5 * (s[0] + s[1]), s[1] - s[0]
        mid = 0.5 * (p_before + p_after)
        rows = np.array([[-mean, diff * mid[1]], [0.0, -diff * mid[0]]])
        d = (p_after - p_before)[:2]
        self._normal += rows.T @ rows
        self._rhs += rows.T @ d
        # Solve once both directions are excited (condition of the 2×2 normal matrix).
        if _condition(self._normal) < 1e8:
            alpha, beta = (float(v) for v in np.linalg.solve(self._normal, self._rhs))
            if alpha > 0.0 and beta > 0.0:  # else keep the last physical estimate (a bad pair of looks)
                self._alpha, self._beta = alpha, beta


def _condition(N: np.ndarray) -> float:
    """The 2-norm condition number of a symmetric positive semi-definite 2×2 matrix N: the ratio of its
    eigenvalues (its singular values), the smaller as det/larger (no cancellation); inf when singular. In
    closed form: ``np.linalg.cond``'s SVD costs more than the rest of a look's learning."""
    (a, b), (_, c) = N.tolist()
    half, mid = 0.5 * (a - c), 0.5 * (a + c)
    large = mid + math.hypot(half, b)
    det = a * c - b * b
    return large * large / det if det > 0.0 and large > 0.0 else math.inf
