"""Wall time of whole simulated maneuvers (plant + sensors + estimator + controller), median of 5.

Run: `.venv/bin/python benchmarks/bench_sim.py`. Prints, per case, the simulated time, the median
wall time and physics steps per second of wall time. Not a test: timings depend on the machine.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import replace

from ncsm.control import make_controller
from ncsm.control.openloop import OpenLoopController
from ncsm.scenario import Scenario
from ncsm.sim import simulate


def main() -> None:
    sc = Scenario()
    drive = replace(sc, run=replace(sc.run, duration_s=30.0))
    cases = {
        "default maneuver (servo-trace), dt = 1 ms": (sc, make_controller),
        # 4 s arm sweep + 26 s S-shaped drive, with the default cameras sampling at 30 Hz.
        "scripted drive of the default scenario, 30 s, dt = 1 ms": (drive, lambda b: OpenLoopController(b, drive_s=26.0)),
    }
    for name, (scenario, factory) in cases.items():
        walls, sim_t = [], 0.0
        for _ in range(5):
            t0 = time.perf_counter()
            res = simulate(scenario, controller_factory=factory)
            walls.append(time.perf_counter() - t0)
            sim_t = res.time_s
        wall = statistics.median(walls)
        steps = round(sim_t / scenario.run.dt)
        print(f"{name}: {sim_t:.2f} s simulated, median wall {wall:.2f} s "
              f"(min {min(walls):.2f}, max {max(walls):.2f}), {steps / wall:,.0f} physics steps/s")


if __name__ == "__main__":
    main()
