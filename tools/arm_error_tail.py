"""|tangent_v| against the drawn arm-length error, from a stored platform sweep (docs/maneuver.md).

Run: `.venv/bin/python tools/arm_error_tail.py SWEEP_DIR [--sweep scenarios/sweep_platforms.toml] [--base BASE]`
(the sweep file, base strategy and trial count the directory was run with; base seed 0). Each trial's
`[model] arm_length_error` is drawn again from the sweep file (trial k depends only on the inputs and k) and
the engaged trials' |tangent_v| (mm) is summarised in bins of |arm-length error|.
"""

from __future__ import annotations

import argparse
from itertools import pairwise

import numpy as np

from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.experiments.store import read_sweep

BINS = (0.0, 0.005, 0.01, 0.015, 0.021)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("directory")
    ap.add_argument("--sweep", default="scenarios/sweep_platforms.toml")
    ap.add_argument("--base", default="arc")
    args = ap.parse_args()
    t = read_sweep(args.directory).table
    n = len(t["trial"])
    spec = load_spec(args.sweep, n, 0, [f"control.base={args.base}"])
    error = {k: sc.model.arm_length_error for k, sc in trial_scenarios(spec, range(n))}
    engaged = t["engaged"].astype(bool)
    tv = np.abs(t["error_tangent_v_mm"][engaged])
    e = np.abs([error[int(k)] for k in t["trial"][engaged]])
    print("| \\|arm-length error\\| | engaged trials | 95th pct \\|tangent_v\\| mm | max |")
    print("|---|---|---|---|")
    for lo, hi in pairwise(BINS):
        m = (e >= lo) & (e < hi)
        if m.any():
            print(f"| {100 * lo:g}–{100 * hi:g} % | {int(m.sum())} | {np.percentile(tv[m], 95):.3f} | {tv[m].max():.3f} |")


if __name__ == "__main__":
    main()
