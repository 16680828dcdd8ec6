"""The marker design rule (docs/vision.md §7): how often, and how precisely, a small marker is found.

Run: ``.venv/bin/python benchmarks/bench_marker_rule.py [--radii-px 3,4,5,6] [--scenes 12]``

For each image radius r (px, of the marker's outer radius) and each of ``--scenes``
realistic scenes (seeds 0 …), the default left camera sees a marker of radius
r · depth / f on the wall at 4 placements (2.5 and 3.5 m ahead, 0.4 m either
side, 0.42 m high), drawn on the scene's background with the default blur and
pixel noise, and detects it tracked (prediction 2 px off). Printed per radius:
found / frames, and the 50th / 95th percentile and largest error (px) of the
found ones against B's exact projection.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from ncsm.scenario import Scenario
from ncsm.sensors.camera import CameraModel, project
from ncsm.vision import Exposure, SceneRenderer, build_scene, detect, render_frame

NORMAL = np.array([-1.0, 0.0, 0.0])  # the wall faces the cart (−x in K)


def errors(cam: CameraModel, radius_px: float, scenes: int) -> np.ndarray:
    """Error (px, NaN where missed) of every frame: ``scenes`` × 4 placements."""
    v = Scenario().vision
    out = []
    for seed in range(scenes):
        view = SceneRenderer(cam, build_scene(0.42, seed))
        for k, (ahead, side) in enumerate(itertools.product((2.5, 3.5), (-0.4, 0.4))):
            B_K = np.array([ahead, side, 0.42])
            radius = radius_px * np.linalg.norm(B_K - cam.p_KO) / cam.focal_px
            image = render_frame(cam, np.zeros((0, 3)), v.cue_radius, B_K, NORMAL, radius, v.blur_px, v.pixel_noise,
                                 np.random.default_rng(k), Exposure(), background=view.background(B_K, NORMAL))
            d = detect(image, 0, None, project(cam, B_K)[0] + 2.0)
            out.append(np.linalg.norm(d.target_uv - project(cam, B_K)[0]))
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--radii-px", default="3,4,5,6")
    ap.add_argument("--scenes", type=int, default=12)
    args = ap.parse_args()
    cam = CameraModel.from_config(Scenario().cameras[0])
    print("| marker image radius | found | 50th / 95th pct / max error |")
    print("|---|---|---|")
    for r in (float(x) for x in args.radii_px.split(",")):
        e = errors(cam, r, args.scenes)
        found = e[np.isfinite(e)]
        print(f"| {r:g} px | {len(found)} / {len(e)} | {np.median(found):.3f} / {np.percentile(found, 95):.3f} / "
              f"{found.max():.3f} px |", flush=True)


if __name__ == "__main__":
    main()
