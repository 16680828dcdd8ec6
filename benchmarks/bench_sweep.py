"""Sweep throughput: maneuvers per second per core for each strategy, HEAD against a baseline commit; 1 → K workers.

Run: ``.venv/bin/python benchmarks/bench_sweep.py [--baseline 87b16e9] [--cpu-trials 3] [--chunks 1 |
--interleave 2] [--trials 100] [--workers 1 2] [--set control.base=arc]`` (prints the figures quoted in docs/sweep.md).

Per core: trials 0 … n−1 of the sweep (``--cpu-trials``, base seed 0) of each strategy, run one after
another in fresh processes (``trial_cpu.py``), each timed by the process's CPU time
(``time.process_time``): other load on the machine then slows it only through the caches and cores they
share. A process first runs trial 0 of each strategy untimed: for HEAD that loads every compiled
kernel from the on-disk cache (or compiles them, the first time), which a sweep pays once per worker;
for the baseline it is the same warm-up. The rate is n / Σ CPU time. ``--baseline COMMIT`` runs the same
trials with that commit's code: a detached ``git worktree`` of it in a temporary directory (removed at
the end), in a process of the same Python with ``PYTHONPATH`` on its ``src``. HEAD is the working tree
of this checkout, run the same way. ``--chunks K`` splits the trials into K runs per checkout, taken in
turn (HEAD, baseline, HEAD, …): this machine's speed drifts by up to 2× within minutes, and alternating
gives both the same share of it, so their ratio holds even when the absolute rates do not. ``--interleave R``
takes them trial by trial instead (``measure_interleaved``: one process per checkout serving trials on
request, each trial R times in each, the checkouts in turn, the least CPU time kept) and also prints the
quartiles of the per-trial speed-ups: seconds apart instead of minutes, the drift barely separates them.

Scaling: the sweep (``--trials``, the template with ``--set``) with 1 and with K local worker processes,
each a fresh sweep into a temporary directory timed end to end (wall time, worker start-up and kernel
loading included; on a cold cache the kernels are compiled first, untimed, as ``ncsm sweep`` does); the
runs must store identical records. The goal is ≥ 90 % efficiency at 1000 trials (``--cpu-trials 0
--trials 1000`` on an otherwise idle machine: each run also prints how many cores it kept busy on
average, and fewer than its workers means other work had the machine).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ncsm.experiments.backends import open_backend
from ncsm.experiments.runner import compile_kernels, run_sweep
from ncsm.experiments.spec import SweepSpec, load_spec
from ncsm.experiments.stats import wilson_interval
from ncsm.experiments.store import SweepStore, read_records
from trial_cpu import BASE_SEED, STRATEGIES

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- per core: CPU time of trials in one process


def measure_checkout(src: Path, scenario: str, trials: int, first: int = 0) -> dict[str, Any]:
    """``trial_cpu.trial_cpu_times`` of trials first … first+trials−1 in a fresh process of this Python
    importing ncsm from ``src``."""
    env = {**os.environ, "PYTHONPATH": str(src)}
    cmd = [sys.executable, str(Path(__file__).with_name("trial_cpu.py")), scenario, str(trials), str(first)]
    out = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"bench_sweep: the measurement with {src} failed:\n{out.stderr.strip()}")
    result = json.loads(out.stdout.splitlines()[-1])
    if Path(result["ncsm"]).resolve().parents[1] != src.resolve():  # PYTHONPATH must win over the venv's install
        sys.exit(f"bench_sweep: the process meant to run {src} imported {result['ncsm']}")
    return result


def git(*args: str) -> str:
    """Output of a git command in this checkout (exits with git's message on failure)."""
    out = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"bench_sweep: git {' '.join(args)}: {out.stderr.strip()}")
    return out.stdout.strip()


@contextmanager
def worktree(commit: str) -> Iterator[tuple[str, Path]]:
    """(short hash, checkout) of a temporary detached worktree of ``commit``, removed afterwards."""
    full = git("rev-parse", "--verify", f"{commit}^{{commit}}")
    short = git("rev-parse", "--short", full)
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        tree = Path(tmp) / short
        git("worktree", "add", "--detach", "--quiet", str(tree), full)
        try:
            yield short, tree
        finally:
            git("worktree", "remove", "--force", str(tree))


def measure_in_turn(checkouts: dict[str, Path], scenario: str, trials: int, chunks: int) -> dict[str, dict[str, Any]]:
    """``measure_checkout`` of trials 0 … trials−1 for each checkout (name → ``src``), in ``chunks`` runs per
    checkout taken in turn; CPU times and engagements concatenated, the first run's warm-up kept."""
    size = -(-trials // chunks)
    results: dict[str, dict[str, Any]] = {}
    for first in range(0, trials, size):
        for name, src in checkouts.items():
            r = measure_checkout(src, scenario, min(size, trials - first), first)
            if name not in results:
                results[name] = r
                continue
            for key in ("cpu_s", "engaged"):
                for base, values in r[key].items():
                    results[name][key][base] += values
    return results


def measure_interleaved(checkouts: dict[str, Path], scenario: str, trials: int, repeats: int) -> dict[str, dict[str, Any]]:
    """``measure_in_turn``'s results, taken trial by trial: one ``trial_cpu.py serve`` process per checkout, warmed
    up on trial 0 of each strategy, then every trial of a strategy run ``repeats`` times in each, the checkouts
    in turn (their order swapped each time); a trial's CPU time in a checkout is the least of its repeats. The
    checkouts' runs of one trial lie seconds apart, so the machine's drift (minutes) falls on both alike, and
    a repeat that met a slow moment is outvoted."""
    procs = {}
    for name, src in checkouts.items():
        env = {**os.environ, "PYTHONPATH": str(src)}
        cmd = [sys.executable, str(Path(__file__).with_name("trial_cpu.py")), scenario, "serve"]
        procs[name] = subprocess.Popen(cmd, env=env, cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        results: dict[str, dict[str, Any]] = {}
        for name, p in procs.items():
            assert p.stdout is not None
            where = json.loads(p.stdout.readline() or "null")
            if where is None or Path(where["ncsm"]).resolve().parents[1] != checkouts[name].resolve():
                sys.exit(f"bench_sweep: the process meant to run {checkouts[name]} imported {where}")
            results[name] = {"ncsm": where["ncsm"], "warm_s": 0.0, "cpu_s": {}, "engaged": {}}

        def run(name: str, base: str, i: int) -> tuple[float, bool] | None:
            p = procs[name]
            assert p.stdin is not None and p.stdout is not None
            p.stdin.write(f"{base} {i}\n")
            p.stdin.flush()
            answer = json.loads(p.stdout.readline() or "null")
            return None if answer is None else (float(answer[0]), bool(answer[1]))  # None: no such strategy

        known = {}
        for name in procs:
            start = time.perf_counter()
            known[name] = [base for base in STRATEGIES if run(name, base, 0) is not None]
            results[name]["warm_s"] = time.perf_counter() - start
        for base in STRATEGIES:
            names = [name for name in procs if base in known[name]]
            for i in range(trials):
                best: dict[str, float] = {}
                for k in range(repeats):
                    for name in (names if (i + k) % 2 == 0 else names[::-1]):
                        cpu, engaged = run(name, base, i)
                        best[name] = min(best.get(name, math.inf), cpu)
                        results[name]["engaged"].setdefault(base, [False] * trials)[i] = engaged
                for name, cpu in best.items():
                    results[name]["cpu_s"].setdefault(base, []).append(cpu)
        return results
    finally:
        for p in procs.values():
            if p.stdin is not None:
                p.stdin.close()
            p.wait()


def print_rates(results: dict[str, dict[str, Any]], scenario: str, trials: int) -> None:
    """Maneuvers per CPU second of each strategy for each checkout, and the first's over each other's."""
    names = list(results)
    print(f"maneuvers/s per core: trials 0–{trials - 1} of {Path(scenario).name} (base seed {BASE_SEED}) for each "
          "strategy, CPU time of one process (ms per maneuver in brackets)")
    print(f"  {'strategy':17}" + "".join(f"{n:>20}" for n in names) + "".join(f"{names[0] + '/' + n:>16}"
                                                                               for n in names[1:]))
    for base in STRATEGIES:
        rates = {n: trials / sum(r["cpu_s"][base]) if base in r["cpu_s"] else None for n, r in results.items()}
        cells = "".join(f"{rates[n]:8.2f} ({1e3 / rates[n]:6.0f} ms)" if rates[n] else f"{'–':>20}" for n in names)
        ratios = "".join(f"{rates[names[0]] / rates[n]:15.2f}×" if rates[n] and rates[names[0]] else f"{'–':>16}"
                         for n in names[1:])
        print(f"  {base:17}{cells}{ratios}")
    for n, r in results.items():
        engaged = ", ".join(f"{base} {sum(e)}/{trials}" for base, e in r["engaged"].items())
        print(f"  {n}: first run's warm-up (trial 0 of each strategy, untimed) {r['warm_s']:.1f} s wall; engaged: {engaged}")
    print("  (HEAD's warm-up loads its compiled kernels from the on-disk cache, or compiles them when it is cold)")


def print_trial_ratios(results: dict[str, dict[str, Any]]) -> None:
    """Per strategy, the quartiles of the per-trial ratios of the other checkouts' CPU time over the first's."""
    names = list(results)
    for n in names[1:]:
        print(f"  per-trial {names[0]}/{n} speed-up, quartiles (25 / 50 / 75 %):")
        for base, head in results[names[0]]["cpu_s"].items():
            if base in results[n]["cpu_s"]:
                q = np.percentile(np.array(results[n]["cpu_s"][base]) / np.array(head), [25, 50, 75])
                print(f"    {base:17}{q[0]:6.2f}× {q[1]:6.2f}× {q[2]:6.2f}×")


# ---------------------------------------------------------------- scaling: wall time of whole sweeps


def cpu_s() -> float:
    """CPU time (s) of this process and of its finished, waited-for children (the sweep's worker processes)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def timed_sweep(spec: SweepSpec, workers: int, out: Path) -> tuple[float, float]:
    """Wall and CPU time (s) of a fresh sweep of ``spec`` on ``workers`` local processes into ``out`` (the CPU time
    of this process and the workers, which have ended when the backend closes)."""
    start, cpu = time.perf_counter(), cpu_s()
    with open_backend(workers, None, 10.0) as backend, SweepStore(out, spec.manifest()) as store:
        run_sweep(spec, store, backend, lambda p: None)
    return time.perf_counter() - start, cpu_s() - cpu


def scaling(spec: SweepSpec, workers: list[int]) -> None:
    """Trials per minute of the sweep on each worker count, the speed-ups over the first, the engagement."""
    print(f"scaling: {spec.trials} trials of {spec.source} {' '.join(spec.overrides)} (base {spec.template.control.base})")
    compile_kernels(lambda line: print(f"  {line}", flush=True))  # untimed, as ``ncsm sweep`` does before its workers
    with tempfile.TemporaryDirectory() as tmp:
        rates: dict[int, float] = {}
        starved = False  # a run kept fewer cores busy than it had workers (with a margin for start-up)
        records = []
        for k in workers:
            wall, cpu = timed_sweep(spec, k, Path(tmp) / f"w{k}")
            rates[k] = 60.0 * spec.trials / wall
            starved |= cpu / wall < 0.9 * k
            records.append(read_records(Path(tmp) / f"w{k}"))
            print(f"  --workers {k}: {wall:7.1f} s wall, {rates[k]:7.1f} trials/min; {cpu:7.1f} s CPU, "
                  f"{cpu / wall:4.2f} cores busy on average", flush=True)
        assert all(r == records[0] for r in records), "runs with different worker counts stored different records"
        engaged = sum(r["engaged"] for r in records[0].values())
    base = workers[0]
    for k in workers[1:]:
        speedup = rates[k] / rates[base]
        print(f"  speed-up {base} → {k} workers: {speedup:.2f}×, scaling efficiency {100 * speedup * base / k:.0f} %")
    lo, hi = wilson_interval(engaged, spec.trials)
    print(f"  engaged {engaged}/{spec.trials} (95 % CI {100 * lo:.1f}–{100 * hi:.1f} %); records identical across runs")
    if starved:
        print("  (fewer cores busy than workers: other work had the machine, so the speed-up says little; with the "
              "kernel's autogroup scheduling, another session's nice does not give way)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "sweep_default.toml"))
    parser.add_argument("--cpu-trials", type=int, default=3,
                        help="trials per strategy for the per-core rates (default 3; 0 skips them)")
    parser.add_argument("--baseline", metavar="COMMIT", help="also measure the per-core rates of this commit")
    parser.add_argument("--chunks", type=int, default=1,
                        help="runs per checkout for the per-core rates, taken in turn with the baseline (default 1)")
    parser.add_argument("--interleave", type=int, metavar="R", default=0,
                        help="per-core rates trial by trial instead of in chunks: each trial R times per checkout, "
                             "the checkouts in turn, the least CPU time of each kept (measure_interleaved)")
    parser.add_argument("--trials", type=int, default=100, help="trials of the scaling sweeps (default 100; 0 skips)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--set", dest="overrides", action="append", default=[], help="TABLE.KEY=VALUE for scaling")
    args = parser.parse_args()
    if args.chunks < 1:
        parser.error(f"--chunks: must be at least 1, got {args.chunks}")
    if args.cpu_trials > 0:
        with ExitStack() as stack:
            checkouts = {"HEAD": ROOT / "src"}
            if args.baseline:
                short, tree = stack.enter_context(worktree(args.baseline))
                checkouts[short] = tree / "src"
            if args.interleave > 0:
                results = measure_interleaved(checkouts, args.scenario, args.cpu_trials, args.interleave)
            else:
                results = measure_in_turn(checkouts, args.scenario, args.cpu_trials, args.chunks)
        print_rates(results, args.scenario, args.cpu_trials)
        if args.interleave > 0:
            print_trial_ratios(results)
    if args.trials > 0:
        scaling(load_spec(args.scenario, args.trials, None, args.overrides), args.workers)


if __name__ == "__main__":
    main()
