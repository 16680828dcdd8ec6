"""Plant benchmark: steps per second of the built-in plant and of MuJoCo on one drive, and the wheel-rate step response.

Run: ``.venv/bin/python benchmarks/bench_plant.py [--repeats 3]`` (prints the figures quoted in
docs/dynamics.md and docs/mujoco.md; about half a minute on the project's 2-core machine).
A fifth case drives the built-in plant on 1 cm terrain.

The drive: 30 s at dt = 1 ms (30 000 steps) from rest at the origin, the arm holding 10°, the wheel
rates of ``drive_commands`` (straight, a left arc, a turn in place, straight). Both plants are driven
through ``Plant.advance`` as the simulation drives them: the command held over windows of one control
period (10 ms, 100 Hz); the built-in plant also in one kernel call per command phase (7–10 s), plain
or recording the observation at every control tick inside the call (``every``/``ticks``, the loop's
held commands). Each figure is the median over ``--repeats`` drives of the CPU time of this process
(``time.process_time``: other load on the machine slows it only through shared caches and cores). The default scenario's target
wall is moved 60 m away so that nothing but the ground touches the MuJoCo cart.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable

import numpy as np

from ncsm.plant.builtin import BuiltinPlant
from ncsm.plant.interface import TICK_SIZE, Plant
from ncsm.plant.mujoco_plant import MujocoPlant
from ncsm.plant.terrain import Terrain
from ncsm.scenario import Arm, Motors, Platform, Scenario, with_overrides

DT = 1e-3
DURATION = 30.0
CONTROL_STEPS = 10  # steps per control period (10 ms at dt = 1 ms: control.rate_hz = 100)
PHASES = ((0.0, (4.0, 4.0)), (10.0, (3.0, 5.0)), (20.0, (-2.0, 2.0)), (23.0, (4.0, 4.0)))  # (from t s, wheel rad/s)
THETA3_REF = math.radians(10.0)
SC = with_overrides(Scenario(), target={"position": [60.0, 0.0, 0.42]})


def drive_commands(t: float) -> np.ndarray:
    """Wheel-rate set points (rad/s) at t (s): straight 10 s, a left arc 10 s, a turn in place 3 s, straight again."""
    return np.array(next(cmd for start, cmd in reversed(PHASES) if t >= start))


def drive_in_ticks(plant: Plant) -> None:
    """The drive, the command held over each control period: one ``advance`` per 10 ms."""
    steps_per_s = round(1.0 / DT)
    for k in range(round(DURATION / DT) // CONTROL_STEPS):
        t = k * CONTROL_STEPS / steps_per_s  # exact at the phase boundaries
        plant.advance(CONTROL_STEPS, drive_commands(t), THETA3_REF, 0.0, t)


def drive_in_phases(plant: Plant, record_ticks: bool) -> None:
    """The drive, one ``advance`` per command phase; with ``record_ticks`` the observation at every control tick
    inside it is written to a ticks array (as the simulation loop does while a command holds)."""
    ends = [start for start, _ in PHASES[1:]] + [DURATION]
    for (start, cmd), end in zip(PHASES, ends, strict=True):
        n = round((end - start) / DT)
        ticks = np.empty((n // CONTROL_STEPS, TICK_SIZE)) if record_ticks else None
        plant.advance(n, np.array(cmd), THETA3_REF, 0.0, start, every=CONTROL_STEPS if record_ticks else 0, ticks=ticks)


def builtin() -> BuiltinPlant:
    return BuiltinPlant(SC.platform, SC.motors, SC.arm, DT, (0.0, 0.0, 0.0), 0.0)


def on_terrain() -> BuiltinPlant:
    """The built-in plant on 1 cm / 1 m uneven ground (``[plant] terrain_*``, seed 0's field)."""
    terrain = Terrain.draw(0.01, 1.0, SC.platform.track, SC.platform.caster_x, np.random.default_rng(0))
    return BuiltinPlant(SC.platform, SC.motors, SC.arm, DT, (0.0, 0.0, 0.0), 0.0, terrain=terrain)


def mujoco() -> MujocoPlant:
    return MujocoPlant(SC, DT, (0.0, 0.0, 0.0), 0.0)


def drive_cpu_s(make: Callable[[], Plant], drive: Callable[[Plant], None], repeats: int) -> tuple[float, np.ndarray]:
    """Median CPU time (s) of ``drive`` on a fresh plant from ``make`` (construction not timed), and the last final
    pose (3,)."""
    times = []
    for _ in range(repeats):
        plant = make()
        t0 = time.process_time()
        drive(plant)
        times.append(time.process_time() - t0)
    return statistics.median(times), plant.pose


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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="drives per figure, the median is shown (default 3)")
    args = parser.parse_args()
    steps = round(DURATION / DT)
    drive_cpu_s(builtin, drive_in_ticks, 1)  # loads the kernel (or compiles it, the first time)
    cases = (
        ("built-in, 10 ms windows", builtin, drive_in_ticks),
        ("built-in, one call per phase", builtin, lambda p: drive_in_phases(p, False)),
        ("built-in, per phase, ticks recorded", builtin, lambda p: drive_in_phases(p, True)),
        ("built-in on 1 cm terrain, per phase", on_terrain, lambda p: drive_in_phases(p, False)),
        ("MuJoCo, 10 ms windows", mujoco, drive_in_ticks),
    )
    print(f"30 s drive at dt = {DT * 1e3:g} ms ({steps} steps), arm at 10°, median CPU time of {args.repeats}:")
    rate, pose = {}, {}
    for label, make, drive in cases:
        cpu, pose[label] = drive_cpu_s(make, drive, args.repeats)
        rate[label] = steps / cpu
        print(f"  {label:36s} {cpu:7.3f} s  {rate[label]:11.0f} steps/s  {DURATION / cpu:7.0f}× real time", flush=True)
    mj = "MuJoCo, 10 ms windows"
    for label in (c[0] for c in cases[:3]):
        print(f"  {label} / MuJoCo: {rate[label] / rate[mj]:.0f}×")
    print(f"  terrain / flat, one call per phase: {rate[cases[3][0]] / rate[cases[1][0]]:.2f}×")
    gap = np.linalg.norm(pose[cases[0][0]][:2] - pose[mj][:2])
    print(f"  same commands: final positions {gap * 1e3:.0f} mm apart after {DURATION:g} s (MuJoCo's wheels slip, "
          f"docs/mujoco.md); the built-in ones of the three windowings differ by at most "
          f"{max(np.abs(pose[c[0]] - pose[cases[0][0]]).max() for c in cases[:3]):.1g}")
    print("wheel-rate step response (both wheels from rest, default gains):")
    for target in (10.0, 20.0):
        s = step_response(target)
        print(f"  0 -> {target:4.1f} rad/s: rise {s['rise_s'] * 1e3:5.0f} ms, overshoot {s['overshoot_pct']:4.2f} %, "
              f"settles to 2 % in {s['settle_2pct_s'] * 1e3:4.0f} ms, peak {s['peak_voltage_V']:5.2f} V")


if __name__ == "__main__":
    main()
