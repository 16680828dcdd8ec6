"""`ncsm report DIR [DIR ...] [--out DIR] --html`: the combined report.md, and report.html read back without a browser.

The stores are synthetic (``report_helpers.synthetic_sweep``): real manifests and start draws, made-up outcomes.
The page in a real browser: ``test_report_browser.py``.
"""

from __future__ import annotations

from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from ncsm.cli import main
from ncsm.experiments.html_report import MAP_CUSTOMDATA, report_html
from ncsm.experiments.report import write_report
from ncsm.experiments.stats import ERROR_COLUMNS, PAPER_TOLERANCE_MM, wilson_interval
from ncsm.experiments.store import read_sweep
from ncsm.experiments.sweeps import read_sweeps, rerun_command, sweep_labels
from report_helpers import page_figures, plotly_array, synthetic_sweep

N = 60
FINISHED_B = 40  # the second sweep is interrupted: 40 of its 60 trials stored


@pytest.fixture(scope="module")
def compared(tmp_path_factory) -> dict[str, Path]:
    """Two sweeps (one incomplete, other starts) reported together with --html into ``out``."""
    root = tmp_path_factory.mktemp("compare")
    paths = {
        "arc": synthetic_sweep(root / "arc", N, base="arc", draw_seed=1),
        "servo-trace": synthetic_sweep(root / "servo-trace", N, finished=FINISHED_B, base_seed=1, draw_seed=2),
        "out": root / "cmp",
    }
    assert main(["report", str(paths["arc"]), str(paths["servo-trace"]), "--out", str(paths["out"]), "--html"]) == 0
    return paths


def _traces(fig: dict, group: str) -> list[dict]:
    return [t for t in fig["data"] if t.get("legendgroup") == group]


def test_every_figure_holds_exactly_the_store_table(compared):
    figs = page_figures((compared["out"] / "report.html").read_text(encoding="utf-8"))
    assert set(figs) == {"errors", "ecdf", "map", "time"}
    for label in ("arc", "servo-trace"):
        table = read_sweep(compared[label]).table
        engaged = table["engaged"].astype(bool)
        n = table["trial"].size
        assert n == (N if label == "arc" else FINISHED_B)
        hists = [t for t in _traces(figs["errors"], label) if t["type"] == "histogram"]
        ecdfs = _traces(figs["ecdf"], label)
        assert len(hists) == len(ecdfs) == len(ERROR_COLUMNS)
        for (name, column), h, e in zip(ERROR_COLUMNS, hists, ecdfs, strict=True):
            np.testing.assert_array_equal(plotly_array(h["x"]), table[column][engaged], err_msg=name)
            a = np.sort(np.abs(table[column][engaged]))
            np.testing.assert_array_equal(plotly_array(e["x"]), a, err_msg=name)
            np.testing.assert_allclose(plotly_array(e["y"]), np.arange(1, a.size + 1) / a.size, rtol=1e-15)
        # the map: one trace per status, together exactly the table's rows, and each point's hover data
        points = [t for t in _traces(figs["map"], label) if t["mode"] == "markers"]
        assert sorted(t["name"].rsplit(": ", 1)[1].split(" (")[0] for t in points) == sorted(set(table["status"]))
        custom = [row for t in points for row in t["customdata"]]
        xs = np.concatenate([plotly_array(t["x"]) for t in points])
        ys = np.concatenate([plotly_array(t["y"]) for t in points])
        order = np.argsort([row[0] for row in custom])
        assert [custom[i][0] for i in order] == table["trial"].tolist()
        np.testing.assert_array_equal(xs[order], table["start_n_m"])
        np.testing.assert_array_equal(ys[order], table["start_t1_m"])
        for i in order:
            row = dict(zip(MAP_CUSTOMDATA, custom[i], strict=True))
            k = row["trial"]
            assert row["seed"] == str(table["seed"][k])  # a string: JavaScript numbers would round a 63-bit seed
            assert row["rerun"] == rerun_command(compared[label], k)
            for name in MAP_CUSTOMDATA[2:-1]:
                assert row[name] == table[name][k], (k, name)
        for t in points:
            status = t["name"].rsplit(": ", 1)[1].split(" (")[0]
            assert all(table["status"][row[0]] == status for row in t["customdata"])
            assert "%{customdata[14]}" in t["hovertemplate"] and MAP_CUSTOMDATA[14] == "rerun"
        # time to engage: the histogram, and the fraction of all finished trials engaged by t
        hist_t, cum = _traces(figs["time"], label)
        np.testing.assert_array_equal(plotly_array(hist_t["x"]), table["time_s"][engaged])
        t_sorted = np.sort(table["time_s"][engaged])
        np.testing.assert_array_equal(plotly_array(cum["x"])[1:-1], t_sorted)
        np.testing.assert_allclose(plotly_array(cum["y"])[-1], engaged.sum() / n, rtol=1e-15)


def test_table_1_limits_are_drawn_in_the_error_figures(compared):
    figs = page_figures((compared["out"] / "report.html").read_text(encoding="utf-8"))
    for name, signed in (("errors", True), ("ecdf", False)):
        lines = [s for s in figs[name]["layout"]["shapes"] if s["type"] == "line"]
        xs = sorted(s["x0"] for s in lines)
        expected = sorted([-v for v in PAPER_TOLERANCE_MM.values()] * signed + list(PAPER_TOLERANCE_MM.values()))
        assert xs == expected, name
        for s in lines:  # each limit is inside its subplot's initial x range
            axis = figs[name]["layout"]["xaxis" + s["xref"][1:]]
            assert axis["range"][0] < s["x0"] < axis["range"][1]


class _Tables(HTMLParser):
    """The rows of every <table id=...> of a page: table id → [(row data-* attributes, [cell texts])]."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[tuple[dict, list[str]]]] = {}
        self._table = self._cell = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self._table = a.get("id")
            self.tables[self._table] = []
        elif tag == "tr" and self._table:
            self.tables[self._table].append(({k[5:]: v for k, v in a.items() if k.startswith("data-")}, []))
        elif tag in ("td", "th") and self._table:
            self._cell = []

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[self._table][-1][1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "table":
            self._table = None


def _page_tables(path: Path) -> dict[str, list[tuple[dict, list[str]]]]:
    parser = _Tables()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser.tables


def test_html_tables_state_the_numbers_and_mark_the_incomplete_sweep(compared):
    page = (compared["out"] / "report.html").read_text(encoding="utf-8")
    tables = _page_tables(compared["out"] / "report.html")
    for label in ("arc", "servo-trace"):
        table = read_sweep(compared[label]).table
        engaged = table["engaged"].astype(bool)
        rows = {attrs["error"]: cells for attrs, cells in tables["tolerance"][1:] if attrs["sweep"] == label}
        for name, column in ERROR_COLUMNS:
            a = np.abs(table[column][engaged])
            expected = [str(a.size)] + [f"{v:.3f}" for v in (np.mean(a), np.std(a, ddof=1), np.percentile(a, 95), np.max(a))]
            assert rows[name][3:] == expected, (label, name)
            assert rows[name][1] == (f"±{PAPER_TOLERANCE_MM[name]}" if name in PAPER_TOLERANCE_MM else "–")
        ((_, outcome),) = [(a, c) for a, c in tables["outcome"][1:] if a["sweep"] == label]
        k, n = int(engaged.sum()), table["trial"].size
        lo, hi = wilson_interval(k, n)
        assert outcome[1:4] == [f"{k}/{n}", f"{100 * k / n:.1f} %", f"[{100 * lo:.1f} %, {100 * hi:.1f} %]"]
        failures = [c for a, c in tables["failures"][1:] if a["sweep"] == label]
        assert [int(c[1]) for c in failures] == table["trial"][~engaged].tolist()
        assert all(c[-1] == rerun_command(compared[label], int(c[1])) for c in failures)
    ((_, b),) = [(a, c) for a, c in tables["sweeps"][1:] if a["sweep"] == "servo-trace"]
    assert b[2] == f"{FINISHED_B} of {N} (incomplete)"
    assert f"servo-trace: {FINISHED_B} of {N} trials finished; run the same <code>ncsm sweep</code> command" in page
    assert f"servo-trace (incomplete: {FINISHED_B}/{N})" in page  # its legend name
    assert "Incomplete sweep</span> arc" not in page
    assert "<script src" not in page  # plotly.js is inlined (the browser test checks that nothing is fetched)


def test_combined_report_md_compares_the_sweeps_and_leaves_their_directories_alone(compared):
    out = compared["out"]
    text = (out / "report.md").read_text(encoding="utf-8")
    assert text.startswith("# Monte Carlo sweep report: 2 sweeps compared")
    for label in ("arc", "servo-trace"):
        table = read_sweep(compared[label]).table
        engaged = table["engaged"].astype(bool)
        k, n = int(engaged.sum()), table["trial"].size
        (row,) = [ln for ln in text.splitlines() if ln.startswith(f"| {label} | {k}/{n} |")]
        assert f"| {100 * k / n:.1f} % |" in row
        a = np.abs(table["error_tangent_v_mm"][engaged])
        assert (f"| \\|tangent_v\\| (t2) | ±0.5 | {label} | {np.mean(a):.3f} | {np.std(a, ddof=1):.3f} | "
                f"{np.percentile(a, 95):.3f} | {np.max(a):.3f} |") in text
        assert f"## Sweep {label}\n" in text
        for png in ("errors.png", "time_to_engage.png", "convergence_map.png"):
            assert f"]({label}-{png})" in text and (out / f"{label}-{png}").read_bytes()[:4] == b"\x89PNG"
        assert not (compared[label] / "report.md").exists() and not (compared[label] / "report.html").exists()
    assert f"| servo-trace | `{compared['servo-trace']}` | {FINISHED_B} of {N} (incomplete) |" in text
    assert f"**{FINISHED_B} of {N} trials finished** (incomplete" in text


def test_single_directory_html_goes_beside_its_report_md(tmp_path, capsys):
    d = synthetic_sweep(tmp_path / "one", 12, draw_seed=3)
    assert main(["report", str(d), "--html"]) == 0
    assert capsys.readouterr().out.startswith(f"wrote {d / 'report.md'} and report.html, errors.png")
    assert (d / "report.md").read_text(encoding="utf-8").startswith("# Monte Carlo sweep report\n")
    page = (d / "report.html").read_text(encoding="utf-8")
    assert "<title>Monte Carlo sweep report: one</title>" in page and 'id="toggles"' not in page
    assert len(_traces(page_figures(page)["map"], "one")) >= 2  # headings and at least one outcome


def test_html_of_an_unstarted_sweep_says_so(tmp_path):
    d = synthetic_sweep(tmp_path / "empty", 5, finished=0)
    assert main(["report", str(d), "--html"]) == 0
    page = (d / "report.html").read_text(encoding="utf-8")
    assert page_figures(page) == {} and "No trial has finished yet." in page
    assert "0 of 5 (incomplete)" in page


def test_a_sweep_from_an_absolute_start_pose_hovers_the_pose(tmp_path):
    toml = "[start]\npose = [-3.0, 0.5, 10.0]\n[target]\nheight = [0.25, 0.60]\n"
    d = synthetic_sweep(tmp_path / "pose", 6, scenario_toml=toml, failure_rate=0.5)
    points = [t for t in page_figures(report_html(read_sweeps([d])))["map"]["data"]
              if t.get("legendgroup") == "pose" and t["mode"] == "markers"]
    assert points and all("start pose in W: x %{customdata[11]:.3f} m" in t["hovertemplate"] for t in points)
    column = MAP_CUSTOMDATA.index("start_distance_m")
    assert all(row[column] is None for t in points for row in t["customdata"])  # no draw: null, not NaN


@pytest.mark.parametrize("html", [[], ["--html"]])
def test_bad_directories_exit_2_with_one_line(tmp_path, capsys, html):
    good = synthetic_sweep(tmp_path / "good", 3)
    (tmp_path / "plain").mkdir()
    cases = [
        ([str(tmp_path / "plain")], "no sweep store (sweep.sqlite) here"),
        ([str(good), str(tmp_path / "plain"), "--out", str(tmp_path / "o")], "plain: no sweep store"),
        ([str(good), str(good), "--out", str(tmp_path / "o")], "given twice"),
        ([str(good), str(tmp_path / "good" / ".." / "good"), "--out", str(tmp_path / "o")], "given twice"),
        ([str(good), str(good)], "--out: required with several sweep directories"),
    ]
    for args, message in cases:
        assert main(["report", *args, *html]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, (args, err)
    assert not (tmp_path / "o").exists()


def test_labels_are_the_shortest_distinct_path_tails(tmp_path):
    assert sweep_labels([tmp_path / "s" / "arc", tmp_path / "s" / "servo-trace"]) == ("arc", "servo-trace")
    assert sweep_labels([tmp_path / "a" / "run", tmp_path / "b" / "run"]) == ("a/run", "b/run")
    assert sweep_labels([tmp_path / "x"]) == ("x",)


def test_write_report_wants_a_sequence_of_directories(tmp_path):
    d = synthetic_sweep(tmp_path / "one", 3, finished=0)  # nothing to draw: fast
    with pytest.raises(TypeError, match="pass \\[path\\]"):
        write_report(str(d))
    assert write_report([d])[0] == d / "report.md"
