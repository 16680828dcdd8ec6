"""Where the engagement error comes from: σ = 0, one ``[model]`` error at a time.

Run: `.venv/bin/python benchmarks/error_budget.py` (about 2 min on 2 cores). Prints a markdown table of
the largest error component (mm) per model error, with flattening's focal length estimated from the
sweep (``[control] focal = "estimate"``, the default) and with the nominal f0 (``"nominal"``), for two
starts: the default scenario's and an oblique one with a high target.
"""

from __future__ import annotations

from dataclasses import replace
from multiprocessing import Pool

from ncsm.record import result_record
from ncsm.scenario import Model, Scenario, Start
from ncsm.sim import simulate

ZERO = Model(arm_length_error=0.0, pivot_error=(0.0, 0.0, 0.0), focal_error=0.0,
             camera_position_error=0.0, camera_rotation_error_deg=0.0)
ERRORS = {
    "none": ZERO,
    "arm length 1 %": replace(ZERO, arm_length_error=0.01),
    "pivot 5 mm": replace(ZERO, pivot_error=(0.005, 0.0, 0.0)),
    "cameras 1 cm": replace(ZERO, camera_position_error=0.01),
    "cameras 1°": replace(ZERO, camera_rotation_error_deg=1.0),
    "focal 5 %": replace(ZERO, focal_error=0.05),
    "all (default)": Model(),
}
BASE = replace(Scenario(), vision=replace(Scenario().vision, noise_px=0.0))
STARTS = {
    "default start": BASE,
    "oblique, B at 0.60 m": replace(BASE, start=Start(distance=4.35, bearing_deg=-19.4, heading_deg=12.1),
                                    target=replace(BASE.target, height=0.60)),
}


def _case(args: tuple[str, str, str]) -> tuple[str, str, str, float]:
    start, focal, error = args
    sc = STARTS[start]
    sc = replace(sc, model=ERRORS[error], control=replace(sc.control, focal=focal))
    e = result_record(simulate(sc))["error_mm"]
    return start, focal, error, max(abs(e["normal"]), abs(e["tangent_h"]), abs(e["tangent_v"]))


def main() -> None:
    cases = [(s, f, e) for s in STARTS for f in ("nominal", "estimate") for e in ERRORS]
    with Pool(2) as pool:
        out = {(s, f, e): v for s, f, e, v in pool.map(_case, cases)}
    print("| start | flattening f | " + " | ".join(ERRORS) + " |")
    print("|---|---|" + "---|" * len(ERRORS))
    for s in STARTS:
        for f in ("nominal", "estimate"):
            print(f"| {s} | {f} | " + " | ".join(f"{out[(s, f, e)]:.3f}" for e in ERRORS) + " |")


if __name__ == "__main__":
    main()
