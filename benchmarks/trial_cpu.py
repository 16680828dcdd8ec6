"""CPU time of sweep trials in this process, printed as one JSON line: what ``bench_sweep.py`` runs against
each checkout it compares (HEAD, a baseline commit) with ``PYTHONPATH`` on that checkout's ``src``.

Run: ``python benchmarks/trial_cpu.py SCENARIO TRIALS [FIRST]`` (the sweep file, the trials per strategy,
the first trial's index: 0 by default), or ``python benchmarks/trial_cpu.py SCENARIO serve`` (trials on
request: ``serve``).

It imports only what every version of ncsm since the sweep runner has: ``load_spec``, ``trial_scenarios``,
``run_trial``, ``ScenarioError``; a strategy the version does not know (csm before it existed) is left out.
Trials FIRST … FIRST+TRIALS−1 of the sweep (base seed 0) of each strategy run one after another,
each timed by ``time.process_time``, after an untimed trial 0 of each strategy (the warm-up: it loads
compiled kernels, or compiles them on a cold cache, where the version has any).
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

import ncsm
from ncsm.errors import ScenarioError
from ncsm.experiments.runner import run_trial
from ncsm.experiments.spec import load_spec, trial_scenarios

STRATEGIES = ("arc", "servo-trace", "servo-horizontal", "csm")
BASE_SEED = 0


def trial_cpu_times(scenario: str, trials: int, first: int = 0) -> dict[str, Any]:
    """CPU time (s) of trials first … first+trials−1 of each strategy in this process, after an untimed trial 0
    of each, and whether each engaged; with the warm-up's wall time (s) and the file the ncsm measured came
    from."""
    specs = {}
    for base in STRATEGIES:
        try:
            specs[base] = load_spec(scenario, first + trials, BASE_SEED, [f"control.base={base}"])
        except ScenarioError:  # a strategy this version does not have
            continue
    start = time.perf_counter()
    for spec in specs.values():
        run_trial(next(trial_scenarios(spec, [0]))[1])
    warm_s = time.perf_counter() - start
    cpu: dict[str, list[float]] = {}
    engaged: dict[str, list[bool]] = {}
    for base, spec in specs.items():
        cpu[base], engaged[base] = [], []
        for _, sc in trial_scenarios(spec, range(first, first + trials)):
            t0 = time.process_time()
            record = run_trial(sc)
            cpu[base].append(time.process_time() - t0)
            engaged[base].append(bool(record["engaged"]))
    return {"ncsm": ncsm.__file__, "warm_s": warm_s, "cpu_s": cpu, "engaged": engaged}


def serve(scenario: str) -> None:
    """Trials on request, for ``bench_sweep.py --interleave``: prints the file the ncsm measured came from (one
    JSON line), then for each line ``STRATEGY INDEX`` read from stdin runs that trial of the sweep (base seed 0)
    and prints its CPU time (s) and whether it engaged (one JSON line; null for a strategy the version lacks)."""
    print(json.dumps({"ncsm": ncsm.__file__}), flush=True)
    specs: dict[str, Any] = {}
    for line in sys.stdin:
        base, index = line.split()
        i = int(index)
        if base not in specs or specs[base].trials <= i:
            try:
                specs[base] = load_spec(scenario, max(i + 1, 1000), BASE_SEED, [f"control.base={base}"])
            except ScenarioError:  # a strategy this version does not have
                print("null", flush=True)
                continue
        sc = next(trial_scenarios(specs[base], [i]))[1]
        t0 = time.process_time()
        record = run_trial(sc)
        print(json.dumps([time.process_time() - t0, bool(record["engaged"])]), flush=True)


if __name__ == "__main__":
    if sys.argv[2] == "serve":
        serve(sys.argv[1])
    else:
        print(json.dumps(trial_cpu_times(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 0)))
