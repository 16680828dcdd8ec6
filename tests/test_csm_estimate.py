"""Estimation of C (paper §3): accuracy with flattening, noise, scipy agreement, identifiability, branches, losses."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares

from ncsm.csm import (
    LOSSES,
    Flatten,
    estimate,
    initial_from_camera,
    jacobian_C,
    optical_axis,
    project,
    scale,
    weights_by_proximity,
    weights_by_recency,
)
from ncsm.errors import EstimationError
from ncsm.geometry import look_at_rotation
from ncsm.kinematics import arm_points, tip_point
from ncsm.scenario import Scenario
from ncsm.sensors.camera import CameraModel, to_camera_frame
from ncsm.sensors.camera import project as pinhole

SC = Scenario()
ARM = SC.arm
LIMITS = np.radians(ARM.limits_deg)
THETA_T = math.asin((0.42 - ARM.pivot[2]) / ARM.length)  # terminal θ3 for the default target height
TIP = tip_point(THETA_T, ARM.pivot, ARM.length)
B = np.array([3.5, 0.3, 0.42])  # a target ~3 m in front of the cameras, off the mid-plane
CAMS = [CameraModel.from_config(c) for c in SC.cameras]
WIDTH = math.radians(10.0)


def image(cam, P):
    """True pinhole image in camera-space coordinates (px relative to the principal point)."""
    return pinhole(cam, P)[0] - cam.principal_px


def arm_samples(cam, theta, cues=ARM.cues, rng=None, sigma=0.0):
    """Cues over the arm's motion: P (N, 3), x (N, 2), θ3 per sample (N,)."""
    P = arm_points(theta, ARM.pivot, np.asarray(cues)).reshape(-1, 3)
    x = image(cam, P)
    if rng is not None:
        x = x + rng.normal(0.0, sigma, x.shape)
    return P, x, np.repeat(theta, len(cues))


def nominal(cam):
    return initial_from_camera(cam.R_KC, cam.p_KO, cam.focal_px, 1.2)


def default_fit(cam, **kw):
    P, x, th = arm_samples(cam, np.linspace(*LIMITS, 36))
    return estimate(P, x, weights_by_proximity(th, THETA_T, WIDTH), initial=nominal(cam), **kw)


# ---------------------------------------------------------------- accuracy of the terminal prediction


@pytest.mark.parametrize("cam", CAMS, ids=[c.name for c in SC.cameras])
def test_flattened_terminal_prediction_matches_the_pinhole(cam):
    truth = image(cam, TIP)
    plain = default_fit(cam)
    flat = default_fit(cam, flatten=Flatten(cam.focal_px, TIP))
    err_plain = np.linalg.norm(project(plain.C, TIP) - truth)
    err_flat = np.linalg.norm(project(flat.C, TIP) - truth)
    assert flat.success and flat.passes > 1
    assert err_flat < 1e-6  # requirement: < 0.02 px
    assert err_plain > 1.0  # measured 2.57 px: perspective is not negligible at 1.2 m
    assert flat.flattening.depth_ref == pytest.approx(to_camera_frame(cam, TIP)[2], rel=1e-9)
    P = arm_samples(cam, np.linspace(*LIMITS, 36))[0]
    np.testing.assert_allclose(flat.flattening.depths, to_camera_frame(cam, P)[:, 2], rtol=1e-9)


@pytest.mark.parametrize("cam", CAMS, ids=[c.name for c in SC.cameras])
def test_focal_length_error_enters_at_second_order_in_the_sample_spread(cam):
    """A 10 % error in f0 leaves < 10 % of the perspective error (default layout), and its effect shrinks
    as the square of the samples' extent about the reference: < 0.02 px once that extent is ≤ 4 cm."""
    exact = project(default_fit(cam, flatten=Flatten(cam.focal_px, TIP)).C, TIP)
    err_plain = np.linalg.norm(project(default_fit(cam).C, TIP) - exact)
    for k in (0.9, 1.1):
        change = np.linalg.norm(project(default_fit(cam, flatten=Flatten(k * cam.focal_px, TIP)).C, TIP) - exact)
        assert change < 0.1 * err_plain  # measured 0.18–0.20 px against 2.57 px

    rng = np.random.default_rng(0)
    uv = rng.uniform(-1.0, 1.0, (60, 2))
    changes = []
    for half_extent in (0.08, 0.04, 0.02):
        P = TIP + half_extent * np.column_stack([uv[:, 0], np.zeros(60), uv[:, 1]])  # mid-plane cloud about the tip
        x = image(cam, P)
        pred = [project(estimate(P, x, initial=nominal(cam), flatten=Flatten(k * cam.focal_px, TIP)).C, TIP)
                for k in (1.0, 0.9, 1.1)]
        changes.append(max(np.linalg.norm(pred[1] - pred[0]), np.linalg.norm(pred[2] - pred[0])))
    assert 3.0 < changes[0] / changes[1] < 5.0 and 3.0 < changes[1] / changes[2] < 5.0
    assert changes[1] < 0.02


def test_terminal_error_shrinks_as_one_over_root_n():
    cam = CAMS[0]
    truth = image(cam, TIP)
    rng = np.random.default_rng(42)
    sizes = [30, 60, 120, 240, 480, 960]
    rms = []
    for n in sizes:
        sq = []
        for _ in range(40):
            P, x, th = arm_samples(cam, rng.uniform(*LIMITS, n // 3), rng=rng, sigma=0.1)
            fit = estimate(P, x, weights_by_proximity(th, THETA_T, WIDTH), initial=nominal(cam),
                           flatten=Flatten(cam.focal_px, TIP))
            sq.append(np.sum((project(fit.C, TIP) - truth) ** 2))
        rms.append(math.sqrt(np.mean(sq)))
    slope = np.polyfit(np.log(sizes), np.log(rms), 1)[0]
    assert -0.65 <= slope <= -0.35  # measured −0.52
    assert rms[-1] < 0.02


def test_covariance_matches_monte_carlo():
    cam = CAMS[0]
    P, x_pin, _ = arm_samples(cam, np.linspace(*LIMITS, 30))
    C_true = estimate(P, x_pin, initial=nominal(cam), flatten=Flatten(cam.focal_px, TIP)).C
    x0 = project(C_true, P)  # data the model fits exactly: the spread is the noise's alone
    rng = np.random.default_rng(7)
    fits = [estimate(P, x0 + rng.normal(0.0, 0.1, x0.shape), initial=nominal(cam)) for _ in range(300)]
    empirical = np.var([f.C for f in fits], axis=0, ddof=1)
    predicted = np.mean([np.diag(f.covariance) for f in fits], axis=0)
    np.testing.assert_array_less(0.8, empirical / predicted)
    np.testing.assert_array_less(empirical / predicted, 1.25)


# ---------------------------------------------------------------- the optimum


def scipy_cost(P, x, W, start):
    L = np.linalg.cholesky(W)  # W_i = L Lᵀ: whitened residual Lᵀ r

    def fun(C):
        return np.einsum("nji,nj->ni", L, project(C, P) - x).ravel()

    def jac(C):
        return np.einsum("nji,njk->nik", L, jacobian_C(C, P)).reshape(-1, 6)

    sol = least_squares(fun, start, jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return 2.0 * sol.cost  # scipy's cost is ½Σ r²


@pytest.mark.parametrize("layout", ["mid-plane", "lateral", "matrix-weights"])
def test_optimum_equals_scipy_least_squares(layout):
    cam = CAMS[1]
    rng = np.random.default_rng(3)
    cues = np.asarray(ARM.cues) + (0.0 if layout == "mid-plane" else np.array([[0, 0.03, 0], [0, -0.03, 0], [0, 0, 0]]))
    P, x, th = arm_samples(cam, rng.uniform(*LIMITS, 40), cues=cues, rng=rng, sigma=0.1)
    w = weights_by_proximity(th, THETA_T, WIDTH)
    if layout == "matrix-weights":
        G = rng.normal(size=(len(P), 2, 2))
        W = (G @ np.swapaxes(G, 1, 2) + 0.1 * np.eye(2)) * w[:, None, None]
        fit = estimate(P, x, W, initial=nominal(cam))
    else:
        W = w[:, None, None] * np.eye(2)
        fit = estimate(P, x, w, initial=nominal(cam))
    reference = scipy_cost(P, x, W, nominal(cam))
    assert fit.success
    assert fit.cost == pytest.approx(reference, rel=1e-9)
    assert fit.cost <= reference * (1 + 1e-12)


# ---------------------------------------------------------------- invariances (hypothesis)


def noisy_default(seed):
    rng = np.random.default_rng(seed)
    cam = CAMS[seed % 2]
    P, x, th = arm_samples(cam, rng.uniform(*LIMITS, 12), rng=rng, sigma=0.3)
    return cam, P, x, weights_by_proximity(th, THETA_T, WIDTH)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_fit_is_invariant_to_a_permutation_of_samples(seed):
    cam, P, x, w = noisy_default(seed)
    perm = np.random.default_rng(seed + 1).permutation(len(P))
    flat = Flatten(cam.focal_px, TIP)
    a = estimate(P, x, w, initial=nominal(cam), flatten=flat)
    b = estimate(P[perm], x[perm], w[perm], initial=nominal(cam), flatten=flat)
    np.testing.assert_allclose(b.C, a.C, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.residuals, a.residuals[perm], atol=1e-7)
    assert b.cost == pytest.approx(a.cost, rel=1e-8)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(-400, 400), st.floats(-400, 400))
def test_shift_of_all_images_shifts_c5_c6(seed, du, dv):
    cam, P, x, w = noisy_default(seed)
    a = estimate(P, x, w, initial=nominal(cam))
    shift = np.array([du, dv])
    b = estimate(P, x + shift, w, initial=nominal(cam))
    np.testing.assert_allclose(b.C[:4], a.C[:4], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.C[4:], a.C[4:] + shift, rtol=1e-9, atol=1e-7)
    assert b.cost == pytest.approx(a.cost, rel=1e-8)


# ---------------------------------------------------------------- identifiability and branches


def test_too_few_or_degenerate_samples_raise():
    cam = CAMS[0]
    P, x, _ = arm_samples(cam, np.linspace(*LIMITS, 5))
    with pytest.raises(EstimationError, match="at least 3"):
        estimate(P[:2], x[:2], initial=nominal(cam))
    w = np.zeros(len(P))
    w[[0, 7]] = 1.0
    with pytest.raises(EstimationError, match="at least 3"):
        estimate(P, x, w, initial=nominal(cam))
    on_axis = [(0.36, 0.0, 0.0), (0.43, 0.0, 0.0), (0.49, 0.0, 0.0)]  # cues on the link axis, one pose: a line
    Pl, xl, _ = arm_samples(cam, np.array([0.2]), cues=on_axis)
    with pytest.raises(EstimationError, match="collinear"):
        estimate(Pl, xl, initial=nominal(cam))
    with pytest.raises(EstimationError, match="coplanar"):
        estimate(P, x)  # mid-plane cues without a branch choice


def test_one_pose_with_offset_cues_or_three_poses_of_one_cue_suffice():
    cam = CAMS[0]
    P, x, _ = arm_samples(cam, np.array([THETA_T]))  # 3 non-collinear cues at one θ3
    assert estimate(P, x, initial=nominal(cam)).condition < 1e8
    P, x, _ = arm_samples(cam, np.radians([0.0, 15.0, 30.0]), cues=[(0.49, 0.0, 0.0)])  # one cue on a circle
    assert estimate(P, x, initial=nominal(cam)).condition < 1e10


def test_optical_axis_normal_to_the_sample_plane_is_not_identifiable():
    """Branch point: det ∂(in-plane columns)/∂q = 16 s²(1 − (n·r3)²) vanishes when the camera faces the plane."""
    p_KO = np.array([0.6, 1.5, 0.4])
    R_KC = look_at_rotation(p_KO, [0.6, 0.0, 0.4])
    cam = CameraModel(R_KC, p_KO, 1000.0, np.array([639.5, 479.5]), (1280, 960))
    P, x, _ = arm_samples(cam, np.linspace(*LIMITS, 20))
    with pytest.raises(EstimationError, match="not identifiable"):
        estimate(P, x, initial=initial_from_camera(R_KC, p_KO, 1000.0, 1.5))


def test_in_plane_jacobian_determinant():
    rng = np.random.default_rng(5)
    for _ in range(5):
        C = rng.normal(size=6)
        h = 1e-6
        J = np.stack([(project(C + h * e, np.eye(3)) - project(C - h * e, np.eye(3))) / (2 * h) for e in np.eye(6)[:4]],
                     axis=-1)  # rows: points e_X, e_Y, e_Z → columns of A
        M = J[[0, 2]].transpose(1, 0, 2).reshape(4, 4)  # (a_X, a_Z, b_X, b_Z) by q
        A_Y = project(C, np.eye(3))[1] - C[4:]
        assert np.linalg.det(M) == pytest.approx(16 * (A_Y @ A_Y), rel=1e-6)


def test_branch_is_chosen_by_initial_and_the_mirror_fits_equally_well():
    cam = CAMS[0]
    P, x, th = arm_samples(cam, np.linspace(*LIMITS, 36))
    w = weights_by_proximity(th, THETA_T, WIDTH)
    backward = look_at_rotation(cam.p_KO, 2 * cam.p_KO - np.array([1.6, 0.0, 0.4]))  # nominal camera turned around
    mirror_initial = initial_from_camera(backward, cam.p_KO, cam.focal_px, 1.2)
    right = estimate(P, x, w, initial=nominal(cam))
    mirror = estimate(P, x, w, initial=mirror_initial)
    assert optical_axis(right.C) @ cam.R_KC[:, 2] > 0.9
    r3 = optical_axis(right.C)
    n = np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(optical_axis(mirror.C), -r3 + 2 * (r3 @ n) * n, atol=1e-9)  # reflected, backwards
    assert mirror.cost == pytest.approx(right.cost, rel=1e-9)
    np.testing.assert_allclose(project(mirror.C, P), project(right.C, P), atol=1e-8)
    # ...but it ruins flattening: a wrong terminal prediction, and a target 3 m ahead lies behind it.
    truth = image(cam, TIP)
    good = estimate(P, x, w, initial=nominal(cam), flatten=Flatten(cam.focal_px, TIP))
    bad = estimate(P, x, w, initial=mirror_initial, flatten=Flatten(cam.focal_px, TIP))
    assert np.linalg.norm(project(good.C, TIP) - truth) < 1e-6
    assert np.linalg.norm(project(bad.C, TIP) - truth) > 1.0
    with pytest.raises(EstimationError, match="non-positive depth"):
        estimate(P, x, w, initial=mirror_initial, flatten=Flatten(cam.focal_px, B))


def test_lateral_cues_fix_the_branch_without_initial():
    cam = CAMS[1]
    cues = np.asarray(ARM.cues) + np.array([[0, 0.03, 0], [0, -0.03, 0], [0, 0, 0]])
    P, x, th = arm_samples(cam, np.linspace(*LIMITS, 20), cues=cues)
    w = weights_by_proximity(th, THETA_T, WIDTH)
    fit = estimate(P, x, w)
    assert optical_axis(fit.C) @ cam.R_KC[:, 2] > 0.9
    assert estimate(P, x, w, initial=nominal(cam)).cost == pytest.approx(fit.cost, rel=1e-12)
    # An `initial` facing backwards still gets the best fit on its branch, and it is clearly worse.
    backward = initial_from_camera(look_at_rotation(cam.p_KO, 2 * cam.p_KO - np.array([1.6, 0.0, 0.4])),
                                   cam.p_KO, cam.focal_px, 1.2)
    mirror = estimate(P, x, w, initial=backward)
    assert optical_axis(mirror.C) @ cam.R_KC[:, 2] < 0
    assert mirror.cost > 10 * fit.cost + 1.0


# ---------------------------------------------------------------- flattening toward a far reference


@pytest.mark.parametrize("cam", CAMS, ids=[c.name for c in SC.cameras])
def test_flattening_toward_a_target_3_m_away(cam):
    P, x, th = arm_samples(cam, np.linspace(*LIMITS, 36))
    w = weights_by_proximity(th, THETA_T, WIDTH)
    Z_B = to_camera_frame(cam, B)[2]
    assert Z_B > 2.5 * to_camera_frame(cam, P)[:, 2].max()  # the plain Z_r update would oscillate and diverge
    fit = estimate(P, x, w, initial=nominal(cam), flatten=Flatten(cam.focal_px, B))
    assert fit.success and fit.passes < 30
    assert fit.flattening.depth_ref == pytest.approx(Z_B, rel=1e-9)
    assert np.all(fit.flattening.depths > 0)
    assert np.linalg.norm(project(fit.C, B) - image(cam, B)) < 1e-5
    # The plain fixed point Z_r = f0/s, Z_i = Z_r + r3·(P_i − P_ref) starts from the samples' scale and
    # puts the samples behind the camera at once: the trap the centroid-depth iteration avoids.
    C = estimate(P, x, w, initial=nominal(cam)).C
    Z_r = cam.focal_px / scale(C)
    assert np.min(Z_r + (P - B) @ optical_axis(C)) < 0


def test_unconverged_flattening_reports_failure():
    fit = default_fit(CAMS[0], flatten=Flatten(CAMS[0].focal_px, B), max_passes=2)
    assert not fit.success and "not converged" in fit.message and fit.passes == 2


# ---------------------------------------------------------------- robust losses and weights


@pytest.mark.parametrize("loss", ["huber", "soft_l1", "cauchy"])
def test_robust_loss_rejects_outlier_detections(loss):
    cam = CAMS[0]
    rng = np.random.default_rng(11)
    P, x, th = arm_samples(cam, np.linspace(*LIMITS, 36), rng=rng, sigma=0.1)
    bad = rng.choice(len(P), size=len(P) // 10, replace=False)
    x_out = x.copy()
    x_out[bad] += rng.choice([-1.0, 1.0], size=(len(bad), 2)) * 20.0
    w = weights_by_proximity(th, THETA_T, WIDTH)
    flat = Flatten(cam.focal_px, TIP)
    truth = image(cam, TIP)
    clean = np.linalg.norm(project(estimate(P, x, w, initial=nominal(cam), flatten=flat).C, TIP) - truth)
    plain = np.linalg.norm(project(estimate(P, x_out, w, initial=nominal(cam), flatten=flat).C, TIP) - truth)
    fit = estimate(P, x_out, w, initial=nominal(cam), flatten=flat, loss=loss, f_scale=0.3)
    robust = np.linalg.norm(project(fit.C, TIP) - truth)
    assert fit.success
    assert plain > 0.5 and robust < clean + 0.05
    good = np.setdiff1d(np.arange(len(P)), bad)
    assert np.max(fit.loss_weights[bad][w[bad] > 0.1]) < 0.1 < np.median(fit.loss_weights[good])
    # stationarity of the robust cost Σ f² ρ(rᵀWr/f²) in the flattened samples
    xs = x_out * fit.flattening.factors[:, None]

    def cost(C):
        r = project(C, P) - xs
        return 0.3**2 * LOSSES[loss](w * np.sum(r * r, axis=1) / 0.3**2)[0].sum()

    h = 1e-7 * np.maximum(np.abs(fit.C), 1.0)
    grad = [(cost(fit.C + hi * e) - cost(fit.C - hi * e)) / (2 * hi) for hi, e in zip(h, np.eye(6), strict=True)]
    assert fit.cost == pytest.approx(cost(fit.C), rel=1e-12)
    np.testing.assert_allclose(grad, 0.0, atol=1e-4 * max(1.0, fit.cost))


def test_scalar_and_isotropic_matrix_weights_agree():
    cam, P, x, w = noisy_default(4)
    a = estimate(P, x, w, initial=nominal(cam))
    b = estimate(P, x, w[:, None, None] * np.eye(2), initial=nominal(cam))
    np.testing.assert_allclose(b.C, a.C, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(b.covariance, a.covariance, rtol=1e-8, atol=1e-14)


def test_weight_schemes():
    th = np.radians([13.9, 23.9, 33.9, 3.9])
    np.testing.assert_allclose(weights_by_proximity(th, math.radians(13.9), math.radians(10.0)),
                               np.exp(-0.5 * np.array([0.0, 1.0, 4.0, 1.0])), rtol=1e-12)
    np.testing.assert_allclose(weights_by_recency([10.0, 9.0, 8.0], 10.0, 1.0), [1.0, 0.5, 0.25], rtol=1e-12)
    with pytest.raises(ValueError):
        weights_by_recency([10.5], 10.0, 1.0)
    with pytest.raises(ValueError):
        weights_by_proximity(th, 0.0, 0.0)
    with pytest.raises(ValueError):
        weights_by_recency([1.0], 2.0, -1.0)


def test_malformed_input_raises_value_error():
    cam, P, x, w = noisy_default(1)
    C0 = nominal(cam)
    bad_calls = [
        lambda: estimate(P, x[:-1], initial=C0),
        lambda: estimate(P[:, :2], x, initial=C0),
        lambda: estimate(np.where(np.arange(len(P))[:, None] == 0, np.nan, P), x, initial=C0),
        lambda: estimate(P, x, -w, initial=C0),
        lambda: estimate(P, x, w[:, None], initial=C0),
        lambda: estimate(P, x, np.tile([[1.0, 2.0], [0.0, 1.0]], (len(P), 1, 1)), initial=C0),
        lambda: estimate(P, x, initial=C0, loss="l2"),
        lambda: estimate(P, x, initial=C0, f_scale=0.0),
        lambda: Flatten(0.0, TIP),
        lambda: Flatten(1000.0, TIP[:2]),
    ]
    for call in bad_calls:
        with pytest.raises(ValueError):
            call()
