"""Size and build time of report.html for large sweeps (synthetic stores: real draws, made-up outcomes).

Run: ``.venv/bin/python benchmarks/bench_report_html.py [--trials 1000] [--sweeps 1 3] [--browser]`` (prints
the figures quoted in docs/report.md). The stores are written with ``tests/report_helpers.synthetic_sweep``
into a temporary directory; only the page is timed (not the PNGs of report.md). ``--browser`` also times
opening each page in Debian's headless Chromium until every figure is drawn.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from plotly.offline import get_plotlyjs

from ncsm.experiments.html_report import report_html
from ncsm.experiments.sweeps import read_sweeps

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from report_helpers import synthetic_sweep  # noqa: E402  (a test helper, not part of the package)
from test_report_browser import CHROMIUM, LAUNCH_ARGS  # noqa: E402

BASES = ("servo-trace", "servo-horizontal", "arc", "servo-trace", "servo-horizontal", "arc")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=1000)
    p.add_argument("--sweeps", type=int, nargs="+", default=[1, 3])
    p.add_argument("--browser", action="store_true", help="also time opening the page in headless Chromium")
    args = p.parse_args()
    js = len(get_plotlyjs().encode())
    print(f"plotly.js inlined: {js / 1e6:.2f} MB")
    with tempfile.TemporaryDirectory() as tmp:
        dirs = [synthetic_sweep(Path(tmp) / f"{i}-{BASES[i]}", args.trials, base=BASES[i], draw_seed=i)
                for i in range(max(args.sweeps))]
        for n in args.sweeps:
            sweeps = read_sweeps(dirs[:n])
            start = time.perf_counter()
            page = report_html(sweeps).encode()
            wall = time.perf_counter() - start
            print(f"{n} sweep(s) × {args.trials} trials: report.html {len(page) / 1e6:.2f} MB "
                  f"({(len(page) - js) / 1e6:.2f} MB besides plotly.js), built in {wall:.2f} s")
            if args.browser:
                path = Path(tmp) / f"report-{n}.html"
                path.write_bytes(page)
                print(f"  opened in headless Chromium, every figure drawn: {open_in_chromium(path, tmp):.2f} s")


def open_in_chromium(path: Path, tmp: str) -> float:
    """Wall time (s) from navigating to ``path`` until the page says every figure is drawn."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(str(Path(tmp) / "profile"), executable_path=str(CHROMIUM),
                                                        headless=True, args=LAUNCH_ARGS)
        try:
            page = context.new_page()
            start = time.perf_counter()
            page.goto(path.as_uri())
            page.wait_for_selector("body[data-ready='1']", state="attached", timeout=120_000)
            return time.perf_counter() - start
        finally:
            context.close()


if __name__ == "__main__":
    main()
