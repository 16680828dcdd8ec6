"""The README's strategy figure: the three base strategies on one scenario (paths, |δ| over time).

Run: `.venv/bin/python tools/strategies_figure.py [OUT.png]` (default docs/strategies.png).
The scenario is the default one with a start that needs a real turn (bearing 25°, heading 12°).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ncsm.record import result_record
from ncsm.scenario import Scenario, Start
from ncsm.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
STRATEGIES = ("servo-trace", "servo-horizontal", "arc")


def main(out: Path) -> None:
    base = replace(Scenario(), start=Start(distance=3.5, bearing_deg=25.0, heading_deg=12.0))
    fig, (top, err) = plt.subplots(1, 2, figsize=(13, 5))
    for name, colour in zip(STRATEGIES, ("tab:blue", "tab:orange", "tab:green"), strict=True):
        res = simulate(replace(base, control=replace(base.control, base=name)))
        rec = result_record(res)
        e = rec["error_mm"]
        label = f"{name}: {rec['status']} in {rec['time_s']:.1f} s, |e| = {e['norm']:.2f} mm"
        top.plot(res.pose[:, 0], res.pose[:, 1], "-", color=colour, label=label)
        log = res.diagnostics["log"]
        delta = np.max(np.abs(np.asarray(log["delta"])), axis=1)
        err.semilogy(log["t"], np.maximum(delta, 1e-4), ".-", ms=2, lw=0.8, color=colour, label=name)
    B = base.target.B
    top.plot(B[0], B[1], "o", color="crimson", ms=10, label="target B")
    top.plot([B[0], B[0]], [B[1] - 0.6, B[1] + 0.6], "k-", lw=3)
    top.set_aspect("equal")
    top.set_xlabel("x_W (m)")
    top.set_ylabel("y_W (m)")
    top.set_title("path of the axle midpoint K")
    top.legend(fontsize=8, loc="lower right")
    top.grid(alpha=0.3)
    err.axhline(base.control.tolerance_px, color="k", ls="--", lw=0.8, label="tolerance")
    err.set_xlabel("t (s)")
    err.set_ylabel("max over cameras of |δ| (px)")
    err.set_title("camera-space error (B to the tip's trace, Fig. 2)")
    err.legend(fontsize=8)
    err.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=100)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "strategies.png")
