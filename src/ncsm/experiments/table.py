"""The analysis table: one flat row per trial, computed from its result record (DESIGN.md §3).

``COLUMNS`` is the schema (name, SQLite type, meaning with unit); ``table_row`` is a pure function
of (trial index, record), so a row can always be rebuilt from the stored record.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ncsm.scenario import scenario_from_dict

COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("trial", "INTEGER PRIMARY KEY", "trial index k, 0 … N−1"),
    ("seed", "INTEGER", "the trial's [run] seed (model-error and image-noise draws)"),
    ("status", "TEXT", "engaged | unconverged | timeout | lost-target | aborted | infeasible | …"),
    ("engaged", "INTEGER", "1 if the status is engaged, else 0"),
    ("error_normal_mm", "REAL", "tip − target along the target normal n, mm (paper Table 1 x)"),
    ("error_tangent_h_mm", "REAL", "tip − target along the horizontal tangent t1, mm (Table 1 y)"),
    ("error_tangent_v_mm", "REAL", "tip − target along the vertical tangent t2, mm (Table 1 z)"),
    ("error_norm_mm", "REAL", "|tip − target|, mm"),
    ("time_s", "REAL", "simulated time at the end of the maneuver, s (time to engage if engaged)"),
    ("samples_used", "INTEGER", "visual samples used by the estimator"),
    ("start_distance_m", "REAL", "[start] distance, m (NaN if the scenario gives an absolute [start] pose)"),
    ("start_bearing_deg", "REAL", "[start] bearing_deg, deg (NaN likewise)"),
    ("start_heading_deg", "REAL", "[start] heading_deg, deg (NaN likewise)"),
    ("target_height_m", "REAL", "height of the target point B above the ground, m"),
    ("start_x_m", "REAL", "start pose x in W, m"),
    ("start_y_m", "REAL", "start pose y in W, m"),
    ("start_phi_rad", "REAL", "start heading phi in W, rad"),
    ("start_n_m", "REAL", "start position relative to B along the horizontal normal n, m (out from the surface)"),
    ("start_t1_m", "REAL", "start position relative to B along the horizontal tangent t1, m"),
    ("start_dir_n", "REAL", "cart's forward direction at the start, component along n (unit vector)"),
    ("start_dir_t1", "REAL", "cart's forward direction at the start, component along t1 (unit vector)"),
    ("final_x_m", "REAL", "final true pose x in W, m"),
    ("final_y_m", "REAL", "final true pose y in W, m"),
    ("final_phi_rad", "REAL", "final true heading phi in W, rad"),
    ("final_theta3_rad", "REAL", "final true arm angle, rad"),
)
COLUMN_NAMES = tuple(name for name, _, _ in COLUMNS)


def table_row(trial: int, record: dict[str, Any]) -> dict[str, Any]:
    """The analysis row of trial ``trial`` from its result record (keys: ``COLUMN_NAMES``)."""
    sc = scenario_from_dict(record["scenario"])
    x, y, phi = (float(v) for v in sc.start_pose)
    frame = sc.target.frame
    n_h = frame[0, :2] / np.linalg.norm(frame[0, :2])  # horizontal part of the normal
    t1 = frame[1, :2]  # t1 = z_W × n is horizontal by construction
    offset = np.array([x, y]) - sc.target.B[:2]
    forward = np.array([math.cos(phi), math.sin(phi)])
    relative = sc.start.pose is None
    start = {
        "start_distance_m": sc.start.distance if relative else math.nan,
        "start_bearing_deg": sc.start.bearing_deg if relative else math.nan,
        "start_heading_deg": sc.start.heading_deg if relative else math.nan,
        "start_x_m": x,
        "start_y_m": y,
        "start_phi_rad": phi,
        "start_n_m": float(offset @ n_h),
        "start_t1_m": float(offset @ t1),
        "start_dir_n": float(forward @ n_h),
        "start_dir_t1": float(forward @ t1),
    }
    row = {**record_columns(trial, record), **start}
    return {name: row[name] for name in COLUMN_NAMES}


def record_columns(trial: int, record: dict[str, Any]) -> dict[str, Any]:
    """The columns of ``table_row`` read straight from the record (no scenario to load: cheap to check)."""
    err = record["error_mm"]
    final = record["final_state"]
    return {
        "trial": trial,
        "seed": record["seed"],
        "status": record["status"],
        "engaged": int(record["engaged"]),
        "error_normal_mm": err["normal"],
        "error_tangent_h_mm": err["tangent_h"],
        "error_tangent_v_mm": err["tangent_v"],
        "error_norm_mm": err["norm"],
        "time_s": record["time_s"],
        "samples_used": record["samples_used"],
        "target_height_m": record["target"][2],
        "final_x_m": final["pose"][0],
        "final_y_m": final["pose"][1],
        "final_phi_rad": final["pose"][2],
        "final_theta3_rad": final["theta3"],
    }
