"""Statistics of a sweep: the Wilson score interval and the Table-1-style tolerance table (pure functions)."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ncsm.record import UNCOUNTED_STATUSES

Z_95 = 1.959963984540054  # standard normal quantile at 0.975 (two-sided 95 %)

ERROR_COLUMNS = (  # (label, table column): the paper's Table 1 directions, then the norm
    ("normal", "error_normal_mm"),
    ("tangent_h", "error_tangent_h_mm"),
    ("tangent_v", "error_tangent_v_mm"),
    ("norm", "error_norm_mm"),
)
PAPER_TOLERANCE_MM = {"normal": 2.0, "tangent_h": 0.5, "tangent_v": 0.5}  # the paper's Table 1 (± mm)


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval (no continuity correction) for a binomial proportion ``successes / n``."""
    if not 0 <= successes <= n or n < 1:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes}/{n}")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # At k = n (k = 0) the upper (lower) bound is exactly 1 (0); rounding would leave it a bit short, and
    # then a rate of 100 % would not lie inside its own interval.
    return (0.0 if successes == 0 else max(0.0, centre - half)), (1.0 if successes == n else min(1.0, centre + half))


@dataclass(frozen=True)
class Tolerance:
    """Spread of one absolute error over the engaged trials, mm."""

    n: int
    mean: float
    std: float  # sample standard deviation (ddof = 1; NaN for n < 2)
    p95: float  # 95th percentile (linear interpolation between order statistics)
    max: float


def tolerance(errors_mm: np.ndarray) -> Tolerance:
    """Mean, std, 95th percentile and max of ``|errors_mm|`` (NaN for an empty array)."""
    a = np.abs(np.asarray(errors_mm, dtype=float))
    if a.size == 0:
        return Tolerance(0, math.nan, math.nan, math.nan, math.nan)
    std = float(np.std(a, ddof=1)) if a.size > 1 else math.nan
    return Tolerance(int(a.size), float(np.mean(a)), std, float(np.percentile(a, 95)), float(np.max(a)))


def tolerance_table(table: dict[str, np.ndarray]) -> dict[str, Tolerance]:
    """``tolerance`` of each error direction (``ERROR_COLUMNS``) over the engaged trials of a sweep table."""
    engaged = table["engaged"].astype(bool)
    return {label: tolerance(table[column][engaged]) for label, column in ERROR_COLUMNS}


def within_paper_tolerance(table: dict[str, np.ndarray]) -> int:
    """Engaged trials whose error is inside the paper's Table 1 tolerance in all three directions."""
    inside = table["engaged"].astype(bool)
    for label, column in ERROR_COLUMNS:
        if label in PAPER_TOLERANCE_MM:
            inside &= np.abs(table[column]) <= PAPER_TOLERANCE_MM[label]
    return int(inside.sum())


@dataclass(frozen=True)
class Agreement:
    """Whether two sweeps' outcomes could come from one distribution.

    rates_overlap: each success rate lies inside the other's 95 % Wilson interval.
    ks_p: per error direction (``ERROR_COLUMNS`` label), the two-sample Kolmogorov–Smirnov p-value of the
    signed errors of the engaged trials (NaN when either sweep has none).
    """

    rates_overlap: bool
    ks_p: dict[str, float]


def agreement(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> Agreement:
    """``Agreement`` of two sweep tables (each with at least one finished trial; a sweep of infeasible draws only
    has no rate, and its interval is taken as [0, 1])."""
    from scipy.stats import ks_2samp  # only the comparison needs scipy.stats (slow to import)

    def rate(t: dict[str, np.ndarray]) -> tuple[float, tuple[float, float]]:
        k, n = success_rate(t)
        return (k / n, wilson_interval(k, n)) if n else (math.nan, (0.0, 1.0))

    (ra, (la, ha)), (rb, (lb, hb)) = rate(a), rate(b)
    ks = {}
    for label, column in ERROR_COLUMNS:
        xa, xb = (t[column][t["engaged"].astype(bool)] for t in (a, b))
        ks[label] = float(ks_2samp(xa, xb).pvalue) if xa.size and xb.size else math.nan
    return Agreement(rates_overlap=bool(lb <= ra <= hb and la <= rb <= ha), ks_p=ks)


def counted(table: dict[str, np.ndarray]) -> np.ndarray:
    """Mask of the trials a success rate counts: all but the infeasible draws (``UNCOUNTED_STATUSES``)."""
    return ~np.isin(table["status"], UNCOUNTED_STATUSES)


def success_rate(table: dict[str, np.ndarray]) -> tuple[int, int]:
    """(engaged, counted) trials of a sweep table: the success rate is their ratio, over the feasible draws."""
    return int(table["engaged"].astype(bool).sum()), int(counted(table).sum())


def status_counts(table: dict[str, np.ndarray]) -> dict[str, int]:
    """Trials per status, most frequent first (ties by name)."""
    counts = Counter(table["status"].tolist())
    return dict(sorted(counts.items(), key=lambda sc: (-sc[1], sc[0])))


def sweep_summary(table: dict[str, np.ndarray], trials: int) -> dict[str, Any]:
    """JSON-able summary of a sweep table: counts, success rate with its 95 % Wilson interval, tolerances (mm).

    The success rate is over the feasible trials (``feasible``: finished minus the infeasible draws).
    Undefined values (no feasible or no engaged trial) are None.
    """
    k, n = success_rate(table)
    return {
        "trials": trials,
        "finished": int(table["trial"].size),
        "feasible": n,
        "infeasible": int(table["trial"].size) - n,
        "engaged": k,
        "statuses": status_counts(table),
        "success_rate": k / n if n else None,
        "success_rate_wilson_95": list(wilson_interval(k, n)) if n else None,
        "within_paper_tolerance": within_paper_tolerance(table),
        "tolerance_mm": {
            label: {key: None if isinstance(v, float) and math.isnan(v) else v for key, v in asdict(t).items()}
            for label, t in tolerance_table(table).items()
        },
    }
