"""The marker's perspective bias (docs/vision.md §7): where the two cameras' marker centroids triangulate.

Run: ``.venv/bin/python benchmarks/bench_marker_bias.py [--radii-mm 12,22,26] [--depths 0.9,1.1,1.3]``

The image of a disc is an ellipse whose centroid is not the projection of the
disc's centre (the nearer half of the disc images larger). For a marker of
outer radius R on a wall facing the cart (normal −x in K, or turned 17° about
z), at B = (x, 0, 0.42) m in K, each default camera's marker centroid is
computed exactly from the projected outline (a 20 000-gon) and weighted as the
detector weighs the marker: the dark annulus by its contrast (85 grey levels)
and the bright dot, half the radius, by its own (115). The two centroids' rays
are triangulated (midpoint of closest approach; the true cameras, no noise);
printed: each camera's centroid − B's projection (px) and the triangulated
point − B along the wall normal n and in all (mm). No rendering: geometry only.
"""

from __future__ import annotations

import argparse

import numpy as np

from ncsm.scenario import Scenario
from ncsm.sensors.camera import CameraModel, project, undistort_normalized

RING, DOT = 85.0, 115.0  # |contrast| of the annulus and the dot against the wall (Exposure: 25, 225 on 110)


def disc_centroid(cam: CameraModel, centre: np.ndarray, normal: np.ndarray, radius: float) -> np.ndarray:
    """Area centroid (px) of the image of a planar disc: its projected outline as a 20 000-gon."""
    t1 = np.cross(normal, [0.0, 0.0, 1.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(normal, t1)
    a = np.linspace(0.0, 2.0 * np.pi, 20000, endpoint=False)
    x, y = project(cam, centre + radius * (np.cos(a)[:, None] * t1 + np.sin(a)[:, None] * t2))[0].T
    x2, y2 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y2 - x2 * y
    return np.array([((x + x2) * cross).sum(), ((y + y2) * cross).sum()]) / (3.0 * cross.sum())


def marker_centroid(cam: CameraModel, B: np.ndarray, normal: np.ndarray, radius: float) -> np.ndarray:
    """The |contrast|-weighted centroid (px) of annulus (R/2 … R) and dot (0 … R/2), area-weighted to first order."""
    outer, inner = disc_centroid(cam, B, normal, radius), disc_centroid(cam, B, normal, 0.5 * radius)
    annulus = (outer - 0.25 * inner) / 0.75  # areas 1 and ¼ (their images' areas differ at second order only)
    return (RING * 0.75 * annulus + DOT * 0.25 * inner) / (RING * 0.75 + DOT * 0.25)


def triangulate(cams: list[CameraModel], uvs: list[np.ndarray]) -> np.ndarray:
    """The midpoint (K, m) of the closest approach of the two cameras' rays through ``uvs``."""
    rays = []
    for cam, uv in zip(cams, uvs, strict=True):
        m = undistort_normalized(cam, uv)
        d = cam.R_KC @ np.array([m[0], m[1], 1.0])
        rays.append((cam.p_KO, d / np.linalg.norm(d)))
    (p1, d1), (p2, d2) = rays
    A = np.array([[d1 @ d1, -d1 @ d2], [d1 @ d2, -d2 @ d2]])
    s, t = np.linalg.solve(A, np.array([(p2 - p1) @ d1, (p2 - p1) @ d2]))
    return 0.5 * (p1 + s * d1 + p2 + t * d2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--radii-mm", default="12,22,26")
    ap.add_argument("--depths", default="0.9,1.1,1.3", help="B's x in K (m)")
    args = ap.parse_args()
    cams = [CameraModel.from_config(c) for c in Scenario().cameras]
    print("| R mm | B x m | wall turned | centroid − projection px (cam 0; cam 1) | error along n mm | error mm |")
    print("|---|---|---|---|---|---|")
    for r_mm in (float(r) for r in args.radii_mm.split(",")):
        for x in (float(d) for d in args.depths.split(",")):
            for turn in (0.0, 0.3):
                n = np.array([-np.cos(turn), np.sin(turn), 0.0])
                B = np.array([x, 0.0, 0.42])
                uvs = [marker_centroid(cam, B, n, 1e-3 * r_mm) for cam in cams]
                offsets = "; ".join(f"{u - project(cam, B)[0][0]:+.3f}, {v - project(cam, B)[0][1]:+.3f}"
                                    for cam, (u, v) in zip(cams, uvs, strict=True))
                e = triangulate(cams, uvs) - B
                print(f"| {r_mm:g} | {x:g} | {np.degrees(turn):.0f}° | {offsets} | {1e3 * e @ n:+.3f} | "
                      f"{1e3 * np.linalg.norm(e):.3f} |")


if __name__ == "__main__":
    main()
