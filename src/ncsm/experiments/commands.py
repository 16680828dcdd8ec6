"""`ncsm sweep`, `ncsm report` and `ncsm rerun` sub-commands (registered into the CLI's parser). Parse, call, print."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ncsm.experiments.backends import open_backend
from ncsm.experiments.errors import SweepError
from ncsm.experiments.progress import ProgressBar, render_summary
from ncsm.experiments.runner import compile_kernels, run_sweep
from ncsm.experiments.spec import load_spec
from ncsm.experiments.store import SweepStore, read_records
from ncsm.record import result_record
from ncsm.scenario import scenario_from_dict
from ncsm.sim import simulate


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
    r = sub.add_parser("report", help="report.md and figures (and an interactive report.html) from sweep directories")
    r.add_argument("directories", nargs="+", metavar="DIR", help="sweep directories (ncsm sweep --out); several are compared")
    r.add_argument("--out", default=None, metavar="DIR",
                   help="where the report goes (default: the sweep directory when one is given; required with several)")
    r.add_argument("--html", action="store_true", help="also write report.html: interactive, self-contained (opens offline)")
    r.set_defaults(func=_cmd_report)
    rr = sub.add_parser("rerun", help="re-run one stored trial of a sweep alone and compare with its stored record")
    rr.add_argument("directory", metavar="DIR", help="the sweep directory (ncsm sweep --out)")
    rr.add_argument("--trial", type=int, required=True, metavar="K", help="the trial index k")
    rr.add_argument("--json", action="store_true", help="print only the re-run's result record as JSON")
    rr.add_argument("--out", default=None, metavar="DIR", help="directory for result.json and the run's figures")
    rr.set_defaults(func=_cmd_rerun)


def _cmd_sweep(args: argparse.Namespace) -> int:
    spec = load_spec(args.scenario, args.trials, args.seed, args.overrides)
    out = Path(args.out)
    with open_backend(args.workers, args.scheduler, args.connect_timeout) as backend:
        with SweepStore(out, spec.manifest()) as store:
            print(f"ncsm sweep: {spec.trials} trials of {spec.source} into {out} on {backend.description}",
                  file=sys.stderr, flush=True)
            if args.scheduler is None and args.workers > 1:  # local workers start at the first trial, after this
                compile_kernels(lambda line: print(line, file=sys.stderr, flush=True))
            bar = ProgressBar(sys.stderr)
            try:
                final = run_sweep(spec, store, backend, bar.update)
            finally:
                bar.close()
    print(render_summary(final, str(out), backend.description))
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from ncsm.experiments.report import write_report  # matplotlib only when a report is asked for (≈ 0.5 s)

    paths = write_report(args.directories, args.out, args.html)
    print(f"wrote {paths[0]}" + (f" and {', '.join(p.name for p in paths[1:])}" if len(paths) > 1 else ""))
    return 0


def _cmd_rerun(args: argparse.Namespace) -> int:
    records = read_records(args.directory)
    if args.trial not in records:
        which = f"{len(records)} stored, {min(records)} … {max(records)}" if records else "none stored yet"
        raise SweepError(f"--trial: trial {args.trial} is not stored in {args.directory} ({which})")
    stored = records[args.trial]
    from ncsm.cli import _write_outputs, check_writable_directory  # as `ncsm run --out` (cli imports this module first)

    if args.out:
        check_writable_directory(Path(args.out))
    result = simulate(scenario_from_dict(stored["scenario"]))
    rec = result_record(result)
    if args.out:
        _write_outputs(result, rec, Path(args.out), figures=True)
    differ = [key for key in stored.keys() | rec.keys() if stored.get(key) != rec.get(key)]
    verdict = "identical to the stored record" if not differ else (
        f"differs from the stored record in {', '.join(sorted(differ))} (stored by ncsm {stored.get('ncsm_version', '?')}, "
        f"re-run by {rec['ncsm_version']})")
    e = rec["error_mm"]
    line = (f"trial {args.trial} of {args.directory} re-run: {rec['status']} at {rec['time_s']:.2f} s (simulated), "
            f"tip − target (mm): normal {e['normal']:+.3f}, tangent_h {e['tangent_h']:+.3f}, "
            f"tangent_v {e['tangent_v']:+.3f}, |e| {e['norm']:.3f}; {verdict}")
    if args.json:
        sys.stdout.write(json.dumps(rec, indent=2, allow_nan=False) + "\n")
        print(line, file=sys.stderr)
    else:
        print(line + (f"\nwrote {args.out}/result.json and figures" if args.out else ""))
    return 0

