"""Sample weights for Γ*(C) (paper §3: "higher weights to those samples acquired nearest to the terminus").

Each scheme returns scalar weights in [0, 1], one per sample; schemes combine
by multiplication (``weights_by_proximity(...) * weights_by_recency(...)``)
and a scalar weight w_i stands for W_i = w_i I in ``estimate``. To also weigh
by detection quality, pass W_i = w_i Σ_i⁻¹ (Σ_i: the 2×2 covariance of the
detected centroid, px²) as (N, 2, 2) weights.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.jit import kernel

Array = NDArray[np.float64]


@kernel
def proximity_weight(theta3: float, theta3_terminal: float, width: float) -> float:
    """exp(−½((θ3 − θ3_terminal)/width)²) of one sample (``weights_by_proximity``)."""
    u = (theta3 - theta3_terminal) / width
    return math.exp(-0.5 * u * u)


@kernel
def _proximity_weights(theta3: Array, theta3_terminal: float, width: float) -> Array:
    out = np.empty_like(theta3)
    for i in range(theta3.shape[0]):
        out[i] = proximity_weight(theta3[i], theta3_terminal, width)
    return out


def weights_by_proximity(theta3: ArrayLike, theta3_terminal: float, width: float) -> Array:
    """Gaussian weights exp(−½((θ3_i − θ3_terminal)/width)²) by joint-space proximity to the terminus.

    theta3 (...) and theta3_terminal in rad; width (rad) > 0 is the standard
    deviation of the bell: samples one width away get 0.61, two widths 0.14.
    """
    if not width > 0:
        raise ValueError(f"width must be > 0, got {width}")
    t = np.asarray(theta3, dtype=float)
    return _proximity_weights(np.ascontiguousarray(t.reshape(-1)), float(theta3_terminal), float(width)).reshape(t.shape)


def weights_by_recency(t: ArrayLike, t_now: float, half_life: float) -> Array:
    """Exponential forgetting 2^(−(t_now − t_i)/half_life) of samples taken at times t (...) in s.

    A sample half_life seconds old gets weight ½. Samples from the future
    (t_i > t_now) are an error: the caller has mixed up clocks.
    """
    if not half_life > 0:
        raise ValueError(f"half_life must be > 0, got {half_life}")
    age = t_now - np.asarray(t, dtype=float)
    if np.any(age < 0):
        raise ValueError(f"sample times must not be later than t_now = {t_now}, got max {t_now - age.min()}")
    return np.exp2(-age / half_life)
