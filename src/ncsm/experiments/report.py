"""``ncsm report DIR [DIR ...]``: report.md and the PNGs it embeds (and with ``html`` report.html), from sweep stores.

One directory: its report goes into it (or ``out``). Several: ``out`` gets one report.md that compares
them in one table, then each sweep's own sections, its figures prefixed with the sweep's label.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ncsm.errors import echo_name
from ncsm.experiments import figures
from ncsm.experiments.errors import SweepError
from ncsm.experiments.progress import format_duration
from ncsm.experiments.stats import ERROR_COLUMNS, PAPER_TOLERANCE_MM, Tolerance, agreement, tolerance_table
from ncsm.experiments.store import SweepData
from ncsm.experiments.sweeps import Sweep, outcome, read_sweeps

REPORT_FILE = "report.md"
HTML_FILE = "report.html"
ERRORS_PNG, TIME_PNG, MAP_PNG = "errors.png", "time_to_engage.png", "convergence_map.png"
FIGURES = {ERRORS_PNG: figures.error_histograms, TIME_PNG: figures.time_to_engage, MAP_PNG: figures.convergence_map}
ROW_LABELS = {"normal": "\\|normal\\| (n)", "tangent_h": "\\|tangent_h\\| (t1)", "tangent_v": "\\|tangent_v\\| (t2)",
              "norm": "\\|A − B\\|"}


def write_report(directories: Sequence[str | Path], out: str | Path | None = None, html: bool = False) -> tuple[Path, ...]:
    """Write ``report.md`` and its figures (and ``report.html`` if ``html``) into ``out``; return the paths written.

    ``out`` defaults to the sweep directory when there is one; with several it is required.
    Raises SweepError (one line) for a missing ``out``, a directory given twice or one that holds no sweep.
    """
    if isinstance(directories, (str, Path)):  # a str is a Sequence too: its characters would be read as directories
        raise TypeError(f"directories: expected a sequence of paths, got the single path {directories!r}; pass [path]")
    if len(directories) > 1 and out is None:
        raise SweepError("--out: required with several sweep directories (where the combined report goes)")
    sweeps = read_sweeps(directories)
    d = Path(out) if out is not None else sweeps[0].directory
    paths = []
    try:
        d.mkdir(parents=True, exist_ok=True)
        for sweep in sweeps:
            if sweep.finished:
                prefix = "" if len(sweeps) == 1 else f"{sweep.slug}-"
                for name, draw in FIGURES.items():
                    draw(sweep.data.table, d / f"{prefix}{name}")
                    paths.append(d / f"{prefix}{name}")
    except OSError as e:
        raise SweepError(f"{echo_name(d)}: cannot write the report there ({e.strerror})") from None
    report = d / REPORT_FILE
    text = report_markdown(sweeps[0].data, str(sweeps[0].directory), sweeps[0].runs) if len(sweeps) == 1 else (
        comparison_markdown(sweeps))
    written = [report]
    try:
        report.write_text(text, encoding="utf-8")
        if html:
            from ncsm.experiments.html_report import report_html  # plotly only when the page is asked for

            (d / HTML_FILE).write_text(report_html(sweeps), encoding="utf-8")
            written.append(d / HTML_FILE)
    except OSError as e:
        raise SweepError(f"{echo_name(d)}: cannot write the report there ({e.strerror})") from None
    return (*written, *paths)


def pct(x: float) -> str:
    """A fraction as a percentage with one decimal (``–`` for NaN)."""
    return "–" if math.isnan(x) else f"{100.0 * x:.1f} %"


def mm(x: float) -> str:
    """A length in mm with three decimals (``–`` for NaN)."""
    return "–" if math.isnan(x) else f"{x:.3f}"


def state_text(sweep: Sweep) -> str:
    """How far the sweep is: ``40 of 40 (complete)`` or ``12 of 40 (incomplete)``."""
    return f"{sweep.finished} of {sweep.trials} ({'complete' if sweep.complete else 'incomplete'})"


def report_markdown(
    data: SweepData,
    where: str,
    runs: Sequence[dict] = (),
    title: str = "Monte Carlo sweep report",
    level: int = 1,
    figure_prefix: str = "",
) -> str:
    """The report text (Markdown) for a sweep's manifest and table, and its runs log (``read_runs``).

    ``title`` is a heading of ``level`` (the sections one below it); the figures are
    ``figure_prefix + ERRORS_PNG`` etc., beside the report.
    """
    h = "#" * level
    identity = data.manifest["identity"]
    table = data.table
    n_total, n = identity["trials"], int(table["trial"].size)
    state = "complete" if n == n_total else "incomplete: run the same `ncsm sweep` command again to resume it"
    lines = [
        f"{h} {title}",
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
    sections = (_outcome(table, h) + _failures(table, h, where) + _tolerance(table, h) + _figures(table, h, figure_prefix)
                + _runs(runs, h))
    return "\n".join(lines + sections) + "\n"


def comparison_markdown(sweeps: Sequence[Sweep]) -> str:
    """The combined report of several sweeps: their outcomes and tolerances in one table each, then each sweep."""
    lines = [
        f"# Monte Carlo sweep report: {len(sweeps)} sweeps compared",
        "",
        "| sweep | directory | trials finished | method | base strategy | `--set` | base seed |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in sweeps:
        identity = s.data.manifest["identity"]
        overrides = ", ".join(f"`{o}`" for o in s.data.manifest["overrides"]) or "none"
        control = identity["template"]["control"]
        method = control.get("method", "csm")  # stores written before the baselines have no method: csm
        lines.append(f"| {s.label} | `{s.directory}` | {state_text(s)} | `{method}` | `{control['base']}` | "
                     f"{overrides} | {identity['base_seed']} |")
    if not all(s.complete for s in sweeps):
        lines += ["", "An incomplete sweep resumes when its `ncsm sweep` command is run again; its numbers below are "
                      "over the trials finished so far."]
    lines += [
        "",
        "## Outcome",
        "",
        "| sweep | engaged / feasible | infeasible draws | success rate | 95 % Wilson interval | inside Table 1 | "
        "time to engage (s): median / 95th / max |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in sweeps:
        o = outcome(s.data.table)
        lo, hi = o.wilson_95
        times = " / ".join("–" if math.isnan(t) else f"{t:.1f}" for t in o.engage_s)
        lines.append(f"| {s.label} | {o.engaged}/{o.feasible} | {o.finished - o.feasible} | {pct(o.rate)} | "
                     f"[{pct(lo)}, {pct(hi)}] | {o.within_paper}/{o.engaged} | {times} |")
    lines += [
        "",
        "## Engagement tolerance (engaged trials)",
        "",
        "Absolute error of the tip A from the target B, mm, over each sweep's engaged trials (as in each sweep's "
        "section below).",
        "",
        "| error | paper Table 1 | sweep | mean | std | 95th pct | max |",
        "|---|---|---|---|---|---|---|",
    ]
    tables = {s.label: tolerance_table(s.data.table) for s in sweeps}
    for label in ROW_LABELS:
        paper = f"±{PAPER_TOLERANCE_MM[label]}" if label in PAPER_TOLERANCE_MM else "–"
        for s in sweeps:
            t = tables[s.label][label]
            lines.append(f"| {ROW_LABELS[label]} | {paper} | {s.label} | {mm(t.mean)} | {mm(t.std)} | {mm(t.p95)} | "
                         f"{mm(t.max)} |")
    lines += _agreement(sweeps)
    lines.append("")
    for s in sweeps:
        lines.append(report_markdown(s.data, str(s.directory), s.runs, title=f"Sweep {s.label}", level=2,
                                     figure_prefix=f"{s.slug}-"))
    return "\n".join(lines)


def _agreement(sweeps: Sequence[Sweep]) -> list[str]:
    """Each sweep against the first: could their outcomes come from one distribution (``stats.agreement``)?"""
    first = sweeps[0]
    if not first.data.table["trial"].size:
        return []
    labels = [label for label, _ in ERROR_COLUMNS]
    lines = [
        "",
        f"## Agreement with {first.label}",
        "",
        "Rates: each success rate inside the other's 95 % Wilson interval. KS: two-sample Kolmogorov–Smirnov "
        "p-value of the engaged trials' signed errors along n, t1, t2 and of |A − B| (a small p says the "
        "distributions differ).",
        "",
        "| sweep | rates overlap | " + " | ".join(f"KS p, {label}" for label in labels) + " |",
        "|---|---|" + "---|" * len(labels),
    ]
    for s in sweeps[1:]:
        if not s.data.table["trial"].size:
            continue
        a = agreement(first.data.table, s.data.table)
        p = " | ".join("–" if math.isnan(a.ks_p[label]) else f"{a.ks_p[label]:.3f}" for label in labels)
        lines.append(f"| {s.label} | {'yes' if a.rates_overlap else 'no'} | {p} |")
    return lines


def _outcome(table: dict[str, np.ndarray], h: str) -> list[str]:
    o = outcome(table)
    lo, hi = o.wilson_95
    lines = [f"{h}# Outcome", "", "| status | trials | share |", "|---|---|---|"]
    lines += [f"| {s} | {c} | {pct(c / o.finished)} |" for s, c in o.statuses.items()]
    infeasible = o.finished - o.feasible
    if not o.feasible:
        return [*lines, "", f"**Every finished trial is an infeasible draw ({infeasible}): no success rate.**", ""]
    lines += [
        "",
        f"**Success rate (engaged): {o.engaged}/{o.feasible} = {pct(o.rate)}; 95 % Wilson score interval "
        f"[{pct(lo)}, {pct(hi)}].**",
        "",
    ]
    if infeasible:
        lines += [f"The rate is over the {o.feasible} feasible trials: {infeasible} drawn platforms "
                  f"({pct(infeasible / o.finished)}) did not have B or the arm's cue trace in every camera at the start "
                  "(status `infeasible`: a property of the draw, not a failure of the method; they never ran).", ""]
    return lines


def _failures(table: dict[str, np.ndarray], h: str, where: str, most: int = 25) -> list[str]:
    """The trials that did not engage (the first ``most``), with their draws, to look at one by one."""
    failed = np.flatnonzero(~table["engaged"].astype(bool))
    if not failed.size:
        return []
    lines = [
        f"{h}# Trials not engaged",
        "",
        f"Each re-runs alone from its stored record: `ncsm rerun {where} --trial K` (`docs/sweep.md` §2).",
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


def _tolerance(table: dict[str, np.ndarray], h: str) -> list[str]:
    tol: dict[str, Tolerance] = tolerance_table(table)
    k = tol["norm"].n
    lines = [
        f"{h}# Engagement tolerance (engaged trials)",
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
        lines.append(f"| {ROW_LABELS[label]} | {paper} | {mm(t.mean)} | {mm(t.std)} | {mm(t.p95)} | {mm(t.max)} |")
    if k:
        inside = outcome(table).within_paper
        lines += ["", f"Inside the paper's tolerance in all three directions: {inside}/{k} engaged trials ({pct(inside / k)})."]
    return [*lines, ""]


def _figures(table: dict[str, np.ndarray], h: str, prefix: str) -> list[str]:
    median, p95, longest = outcome(table).engage_s
    timing = (
        f"Simulated time from the start to engagement: median {median:.1f} s, 95th pct {p95:.1f} s, max {longest:.1f} s."
        if not math.isnan(median)
        else "No engaged trial."
    )
    return [
        f"{h}# Error histograms",
        "",
        "Signed errors (tip − target) of the engaged trials; the shaded band is the paper's Table 1 tolerance.",
        "",
        f"![Engagement error histograms]({prefix}{ERRORS_PNG})",
        "",
        f"{h}# Time to engage",
        "",
        timing,
        "",
        f"![Time to engage]({prefix}{TIME_PNG})",
        "",
        f"{h}# Convergence map",
        "",
        "Each point is one trial's start position, seen from above in the target's frame: B at the origin, the "
        "target surface along the vertical axis, the cart starting out along n. Arrows show the initial heading. "
        "Left: outcome; right: the final error of the engaged trials (crosses: not engaged).",
        "",
        f"![Convergence map]({prefix}{MAP_PNG})",
    ]


def _runs(runs: Sequence[dict], h: str) -> list[str]:
    """Wall time and throughput of each invocation that stored trials (a resumed sweep has several)."""
    if not runs:
        return []
    lines = [
        "",
        f"{h}# Wall time",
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
