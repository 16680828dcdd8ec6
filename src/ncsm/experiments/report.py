"""``ncsm report DIR``: report.md and the PNGs it embeds, from a sweep directory's store."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ncsm.errors import echo_name
from ncsm.experiments import figures
from ncsm.experiments.errors import SweepError
from ncsm.experiments.progress import format_duration
from ncsm.experiments.stats import (
    PAPER_TOLERANCE_MM,
    Tolerance,
    status_counts,
    tolerance_table,
    wilson_interval,
    within_paper_tolerance,
)
from ncsm.experiments.store import SweepData, check_store, read_runs, read_sweep

REPORT_FILE = "report.md"
ERRORS_PNG, TIME_PNG, MAP_PNG = "errors.png", "time_to_engage.png", "convergence_map.png"
FIGURES = {ERRORS_PNG: figures.error_histograms, TIME_PNG: figures.time_to_engage, MAP_PNG: figures.convergence_map}
ROW_LABELS = {"normal": "\\|normal\\| (n)", "tangent_h": "\\|tangent_h\\| (t1)", "tangent_v": "\\|tangent_v\\| (t2)",
              "norm": "\\|A − B\\|"}


def write_report(directory: str | Path) -> tuple[Path, ...]:
    """Write ``report.md`` and its figures into the sweep directory; return the paths written."""
    d = Path(directory)
    check_store(d)
    data = read_sweep(d)
    runs = read_runs(d)
    paths = []
    report = d / REPORT_FILE
    try:
        if data.table["trial"].size:
            for name, draw in FIGURES.items():
                draw(data.table, d / name)
                paths.append(d / name)
        report.write_text(report_markdown(data, str(d), runs), encoding="utf-8")
    except OSError as e:
        raise SweepError(f"{echo_name(d)}: cannot write the report there ({e.strerror})") from None
    return (report, *paths)


def _pct(x: float) -> str:
    return f"{100.0 * x:.1f} %"


def _mm(x: float) -> str:
    return "–" if math.isnan(x) else f"{x:.3f}"


def report_markdown(data: SweepData, where: str, runs: Sequence[dict] = ()) -> str:
    """The report text (Markdown) for a sweep's manifest and table, and its runs log (``read_runs``)."""
    identity = data.manifest["identity"]
    table = data.table
    n_total, n = identity["trials"], int(table["trial"].size)
    state = "complete" if n == n_total else "incomplete: run the same `ncsm sweep` command again to resume it"
    lines = [
        "# Monte Carlo sweep report",
        "",
        f"Sweep directory `{where}`: **{n} of {n_total} trials finished** ({state}).",
        "",
        "| input | value |",
        "|---|---|",
        f"| scenario file | `{data.manifest['source']}` |",
        f"| `--set` | {', '.join(f'`{o}`' for o in data.manifest['overrides']) or 'none'} |",
        f"| base strategy | `{identity['template']['control']['base']}` |",
        f"| trials | {n_total} |",
        f"| base seed | {identity['base_seed']} (trial k: child k of `SeedSequence(base seed).spawn(trials)`) |",
        f"| ncsm version | {identity['ncsm_version']} |",
        "",
    ]
    if identity["ranges"]:
        lines += ["Drawn uniformly per trial:", "", "| field | min | max |", "|---|---|---|"]
        lines += [f"| `{path}` | {lo:g} | {hi:g} |" for path, lo, hi in identity["ranges"]]
    else:
        lines.append("No ranges declared: the trials differ only in their seeds (model errors, image noise).")
    lines += ["", "Each trial's seed also draws the nominal model's errors and the image noise.", ""]
    if n == 0:
        return "\n".join([*lines, "No trial has finished yet.", ""])
    return "\n".join(lines + _outcome(table) + _failures(table) + _tolerance(table) + _figures(table) + _runs(runs)) + "\n"


def _outcome(table: dict[str, np.ndarray]) -> list[str]:
    n = int(table["trial"].size)
    k = int(table["engaged"].sum())
    lo, hi = wilson_interval(k, n)
    lines = ["## Outcome", "", "| status | trials | share |", "|---|---|---|"]
    lines += [f"| {s} | {c} | {_pct(c / n)} |" for s, c in status_counts(table).items()]
    lines += [
        "",
        f"**Success rate (engaged): {k}/{n} = {_pct(k / n)}; 95 % Wilson score interval [{_pct(lo)}, {_pct(hi)}].**",
        "",
    ]
    return lines


def _failures(table: dict[str, np.ndarray], most: int = 25) -> list[str]:
    """The trials that did not engage (the first ``most``), with their draws, to look at one by one."""
    failed = np.flatnonzero(~table["engaged"].astype(bool))
    if not failed.size:
        return []
    lines = [
        "## Trials not engaged",
        "",
        "Each re-runs alone from its stored record (`docs/sweep.md` §2).",
        "",
        "| trial | status | distance (m) | bearing (deg) | heading (deg) | height (m) | simulated time (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for i in failed[:most]:
        lines.append(
            f"| {table['trial'][i]} | {table['status'][i]} | {table['start_distance_m'][i]:.3f} | "
            f"{table['start_bearing_deg'][i]:.2f} | {table['start_heading_deg'][i]:.2f} | "
            f"{table['target_height_m'][i]:.3f} | {table['time_s'][i]:.1f} |"
        )
    if failed.size > most:
        lines.append(f"| … | {failed.size - most} more | | | | | |")
    return [*lines, ""]


def _tolerance(table: dict[str, np.ndarray]) -> list[str]:
    tol: dict[str, Tolerance] = tolerance_table(table)
    k = tol["norm"].n
    lines = [
        "## Engagement tolerance (engaged trials)",
        "",
        f"Absolute error of the arm's tip A from the target B at the end of the maneuver (true positions), "
        f"on the target frame's axes (n normal, t1 horizontal tangent, t2 vertical tangent), mm, over the "
        f"{k} engaged trials. std is the sample standard deviation; 95th pct interpolates linearly.",
        "",
        "| error | paper Table 1 | mean | std | 95th pct | max |",
        "|---|---|---|---|---|---|",
    ]
    for label, t in tol.items():
        paper = f"±{PAPER_TOLERANCE_MM[label]}" if label in PAPER_TOLERANCE_MM else "–"
        lines.append(f"| {ROW_LABELS[label]} | {paper} | {_mm(t.mean)} | {_mm(t.std)} | {_mm(t.p95)} | {_mm(t.max)} |")
    if k:
        inside = within_paper_tolerance(table)
        share = _pct(inside / k)
        lines += ["", f"Inside the paper's tolerance in all three directions: {inside}/{k} engaged trials ({share})."]
    return [*lines, ""]


def _figures(table: dict[str, np.ndarray]) -> list[str]:
    t = table["time_s"][table["engaged"].astype(bool)]
    timing = (
        f"Simulated time from the start to engagement: median {np.median(t):.1f} s, "
        f"95th pct {np.percentile(t, 95):.1f} s, max {np.max(t):.1f} s."
        if t.size
        else "No engaged trial."
    )
    return [
        "## Error histograms",
        "",
        "Signed errors (tip − target) of the engaged trials; the shaded band is the paper's Table 1 tolerance.",
        "",
        f"![Engagement error histograms]({ERRORS_PNG})",
        "",
        "## Time to engage",
        "",
        timing,
        "",
        f"![Time to engage]({TIME_PNG})",
        "",
        "## Convergence map",
        "",
        "Each point is one trial's start position, seen from above in the target's frame: B at the origin, the "
        "target surface along the vertical axis, the cart starting out along n. Arrows show the initial heading. "
        "Left: outcome; right: the final error of the engaged trials (crosses: not engaged).",
        "",
        f"![Convergence map]({MAP_PNG})",
    ]


def _runs(runs: Sequence[dict]) -> list[str]:
    """Wall time and throughput of each invocation that stored trials (a resumed sweep has several)."""
    if not runs:
        return []
    lines = [
        "",
        "## Wall time",
        "",
        "Each invocation of `ncsm sweep` that stored trials, timed from its start (workers included) to its "
        "last stored trial.",
        "",
        "| started (UTC) | backend | trials run | wall time | trials/min |",
        "|---|---|---|---|---|",
    ]
    for r in runs:
        per_min = 60.0 * r["trials_run"] / r["wall_s"] if r["wall_s"] > 0 else math.nan
        lines.append(f"| {r['started_utc']} | {r['backend']} | {r['trials_run']} | {format_duration(r['wall_s'])} | "
                     f"{per_min:.1f} |")
    return [*lines, ""]
