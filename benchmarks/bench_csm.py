"""Figures of ncsm.csm (docs/csm.md): terminal-prediction accuracy, noise scaling, and timing against scipy.

Run: .venv/bin/python benchmarks/bench_csm.py   (prints tables; about a minute on two cores)

Data: the default scenario's two true pinhole cameras, the arm's three cues
over its joint range, weights toward the terminal θ3 = asin((0.42 − 0.30)/0.5)
(Gaussian, width 10°), camera-space coordinates relative to the principal point.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.optimize import least_squares

from ncsm.csm import Flatten, estimate, initial_from_camera, jacobian_C, project, weights_by_proximity
from ncsm.kinematics import arm_points, tip_point
from ncsm.scenario import Scenario
from ncsm.sensors.camera import CameraModel, to_camera_frame
from ncsm.sensors.camera import project as pinhole

SC = Scenario()
ARM = SC.arm
LIMITS = np.radians(ARM.limits_deg)
THETA_T = math.asin((0.42 - ARM.pivot[2]) / ARM.length)
TIP = tip_point(THETA_T, ARM.pivot, ARM.length)
B = np.array([3.5, 0.3, 0.42])
CAMS = [CameraModel.from_config(c) for c in SC.cameras]
WIDTH = math.radians(10.0)


def image(cam: CameraModel, P: np.ndarray) -> np.ndarray:
    return pinhole(cam, P)[0] - cam.principal_px


def samples(cam: CameraModel, theta: np.ndarray, rng: np.random.Generator | None = None, sigma: float = 0.0):
    P = arm_points(theta, ARM.pivot, ARM.cues).reshape(-1, 3)
    x = image(cam, P) + (0.0 if rng is None else rng.normal(0.0, sigma, (len(P), 2)))
    return P, x, weights_by_proximity(np.repeat(theta, len(ARM.cues)), THETA_T, WIDTH)


def nominal(cam: CameraModel) -> np.ndarray:
    return initial_from_camera(cam.R_KC, cam.p_KO, cam.focal_px, 1.2)


def accuracy() -> None:
    print("Terminal-prediction error |h*(tip, C) − pinhole(tip)| (px), noise-free, 36 poses × 3 cues")
    print(f"{'camera':8} {'no flattening':>14} {'flattened':>10} {'f0 −10 %':>9} {'f0 +10 %':>9} {'pp +5 px':>9}"
          f" {'B @3.8 m':>9} {'passes':>6}")
    for cam, cfg in zip(CAMS, SC.cameras, strict=True):
        P, x, w = samples(cam, np.linspace(*LIMITS, 36))
        truth = image(cam, TIP)

        def err(f0: float, ref: np.ndarray = TIP, shift: float = 0.0, x=x, P=P, w=w, cam=cam) -> tuple[float, int]:
            d = np.array([shift, shift])  # principal point assumed (shift, shift) px off
            fit = estimate(P, x - d, w, initial=nominal(cam), flatten=Flatten(f0, ref))
            return float(np.linalg.norm(project(fit.C, ref) + d - image(cam, ref))), fit.passes

        plain = np.linalg.norm(project(estimate(P, x, w, initial=nominal(cam)).C, TIP) - truth)
        f = cam.focal_px
        flat, passes = err(f)
        print(f"{cfg.name:8} {plain:14.3g} {flat:10.2g} {err(0.9 * f)[0]:9.3g} {err(1.1 * f)[0]:9.3g}"
              f" {err(f, shift=5.0)[0]:9.3g} {err(f, ref=B)[0]:9.2g} {passes:6d}")
    print(f"  (B is at camera depth {to_camera_frame(CAMS[0], B)[2]:.2f} m; the samples at "
          f"{to_camera_frame(CAMS[0], samples(CAMS[0], LIMITS)[0])[:, 2].min():.2f}–"
          f"{to_camera_frame(CAMS[0], samples(CAMS[0], LIMITS)[0])[:, 2].max():.2f} m)")
    print()
    print("Effect of a 10 % f0 error vs the half-extent of a mid-plane sample cloud about the tip (camera left, px)")
    cam = CAMS[0]
    uv = np.random.default_rng(0).uniform(-1.0, 1.0, (60, 2))
    print(f"{'half-extent':>11} {'no flattening':>14} {'f0 ±10 % (max)':>15}")
    for h in (0.16, 0.08, 0.04, 0.02):
        P = TIP + h * np.column_stack([uv[:, 0], np.zeros(60), uv[:, 1]])
        x = image(cam, P)
        pred = [project(estimate(P, x, initial=nominal(cam), flatten=Flatten(k * cam.focal_px, TIP)).C, TIP)
                for k in (1.0, 0.9, 1.1)]
        plain = np.linalg.norm(project(estimate(P, x, initial=nominal(cam)).C, TIP) - image(cam, TIP))
        change = max(np.linalg.norm(pred[1] - pred[0]), np.linalg.norm(pred[2] - pred[0]))
        print(f"{h:9.2f} m {plain:14.3g} {change:15.3g}")
    print()


def noise() -> None:
    cam = CAMS[0]
    rng = np.random.default_rng(42)
    truth = image(cam, TIP)
    sizes = [30, 60, 120, 240, 480, 960]
    print("σ = 0.1 px: RMS terminal-prediction error (flattened, f0 exact) over 100 seeded trials, camera left")
    rms = []
    for n in sizes:
        sq = []
        for _ in range(100):
            P, x, w = samples(cam, rng.uniform(*LIMITS, n // 3), rng, 0.1)
            fit = estimate(P, x, w, initial=nominal(cam), flatten=Flatten(cam.focal_px, TIP))
            sq.append(np.sum((project(fit.C, TIP) - truth) ** 2))
        rms.append(math.sqrt(np.mean(sq)))
        print(f"  N = {n:4d}: {rms[-1]:.4f} px")
    print(f"  log-log slope {np.polyfit(np.log(sizes), np.log(rms), 1)[0]:.3f} (1/√N: −0.5)")
    print()


def median_time(fn, repeat: int = 200) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def timing() -> None:
    cam = CAMS[0]
    rng = np.random.default_rng(1)
    print("Median time of one call (σ = 0.1 px data, scalar weights, start/branch from the nominal camera)")
    print(f"{'N':>5} {'estimate':>10} {'scipy lm':>10} {'ratio':>6} {'scipy trf':>10} {'ratio':>6}"
          f" {'flattened':>10} {'passes':>6}")
    for n in (50, 200, 1000):
        theta = rng.uniform(*LIMITS, math.ceil(n / 3))
        P, x, w = samples(cam, theta, rng, 0.1)
        P, x, w = P[:n], x[:n], w[:n]
        sw = np.sqrt(w)[:, None]
        C0 = nominal(cam)

        def fun(C, P=P, x=x, sw=sw):
            return ((project(C, P) - x) * sw).ravel()

        def jac(C, P=P, sw=sw):
            return (jacobian_C(C, P) * sw[:, :, None]).reshape(-1, 6)

        ours = estimate(P, x, w, initial=C0)
        ref = least_squares(fun, C0, jac=jac, method="lm")
        assert abs(ours.cost - 2 * ref.cost) <= 1e-8 * ours.cost, "not the same optimum"
        t_ours = median_time(lambda P=P, x=x, w=w, C0=C0: estimate(P, x, w, initial=C0))
        t_lm = median_time(lambda C0=C0, fun=fun, jac=jac: least_squares(fun, C0, jac=jac, method="lm"))
        t_trf = median_time(lambda C0=C0, fun=fun, jac=jac: least_squares(fun, C0, jac=jac, method="trf"), 50)
        flat = Flatten(cam.focal_px, TIP)
        t_flat = median_time(lambda P=P, x=x, w=w, C0=C0, flat=flat: estimate(P, x, w, initial=C0, flatten=flat), 100)
        passes = estimate(P, x, w, initial=C0, flatten=flat).passes
        print(f"{n:5d} {t_ours * 1e3:8.3f}ms {t_lm * 1e3:8.3f}ms {t_lm / t_ours:6.1f} {t_trf * 1e3:8.3f}ms"
              f" {t_trf / t_ours:6.1f} {t_flat * 1e3:8.3f}ms {passes:6d}")
    print("  estimate includes the branch choice, covariance and condition number; scipy gets the same start and"
          " analytic Jacobian.")


if __name__ == "__main__":
    accuracy()
    noise()
    timing()
