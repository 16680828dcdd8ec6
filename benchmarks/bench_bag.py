"""The cost of writing a run as a bag (docs/bag.md): the default scenario simulated with and without
``run_with_bag``, in one warm process (kernels loaded, imports done), and the bag's size.

Run: .venv/bin/python benchmarks/bench_bag.py [--repeats 5]   (about half a minute on two cores)

The whole-process figure (``ncsm run`` with and without ``--bag``, start-up included) is farm-bench's:
    farm-bench -n 7 --vs "sh -c 'rm -rf /tmp/nb; exec ncsm run scenarios/default.toml'" -- \\
        sh -c 'rm -rf /tmp/nb; exec ncsm run scenarios/default.toml --bag /tmp/nb'
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from ncsm.bag.writer import run_with_bag
from ncsm.scenario import Scenario
from ncsm.sim import simulate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    sc = Scenario()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        simulate(sc)
        run_with_bag(sc, bag, 10)  # warm: every kernel loaded, every module imported
        plain, with_bag = [], []
        for _ in range(args.repeats):
            shutil.rmtree(bag)
            t0 = time.perf_counter()
            simulate(sc)
            t1 = time.perf_counter()
            run_with_bag(sc, bag, 10)
            t2 = time.perf_counter()
            plain.append(t1 - t0)
            with_bag.append(t2 - t1)
        size = sum(f.stat().st_size for f in bag.iterdir())
    a, b = statistics.median(plain), statistics.median(with_bag)
    print(f"default scenario, warm process, median of {args.repeats} (load average {os.getloadavg()[0]:.1f}):")
    print(f"  simulate {a:.3f} s   with the bag {b:.3f} s   bag cost {b - a:.3f} s   bag {size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
