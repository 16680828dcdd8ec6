"""report.html in a real browser: Debian's headless Chromium driven by playwright (never a downloaded browser).

`tools/install_system_deps.sh` installs the `chromium` package (as `make test` runs it); without it these
tests skip, except in CI (CI set), where they fail. See docs/report.md for what the browser costs CI.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from playwright.sync_api import Page, sync_playwright

from ncsm.experiments.html_report import report_html
from ncsm.experiments.sweeps import read_sweeps, rerun_command
from report_helpers import page_figures, synthetic_sweep

CHROMIUM = Path("/usr/bin/chromium")
LAUNCH_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync"]
LOAD_TIMEOUT_MS = 60_000  # a 5 MB page on a busy 2-core machine


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> tuple[Path, tuple]:
    """report.html of two small sweeps (the second incomplete, with other start draws), and the sweeps."""
    root = tmp_path_factory.mktemp("browser")
    dirs = [synthetic_sweep(root / "arc", 30, base="arc", draw_seed=1, failure_rate=0.2),
            synthetic_sweep(root / "servo-trace", 30, finished=20, base_seed=1, draw_seed=2, failure_rate=0.2)]
    sweeps = read_sweeps(dirs)
    path = root / "report.html"
    path.write_text(report_html(sweeps), encoding="utf-8")
    return path, sweeps


@pytest.fixture(scope="module")
def browser(report, tmp_path_factory):
    """(page with report.html loaded, JavaScript errors seen, requests that tried to leave the file)."""
    if not CHROMIUM.is_file():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} missing in CI: tools/install_system_deps.sh should have installed Debian's chromium")
        pytest.skip(f"{CHROMIUM} not installed: run tools/install_system_deps.sh (Debian's chromium package)")
    errors: list[str] = []
    outside: list[str] = []
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=str(CHROMIUM), headless=True,
            args=LAUNCH_ARGS, viewport={"width": 1300, "height": 900})
        try:
            def only_the_file(route):
                if route.request.url.startswith("file://"):
                    route.continue_()
                else:
                    outside.append(route.request.url)
                    route.abort()

            context.route("**/*", only_the_file)
            page = context.new_page()
            page.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
            page.on("console", lambda m: errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
            page.goto(report[0].as_uri())
            page.wait_for_selector("body[data-ready='1']", timeout=LOAD_TIMEOUT_MS, state="attached")
            yield page, errors, outside
        finally:
            context.close()


def test_page_loads_offline_without_errors_and_every_figure_has_its_traces(report, browser):
    page, errors, outside = browser
    specs = page_figures(report[0].read_text(encoding="utf-8"))
    assert set(specs) == {"errors", "ecdf", "map", "time"}
    for name, spec in specs.items():
        drawn = page.evaluate("(id) => { const gd = document.getElementById(id); "
                              "return [gd.data.length, gd.querySelectorAll('g.trace').length]; }", f"fig-{name}")
        assert drawn[0] == len(spec["data"]) and drawn[1] >= len(spec["data"]), (name, drawn)
    markers = [t for t in specs["map"]["data"] if t.get("mode") == "markers" and t.get("legendgroup")]
    n_points = sum(len(t["customdata"]) for t in markers)
    assert n_points == 30 + 20
    assert page.evaluate("document.querySelectorAll('#fig-map .scatterlayer .point').length") == n_points + 1  # + B
    assert errors == [] and outside == []


def _pixel(page: Page, x: float, y: float) -> tuple[float, float]:
    """Viewport pixel of map data point (x, y) (plotly's axis conversion)."""
    return tuple(page.evaluate(
        "([x, y]) => { const gd = document.getElementById('fig-map'), fl = gd._fullLayout, "
        "r = gd.getBoundingClientRect(); return [r.left + fl.xaxis._offset + fl.xaxis.l2p(x), "
        "r.top + fl.yaxis._offset + fl.yaxis.l2p(y)]; }", [x, y]))


def test_hovering_a_failure_shows_its_rerun_command_and_a_click_puts_it_in_the_box(report, browser):
    page, errors, _ = browser
    sweeps = report[1]
    everything = np.concatenate([np.column_stack([s.data.table["start_n_m"], s.data.table["start_t1_m"]]) for s in sweeps])
    arc = sweeps[0].data.table
    failed = np.flatnonzero(~arc["engaged"].astype(bool))
    assert failed.size
    # the failure of the first sweep farthest from any other start, so that the hover cannot pick a neighbour
    xy = np.column_stack([arc["start_n_m"], arc["start_t1_m"]])[failed]
    gaps = [np.sort(np.linalg.norm(everything - p, axis=1))[1] for p in xy]
    k = int(arc["trial"][failed[int(np.argmax(gaps))]])
    command = rerun_command(sweeps[0].directory, k)
    page.locator("#fig-map").scroll_into_view_if_needed()
    px, py = _pixel(page, float(arc["start_n_m"][k]), float(arc["start_t1_m"][k]))
    page.mouse.move(px - 40, py - 40)
    page.mouse.move(px, py, steps=8)
    page.wait_for_selector("#fig-map .hoverlayer .hovertext", timeout=10_000)
    hover = page.locator("#fig-map .hoverlayer").text_content()
    assert command in hover and f"trial {k} of arc" in hover and str(arc["status"][k]) in hover
    assert f"{arc['start_distance_m'][k]:.3f} m" in hover and str(arc["seed"][k]) in hover
    page.mouse.click(px, py)
    page.wait_for_function("document.getElementById('rerun').textContent.startsWith('ncsm rerun')", timeout=10_000)
    assert page.locator("#rerun").text_content() == command
    assert errors == []


def test_a_sweep_check_box_hides_that_sweep_in_every_figure_and_table(report, browser):
    page, errors, _ = browser
    specs = page_figures(report[0].read_text(encoding="utf-8"))
    visible = ("(id) => document.getElementById(id).data.map((t) => [t.legendgroup || '', t.visible !== false])")
    box = page.locator("input.sweep-toggle[value='servo-trace']")
    box.uncheck()
    for name in specs:
        state = page.evaluate(visible, f"fig-{name}")
        assert {group for group, shown in state if not shown} == {"servo-trace"}, name
        assert all(shown for group, shown in state if group != "servo-trace"), name
    assert page.locator("tr[data-sweep='servo-trace']:visible").count() == 0
    assert page.locator("tr[data-sweep='arc']:visible").count() > 0
    box.check()
    for name in specs:
        assert all(shown for _, shown in page.evaluate(visible, f"fig-{name}")), name
    assert errors == []


def test_screenshots_of_the_figures_are_not_blank(browser):
    page, _, _ = browser
    for name in ("errors", "map"):
        png = page.locator(f"#fig-{name}").screenshot()
        image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        assert image.shape[0] > 300 and image.shape[1] > 800, name
        colours = np.unique(image.reshape(-1, 3), axis=0).shape[0]
        assert image.std() > 10.0 and colours > 100, (name, image.std(), colours)
