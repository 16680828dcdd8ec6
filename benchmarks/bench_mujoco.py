"""MuJoCo plant benchmark: physics speed, offscreen render time, agreement with the built-in plant, slip, convergence.

Run: ``.venv/bin/python benchmarks/bench_mujoco.py`` (prints the figures quoted in docs/mujoco.md). The 30 s
drive is ``bench_plant``'s. Takes about a minute on the project's 2-core machine.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable

import numpy as np

from bench_plant import DT, DURATION, drive_commands
from ncsm.plant.builtin import BuiltinPlant
from ncsm.plant.mjcf import build_mjcf
from ncsm.plant.mujoco_plant import SUBSTEP, MujocoPlant  # sets MUJOCO_GL before MuJoCo is imported
from ncsm.scenario import Scenario, with_overrides

REPEATS = 3
RENDERS = 20
SC = with_overrides(Scenario(), target={"position": [60.0, 0.0, 0.42]})  # the wall far away from the drives
START = (-5.0, 0.2, 0.4)

Command = Callable[[float], tuple[float, float]]


def run(plant, command: Command, duration: float, arm: Command = lambda t: (0.0, 0.0)) -> None:
    """Step ``plant`` for ``duration`` s; wheel command(t) and arm (θ3_r, θ̇3_r)(t) held over 10 ms (100 Hz)."""
    for k in range(round(duration / plant.dt)):
        tc = math.floor(k * plant.dt * 100.0 + 1e-9) / 100.0
        plant.step(np.array(command(tc)), *arm(tc))


def physics_speed(substep: float) -> float:
    """Median wall time (s) of bench_plant's 30 s drive, arm held at 10°, at dt = 1 ms."""
    n = round(DURATION / DT)
    cmds = [drive_commands(k * DT) for k in range(n)]
    th = math.radians(10.0)
    times = []
    for _ in range(REPEATS):
        plant = MujocoPlant(SC, DT, (0.0, 0.0, 0.0), 0.0, substep=substep)
        start = time.perf_counter()
        for k in range(n):
            plant.step(cmds[k], th, 0.0)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bare_mujoco_speed(substep: float, steps: int = 20000) -> float:
    """mj_step calls per second on the generated model (no drives, no motors), cart rolling freely."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(build_mjcf(SC, substep))
    data = mujoco.MjData(model)
    data.qvel[0] = 0.5
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return steps / (time.perf_counter() - start)


def render_times() -> tuple[float, float, float]:
    """First render (GL context), then the median RGB and grey render of one 1280×960 camera (s)."""
    plant = MujocoPlant(Scenario(), DT, Scenario().start_pose, math.radians(20.0))
    start = time.perf_counter()
    plant.render(0)
    first = time.perf_counter() - start
    rgb, grey = [], []
    for i in range(RENDERS):
        start = time.perf_counter()
        plant.render(i % 2)
        rgb.append(time.perf_counter() - start)
        start = time.perf_counter()
        plant.render_grey(i % 2)
        grey.append(time.perf_counter() - start)
    plant.close()
    return first, statistics.median(rgb), statistics.median(grey)


def agreement(command: Command, duration: float, pose0=START, friction: float = 1.0) -> tuple[float, float]:
    """Position (m) and heading (rad) difference MuJoCo − built-in after the same commands."""
    sc = with_overrides(SC, plant={"friction": friction})
    mj = MujocoPlant(sc, DT, pose0, 0.0)
    bi = BuiltinPlant(sc.platform, sc.motors, sc.arm, DT, pose0, 0.0)
    run(mj, command, duration)
    run(bi, command, duration)
    d = mj.pose - bi.pose
    return float(math.hypot(d[0], d[1])), float(d[2])


def slip(command: Command, friction: float, duration: float = 1.5) -> float:
    """Distance travelled / r·(mean wheel angle): 1 without slip."""
    plant = MujocoPlant(with_overrides(SC, plant={"friction": friction}), DT, START, 0.0)
    run(plant, command, duration)
    return float(math.hypot(*(plant.pose[:2] - START[:2])) / (SC.platform.wheel_radius * np.mean(plant.wheel_angles)))


def manoeuvre(t: float) -> tuple[float, float]:
    """Straight, arc, turn in place, reverse: 1 s each (the convergence run)."""
    return (4.0, 4.0) if t < 1.0 else (3.0, 5.0) if t < 2.0 else (-2.0, 2.0) if t < 3.0 else (-3.0, -3.0)


def swing(t: float) -> tuple[float, float]:
    """Arm reference θ3_r = 0.2 + 0.4 sin(πt) rad and its rate."""
    return 0.2 + 0.4 * math.sin(math.pi * t), 0.4 * math.pi * math.cos(math.pi * t)


def convergence() -> list[tuple[float, float, float, float]]:
    """(substep s, |Δ position| m, |Δ heading| rad, max |Δθ3| rad) of the 4 s manoeuvre against 1/16 ms steps."""
    def trace(substep: float) -> tuple[np.ndarray, np.ndarray]:
        plant = MujocoPlant(SC, DT, START, 0.2, substep=substep)
        th = np.empty(4000)
        for k in range(4000):
            tc = math.floor(k * DT * 100.0 + 1e-9) / 100.0
            plant.step(np.array(manoeuvre(tc)), *swing(tc))
            th[k] = plant.theta3
        return plant.pose, th

    ref_pose, ref_th = trace(1e-3 / 16)
    rows = []
    for h in (1e-3, 5e-4, 2.5e-4, 1.25e-4):
        pose, th = trace(h)
        rows.append((h, float(np.hypot(*(pose - ref_pose)[:2])), float(abs(pose[2] - ref_pose[2])),
                     float(np.max(np.abs(th - ref_th)))))
    return rows


def energy_balance(friction: float, command: Command) -> tuple[float, float]:
    """Electrical work (J) and balance error / work after 3 s with the arm swinging."""
    plant = MujocoPlant(with_overrides(SC, plant={"friction": friction}), DT, START, 0.2)
    run(plant, command, 3.0, arm=swing)
    e = plant.energy
    return e.electrical_work, e.balance_error / e.electrical_work


def main() -> None:
    steps = round(DURATION / DT)
    print(f"physics: bench_plant's 30 s drive at dt = {DT * 1e3:g} ms ({steps} steps), median of {REPEATS}")
    for substep in (SUBSTEP, 1e-3):
        wall = physics_speed(substep)
        print(f"  MuJoCo step {substep * 1e3:5.2f} ms ({round(DT / substep)} per dt): {wall:6.2f} s wall, "
              f"{steps / wall:7.0f} plant steps/s, {DURATION / wall:5.1f}x real time")
    for substep in (SUBSTEP, 1e-3):
        print(f"  bare mj_step at {substep * 1e3:5.2f} ms: {bare_mujoco_speed(substep):7.0f} calls/s")
    first, rgb, grey = render_times()
    print(f"render 1280x960 (offscreen EGL, shadows off, 4x MSAA): first {first * 1e3:.0f} ms (GL context), "
          f"median RGB {rgb * 1e3:.1f} ms, grey {grey * 1e3:.1f} ms (of {RENDERS})")

    print("agreement with the built-in plant, same commands (MuJoCo − built-in):")
    cases = (("straight, ramp 0->6 rad/s over 1 s, 3 s", lambda t: (6.0 * min(t, 1.0),) * 2, START),
             ("straight, step to 4 rad/s, 3 s", lambda t: (4.0, 4.0), START),
             ("straight, step to 8 rad/s, 3 s", lambda t: (8.0, 8.0), START),
             ("turn in place (-3, 3) rad/s, 3 s", lambda t: (-3.0, 3.0), (-5.0, 0.2, 3.0)),
             ("bench_plant's 30 s drive", lambda t: tuple(drive_commands(t)), (0.0, 0.0, 0.0)))
    for label, command, pose0 in cases:
        duration = DURATION if "30 s" in label else 3.0
        dp, dphi = agreement(command, duration, pose0)
        print(f"  {label:42s} position {dp * 1e3:8.3f} mm, heading {dphi * 1e3:8.4f} mrad")

    print("slip: distance / (r x wheel angle) after 1.5 s (1 = no slip)")
    for friction in (1.0, 0.05):
        gentle = slip(lambda t: (6.0 * min(t, 1.0),) * 2, friction)
        hard = slip(lambda t: (15.0, 15.0), friction)
        print(f"  friction {friction:4.2f}: ramp 0->6 rad/s over 1 s {gentle:.6f}, step to 15 rad/s {hard:.4f}")

    print("convergence in the MuJoCo step (4 s manoeuvre with the arm swinging, against 1/16 ms):")
    for h, dp, dphi, dth in convergence():
        print(f"  {h * 1e3:6.3f} ms: position {dp * 1e3:7.4f} mm, heading {dphi * 1e3:7.4f} mrad, θ3 {dth * 1e3:7.4f} mrad")

    print("energy balance error / electrical work, 3 s, arm swinging:")
    for friction, command, label in ((1.0, lambda t: (6.0 * min(t, 1.0), 5.0 * min(t, 1.0)), "gentle arc"),
                                     (0.05, lambda t: (15.0, 15.0), "slipping launch")):
        work, rel = energy_balance(friction, command)
        print(f"  friction {friction:4.2f}, {label:16s}: work {work:6.2f} J, balance {rel * 100:6.2f} %")


if __name__ == "__main__":
    main()
