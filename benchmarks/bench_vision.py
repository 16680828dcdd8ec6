"""Figures of ncsm.vision (docs/vision.md): render and detect time per frame, detector error, centroid noise.

Run: .venv/bin/python benchmarks/bench_vision.py   (prints tables; about a minute on two cores)

Scenes: the default scenario's two true 1280×960 cameras; the three cues at
random joint angles over the arm's range; the target on the default wall seen
from random default-sweep starts (distance 2–5 m, bearing ±30°, heading ±15°,
height 0.25–0.60 m); default [vision] (cue radius 8 mm, marker 22 mm, blur
0.8 px, pixel noise 2 grey levels). Errors are against the exact projection of
each centre; cues are gated by predictions 1 px off (as a tracker gives), the
target by a prediction 3 px off.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ncsm.geometry import rot_z, world_to_cart
from ncsm.kinematics import arm_points
from ncsm.scenario import Scenario, Start
from ncsm.sensors.camera import CameraModel, project
from ncsm.vision import (
    RenderedImager,
    correct_sphere_offsets,
    detect,
    render_frame,
    render_optical,
    sphere_half_angle_from_size,
)

SC = Scenario()
V = SC.vision
CAMS = [CameraModel.from_config(c) for c in SC.cameras]
N_SCENES = 150


def random_scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cue centres (3, 3), B and the wall normal in K for a random joint angle and default-sweep start."""
    theta3 = rng.uniform(*np.radians(SC.arm.limits_deg))
    cues_K = arm_points(theta3, SC.arm.pivot, SC.arm.cues)
    height = rng.uniform(0.25, 0.60)
    bearing, distance, heading = rng.uniform(-30.0, 30.0), rng.uniform(2.0, 5.0), rng.uniform(-15.0, 15.0)
    sc = replace(SC, start=Start(distance=distance, bearing_deg=bearing, heading_deg=heading),
                 target=replace(SC.target, height=height))
    pose = sc.start_pose
    normal_K = rot_z(-pose[2]) @ np.array(sc.target.normal, dtype=float)
    return cues_K, world_to_cart(pose, sc.target.B), normal_K


def timing(n: int = 60) -> None:
    rng = np.random.default_rng(1)
    scenes = [random_scene(rng) for _ in range(n)]
    cam = CAMS[0]
    t_render, t_optical, t_gated, t_geom = [], [], [], []
    for cues_K, B_K, normal_K in scenes:
        t0 = time.perf_counter()
        render_optical(cam, cues_K, V.cue_radius, B_K, normal_K, V.target_radius, V.blur_px)
        t_optical.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        image = render_frame(cam, cues_K, V.cue_radius, B_K, normal_K, V.target_radius, V.blur_px, V.pixel_noise, rng)
        t1 = time.perf_counter()
        uv, _ = project(cam, cues_K)
        tuv, _ = project(cam, B_K)
        detect(image, 3, uv + 1.0, tuv + 3.0)
        t2 = time.perf_counter()
        detect(image, 3)
        t3 = time.perf_counter()
        t_render.append(t1 - t0)
        t_gated.append(t2 - t1)
        t_geom.append(t3 - t2)
    imager = RenderedImager(SC.cameras, V, np.random.default_rng(2))
    t_measure = []
    for cues_K, B_K, normal_K in scenes:
        t0 = time.perf_counter()
        imager.measure(cues_K, B_K, normal_K)
        t_measure.append(time.perf_counter() - t0)
    ms = lambda t: f"{1e3 * np.median(t):.1f}"  # noqa: E731
    print("time per 1280×960 frame, median (ms)")
    print(f"  render_frame (3 cues + marker, blur, noise)  {ms(t_render)}")
    print(f"    of which drawing + blur (render_optical)   {ms(t_optical)}")
    print(f"  detect, gated by predictions                 {ms(t_gated)}")
    print(f"  detect, no predictions (chain association)   {ms(t_geom)}")
    print(f"  RenderedImager.measure, 2 cameras            {ms(t_measure)}")


def accuracy() -> None:
    rng = np.random.default_rng(3)
    rows: dict[str, list] = {"cue": [], "cue_corrected": [], "target": []}
    missing = {"cue": 0, "target": 0}
    for k in range(N_SCENES):
        cues_K, B_K, normal_K = random_scene(rng)
        cam = CAMS[k % 2]
        uv, _ = project(cam, cues_K)
        tuv, _ = project(cam, B_K)
        for noise in (0.0, V.pixel_noise):
            image = render_frame(cam, cues_K, V.cue_radius, B_K, normal_K, V.target_radius, V.blur_px, noise, rng)
            d = detect(image, 3, uv + 1.0, tuv + 3.0)
            corrected = correct_sphere_offsets(cam, d.cues_uv, sphere_half_angle_from_size(cam, d.cues_uv, d.cues_radius_px))
            rows["cue"].append((noise, *np.linalg.norm(d.cues_uv - uv, axis=1)))
            rows["cue_corrected"].append((noise, *np.linalg.norm(corrected - uv, axis=1)))
            rows["target"].append((noise, np.linalg.norm(d.target_uv - tuv)))
            if noise == 0.0:
                missing["cue"] += int(np.isnan(d.cues_uv[:, 0]).sum())
                missing["target"] += int(np.isnan(d.target_uv[0]))
    print(f"\ndetector error against the projected centre (px), {N_SCENES} scenes, both cameras")
    print("  feature              pixel_noise   mean     max    (missing, noise-free)")
    for name, r in rows.items():
        a = np.array(r)
        for noise in (0.0, V.pixel_noise):
            e = a[a[:, 0] == noise, 1:].ravel()
            e = e[np.isfinite(e)]
            miss = missing["target" if name == "target" else "cue"]
            print(f"  {name:20s} {noise:6.1f}   {e.mean():8.4f} {e.max():8.4f}    {miss if noise == 0.0 else ''}")


def noise(n_seeds: int = 40) -> None:
    """Std of the centroid across noise seeds, same scene: the rendered-mode equivalent of noise_px."""
    rng = np.random.default_rng(4)
    print(f"\ncentroid std across {n_seeds} noise seeds (px per coordinate), pixel_noise = {V.pixel_noise}")
    for k in range(4):
        cues_K, B_K, normal_K = random_scene(rng)
        cam = CAMS[k % 2]
        uv, _ = project(cam, cues_K)
        tuv, _ = project(cam, B_K)
        found = [
            detect(
                render_frame(cam, cues_K, V.cue_radius, B_K, normal_K, V.target_radius, V.blur_px, V.pixel_noise, rng),
                3,
                uv + 1.0,
                tuv + 3.0,
            )
            for _ in range(n_seeds)
        ]
        cues = np.array([d.cues_uv for d in found])
        target = np.array([d.target_uv for d in found])
        depth = np.linalg.norm(B_K - cam.p_KO)
        print(
            f"  scene {k}: cues {np.nanstd(cues, axis=0).mean():.4f}   target {np.nanstd(target, axis=0).mean():.4f}"
            f"  (target {depth:.1f} m away)"
        )


if __name__ == "__main__":
    timing()
    accuracy()
    noise()
