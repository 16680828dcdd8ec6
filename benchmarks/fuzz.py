"""Fuzz `ncsm run` with N scenario files (default 10 000) and count the cases that break the CLI contract.

Run: nice -n 10 .venv/bin/python benchmarks/fuzz.py [N] [--out DIR]

The cases are tests/fuzz_scenarios.py's (valid, mutated, hostile), drawn by hypothesis without
shrinking; each runs `ncsm run FILE --json` in this process. Prints how the cases ended (exit 0 by
record status, exit 2, failures), the wall time, the slowest case, and the failure count (the goal
is 0). Each failing file is saved in DIR (default ./fuzz-failures) with its reason, to re-run alone:
`ncsm run DIR/case-K.toml --json`; so is the slowest case (DIR/slowest.toml). --seed S draws the same
cases again.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

from hypothesis import HealthCheck, Phase, given, seed, settings

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from fuzz_scenarios import failure, run_case, scenario_files  # tests/ is not a package: on the path above


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("n", nargs="?", type=int, default=10_000, help="number of cases (default 10000)")
    p.add_argument("--out", default="fuzz-failures", help="directory for the failing cases and the slowest one")
    p.add_argument("--seed", type=int, default=None, help="hypothesis seed, to draw the same cases again")
    args = p.parse_args()
    out = Path(args.out)
    outcomes: Counter[str] = Counter()
    failures: list[str] = []
    slowest = (0.0, b"")
    start = time.monotonic()

    @settings(max_examples=args.n, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(content=scenario_files())
    def case(content: bytes) -> None:
        nonlocal slowest
        o = run_case(content)
        problem = failure(o)
        if problem is not None:
            outcomes["FAILURE"] += 1
            out.mkdir(parents=True, exist_ok=True)
            k = len(failures)
            (out / f"case-{k}.toml").write_bytes(content)
            (out / f"case-{k}.txt").write_text(problem + "\n", encoding="utf-8")
            failures.append(problem)
        elif o.returncode == 0:
            outcomes[f"exit 0, {json.loads(o.stdout)['status']}"] += 1
        else:
            outcomes["exit 2"] += 1
        slowest = max(slowest, (o.seconds, content))
        done = sum(outcomes.values())
        if done % 500 == 0:
            print(f"{done} cases, {len(failures)} failures, {time.monotonic() - start:.0f} s", file=sys.stderr, flush=True)

    (case if args.seed is None else seed(args.seed)(case))()
    total = sum(outcomes.values())
    out.mkdir(parents=True, exist_ok=True)
    (out / "slowest.toml").write_bytes(slowest[1])
    print(f"{total} cases in {time.monotonic() - start:.0f} s; slowest {slowest[0]:.1f} s ({out}/slowest.toml)")
    for what, count in sorted(outcomes.items(), key=lambda kv: -kv[1]):
        print(f"  {what}: {count}")
    for k, problem in enumerate(failures[:20]):
        print(f"  case-{k}: {problem[:300]}")
    print(f"failures: {len(failures)} of {total}" + (f" (files in {out}/)" if failures else ""))


if __name__ == "__main__":
    main()
