"""Figures of ncsm.csm (docs/csm.md): terminal-prediction accuracy, noise scaling, and timing against scipy.

Run: .venv/bin/python benchmarks/bench_csm.py [--repeats 200] [--samples 100]   (prints tables; about a
minute on two cores)

Data: the default scenario's two true pinhole cameras, the arm's three cues
over its joint range, weights toward the terminal θ3 = asin((0.42 − 0.30)/0.5)
(Gaussian, width 10°), camera-space coordinates relative to the principal point.

The controller's re-fit (``refit``): ``CameraSpaceEstimator.fit`` of the nominal model of the default
scenario (its seed-0 ``[model]`` errors) after ``--samples`` frames with the arm at random angles over
its range (both cameras, every cue seen, σ = 0.1 px), weighted and flattened as in the maneuver; against
scipy ``least_squares(method="lm")`` with the analytic Jacobian on the same camera's last flattening pass
(same points, weights and flattening factors), from the same start, reaching the same C.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from functools import partial

import numpy as np
from scipy.optimize import least_squares

from ncsm.belief import make_belief
from ncsm.control.camera_models import WEIGHT_FLOOR, CameraSpaceEstimator
from ncsm.csm import (
    Flatten,
    Moments,
    estimate,
    estimate_moments,
    initial_from_camera,
    jacobian_C,
    project,
    weights_by_proximity,
)
from ncsm.kinematics import arm_points, tip_point
from ncsm.scenario import Scenario
from ncsm.sensors.camera import CameraModel, to_camera_frame
from ncsm.sensors.camera import project as pinhole
from ncsm.sensors.vision import Encoders, VisualSample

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


def median_time(fn: Callable[[], object], repeat: int) -> float:
    """Median wall time (s) of ``fn()`` over ``repeat`` calls, after one untimed call."""
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def timing(repeats: int) -> None:
    cam = CAMS[0]
    rng = np.random.default_rng(1)
    print("Median time of one call (σ = 0.1 px data, scalar weights, start/branch from the nominal camera)")
    print(f"{'N':>5} {'estimate':>10} {'scipy lm':>10} {'ratio':>6} {'scipy trf':>10} {'ratio':>6}"
          f" {'flattened':>10} {'passes':>6}")
    for n in (50, 200, 1000):
        theta = rng.uniform(*LIMITS, math.ceil(n / 3))
        P, x, w = samples(cam, theta, rng, 0.1)
        P, x, w = P[:n], x[:n], w[:n]
        C0 = nominal(cam)
        fun, jac = scipy_problem(P, x, w)
        ours = estimate(P, x, w, initial=C0)
        ref = least_squares(fun, C0, jac=jac, method="lm")
        assert abs(ours.cost - 2 * ref.cost) <= 1e-8 * ours.cost, "not the same optimum"
        t_ours = median_time(lambda P=P, x=x, w=w, C0=C0: estimate(P, x, w, initial=C0), repeats)
        t_lm = median_time(lambda C0=C0, fun=fun, jac=jac: least_squares(fun, C0, jac=jac, method="lm"), repeats)
        t_trf = median_time(lambda C0=C0, fun=fun, jac=jac: least_squares(fun, C0, jac=jac, method="trf"),
                            max(repeats // 4, 1))
        flat = Flatten(cam.focal_px, TIP)
        t_flat = median_time(lambda P=P, x=x, w=w, C0=C0, flat=flat: estimate(P, x, w, initial=C0, flatten=flat),
                             max(repeats // 2, 1))
        passes = estimate(P, x, w, initial=C0, flatten=flat).passes
        print(f"{n:5d} {t_ours * 1e3:8.3f}ms {t_lm * 1e3:8.3f}ms {t_lm / t_ours:6.1f} {t_trf * 1e3:8.3f}ms"
              f" {t_trf / t_ours:6.1f} {t_flat * 1e3:8.3f}ms {passes:6d}")
    print("  estimate includes the branch choice, covariance and condition number; scipy gets the same start and"
          " analytic Jacobian.")
    print()


def scipy_problem(P: np.ndarray, x: np.ndarray, w: np.ndarray):
    """Residuals √w_i (h*(P_i, C) − x_i) (2N,) and their Jacobian (2N, 6) of C, for scipy's least_squares."""
    sw = np.sqrt(w)[:, None]

    def fun(C: np.ndarray) -> np.ndarray:
        return ((project(C, P) - x) * sw).ravel()

    def jac(C: np.ndarray) -> np.ndarray:
        return (jacobian_C(C, P) * sw[:, :, None]).reshape(-1, 6)

    return fun, jac


# ---------------------------------------------------------------- the controller's re-fit

BELIEF = make_belief(SC, np.random.default_rng(0))


def frames(n: int, rng: np.random.Generator, sigma: float = 0.1) -> list[VisualSample]:
    """n frames of the arm at random angles over its range: the true cameras' images (px) of the true cues plus
    Gaussian noise of ``sigma`` px; B not seen."""
    out = []
    for k, th in enumerate(rng.uniform(*LIMITS, n)):
        P = arm_points(th, ARM.pivot, ARM.cues)
        uv = np.stack([pinhole(cam, P)[0] for cam in CAMS]) + rng.normal(0.0, sigma, (len(CAMS), len(P), 2))
        t = k / SC.vision.rate_hz
        out.append(VisualSample(t_taken=t, t_delivered=t, cues_uv=uv, target_uv=np.full((len(CAMS), 2), np.nan),
                                encoders=Encoders(t=t, wheel_angles=np.zeros(2), theta3=float(th)), sees_target=False))
    return out


def estimator(data: list[VisualSample]) -> CameraSpaceEstimator:
    """A fresh estimator of the default belief holding ``data``."""
    est = CameraSpaceEstimator(BELIEF)
    for sample in data:
        est.add(sample)
    return est


def timed(fn: Callable[[], object]) -> float:
    """Wall time (s) of one call of ``fn``."""
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def refit(n: int, repeats: int) -> None:
    """The controller's re-fit after n frames (both cameras): warm (the previous fit at n − 1 frames) and cold (the
    first fit), per camera against scipy lm on that camera's last flattening pass, from the same start. Ours and
    scipy's calls alternate, so both medians see the same load on the machine."""
    data = frames(n, np.random.default_rng(7))
    theta = np.array([s.encoders.theta3 for s in data])
    est_prev = estimator(data[:-1])
    est_prev.fit(THETA_T)
    est = estimator(data)
    est.fit(THETA_T)
    ref = BELIEF.arm.tip(THETA_T)
    cues = len(BELIEF.arm.cues_L)
    P = BELIEF.arm.cues(theta).reshape(-1, 3)  # the nominal cue positions the estimator uses
    w = np.repeat(np.maximum(weights_by_proximity(theta, THETA_T, est.width), WEIGHT_FLOOR), cues)
    lm, public = {}, []
    for j, cam in enumerate(BELIEF.cameras):
        x = np.array([s.cues_uv[j] for s in data]).reshape(-1, 2) - cam.principal_px
        flat = Flatten(est.focal_px[j], ref)
        fit = estimate(P, x, w, initial=est.C[j], flatten=flat)  # the same optimum, with its flattening factors
        assert np.max(np.abs(fit.C - est.C[j])) <= 1e-7 * np.max(np.abs(fit.C)), "estimate and the estimator differ"
        fun, jac = scipy_problem(P, x * fit.flattening.factors[:, None], w)
        nominal_C = initial_from_camera(cam.R_KC, cam.p_KO, cam.focal_px, float(to_camera_frame(cam, ref)[2]))
        for start, C0 in (("warm", est_prev.C[j]), ("cold", nominal_C)):
            lm[j, start] = (lambda fun=fun, C0=C0, jac=jac: least_squares(fun, C0, jac=jac, method="lm"))
        mo = Moments.of(P, x, w, origin=BELIEF.arm.pivot)
        public.append((median_time(lambda mo=mo, C0=nominal_C, flat=flat: estimate_moments(mo, initial=C0, flatten=flat),
                                   repeats),
                       median_time(lambda x=x, C0=nominal_C, flat=flat: estimate(P, x, w, initial=C0, flatten=flat),
                                   repeats)))
    times: dict[object, list[float]] = {key: [] for key in ("warm", "cold", *lm)}
    for _ in range(repeats):
        e = estimator(data[:-1])
        e.fit(THETA_T)
        e.add(data[-1])
        times["warm"].append(timed(partial(e.fit, THETA_T)))
        times["cold"].append(timed(partial(estimator(data).fit, THETA_T)))
        for key, solve in lm.items():
            times[key].append(timed(solve))
    assert np.max(np.abs(e.C - est.C)) <= 1e-7 * np.max(np.abs(est.C)), "the warm and the cold fit differ"
    med = {key: float(np.median(t)) for key, t in times.items()}
    print(f"One re-fit of CameraSpaceEstimator at N = {n} samples ({n * cues} cue images per camera, σ = 0.1 px), "
          f"weighted toward θ3 = {math.degrees(THETA_T):.1f}° (floor {WEIGHT_FLOOR:g}), flattened at the nominal tip "
          f"there; median of {repeats}:")
    print(f"  CameraSpaceEstimator.fit, both cameras: warm (the previous fit at N − 1) {med['warm'] * 1e6:.1f} µs, "
          f"cold (the first fit) {med['cold'] * 1e6:.1f} µs")
    print("  per camera (ours: that fit / 2) against scipy lm on the camera's last flattening pass, from the same start:")
    print(f"  {'camera':8} {'start':5} {'ours':>10} {'scipy lm':>10} {'ratio':>6} {'scipy nfev':>10} {'max|ΔC_k|/|C_k|':>16}")
    for (j, start), solve in lm.items():
        sol = solve()
        C_lm = sol.x * np.array([np.sign(sol.x[0])] * 4 + [1.0, 1.0])  # −C1…−C4 is the same model
        rel = np.max(np.abs(C_lm - est.C[j]) / np.abs(est.C[j]))
        ours = med[start] / len(BELIEF.cameras)
        print(f"  {BELIEF.camera_names[j]:8} {start:5} {ours * 1e6:7.1f} µs {med[j, start] * 1e6:7.0f} µs"
              f" {med[j, start] / ours:5.1f}× {sol.nfev:10d} {rel:16.1e}")
    print("  scipy re-solves only the last pass (its flattening factors given); ours also finds them, chooses the branch"
          " and checks the condition.")
    print("  the public API on one camera, cold: estimate_moments (from the samples' moments) "
          + ", ".join(f"{t * 1e6:.0f} µs" for t, _ in public) + f"; estimate (from the {n * cues} points) "
          + ", ".join(f"{t * 1e6:.0f} µs" for _, t in public))
    print("  goal: one re-fit ≤ 100 µs and ≥ 10× scipy lm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200, help="timed calls per figure (median; default 200)")
    parser.add_argument("--samples", type=int, default=100, help="frames held at the timed re-fit (default 100)")
    args = parser.parse_args()
    accuracy()
    noise()
    timing(args.repeats)
    refit(args.samples, args.repeats)


if __name__ == "__main__":
    main()
