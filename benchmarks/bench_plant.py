"""Plant benchmark: wall time of a 30 s drive at dt = 1 ms, and the wheel-rate step response.

Run: ``.venv/bin/python benchmarks/bench_plant.py`` (prints the figures quoted in docs/dynamics.md).
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from ncsm.plant.builtin import BuiltinPlant
from ncsm.scenario import Arm, Motors, Platform

DT = 1e-3
DURATION = 30.0
REPEATS = 5


def drive_commands(t: float) -> np.ndarray:
    """Wheel-rate set points (rad/s): straight 10 s, a left arc 10 s, a turn in place 3 s, straight again."""
    if t < 10.0:
        return np.array([4.0, 4.0])
    if t < 20.0:
        return np.array([3.0, 5.0])
    if t < 23.0:
        return np.array([-2.0, 2.0])
    return np.array([4.0, 4.0])


def timed_drive(read_every: int) -> tuple[float, np.ndarray]:
    """Wall time (s) of one 30 s drive, commands and the pose read every ``read_every`` steps (0: never)."""
    plant = BuiltinPlant(Platform(), Motors(), Arm(), DT, (0.0, 0.0, 0.0), 0.0)
    n = round(DURATION / DT)
    cmds = [drive_commands(k * DT) for k in range(n)]
    theta3_ref = math.radians(10.0)
    start = time.perf_counter()
    for k in range(n):
        plant.step(cmds[k], theta3_ref, 0.0)
        if read_every and k % read_every == 0:
            plant.pose  # noqa: B018  (the read is what is timed)
    pose = plant.pose
    return time.perf_counter() - start, pose


def step_response(target: float) -> dict[str, float]:
    """Both wheels from rest to ``target`` rad/s: 10–90 % rise time, overshoot, 2 % settling time, peak |V|."""
    plant = BuiltinPlant(Platform(), Motors(), Arm(), DT, (0.0, 0.0, 0.0), 0.0)
    n = round(1.5 / DT)
    w, V = np.empty(n), np.empty(n)
    for k in range(n):
        plant.step(np.array([target, target]), 0.0, 0.0)
        w[k], V[k] = plant.wheel_rates[0], plant.voltages[0]
    t = (np.arange(n) + 1) * DT
    outside = np.nonzero(np.abs(w - target) > 0.02 * target)[0]
    return {
        "rise_s": float(t[np.argmax(w >= 0.9 * target)] - t[np.argmax(w >= 0.1 * target)]),
        "overshoot_pct": float(100.0 * (w.max() - target) / target),
        "settle_2pct_s": float(t[outside[-1] + 1]),
        "peak_voltage_V": float(np.max(np.abs(V))),
    }


def main() -> None:
    print(f"30 s drive at dt = {DT * 1e3:g} ms ({round(DURATION / DT)} steps), median of {REPEATS}:")
    reads = ((0, "pose read at the end only"), (33, "pose read every 33 steps (30 Hz)"),
             (10, "pose read every 10 steps (100 Hz)"))
    for read_every, label in reads:
        times = [timed_drive(read_every)[0] for _ in range(REPEATS)]
        med = statistics.median(times)
        print(f"  {label:36s} {med:6.3f} s wall  {DURATION / DT / med:9.0f} steps/s  {DURATION / med:6.0f}x real time")
    print("wheel-rate step response (both wheels from rest, default gains):")
    for target in (10.0, 20.0):
        s = step_response(target)
        print(f"  0 -> {target:4.1f} rad/s: rise {s['rise_s'] * 1e3:5.0f} ms, overshoot {s['overshoot_pct']:4.2f} %, "
              f"settles to 2 % in {s['settle_2pct_s'] * 1e3:4.0f} ms, peak {s['peak_voltage_V']:5.2f} V")


if __name__ == "__main__":
    main()
