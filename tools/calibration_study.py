"""The baselines study (issue: what camera-space manipulation buys): each method at each magnitude of each
nominal-model error on its own, and at the default mix, on scenarios/sweep_default.toml.

Run: `.venv/bin/python tools/calibration_study.py OUT [--trials 200] [--workers 2] [--methods csm,calibrated,ibvs]`
Every point is one `ncsm sweep` into OUT/METHOD/POINT (printed as it starts, resumable: re-run the same
command to continue after an interruption). Then OUT/baselines.png (95th pct |A − B| against the magnitude, one
curve per method, log axes, with the engagement rate) and OUT/baselines.md (the points' figures, the default-mix
table) are written from whatever is stored. `--figure-only` skips the sweeps.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ncsm.errors import NcsmError
from ncsm.experiments.stats import PAPER_TOLERANCE_MM, wilson_interval
from ncsm.experiments.store import read_sweep

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ROOT / "scenarios" / "sweep_default.toml"
EXACT = {"arm_length_error": "0.0", "pivot_error": "[0.0, 0.0, 0.0]", "focal_error": "0.0",
         "camera_position_error": "0.0", "camera_rotation_error_deg": "0.0"}
# (panel title, model field, magnitudes as shown, scale from shown to the field's unit)
ERRORS = (
    ("camera rotation (deg, each axis ±)", "camera_rotation_error_deg", (0.25, 0.5, 1.0, 2.0), 1.0),
    ("camera position (cm, each axis ±)", "camera_position_error", (0.5, 1.0, 2.0), 0.01),
    ("focal length (%, ±)", "focal_error", (2.0, 5.0, 10.0), 0.01),
    ("arm length (%)", "arm_length_error", (0.5, 1.0, 2.0), 0.01),
)
METHODS = ("csm", "calibrated", "ibvs")
COLOURS = {"csm": "tab:blue", "calibrated": "tab:red", "ibvs": "tab:green"}


def points() -> list[tuple[str, dict[str, str]]]:
    """(directory name, model overrides) of every study point: the exact model, each error alone, the mix."""
    out = [("exact", dict(EXACT))]
    for _, field, magnitudes, scale in ERRORS:
        for m in magnitudes:
            out.append((f"{field}={m:g}", {**EXACT, field: repr(m * scale)}))
    out.append(("default-mix", {}))
    return out


def run(out: Path, trials: int, workers: int, methods: tuple[str, ...]) -> None:
    for method in methods:
        for name, model in points():
            cmd = [str(Path(sys.executable).with_name("ncsm")), "sweep", str(SWEEP), "--trials", str(trials),
                   "--workers", str(workers), "--set", f"control.method={method}", "--out", str(out / method / name)]
            for k, v in model.items():
                cmd += ["--set", f"model.{k}={v}"]
            print(" ".join(cmd), flush=True)
            subprocess.run(cmd, check=True)


def figures(directory: Path) -> dict[str, float] | None:
    """Engagement rate (over the counted trials) and the 95th percentiles of one stored sweep, or None."""
    try:
        t = read_sweep(directory).table
    except (NcsmError, FileNotFoundError):
        return None
    n = len(t["status"])
    if not n:
        return None
    engaged = t["engaged"].astype(bool)
    lo, hi = wilson_interval(int(engaged.sum()), n)
    row = {"n": n, "engaged": int(engaged.sum()), "rate": engaged.mean(), "lo": lo, "hi": hi}
    for label in ("normal", "tangent_h", "tangent_v", "norm"):
        e = np.abs(t[f"error_{label}_mm"][engaged])
        row[label] = float(np.percentile(e, 95)) if len(e) else np.nan
    row["time"] = float(np.median(t["time_s"][engaged])) if engaged.any() else np.nan
    row["inside"] = int(np.sum(np.all([np.abs(t[f"error_{k}_mm"][engaged]) <= v
                                       for k, v in PAPER_TOLERANCE_MM.items()], axis=0))) if engaged.any() else 0
    return row


def report(out: Path, methods: tuple[str, ...]) -> None:
    fig, axes = plt.subplots(2, len(ERRORS), figsize=(4.2 * len(ERRORS), 7), sharey="row",
                             gridspec_kw={"height_ratios": [2.2, 1]})
    lines = ["| point | method | engaged / trials | 95 % Wilson | 95th pct |A − B| mm | normal | tangent_h | "
             "tangent_v | median time s |", "|---|---|---|---|---|---|---|---|---|"]
    for name, _ in points():
        for method in methods:
            f = figures(out / method / name)
            if f is not None:
                lines.append(f"| {name} | {method} | {f['engaged']} / {f['n']} | {100 * f['lo']:.1f}–{100 * f['hi']:.1f} % | "
                             f"{f['norm']:.3f} | {f['normal']:.3f} | {f['tangent_h']:.3f} | {f['tangent_v']:.3f} | "
                             f"{f['time']:.1f} |")
    for col, (title, field, magnitudes, _) in enumerate(ERRORS):
        zero = magnitudes[0] / 2.0  # where "0" (the exact model) sits on the log axis
        for method in methods:
            xs, p95, rate = [], [], []
            for x, name in [(zero, "exact")] + [(m, f"{field}={m:g}") for m in magnitudes]:
                f = figures(out / method / name)
                if f is not None:
                    xs.append(x), p95.append(f["norm"]), rate.append(100 * f["rate"])
            mix = figures(out / method / "default-mix")
            if mix is not None:  # the default mix of all errors at once, for reference
                axes[0, col].axhline(mix["norm"], color=COLOURS[method], ls="--", lw=0.8, alpha=0.7)
            if xs:
                axes[0, col].loglog(xs, p95, "o-", color=COLOURS[method], label=method)
                axes[1, col].semilogx(xs, rate, "o-", color=COLOURS[method], label=method)
        for ax in axes[:, col]:
            ax.set_xticks([zero, *magnitudes], ["0", *[f"{m:g}" for m in magnitudes]])
            ax.minorticks_off()
            ax.grid(alpha=0.3)
        axes[0, col].set_title(title)
        axes[1, col].set_xlabel(title.split(" (")[0] + " error")
    axes[0, 0].set_ylabel("95th pct |A − B| of engaged trials, mm")
    axes[1, 0].set_ylabel("engaged, %")
    axes[0, 0].legend()
    fig.suptitle("Each nominal-model error on its own (the others 0; dashed: the default mix of all of them), "
                 "scenarios/sweep_default.toml")
    fig.tight_layout()
    fig.savefig(out / "baselines.png", dpi=110)
    (out / "baselines.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    print(f"wrote {out / 'baselines.png'} and {out / 'baselines.md'}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path)
    p.add_argument("--trials", type=int, default=200)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--figure-only", action="store_true")
    a = p.parse_args()
    methods = tuple(m for m in a.methods.split(",") if m)
    if not a.figure_only:
        run(a.out, a.trials, a.workers, methods)
    report(a.out, methods)


if __name__ == "__main__":
    main()
