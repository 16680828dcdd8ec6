"""Sweep throughput: the same trials with 1 and with K local worker processes; trials per minute and scaling.

Run: ``.venv/bin/python benchmarks/bench_sweep.py [--trials 20] [--workers 1 2] [--set control.base=arc]``
(prints the figures quoted in docs/sweep.md). Each run is a fresh sweep into a temporary directory,
timed end to end (worker start-up included); the runs must store identical records.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ncsm.experiments.backends import open_backend
from ncsm.experiments.runner import run_sweep
from ncsm.experiments.spec import SweepSpec, load_spec
from ncsm.experiments.stats import wilson_interval
from ncsm.experiments.store import SweepStore, read_records

ROOT = Path(__file__).resolve().parents[1]


def timed_sweep(spec: SweepSpec, workers: int, out: Path) -> float:
    """Wall time (s) of a fresh sweep of ``spec`` on ``workers`` local processes into ``out``."""
    start = time.perf_counter()
    with open_backend(workers, None, 10.0) as backend, SweepStore(out, spec.manifest()) as store:
        run_sweep(spec, store, backend, lambda p: None)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "sweep_default.toml"))
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    spec = load_spec(args.scenario, args.trials, None, args.overrides)
    print(f"{args.trials} trials of {args.scenario} {' '.join(args.overrides)} (base {spec.template.control.base})")
    with tempfile.TemporaryDirectory() as tmp:
        rates: dict[int, float] = {}
        records = []
        for k in args.workers:
            wall = timed_sweep(spec, k, Path(tmp) / f"w{k}")
            rates[k] = 60.0 * args.trials / wall
            records.append(read_records(Path(tmp) / f"w{k}"))
            print(f"--workers {k}: {wall:7.1f} s wall, {rates[k]:6.2f} trials/min", flush=True)
        assert all(r == records[0] for r in records), "runs with different worker counts stored different records"
        engaged = sum(r["engaged"] for r in records[0].values())
    base = args.workers[0]
    for k in args.workers[1:]:
        speedup = rates[k] / rates[base]
        print(f"speed-up {base} → {k} workers: {speedup:.2f}×, scaling efficiency {100 * speedup * base / k:.0f} %")
    lo, hi = wilson_interval(engaged, args.trials)
    print(f"engaged {engaged}/{args.trials} (95 % CI {100 * lo:.1f}–{100 * hi:.1f} %); records identical across runs")


if __name__ == "__main__":
    main()
