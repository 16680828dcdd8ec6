"""Helpers of the report tests: synthetic sweep stores, and the figures read back from a report.html.

``synthetic_sweep`` writes a store with real manifests and trial draws but made-up outcomes, no simulation:

Each trial's record is built directly (DESIGN.md §3 keys) from the sweep's resolved scenario for that
trial, so the table's start poses are the real draws while status, errors and times come from a known
random draw. Writing a store of N trials takes about N × 5 ms (one committed transaction per trial).
"""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np

from ncsm import __version__
from ncsm.experiments.html_report import FIGURES_ID
from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.experiments.store import SweepStore

SWEEP_TOML = """
[start]
distance = [2.0, 5.0]
bearing_deg = [-30.0, 30.0]
heading_deg = [-15.0, 15.0]
[target]
height = [0.25, 0.60]
"""
QUICK_SWEEP_TOML = """
[start]
distance = [2.0, 5.0]
bearing_deg = [-30.0, 30.0]
[control]
base = "open-loop"
[run]
duration_s = 0.5
"""  # real trials that cost almost nothing: a scripted half-second drive from drawn starts
FAILURES = ("timeout", "lost-target", "aborted")


def synthetic_sweep(out: Path, trials: int, base: str = "servo-trace", finished: int | None = None, base_seed: int = 0,
                    failure_rate: float = 0.1, error_scale_mm: float = 0.2, draw_seed: int = 0,
                    scenario_toml: str = SWEEP_TOML) -> Path:
    """Write a sweep store of ``trials`` trials (the first ``finished`` stored; ``base_seed`` draws the starts) into ``out``.

    Engaged trials' errors are normal with std ``error_scale_mm`` × (4, 1, 1) along (n, t1, t2); failures
    cycle through ``FAILURES`` and have larger errors.
    """
    scenario = out.parent / f"{out.name}.toml"
    scenario.write_text(scenario_toml, encoding="utf-8")
    spec = load_spec(scenario, trials, base_seed, (f"control.base={base}",))
    rng = np.random.default_rng(draw_seed)
    with SweepStore(out, spec.manifest()) as store:
        store.begin_run("synthetic")
        for k, sc in trial_scenarios(spec, range(trials if finished is None else finished)):
            failed = rng.random() < failure_rate
            e = rng.normal(0.0, error_scale_mm * np.array([4.0, 1.0, 1.0]) * (20.0 if failed else 1.0))
            x, y, phi = rng.normal(0.0, 0.01, 3)
            store.add(k, {
                "status": FAILURES[k % len(FAILURES)] if failed else "engaged",
                "message": "synthetic",
                "engaged": not failed,
                "error_mm": {"normal": e[0], "tangent_h": e[1], "tangent_v": e[2], "norm": float(np.linalg.norm(e))},
                "time_s": 60.0 if failed else float(rng.uniform(20.0, 45.0)),
                "samples_used": int(rng.integers(100, 2000)),
                "final_state": {"pose": [x, y, phi], "theta3": float(rng.uniform(-0.2, 0.5)), "tip": [0.0, 0.0, 0.4]},
                "target": [float(v) for v in sc.target.B],
                "seed": sc.run.seed,
                "ncsm_version": __version__,
                "scenario": sc.to_dict(),
            })
    return out


def page_figures(page: str) -> dict[str, dict]:
    """The figures' JSON embedded in the text of a report.html (name → {data, layout}); strict JSON, as browsers parse it."""
    (text,) = re.findall(rf'<script type="application/json" id="{FIGURES_ID}">(.*?)</script>', page, re.S)
    return json.loads(text, parse_constant=_not_json)


def _not_json(name: str) -> None:
    raise ValueError(f"{name} is not JSON: JSON.parse in the page would fail")


def plotly_array(v: list | dict) -> np.ndarray:
    """A plotly JSON array: a list, or a base64 typed array {dtype, bdata[, shape]} (little-endian)."""
    if isinstance(v, dict):
        a = np.frombuffer(base64.b64decode(v["bdata"]), dtype=np.dtype("<" + v["dtype"]))
        return a.reshape([int(d) for d in v["shape"].split(",")]) if "shape" in v else a
    return np.array(v)
