"""Focal length from the samples themselves: removing the nominal f0's error from flattening.

Flattening (``ncsm.csm.estimation``) needs an approximate focal length f0 to
turn the fitted scale into depths, Z_r = f0/s. With exact depths the
flattened samples are an exact weak-perspective image and the fit's residual
vanishes; with a wrong f0 the depths are scaled, the flattening factors
Z_i/Z_r are wrong in proportion to the samples' depth spread, and the
residual grows quadratically with the error (measured on the default
platform: cost ×4 for ±2 %, prediction at the terminus off by 0.13 px for
±5 %). So the sweep's perspective signal identifies f: we take the f that
minimises the flattened fit's cost Γ*, a 1-D bounded problem solved by
Brent's method, each evaluation one fit from the samples' moments
(``estimate_moments``: O(1) in the number of samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize_scalar

from ncsm.csm.estimation import CSMFit, Flatten, Moments, _optical_axis, estimate_moments, flattened_cost, raise_for
from ncsm.errors import EstimationError


@dataclass(frozen=True)
class FocalFit:
    """Result of ``estimate_focal``: f (px), the fit at f, and Brent's evaluation count."""

    focal_px: float
    fit: CSMFit
    evaluations: int


def estimate_focal(
    samples: Moments,
    initial: ArrayLike,
    reference: ArrayLike,
    focal_guess: float,
    rel_bounds: tuple[float, float] = (0.7, 1.3),
    rel_tol: float = 1e-4,
) -> FocalFit:
    """The focal length (px) whose flattening makes the samples most nearly weak-perspective.

    samples: the weighted samples' ``Moments`` (``Moments.of(P, x, weights)`` for cart-frame cue positions
    P (N, 3), m, and their images x (N, 2), px relative to the principal point); initial the
    branch-defining C (see ``estimate``), reference the flattening reference P_ref (m, K), focal_guess
    the nominal f0 (px). Searches f in focal_guess·rel_bounds. Requires samples with depth spread (an arm
    sweep); raises EstimationError when the cost does not discriminate (flat within rounding), i.e. f is
    not observable.
    """
    lo, hi = (focal_guess * b for b in rel_bounds)

    def fit(f: float) -> CSMFit:
        return estimate_moments(samples, initial=initial, flatten=Flatten(focal_px=f, reference=reference))

    ref = Flatten(focal_px=lo, reference=reference).reference - samples.origin  # (validated)
    axis = _optical_axis(np.ascontiguousarray(initial, dtype=float))

    def cost(f: float) -> float:  # ``fit(f).cost`` (f within the positive bounds), without the rest of the fit
        status, payload, value = flattened_cost(samples.M, samples.n_positive, samples.lo, samples.hi, axis,
                                                float(f), ref, samples.origin)
        raise_for(status, payload)
        return value

    res = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": rel_tol * focal_guess})
    c_lo, c_hi = cost(lo), cost(hi)
    if not (min(c_lo, c_hi) > res.fun * (1 + 1e-6) + 1e-12 + samples.rounding):
        raise EstimationError(f"focal length not observable from these samples (cost {res.fun:.3g} at best, "
                              f"{c_lo:.3g} / {c_hi:.3g} at the bounds)")
    f = float(res.x)
    return FocalFit(f, fit(f), int(res.nfev) + 3)
