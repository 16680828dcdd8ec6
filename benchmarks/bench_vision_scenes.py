"""Detection against each scene (docs/vision.md §7): miss rate and error vs distance, cost per frame.

Run: .venv/bin/python benchmarks/bench_vision_scenes.py [--trials 12] [--target-radius 0.012] [--mujoco]

For each scene ("uniform", "realistic") and each distance (m, B's ground point
to the cart), ``--trials`` random starts (bearing ±30°, heading ±15°, height
0.25–0.60 m, a random joint angle θ3 in [15°, 50°]: the raised arm of a first
frame), each with its own scene seed, both default cameras. Per frame:

- *search*: ``detect`` without predictions (the first frame: the cues by their
  chain, the target by its appearance alone);
- *tracked*: with predictions 1 px (cues) and 3 px (target) off the truth, as the
  tracker gives them.

Reported: the share of features missing, and the 95th-percentile error (px)
of those found against the exact projection (cues perspective-corrected by
their size). A target found more than 3 px from B is counted as *wrong*. With
``--mujoco`` the frames are MuJoCo's (``MujocoPlant.render_grey``, no rod) put
through the same sensor stage as the imager does (exposure, vignetting, noise).
Time: median render and detect ms per frame per scene and renderer.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from ncsm.geometry import rot_z, world_to_cart
from ncsm.kinematics import arm_points
from ncsm.scenario import Scenario, Start
from ncsm.sensors.camera import CameraModel, project
from ncsm.vision import (
    Exposure,
    SceneRenderer,
    build_scene,
    correct_sphere_offsets,
    detect,
    expose,
    render_frame,
    sphere_half_angle_from_size,
)
from ncsm.vision.scene import CUE_LEVEL

WRONG_PX = 3.0


def starts(rng: np.random.Generator, distance: float, n: int, target_radius: float) -> list[tuple[Scenario, float]]:
    out = []
    for _ in range(n):
        sc = Scenario()
        sc = replace(sc, start=Start(distance=distance, bearing_deg=rng.uniform(-30, 30), heading_deg=rng.uniform(-15, 15)),
                     target=replace(sc.target, height=rng.uniform(0.25, 0.60)),
                     vision=replace(sc.vision, target_radius=target_radius), run=replace(sc.run, seed=int(rng.integers(2**31))))
        out.append((sc, float(np.radians(rng.uniform(15.0, 50.0)))))
    return out


def frames(sc: Scenario, theta3: float, scene_name: str, mujoco: bool, rng: np.random.Generator):
    """(camera, image, cues_K, B_K, render ms) for both cameras of one start."""
    pose = sc.start_pose
    B_K = world_to_cart(pose, sc.target.B)
    n_K = rot_z(-pose[2]) @ np.array(sc.target.normal, dtype=float)
    cues_K = arm_points(theta3, sc.arm.pivot, sc.arm.cues)
    scene = build_scene(float(sc.target.B[2]), sc.run.seed) if scene_name == "realistic" else None
    v = sc.vision
    plant = None
    if mujoco:
        from ncsm.plant.mujoco_plant import MujocoPlant

        plant = MujocoPlant(replace(sc, vision=replace(v, scene=scene_name)), sc.run.dt, pose, theta3)
    out = []
    for k, c in enumerate(sc.cameras):
        cam = CameraModel.from_config(c)
        view = None if scene is None else SceneRenderer(cam, scene)
        t0 = time.perf_counter()
        if plant is not None:
            image = plant.render_grey(k, link=False)
            if view is not None:
                image = expose(image.astype(np.float32), v.pixel_noise, rng, view.response(0.0))
        else:
            exposure = Exposure() if scene is None else Exposure(cue=CUE_LEVEL, ring=scene.ring_level, dot=scene.dot_level)
            image = render_frame(cam, cues_K, v.cue_radius, B_K, n_K, v.target_radius, v.blur_px, v.pixel_noise, rng,
                                 exposure, background=None if view is None else view.background(B_K, n_K),
                                 response=None if view is None else view.response(0.0))
        out.append((cam, image, cues_K, B_K, 1e3 * (time.perf_counter() - t0)))
    if plant is not None:
        plant.close()
    return out


def measure(cam, image, cues_K, B_K, rng):
    """Errors (px, NaN if missing) of cues (3,) and target, searched and tracked; detect ms of each."""
    true_cues, true_B = project(cam, cues_K)[0], project(cam, B_K)[0]
    res = {}
    for mode in ("search", "tracked"):
        pred_c = true_cues + rng.normal(size=true_cues.shape) * (1.0 / np.sqrt(2)) if mode == "tracked" else None
        pred_t = true_B + rng.normal(size=2) * (3.0 / np.sqrt(2)) if mode == "tracked" else None
        t0 = time.perf_counter()
        d = detect(image, len(cues_K), pred_c, pred_t)
        ms = 1e3 * (time.perf_counter() - t0)
        cues = correct_sphere_offsets(cam, d.cues_uv, sphere_half_angle_from_size(cam, d.cues_uv, d.cues_radius_px))
        res[mode] = (np.linalg.norm(cues - true_cues, axis=1), float(np.linalg.norm(d.target_uv - true_B)), ms)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=12)
    ap.add_argument("--distances", default="2,3,4,5,5.5,6")
    ap.add_argument("--target-radius", type=float, default=Scenario().vision.target_radius)
    ap.add_argument("--scenes", default="uniform,realistic")
    ap.add_argument("--mujoco", action="store_true")
    args = ap.parse_args()
    renderer = "MuJoCo" if args.mujoco else "built-in"
    print(f"{renderer} renderer, marker radius {1e3 * args.target_radius:.0f} mm, {args.trials} starts × 2 cameras per row")
    print("| scene | distance m | marker px | target miss search / tracked | target wrong | target err95 px | "
          "cue miss search / tracked | cue err95 px |")
    print("|---|---|---|---|---|---|---|---|")
    times: dict[str, list[tuple[float, float, float]]] = {}
    for scene_name in args.scenes.split(","):
        rng = np.random.default_rng(7)
        for distance in (float(x) for x in args.distances.split(",")):
            t_miss: dict[str, list] = {"search": [], "tracked": []}
            c_miss: dict[str, list] = {"search": [], "tracked": []}
            t_err, c_err, wrong, radius = [], [], 0, []
            for sc, theta3 in starts(rng, distance, args.trials, args.target_radius):
                for cam, image, cues_K, B_K, ms in frames(sc, theta3, scene_name, args.mujoco, rng):
                    depth = np.linalg.norm(B_K - cam.p_KO)
                    radius.append(cam.focal_px * args.target_radius / depth)
                    res = measure(cam, image, cues_K, B_K, rng)
                    times.setdefault(scene_name, []).append((ms, res["search"][2], res["tracked"][2]))
                    for mode, (ce, te, _) in res.items():
                        found = np.isfinite(te)
                        t_miss[mode].append(not found)
                        c_miss[mode].extend(~np.isfinite(ce))
                        if found and te > WRONG_PX:
                            wrong += 1
                        elif found and mode == "tracked":
                            t_err.append(te)
                        if mode == "tracked":
                            c_err.extend(ce[np.isfinite(ce)])

            def p95(x: list) -> str:
                return f"{np.percentile(x, 95):.3f}" if x else "—"

            print(f"| {scene_name} | {distance:g} | {min(radius):.2f}–{max(radius):.2f} | "
                  f"{np.mean(t_miss['search']):.2f} / {np.mean(t_miss['tracked']):.2f} | {wrong} | {p95(t_err)} | "
                  f"{np.mean(c_miss['search']):.2f} / {np.mean(c_miss['tracked']):.2f} | {p95(c_err)} |", flush=True)
    print("\nmedian ms per frame: | scene | render | detect (search) | detect (tracked) |")
    for scene_name, rows in times.items():
        r = np.median(np.array(rows), axis=0)
        print(f"| {scene_name} | {r[0]:.1f} | {r[1]:.1f} | {r[2]:.1f} |")


if __name__ == "__main__":
    main()
