"""The result record (DESIGN.md §3): one JSON object per maneuver.

``error_mm`` is computed here from the plant's true final state and the true
geometry; anyone can recompute it from ``final_state`` and ``scenario``.

A record is valid JSON: a number that is not finite (a diverged plant's NaN
state, say) is written as null, and the record then lists each such value's
path in ``non_finite`` (the key is present only then).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ncsm import __version__
from ncsm.feasibility import INFEASIBLE
from ncsm.sim import SimResult

ENGAGED_STATUSES = ("engaged",)
# A property of the draw, not an outcome of the method: neither engaged nor failed, and left out of the
# success rate (ncsm.experiments.stats).
UNCOUNTED_STATUSES = (INFEASIBLE,)


def engagement_error_m(tip_W: np.ndarray, B_W: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Components (normal, tangent_h, tangent_v) in m of A − B on the target frame rows (n, t1, t2)."""
    return frame @ (np.asarray(tip_W, dtype=float) - np.asarray(B_W, dtype=float))


def result_record(result: SimResult) -> dict[str, Any]:
    """The JSON-able record of a run."""
    sc = result.scenario
    B = sc.target.B
    with np.errstate(invalid="ignore", over="ignore"):  # a non-finite tip gives non-finite errors: null below
        e = engagement_error_m(result.final.tip, B, sc.target.frame) * 1e3
    return finite_record({
        "status": result.status,
        "message": result.message,
        "engaged": result.status in ENGAGED_STATUSES,
        "error_mm": {
            "normal": float(e[0]),
            "tangent_h": float(e[1]),
            "tangent_v": float(e[2]),
            "norm": float(np.linalg.norm(e)),
        },
        "penetration_mm": float(result.penetration_mm),
        "wall_contact": None if (w := result.wall_contact) is None else {
            "force_N": float(w.force_N), "depth_mm": float(w.depth_mm), "first_s": float(w.first_s)},
        "time_s": float(result.time_s),
        "samples_used": int(result.diagnostics.get("samples_used", len(result.samples))),
        "final_state": {
            "pose": [float(x) for x in result.final.pose],
            "theta3": float(result.final.theta3),
            "tip": [float(x) for x in result.final.tip],
        },
        "target": [float(x) for x in B],
        "seed": int(sc.run.seed),
        "ncsm_version": __version__,
        "scenario": sc.to_dict(),
    })


def finite_record(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` with each non-finite float replaced by None and listed by path in ``non_finite``."""
    paths: list[str] = []

    def clean(value: Any, path: str) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            paths.append(path)
            return None
        if isinstance(value, dict):
            return {k: clean(v, f"{path}.{k}" if path else k) for k, v in value.items()}
        if isinstance(value, list):
            return [clean(v, f"{path}[{i}]") for i, v in enumerate(value)]
        return value

    cleaned = clean(record, "")
    if paths:
        cleaned["non_finite"] = paths
    return cleaned


def write_record(record: dict[str, Any], path: str | Path) -> None:
    """Write a record as pretty JSON (atomically: a reader never sees half a file). Raises ValueError on NaN or ±inf."""
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(record, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    tmp.replace(p)
