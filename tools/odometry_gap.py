"""How far dead reckoning from the encoders ends from the true pose, over sweep trials (docs/faults.md).

Run: `.venv/bin/python tools/odometry_gap.py [--sweep scenarios/sweep_default.toml] [--trials 100]
[--set TABLE.KEY=VALUE ...]` (base seed 0; trial k as `ncsm sweep` draws it). Each trial is simulated and
its samples' wheel-encoder readings are integrated along the exact arcs with the true wheel radius and
track; the gap to the plant's final pose (position cm, heading deg) is what wheel slip did to odometry.
"""

from __future__ import annotations

import argparse

import numpy as np

from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.kinematics import advance_pose
from ncsm.sim import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default="scenarios/sweep_default.toml")
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--set", dest="sets", action="append", default=[])
    args = ap.parse_args()
    spec = load_spec(args.sweep, args.trials, 0, args.sets)
    position, heading = [], []
    for _, sc in trial_scenarios(spec, range(args.trials)):
        res = simulate(sc)
        pose, previous = np.array(sc.start_pose, dtype=float), np.zeros(2)
        for sample in res.samples:
            pose = advance_pose(pose, sample.encoders.wheel_angles - previous, sc.platform.wheel_radius, sc.platform.track)
            previous = sample.encoders.wheel_angles
        position.append(100.0 * np.hypot(*(pose[:2] - res.final.pose[:2])))
        heading.append(abs(np.degrees(pose[2] - res.final.pose[2])))
    for name, unit, v in (("position", "cm", np.array(position)), ("heading", "deg", np.array(heading))):
        print(f"{name} gap ({unit}) over {args.trials} trials: median {np.median(v):.2f}, "
              f"95th pct {np.percentile(v, 95):.2f}, max {v.max():.2f}")


if __name__ == "__main__":
    main()
