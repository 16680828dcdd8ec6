"""`ncsm sweep` and `ncsm report` sub-commands (registered into the CLI's parser). Parse, call, print."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ncsm.experiments.backends import open_backend
from ncsm.experiments.progress import ProgressBar, render_summary
from ncsm.experiments.report import write_report
from ncsm.experiments.runner import run_sweep
from ncsm.experiments.spec import load_spec
from ncsm.experiments.store import SweepStore


def register(sub: argparse._SubParsersAction) -> None:
    """Add the experiment sub-commands to the `ncsm` parser."""
    s = sub.add_parser("sweep", help="Monte Carlo over the scenario's ranges (resumable)")
    s.add_argument("scenario", help="scenario TOML; sweepable fields may be ranges [lo, hi], drawn uniformly")
    s.add_argument("--trials", type=int, required=True, help="number of trials N")
    s.add_argument("--out", required=True, help="sweep directory (a sweep of the same inputs there resumes)")
    s.add_argument("--seed", type=int, default=None, help="base seed (default: the scenario's [run] seed)")
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="override a scenario field, VALUE in TOML syntax (a bare word is a string); repeatable")
    where = s.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=1, help="local worker processes (default 1: this process)")
    where.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="an existing Dask scheduler")
    s.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the scheduler and its first worker (default 10)")
    s.set_defaults(func=_cmd_sweep)
    r = sub.add_parser("report", help="report.md and figures from a sweep directory")
    r.add_argument("directory", help="the sweep directory (ncsm sweep --out)")
    r.set_defaults(func=_cmd_report)


def _cmd_sweep(args: argparse.Namespace) -> int:
    spec = load_spec(args.scenario, args.trials, args.seed, args.overrides)
    out = Path(args.out)
    with open_backend(args.workers, args.scheduler, args.connect_timeout) as backend:
        with SweepStore(out, spec.manifest()) as store:
            print(f"ncsm sweep: {spec.trials} trials of {spec.source} into {out} on {backend.description}",
                  file=sys.stderr, flush=True)
            bar = ProgressBar(sys.stderr)
            try:
                final = run_sweep(spec, store, backend, bar.update)
            finally:
                bar.close()
    print(render_summary(final, str(out), backend.description))
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    paths = write_report(args.directory)
    print(f"wrote {paths[0]}" + (f" and {', '.join(p.name for p in paths[1:])}" if len(paths) > 1 else ""))
    return 0
