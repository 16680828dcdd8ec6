"""Exact one-step maps of an autonomous linear system, computed once per plant.

The plant's linear parts (motor currents and joint rates under held voltages)
are written as *autonomous* systems ξ̇ = Ã ξ by carrying the inputs in the
state: a held input u has u̇ = 0, a ramp input has u̇ = u1 with u̇1 = 0. Over one
step of length dt from ξ0 everything then follows from matrix exponentials:

    ξ(dt)            = e^{Ã dt} ξ0                       (``transition``)
    ∫₀^dt ξ(s) ds    = (∫₀^dt e^{Ã s} ds) ξ0              (``integral``)
    ∫₀^dt ξᵀ Q ξ ds  = ξ0ᵀ (∫₀^dt e^{Ãᵀ s} Q e^{Ã s} ds) ξ0  (``quadratic``, Van Loan 1978)

so wheel-angle increments (∫ rates), charge (∫ currents) and dissipated energy
(∫ R i², ∫ c θ̇²) are exact to rounding under zero-order-hold voltage, however
stiff the electrical dynamics (L/R = 0.5 ms against dt = 1 ms).

Rows of the exponential that the structure of Ã fixes are written exactly rather
than taken from ``expm`` (which leaves rounding of ~1e-17 in them): a state
whose row of Ã is zero (a held input, the rate of a locked joint) keeps its
value, so its rows are e_iᵀ and dt·e_iᵀ; a state driven only by such states
(a ramp, the angle of a locked joint) moves linearly, with rows e_iᵀ + dt·Ã_i and
dt·e_iᵀ + ½dt²·Ã_i. So a held voltage stays bit-for-bit held and a locked joint
does not creep.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ExactStep:
    """Exact maps over one step dt of ξ̇ = Ã ξ (n states).

    transition: (n, n) e^{Ã dt}; integral: (n, n) ∫₀^dt e^{Ã s} ds (s);
    quadratic: (k, n, n) ∫₀^dt e^{Ãᵀ s} Q_j e^{Ã s} ds for each weight Q_j (s · unit of Q).
    """

    transition: Array
    integral: Array
    quadratic: Array


def exact_step(A: ArrayLike, dt: float, weights: Sequence[ArrayLike] = ()) -> ExactStep:
    """Transition, state integral and quadratic-form integrals of ξ̇ = Ã ξ over dt (s).

    ``weights`` are symmetric (n, n) matrices Q_j; each quadratic integral comes
    from one exponential of the block matrix [[−Ãᵀ, Q], [0, Ã]] (Van Loan).
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    aug = np.zeros((2 * n, 2 * n))
    aug[:n, :n] = A
    aug[:n, n:] = np.eye(n)
    E = expm(aug * dt)
    transition, integral = E[:n, :n].copy(), E[:n, n:].copy()
    constant = ~A.any(axis=1)
    for i in range(n):
        if constant[i]:
            transition[i], integral[i] = 0.0, 0.0
            transition[i, i], integral[i, i] = 1.0, dt
        elif not A[i, ~constant].any():  # driven by constant states only: exactly linear in time
            transition[i], integral[i] = dt * A[i], 0.5 * dt * dt * A[i]
            transition[i, i] += 1.0
            integral[i, i] += dt
    quads = []
    for Q in weights:
        vl = np.zeros((2 * n, 2 * n))
        vl[:n, :n] = -A.T
        vl[:n, n:] = np.asarray(Q, dtype=float)
        vl[n:, n:] = A
        F = expm(vl * dt)
        W = transition.T @ F[:n, n:]
        quads.append(0.5 * (W + W.T))  # symmetric by construction; remove rounding asymmetry
    quadratic = np.array(quads).reshape(len(quads), n, n)
    return ExactStep(transition=transition, integral=integral, quadratic=quadratic)
