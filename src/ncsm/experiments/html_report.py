"""``report.html``: the interactive sweep report, one self-contained file (plotly, with plotly.js inlined).

The page holds the sweeps and their state, the outcome and tolerance tables, the error histograms and
ECDFs per component with the paper's Table 1 limits, the convergence map (hover: a trial's draws,
outcome, errors and the command that re-runs it; click: that command in a box, to copy), the time to
engage, the trials not engaged and the runs log. Several sweeps are overlaid; each trace's
``legendgroup`` is its sweep's label, which the legend toggles in one figure and the page's sweep check
boxes in every figure at once.

Every figure is plain plotly JSON (``figure_specs``: name → {data, layout}) in one
``<script type="application/json" id="ncsm-figures">``; numeric arrays are plotly's base64 typed
arrays (exact float64). Reading the figures back from the page gives the store's table (tested).
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Sequence

import numpy as np
import plotly.graph_objects as go
from matplotlib.colors import to_hex
from plotly.offline import get_plotlyjs
from plotly.subplots import make_subplots

from ncsm.experiments.figures import ERROR_TITLES, OTHER_COLOUR, STATUS_COLOURS
from ncsm.experiments.progress import format_duration
from ncsm.experiments.report import mm, pct, state_text
from ncsm.experiments.stats import ERROR_COLUMNS, PAPER_TOLERANCE_MM, counted, tolerance_table
from ncsm.experiments.sweeps import Sweep, outcome, rerun_command

FIGURES_ID = "ncsm-figures"  # the <script> element that holds every figure's JSON
SWEEP_COLOURS = ("#1f77b4", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f", "#393b79", "#637939")
SWEEP_SYMBOLS = ("circle", "diamond", "square", "triangle-up", "cross", "star-triangle-up", "hexagon", "x")
MAP_CUSTOMDATA = (  # columns of a convergence-map point's customdata (the hover and click read them)
    "trial", "seed", "start_distance_m", "start_bearing_deg", "start_heading_deg", "target_height_m",
    "error_normal_mm", "error_tangent_h_mm", "error_tangent_v_mm", "error_norm_mm", "time_s",
    "start_x_m", "start_y_m", "start_phi_rad", "rerun",
)
HEADING_ARROW_M = 0.3  # drawn length of the initial-heading segments on the map, as in the PNG
PLOT_TEMPLATE = "plotly_white"


def _colour(i: int) -> str:
    return SWEEP_COLOURS[i % len(SWEEP_COLOURS)]


def _name(sweep: Sweep) -> str:
    """A sweep's name in legends: its label, and its state when incomplete."""
    return sweep.label if sweep.complete else f"{sweep.label} (incomplete: {sweep.finished}/{sweep.trials})"


def _limit_span(label: str, values: Sequence[np.ndarray], signed: bool) -> float:
    """Half-width (signed) or width of an error axis: the data and, when there is one, the Table 1 limit."""
    biggest = max((float(np.max(np.abs(v))) for v in values if v.size), default=1.0)
    return max((1.25 if signed else 1.05) * biggest, 1.1 * PAPER_TOLERANCE_MM.get(label, 0.0))


def error_histograms(sweeps: Sequence[Sweep]) -> go.Figure:
    """Signed errors of the engaged trials per component (and |A − B|), mm; one overlaid histogram per sweep."""
    fig = make_subplots(rows=2, cols=2, subplot_titles=[ERROR_TITLES[label] for label, _ in ERROR_COLUMNS],
                        horizontal_spacing=0.08, vertical_spacing=0.18)
    for j, (label, column) in enumerate(ERROR_COLUMNS):
        row, col = divmod(j, 2)
        values = []
        for i, s in enumerate(sweeps):
            e = s.data.table[column][s.data.table["engaged"].astype(bool)]
            values.append(e)
            fig.add_trace(go.Histogram(x=e, name=_name(s), legendgroup=s.label, showlegend=j == 0, bingroup=label,
                                       marker_color=_colour(i), opacity=0.6,
                                       hovertemplate=f"{html.escape(s.label)}<br>%{{x}} mm: %{{y}} trials<extra></extra>"),
                          row=row + 1, col=col + 1)
        signed = label != "norm"
        span = _limit_span(label, values, signed)
        fig.update_xaxes(range=[-span, span] if signed else [0.0, span],
                         title_text="tip A − target B (mm)" if signed else "|A − B| (mm)", row=row + 1, col=col + 1)
        fig.update_yaxes(title_text="trials", row=row + 1, col=col + 1)
        if label in PAPER_TOLERANCE_MM:
            _draw_limits(fig, PAPER_TOLERANCE_MM[label], True, row + 1, col + 1)
    fig.update_layout(barmode="overlay", height=720, template=PLOT_TEMPLATE, legend_title_text="sweep",
                      title="Engagement error of the engaged trials (truth); dashed: the paper's Table 1 tolerance")
    return fig


def _draw_limits(fig: go.Figure, tol: float, signed: bool, row: int, col: int) -> None:
    """The paper's Table 1 tolerance on one subplot: dashed at ±tol (signed errors) or +tol (|error|), band shaded."""
    lo = -tol if signed else 0.0
    for x in (lo, tol) if signed else (tol,):
        fig.add_vline(x=x, line_dash="dash", line_color="#2ca02c", line_width=1.5, row=row, col=col,
                      exclude_empty_subplots=False)
    fig.add_vrect(x0=lo, x1=tol, fillcolor="#2ca02c", opacity=0.07, line_width=0, layer="below", row=row, col=col,
                  exclude_empty_subplots=False, annotation_text=f"Table 1 ±{tol:g} mm",
                  annotation_position="top right" if signed else "bottom right",
                  annotation_font_size=10, annotation_font_color="#2ca02c")


def error_ecdfs(sweeps: Sequence[Sweep]) -> go.Figure:
    """Empirical CDFs of |error| per component over each sweep's engaged trials, mm (fraction within x)."""
    fig = make_subplots(rows=2, cols=2, subplot_titles=[ERROR_TITLES[label] for label, _ in ERROR_COLUMNS],
                        horizontal_spacing=0.08, vertical_spacing=0.18)
    for j, (label, column) in enumerate(ERROR_COLUMNS):
        row, col = divmod(j, 2)
        values = []
        for i, s in enumerate(sweeps):
            a = np.sort(np.abs(s.data.table[column][s.data.table["engaged"].astype(bool)]))
            values.append(a)
            fig.add_trace(go.Scatter(x=a, y=np.arange(1, a.size + 1) / max(a.size, 1), mode="lines", line_shape="hv",
                                     name=_name(s), legendgroup=s.label, showlegend=j == 0, line_color=_colour(i),
                                     hovertemplate=f"{html.escape(s.label)}<br>%{{y:.1%}} of the engaged trials within "
                                                   f"%{{x:.3f}} mm<extra></extra>"),
                          row=row + 1, col=col + 1)
        axis = "|A − B| (mm)" if label == "norm" else f"|{label} error| (mm)"
        fig.update_xaxes(range=[0.0, _limit_span(label, values, signed=False)], title_text=axis,
                         row=row + 1, col=col + 1)
        fig.update_yaxes(range=[0.0, 1.02], title_text="fraction of engaged trials", row=row + 1, col=col + 1)
        if label in PAPER_TOLERANCE_MM:
            _draw_limits(fig, PAPER_TOLERANCE_MM[label], False, row + 1, col + 1)
    fig.update_layout(height=720, template=PLOT_TEMPLATE, legend_title_text="sweep",
                      title="Fraction of the engaged trials within an absolute error; dashed: the paper's Table 1 tolerance")
    return fig


def _map_hover(sweep: Sweep, status: str) -> str:
    """The hover text of a convergence-map point (plotly template over ``MAP_CUSTOMDATA``)."""
    c = {name: f"customdata[{i}]" for i, name in enumerate(MAP_CUSTOMDATA)}
    relative = not np.all(np.isnan(sweep.data.table["start_distance_m"]))
    start = (f"start: distance %{{{c['start_distance_m']}:.3f}} m, bearing %{{{c['start_bearing_deg']}:.2f}}°, "
             f"heading %{{{c['start_heading_deg']}:.2f}}°" if relative else
             f"start pose in W: x %{{{c['start_x_m']}:.3f}} m, y %{{{c['start_y_m']}:.3f}} m, "
             f"φ %{{{c['start_phi_rad']}:.4f}} rad")
    return (f"<b>trial %{{{c['trial']}}}</b> of {html.escape(sweep.label)}: <b>{html.escape(status)}</b><br>"
            f"{start}<br>target height %{{{c['target_height_m']}:.3f}} m, seed %{{{c['seed']}}}<br>"
            f"final tip − target (mm): n %{{{c['error_normal_mm']}:+.3f}}, t1 %{{{c['error_tangent_h_mm']}:+.3f}}, "
            f"t2 %{{{c['error_tangent_v_mm']}:+.3f}}, |A − B| %{{{c['error_norm_mm']}:.3f}}<br>"
            f"simulated time %{{{c['time_s']}:.1f}} s<br>re-run: <b>%{{{c['rerun']}}}</b><extra></extra>")


def _map_customdata(table: dict[str, np.ndarray], k: int, command: str) -> list:
    """Trial row k's hover data, in ``MAP_CUSTOMDATA`` order: NaN (absent draws) as None, which JSON has; the seed as
    text, which a JavaScript number would round (seeds go up to 2⁶³)."""
    row = {name: table[name][k].item() for name in MAP_CUSTOMDATA[:-1]}
    row = {name: None if isinstance(v, float) and math.isnan(v) else v for name, v in row.items()}
    row["seed"] = str(table["seed"][k])
    return [*row.values(), command]


def convergence_map(sweeps: Sequence[Sweep]) -> go.Figure:
    """Start positions in the target's frame (top view, B at the origin), coloured by outcome, one symbol per sweep."""
    fig = go.Figure()
    reach = [max(1.0, float(np.max(s.data.table["start_n_m"]))) for s in sweeps]
    side = [max(0.5, float(np.max(np.abs(s.data.table["start_t1_m"])))) for s in sweeps]
    n_max, t1_max = 1.08 * max(reach), 1.15 * max(side)
    fig.add_trace(go.Scatter(x=[0.0, 0.0], y=[-t1_max, t1_max], mode="lines", line=dict(color="#333", width=5),
                             name="target surface", hoverinfo="skip"))
    fig.add_trace(go.Scatter(x=[0.0], y=[0.0], mode="markers", name="target B", hoverinfo="skip",
                             marker=dict(symbol="star", size=16, color="gold", line=dict(color="black", width=1))))
    for i, s in enumerate(sweeps):
        t = s.data.table
        n, t1 = t["start_n_m"], t["start_t1_m"]
        seg_x = np.column_stack([n, n + HEADING_ARROW_M * t["start_dir_n"], np.full(n.size, np.nan)]).ravel()
        seg_y = np.column_stack([t1, t1 + HEADING_ARROW_M * t["start_dir_t1"], np.full(n.size, np.nan)]).ravel()
        fig.add_trace(go.Scatter(x=seg_x, y=seg_y, mode="lines", line=dict(color=_colour(i), width=1), opacity=0.35,
                                 name=f"{_name(s)}: initial heading", legendgroup=s.label, hoverinfo="skip"))
        symbol = SWEEP_SYMBOLS[i % len(SWEEP_SYMBOLS)]
        for status in sorted(set(t["status"].tolist()), key=lambda st: (st != "engaged", st)):
            m = np.flatnonzero(t["status"] == status)
            engaged = status == "engaged"
            custom = [_map_customdata(t, k, rerun_command(s.directory, int(t["trial"][k]))) for k in m]
            # Failures are rare in a good sweep: larger, outlined and on top of the engaged cloud (as in the PNG).
            fig.add_trace(go.Scatter(
                x=n[m], y=t1[m], mode="markers", name=f"{_name(s)}: {status} ({m.size})", legendgroup=s.label,
                customdata=custom, hovertemplate=_map_hover(s, status),
                marker=dict(symbol=symbol, size=7 if engaged else 13, color=to_hex(STATUS_COLOURS.get(status, OTHER_COLOUR)),
                            line=dict(color="black", width=0 if engaged else 1.2), opacity=0.75 if engaged else 1.0),
            ))
    fig.update_xaxes(range=[-0.3, n_max], title_text="start position out from the surface, along n (m)")
    fig.update_yaxes(range=[-t1_max, t1_max], scaleanchor="x", scaleratio=1,
                     title_text="start position along the surface, along t1 (m)")
    fig.update_layout(height=640, template=PLOT_TEMPLATE, hovermode="closest", legend_title_text="sweep: outcome",
                      title="Convergence map: start positions seen from above in the target's frame "
                            "(hover a point for its trial; click it for the re-run command)")
    return fig


def time_to_engage(sweeps: Sequence[Sweep]) -> go.Figure:
    """Histogram of the simulated time to engage, and the fraction of all trials engaged by time t, per sweep."""
    fig = make_subplots(rows=1, cols=2, horizontal_spacing=0.1, subplot_titles=[
        "time to engage (engaged trials)", "fraction of the feasible trials engaged by time t"])
    t_end = max(float(np.max(s.data.table["time_s"])) for s in sweeps)
    for i, s in enumerate(sweeps):
        table = s.data.table
        t = np.sort(table["time_s"][table["engaged"].astype(bool)])
        n = max(1, int(counted(table).sum()))  # no feasible trial: no engaged one either, the curve stays at 0
        fig.add_trace(go.Histogram(x=table["time_s"][table["engaged"].astype(bool)], name=_name(s), legendgroup=s.label,
                                   bingroup="time", marker_color=_colour(i), opacity=0.6,
                                   hovertemplate=f"{html.escape(s.label)}<br>%{{x}} s: %{{y}} trials<extra></extra>"),
                      row=1, col=1)
        fig.add_trace(go.Scatter(x=np.concatenate([[0.0], t, [t_end]]), y=np.concatenate([np.arange(t.size + 1), [t.size]]) / n,
                                 mode="lines", line_shape="hv", line_color=_colour(i), name=_name(s), legendgroup=s.label,
                                 showlegend=False,
                                 hovertemplate=f"{html.escape(s.label)}<br>%{{y:.1%}} engaged by %{{x:.1f}} s<extra></extra>"),
                      row=1, col=2)
    fig.update_xaxes(title_text="simulated time from start to engagement (s)", row=1, col=1)
    fig.update_yaxes(title_text="trials", row=1, col=1)
    fig.update_xaxes(range=[0.0, 1.02 * t_end], title_text="simulated time t (s)", row=1, col=2)
    fig.update_yaxes(range=[0.0, 1.02], title_text="fraction engaged", row=1, col=2)
    fig.update_layout(barmode="overlay", height=440, template=PLOT_TEMPLATE, legend_title_text="sweep")
    return fig


FIGURE_BUILDERS = {"errors": error_histograms, "ecdf": error_ecdfs, "map": convergence_map, "time": time_to_engage}


def figure_specs(sweeps: Sequence[Sweep]) -> dict[str, dict]:
    """Every figure of the page as plotly JSON data (name → {data, layout}), over the sweeps with finished trials."""
    shown = [s for s in sweeps if s.finished]
    if not shown:
        return {}
    return {name: json.loads(build(shown).to_json()) for name, build in FIGURE_BUILDERS.items()}


# ---------------------------------------------------------------- the page

_CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1250px; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f3f3f3; text-align: left; } td.text { text-align: left; }
.incomplete { color: #b00; font-weight: bold; }
.banner { background: #fff3f3; border: 1px solid #e99; padding: 0.6em 1em; }
code, pre { background: #f6f6f6; padding: 0.1em 0.3em; }
#rerun { display: block; padding: 0.6em; border: 1px solid #ccc; white-space: pre-wrap; cursor: text; }
.figure { width: 100%; margin-bottom: 1.5em; }
.failures { max-height: 24em; overflow-y: auto; display: inline-block; }
"""

_SCRIPT = """
(function () {
  const specs = JSON.parse(document.getElementById("%(figures_id)s").textContent);
  const config = {responsive: true, displaylogo: false};
  const drawn = Object.entries(specs).map(([name, fig]) => Plotly.newPlot("fig-" + name, fig.data, fig.layout, config));
  Promise.all(drawn).then(() => {
    const map = document.getElementById("fig-map");
    if (map) {
      map.on("plotly_click", (ev) => {
        const p = ev.points[0];
        if (p && p.customdata) { document.getElementById("rerun").textContent = p.customdata[%(rerun_column)d]; }
      });
    }
    document.body.dataset.ready = "1";
  });
  const rerun = document.getElementById("rerun");
  if (rerun) { rerun.addEventListener("click", () => window.getSelection().selectAllChildren(rerun)); }
  for (const box of document.querySelectorAll("input.sweep-toggle")) {
    box.addEventListener("change", () => {
      for (const name of Object.keys(specs)) {
        const gd = document.getElementById("fig-" + name);
        const idx = gd.data.flatMap((t, i) => (t.legendgroup === box.value ? [i] : []));
        if (idx.length) { Plotly.restyle(gd, {visible: box.checked}, idx); }
      }
      for (const row of document.querySelectorAll("tr[data-sweep]")) {
        if (row.dataset.sweep === box.value) { row.hidden = !box.checked; }
      }
    });
  }
})();
"""


def _cell(value: object, text: bool = False) -> str:
    return f'<td class="text">{html.escape(str(value))}</td>' if text else f"<td>{html.escape(str(value))}</td>"


def _head(*names: str) -> str:
    return "<tr>" + "".join(f"<th>{html.escape(n)}</th>" for n in names) + "</tr>"


def _row(sweep: Sweep, cells: str, **data: str) -> str:
    attrs = "".join(f' data-{k}="{html.escape(v)}"' for k, v in data.items())
    return f'<tr data-sweep="{html.escape(sweep.label)}"{attrs}>{cells}</tr>'


def _sweeps_table(sweeps: Sequence[Sweep]) -> str:
    rows = []
    for s in sweeps:
        identity = s.data.manifest["identity"]
        ranges = ", ".join(f"{p} [{lo:g}, {hi:g}]" for p, lo, hi in identity["ranges"]) or "none"
        state = (f'<td class="text">{html.escape(state_text(s))}</td>' if s.complete else
                 f'<td class="text incomplete">{html.escape(state_text(s))}</td>')
        cells = (_cell(s.label, True) + _cell(s.directory, True) + state
                 + _cell(identity["template"]["control"]["base"], True)
                 + _cell(", ".join(s.data.manifest["overrides"]) or "none", True) + _cell(identity["base_seed"])
                 + _cell(identity["ncsm_version"]) + _cell(ranges, True))
        rows.append(_row(s, cells))
    head = _head("sweep", "directory", "trials finished", "base strategy", "--set", "base seed", "ncsm", "drawn per trial")
    return f'<table id="sweeps">{head}{"".join(rows)}</table>'


def _outcome_table(sweeps: Sequence[Sweep]) -> str:
    rows = []
    for s in sweeps:
        o = outcome(s.data.table)
        lo, hi = o.wilson_95
        statuses = ", ".join(f"{st} {c}" for st, c in o.statuses.items()) or "–"
        times = " / ".join("–" if math.isnan(t) else f"{t:.1f}" for t in o.engage_s)
        cells = (_cell(s.label, True) + _cell(f"{o.engaged}/{o.feasible}") + _cell(pct(o.rate))
                 + _cell(f"[{pct(lo)}, {pct(hi)}]") + _cell(statuses, True) + _cell(f"{o.within_paper}/{o.engaged}")
                 + _cell(times))
        rows.append(_row(s, cells))
    head = _head("sweep", "engaged / feasible", "success rate", "95 % Wilson interval", "statuses", "inside Table 1 (all 3)",
                 "time to engage (s): median / 95th / max")
    return f'<table id="outcome">{head}{"".join(rows)}</table>'


def _tolerance_table(sweeps: Sequence[Sweep]) -> str:
    tables = {s.label: tolerance_table(s.data.table) for s in sweeps}
    rows = []
    for label, _ in ERROR_COLUMNS:
        paper = f"±{PAPER_TOLERANCE_MM[label]}" if label in PAPER_TOLERANCE_MM else "–"
        for s in sweeps:
            t = tables[s.label][label]
            cells = (_cell(ERROR_TITLES[label], True) + _cell(paper) + _cell(s.label, True) + _cell(t.n) + _cell(mm(t.mean))
                     + _cell(mm(t.std)) + _cell(mm(t.p95)) + _cell(mm(t.max)))
            rows.append(_row(s, cells, error=label))
    head = _head("|error|", "paper Table 1", "sweep", "engaged", "mean", "std", "95th pct", "max")
    return f'<table id="tolerance">{head}{"".join(rows)}</table>'


def _failures_table(sweeps: Sequence[Sweep], most: int = 200) -> str:
    rows, left = [], 0
    for s in sweeps:
        t = s.data.table
        failed = np.flatnonzero(~t["engaged"].astype(bool))
        left += max(0, failed.size - most)
        for k in failed[:most]:
            cells = (_cell(s.label, True) + _cell(t["trial"][k]) + _cell(t["status"][k], True)
                     + "".join(_cell(f"{t[c][k]:.{d}f}") for c, d in (("start_distance_m", 3), ("start_bearing_deg", 2),
                                                                     ("start_heading_deg", 2), ("target_height_m", 3),
                                                                     ("time_s", 1)))
                     + f'<td class="text"><code>{html.escape(rerun_command(s.directory, int(t["trial"][k])))}</code></td>')
            rows.append(_row(s, cells))
    if not rows:
        return "<p>Every finished trial engaged.</p>"
    head = _head("sweep", "trial", "status", "distance (m)", "bearing (deg)", "heading (deg)", "height (m)",
                 "simulated time (s)", "re-run")
    more = f"<p>… and {left} more not shown.</p>" if left else ""
    return f'<div class="failures"><table id="failures">{head}{"".join(rows)}</table></div>{more}'


def _runs_table(sweeps: Sequence[Sweep]) -> str:
    rows = []
    for s in sweeps:
        for r in s.runs:
            per_min = 60.0 * r["trials_run"] / r["wall_s"] if r["wall_s"] > 0 else math.nan
            cells = (_cell(s.label, True) + _cell(r["started_utc"], True) + _cell(r["backend"], True) + _cell(r["trials_run"])
                     + _cell(format_duration(r["wall_s"])) + _cell(f"{per_min:.1f}"))
            rows.append(_row(s, cells))
    if not rows:
        return "<p>No runs log (a store written before it existed, or no trial stored yet).</p>"
    head = _head("sweep", "started (UTC)", "backend", "trials run", "wall time", "trials/min")
    return f'<table id="runs">{head}{"".join(rows)}</table>'


def _toggles(sweeps: Sequence[Sweep]) -> str:
    if len(sweeps) < 2:
        return ""
    boxes = "".join(f'<label><input type="checkbox" class="sweep-toggle" value="{html.escape(s.label)}" checked> '
                    f'{html.escape(_name(s))}</label> ' for s in sweeps)
    return f'<p id="toggles">Sweeps shown in every figure and table: {boxes}</p>'


def report_html(sweeps: Sequence[Sweep]) -> str:
    """The whole page (one self-contained HTML document: no request leaves it)."""
    specs = figure_specs(sweeps)
    title = "Monte Carlo sweep report" + (f": {len(sweeps)} sweeps compared" if len(sweeps) > 1 else f": {sweeps[0].label}")
    incomplete = [s for s in sweeps if not s.complete]
    banner = ("".join(f'<p class="banner"><span class="incomplete">Incomplete sweep</span> {html.escape(s.label)}: '
                      f"{s.finished} of {s.trials} trials finished; run the same <code>ncsm sweep</code> command again to "
                      f"resume it. Its numbers are over the finished trials.</p>" for s in incomplete))
    body = [f"<h1>{html.escape(title)}</h1>", banner, _toggles(sweeps), "<h2>Sweeps</h2>", _sweeps_table(sweeps)]
    if not specs:
        body.append("<p>No trial has finished yet.</p>")
    else:
        body += [
            "<h2>Outcome</h2>", _outcome_table(sweeps),
            "<h2>Engagement tolerance (engaged trials)</h2>",
            "<p>Absolute error of the tip A from the target B at the end of the maneuver (true positions), mm, on the "
            "target frame's axes (n normal, t1 horizontal tangent, t2 vertical tangent). std is the sample standard "
            "deviation; 95th pct interpolates linearly.</p>",
            _tolerance_table(sweeps),
            "<h2>Error histograms</h2>", '<div class="figure" id="fig-errors"></div>',
            "<h2>Error ECDFs</h2>", '<div class="figure" id="fig-ecdf"></div>',
            "<h2>Convergence map</h2>",
            "<p>Each point is one trial's start position, seen from above in the target's frame: B at the origin, the "
            "target surface along the vertical axis; segments show the initial heading. Colour: outcome; symbol: sweep. "
            "Hover a point for its draws, outcome and errors; click it to put its re-run command here:</p>",
            '<code id="rerun">(click a point of the map)</code>',
            '<div class="figure" id="fig-map"></div>',
            "<h2>Time to engage</h2>", '<div class="figure" id="fig-time"></div>',
            "<h2>Trials not engaged</h2>", _failures_table(sweeps),
            "<h2>Wall time</h2>", _runs_table(sweeps),
        ]
    figures_json = json.dumps(specs, separators=(",", ":")).replace("</", "<\\/")  # no "</script>" inside the data
    script = _SCRIPT % {"figures_id": FIGURES_ID, "rerun_column": MAP_CUSTOMDATA.index("rerun")}
    return "\n".join([
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        f"<style>{_CSS}</style>",
        f"<script>{get_plotlyjs()}</script>",
        "</head><body>",
        *body,
        f'<script type="application/json" id="{FIGURES_ID}">{figures_json}</script>',
        f"<script>{script}</script>",
        "</body></html>",
        "",
    ])
