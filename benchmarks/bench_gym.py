"""Environment steps per second of wall time of ``ncsm/CameraSpaceReach-v0`` (docs/gym.md), median of 3.

Run: `.venv/bin/python benchmarks/bench_gym.py`. Prints, per case, the steps taken, the median wall time
and env steps per second (one step = one 10 ms control tick of the default scenario, so 100 steps/s is
real time), and the same maneuver through ``ncsm.sim.simulate`` for comparison. Not a test: timings
depend on the machine.
"""

from __future__ import annotations

import statistics
import time

import gymnasium
import numpy as np

import ncsm.gym
from ncsm.sim import simulate

REPEATS = 3


def _episode(env: gymnasium.Env, policy, seed: int) -> tuple[int, float]:
    """(steps, wall s) of one episode from reset(seed) to its end."""
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    steps, done = 0, False
    while not done:
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        steps += 1
        done = terminated or truncated
    return steps, time.perf_counter() - t0


def _report(name: str, runs: list[tuple[int, float]]) -> None:
    steps = runs[0][0]
    wall = statistics.median(w for _, w in runs)
    print(f"{name}: {steps} steps, median wall {wall:.2f} s (min {min(w for _, w in runs):.2f}), "
          f"{steps / wall:,.0f} env steps/s")


def main() -> None:
    env = gymnasium.make(ncsm.gym.ENV_ID)
    expert = ncsm.gym.CSMPolicy(env)
    _episode(env, expert, 0)  # warm-up: loads the compiled kernels, builds the plant's maps
    _report("CSMPolicy, default scenario, trial 0 (engaged)", [_episode(env, expert, 0) for _ in range(REPEATS)])
    scenario = env.unwrapped.scenario
    walls = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        simulate(scenario)
        walls.append(time.perf_counter() - t0)
    print(f"  the same run through ncsm.sim.simulate: median wall {statistics.median(walls):.2f} s")

    env.unwrapped.attach(None)
    rng = np.random.default_rng(0)
    random_env = gymnasium.make(ncsm.gym.ENV_ID, run={"duration_s": 20.0})
    _report("random actions in [-0.05, 0.05], 20 s time limit",
            [_episode(random_env, lambda obs: rng.uniform(-0.05, 0.05, 3).astype(np.float32), 0)
             for _ in range(REPEATS)])
    frames = gymnasium.make(ncsm.gym.ENV_ID, render_mode="rgb_array")
    frames.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(20):
        frames.render()
    print(f"render(): {(time.perf_counter() - t0) / 20 * 1e3:.0f} ms a frame (both cameras)")


if __name__ == "__main__":
    main()
