"""The detector on rendered frames: accuracy, perspective correction, noise, distractors, missing and close cues."""

from __future__ import annotations

import itertools
from dataclasses import replace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncsm.sensors.camera import project, to_camera_frame
from ncsm.vision import (
    DEFAULT_CONFIG,
    Exposure,
    VisionError,
    chain_span_radii,
    correct_sphere_offsets,
    detect,
    draw_detections,
    render_frame,
    render_optical,
    sphere_half_angle,
    sphere_half_angle_from_size,
)
from ncsm.vision.detect import _mad, _union_boxes
from test_vision_scenes import CAMS, LIMITS, SC, V, cues_at, random_target, sphere_image_centre

NORMAL = np.array([-1.0, 0.0, 0.0])
ARM_CONFIG = replace(DEFAULT_CONFIG, chain_max_span_radii=chain_span_radii(SC.arm.cues, V.cue_radius))  # as the imager


def frame(cam, cues_K, B_K=None, normal_K=NORMAL, noise=0.0, rng=None) -> np.ndarray:
    rng = np.random.default_rng(0) if rng is None else rng
    return render_frame(cam, cues_K, V.cue_radius, B_K, normal_K, V.target_radius, V.blur_px, noise, rng)


def image_radius_px(cam, p) -> float:
    return cam.focal_px * V.cue_radius / to_camera_frame(cam, p)[2]


def test_cue_centroids_match_the_exact_image_centre():
    """Noise-free, gated 1 px off: error against the exact centre of each sphere's image (the ellipse)."""
    rng = np.random.default_rng(10)
    errors, missing = [], 0
    for k in range(60):
        cam = CAMS[k % 2]
        P = cues_at(rng.uniform(*LIMITS))
        uv, _ = project(cam, P)
        d = detect(frame(cam, P), 3, uv + rng.normal(0.0, 1.0, uv.shape))
        for i in range(3):
            if np.isnan(d.cues_uv[i, 0]):
                # Only a cue whose image (nearly) touches another's may be missed.
                gaps = [np.linalg.norm(uv[i] - uv[j]) - image_radius_px(cam, P[i]) - image_radius_px(cam, P[j]) for j in range(3)]
                assert min(g for j, g in enumerate(gaps) if j != i) < 2.0
                missing += 1
            else:
                errors.append(np.linalg.norm(d.cues_uv[i] - sphere_image_centre(cam, P[i], V.cue_radius)))
    errors = np.array(errors)
    assert missing < 0.2 * 180
    assert errors.mean() < 0.006 and errors.max() < 0.03  # measured 0.004 / 0.021 px (the largest: cues < 5 px apart)


def test_perspective_correction_pays():
    """Against the projected centres: the correction (half-angle from the true distance or the blob size) removes the offset."""
    rng = np.random.default_rng(11)
    raw, from_distance, from_size = [], [], []
    for k in range(40):
        cam = CAMS[k % 2]
        P = cues_at(rng.uniform(*LIMITS))
        uv, _ = project(cam, P)
        d = detect(frame(cam, P), 3, uv + 1.0)
        beta = sphere_half_angle(V.cue_radius, np.linalg.norm(P - cam.p_KO, axis=1))
        raw.append(np.linalg.norm(d.cues_uv - uv, axis=1))
        from_distance.append(np.linalg.norm(correct_sphere_offsets(cam, d.cues_uv, beta) - uv, axis=1))
        beta_size = sphere_half_angle_from_size(cam, d.cues_uv, d.cues_radius_px)
        from_size.append(np.linalg.norm(correct_sphere_offsets(cam, d.cues_uv, beta_size) - uv, axis=1))
    raw, from_distance, from_size = (np.nanmean(np.concatenate(a)) for a in (raw, from_distance, from_size))
    assert raw > 0.008  # measured 0.011 px: the perspective offset dominates the noise-free error
    assert from_distance < 0.6 * raw and from_size < 0.6 * raw  # measured 0.004 px for both


def test_correction_inverts_the_exact_offset():
    rng = np.random.default_rng(12)
    for cam in CAMS:
        P = cues_at(rng.uniform(*LIMITS))
        centres = np.array([sphere_image_centre(cam, p, V.cue_radius) for p in P])
        beta = sphere_half_angle(V.cue_radius, np.linalg.norm(P - cam.p_KO, axis=1))
        np.testing.assert_allclose(correct_sphere_offsets(cam, centres, beta), project(cam, P)[0], atol=1e-9)


def test_target_centroid_accuracy():
    rng = np.random.default_rng(13)
    clean, noisy = [], []
    for k in range(40):
        cam = CAMS[k % 2]
        B_K, n_K = random_target(rng)
        tuv, _ = project(cam, B_K)
        for noise, out in ((0.0, clean), (V.pixel_noise, noisy)):
            d = detect(frame(cam, np.zeros((0, 3)), B_K, n_K, noise, rng), 0, np.zeros((0, 2)), tuv + rng.normal(0.0, 3.0, 2))
            out.append(np.linalg.norm(d.target_uv - tuv))
    clean, noisy = np.array(clean), np.array(noisy)
    assert np.isfinite(clean).all() and np.isfinite(noisy).all()
    assert clean.mean() < 0.025 and clean.max() < 0.08  # measured 0.018 / 0.051 px
    assert noisy.mean() < 0.06  # measured 0.039 px


def test_marker_centre_is_the_image_of_b_not_the_centroid():
    """A disc's image centroid is off its centre's image by ≈ k r² (benchmarks/bench_marker_bias.py: 0.02–0.09 px,
    B 0.21 mm behind the wall from both cameras); the marker's annulus and dot centroids remove it. Noise-free
    22 mm markers 1–2 m ahead, the wall square or turned 17°: B's image to < 0.04 px (the mixed centroid:
    0.030–0.108 px, mean 0.07 at 1 m)."""
    errors = []
    for x, turn, y, cam in itertools.product((1.0, 1.2, 2.0), (0.0, 0.3), (-0.2, 0.2), CAMS):
        n_K, B_K = np.array([-np.cos(turn), np.sin(turn), 0.0]), np.array([x, y, 0.42])
        image = frame(cam, np.zeros((0, 3)), B_K, n_K)  # V.target_radius: the default 22 mm
        d = detect(image, 0, np.zeros((0, 2)), project(cam, B_K)[0] + 1.0)
        errors.append(np.linalg.norm(d.target_uv - project(cam, B_K)[0]))
    assert max(errors) < 0.04, errors  # measured 0.028 px at most, 0.016 px on average


def test_centroid_noise_across_seeds():
    """pixel_noise = 2 grey levels → the rendered-mode equivalent of noise_px (measured 0.007 px cues, 0.02–0.03 target)."""
    rng = np.random.default_rng(14)
    cam = CAMS[0]
    P = cues_at(0.4)
    B_K, n_K = random_target(rng)
    uv, _ = project(cam, P)
    tuv, _ = project(cam, B_K)
    found = [detect(frame(cam, P, B_K, n_K, V.pixel_noise, rng), 3, uv + 1.0, tuv + 3.0) for _ in range(30)]
    cue_std = np.std([d.cues_uv for d in found], axis=0)
    target_std = np.std([d.target_uv for d in found], axis=0)
    assert np.all((0.003 < cue_std) & (cue_std < 0.012))
    assert np.all((0.005 < target_std) & (target_std < 0.05))


def _stamp_disc(image, centre, radius, level):
    cv2.circle(image, (round(centre[0] * 16), round(centre[1] * 16)), round(radius * 16), level, -1, cv2.LINE_AA, 4)


def test_distractors_are_rejected_with_predictions():
    rng = np.random.default_rng(15)
    cam = CAMS[1]
    P = cues_at(0.35)
    B_K, n_K = random_target(rng)
    uv, _ = project(cam, P)
    tuv, _ = project(cam, B_K)
    clean = frame(cam, P, B_K, n_K, V.pixel_noise, rng)
    cluttered = clean.copy()
    r = image_radius_px(cam, P[0])
    for offset in ((40.0, 0.0), (-35.0, 20.0), (0.0, -45.0)):  # cue look-alikes beside the arm, outside the gates
        _stamp_disc(cluttered, uv[1] + offset, r, 225)
    _stamp_disc(cluttered, tuv + np.array([25.0, 5.0]), 5.0, 25)  # a dark spot without a bright centre inside the target gate
    cv2.line(cluttered, (100, 100), (160, 110), 225, 3)  # a bright streak
    ref = detect(clean, 3, uv + 1.0, tuv + 3.0)
    got = detect(cluttered, 3, uv + 1.0, tuv + 3.0)
    # Within the noise (σ ≈ 0.007 px): the clutter moves the estimated noise level, hence the weight threshold.
    np.testing.assert_allclose(got.cues_uv, ref.cues_uv, atol=0.03)
    np.testing.assert_allclose(got.target_uv, ref.target_uv, atol=0.1)
    assert len(got.blobs) >= len(ref.blobs) + 3  # the look-alikes and the spot; the streak is outside every gate,
    # where a tracked frame is not searched


def test_distractors_are_rejected_without_predictions():
    """First frame (no predictions), arm raised: the chain of cues and the ringed target are found among distractors."""
    rng = np.random.default_rng(16)
    for cam in CAMS:
        P = cues_at(np.radians(45.0))
        B_K, n_K = random_target(rng)
        image = frame(cam, P, B_K, n_K, V.pixel_noise, rng)
        r = image_radius_px(cam, P[0])
        _stamp_disc(image, (200.0, 300.0), r, 225)  # same look as a cue, far off the chain
        _stamp_disc(image, (1000.0, 200.0), 2.0 * r, 225)  # a larger bright disc
        _stamp_disc(image, (300.0, 700.0), 6.0, 25)  # a plain dark disc, darker and larger than the marker
        cv2.line(image, (900, 700), (960, 760), 225, 3)
        d = detect(image, 3)
        np.testing.assert_allclose(d.cues_uv, project(cam, P)[0], atol=0.06)
        np.testing.assert_allclose(d.target_uv, project(cam, B_K)[0], atol=0.15)


def test_missing_cue_is_nan_and_the_others_are_right():
    rng = np.random.default_rng(17)
    cam = CAMS[0]
    P = cues_at(0.6)
    uv, _ = project(cam, P)
    image = frame(cam, P[[0, 2]], noise=V.pixel_noise, rng=rng)
    d = detect(image, 3, uv + 1.0)
    assert np.isnan(d.cues_uv[1]).all() and d.cue_blobs[1] == -1
    np.testing.assert_allclose(d.cues_uv[[0, 2]], uv[[0, 2]], atol=0.06)
    # Without predictions two blobs cannot be told apart as a three-cue chain: all reported missing.
    assert np.isnan(detect(image, 3).cues_uv).all()


def test_a_cue_without_prediction_is_not_looked_for():
    cam = CAMS[0]
    P = cues_at(0.6)
    uv, _ = project(cam, P)
    pred = uv.copy()
    pred[2] = np.nan
    d = detect(frame(cam, P), 3, pred)
    assert np.isnan(d.cues_uv[2]).all() and np.isfinite(d.cues_uv[:2]).all()


def _row_of_spheres(cam, spacing_radii: float, depth: float = 1.2) -> np.ndarray:
    """Three cues side by side at one depth, their images ``spacing_radii`` image radii apart."""
    centre = cam.p_KO + depth * cam.R_KC[:, 2] + 0.2 * cam.R_KC[:, 1]
    return centre + spacing_radii * V.cue_radius * np.outer([-1.0, 0.0, 1.0], cam.R_KC[:, 0])


@pytest.mark.parametrize("shift", [0.0, 0.3, 0.45])
def test_close_cues_keep_their_identity(shift):
    """Images 2.6 radii apart (gap ≈ 4 px): each prediction, shifted by ``shift`` × spacing, gets its own cue."""
    cam = CAMS[0]
    P = _row_of_spheres(cam, 2.6)
    uv, _ = project(cam, P)
    spacing = np.linalg.norm(uv[1] - uv[0])
    gates = np.full(3, 0.6 * spacing)
    d = detect(frame(cam, P), 3, uv + shift * (uv[1] - uv[0]), cue_gates_px=gates)
    exact = np.array([sphere_image_centre(cam, p, V.cue_radius) for p in P])
    np.testing.assert_allclose(d.cues_uv, exact, atol=0.05)


def test_touching_cues_are_split_or_reported_missing():
    """Images 2.2 radii apart (gap 1.3 px, one component above the threshold) are split at half peak; 2.15 (gap 1 px)
    stay merged at half peak and are reported missing, not wrong."""
    cam = CAMS[0]
    P = _row_of_spheres(cam, 2.2)
    uv, _ = project(cam, P)
    d = detect(frame(cam, P), 3, uv)
    assert len([b for b in d.blobs if b.polarity > 0]) == 3
    exact = np.array([sphere_image_centre(cam, p, V.cue_radius) for p in P])
    np.testing.assert_allclose(d.cues_uv, exact, atol=0.02)  # measured 0.007 px
    P = _row_of_spheres(cam, 2.15)
    assert np.isnan(detect(frame(cam, P), 3, project(cam, P)[0]).cues_uv).all()


def test_overlapping_cues_are_reported_missing_not_wrong():
    """A cue partly hidden behind another: its blob is ambiguous, so neither is reported."""
    cam = CAMS[0]
    front = cam.p_KO + 1.2 * cam.R_KC[:, 2]
    behind = cam.p_KO + 1.3 * cam.R_KC[:, 2] + 0.6 * V.cue_radius * cam.R_KC[:, 0]
    uv, _ = project(cam, np.array([front, behind]))
    d = detect(frame(cam, np.array([front, behind])), 2, uv)
    assert np.isnan(d.cues_uv).all()


def marker_view(cam):
    """A target of the default sweep (seed 18) seen by ``cam``: B_K, n_K, the unit ray to B, a unit direction
    across it (image-horizontal) and B's image."""
    B_K, n_K = random_target(np.random.default_rng(18))
    ray = (B_K - cam.p_KO) / np.linalg.norm(B_K - cam.p_KO)
    return B_K, n_K, ray, np.cross(ray, cam.R_KC[:, 1]), project(cam, B_K)[0]


def test_occluded_target_is_reported_missing():
    cam = CAMS[0]
    B_K, n_K, ray, side, tuv = marker_view(cam)
    visible = detect(frame(cam, np.zeros((0, 3)), B_K, n_K), 0, np.zeros((0, 2)), tuv)
    assert np.isfinite(visible.target_uv).all()
    occluder = cam.p_KO + 1.2 * ray + 0.9 * V.cue_radius * side  # a cue over the edge of the marker
    d = detect(frame(cam, occluder[None, :], B_K, n_K), 1, None, tuv)
    assert np.isnan(d.target_uv).all()


def test_a_cue_inside_the_marker_off_its_centre_hides_it():
    """A cue's image inside the marker's (a resolved 8.4 px marker, a 3.2 px cue 0.35 and 0.5 of its radius off
    the centre, across and along the image rows): the marker's dot and disc are no longer concentric
    (``max_eccentricity``) and B is missing, where it was 1.4 px off at 0.35; on the centre it is found."""
    cam = CAMS[0]
    B_K, n_K, ray, side, tuv = marker_view(cam)
    up = np.cross(side, ray)
    depth = 0.8 * to_camera_frame(cam, B_K)[2]
    marker_px = cam.focal_px * V.target_radius / to_camera_frame(cam, B_K)[2]
    for frac, direction in itertools.product((0.0, 0.35, 0.5), (side, up)):
        cue = cam.p_KO + depth * ray + frac * marker_px * depth / cam.focal_px * direction
        d = detect(frame(cam, cue[None, :], B_K, n_K), 1, project(cam, cue)[0][None, :], tuv)
        if frac == 0.0:
            assert np.linalg.norm(d.target_uv - tuv) < 0.05  # measured 0.004 px: concentric with the dot
        else:
            assert np.isnan(d.target_uv).all(), (frac, d.target_uv - tuv)


def test_cue_beside_the_target_is_guarded_off_until_it_touches():
    """A cue whose image passes beside the marker's (the raised arm near B at the closest approach): its light is
    kept out of the marker's weights and window background, so the marker is found, nearly as without the cue
    (unguarded, a 2 px gap pulled it by 0.58 px); a cue whose disc overlaps the marker's (its annulus and dot
    together, half-peak radii) by more than OCCLUSION_OVERLAP_PX hides it: for the default 26 mm marker (8.4 px
    here) that is a geometric overlap between 2 and 2.5 px (22 mm: between 1.5 and 2)."""
    cam = CAMS[0]
    B_K, n_K, ray, side, tuv = marker_view(cam)
    alone = detect(frame(cam, np.zeros((0, 3)), B_K, n_K), 0, np.zeros((0, 2)), tuv).target_uv
    marker_px = cam.focal_px * V.target_radius / to_camera_frame(cam, B_K)[2]
    cue_px = cam.focal_px * V.cue_radius / 1.2
    errors = {}
    for gap_px in (-8.0, -4.0, -3.0, -2.0, -1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 10.0):
        cue = cam.p_KO + 1.2 * ray + (marker_px + cue_px + gap_px) * 1.2 / cam.focal_px * side
        d = detect(frame(cam, cue[None, :], B_K, n_K), 1, project(cam, cue)[0][None, :], tuv)
        errors[gap_px] = np.linalg.norm(d.target_uv - alone)
    assert all(np.isnan(errors[g]) for g in errors if g <= -3.0), errors  # overlapping by more than 1 px: hidden
    # Measured 0.153, 0.141, 0.095, 0.041 px at −2, −1.5, −1, −0.5 px (22 mm: −2 hidden, then 0.153, 0.117, 0.083).
    assert max(errors[g] for g in errors if -3.0 < g < 0.0 and np.isfinite(errors[g])) < 0.25, errors
    # Measured 0.016, 0.008, 0.009, 0.001, 0 … px from touching on (22 mm: 0.036, 0.014, 0.006, 0.003, 0.001; without
    # the reflection 0.064 px at a 0.5 px gap, the marker's centroid instead of its centre 0.10 px touching).
    assert max(errors[g] for g in errors if g >= 0.0) < 0.08, errors
    assert errors[10.0] < 1e-9, errors  # far enough for the window not to see it: the same pixels


def test_cue_cut_by_the_frame_edge_is_missing():
    cam = CAMS[0]
    edge = cam.p_KO + 1.2 * (cam.R_KC[:, 2] + (639.5 / cam.focal_px) * cam.R_KC[:, 0])
    uv, _ = project(cam, edge)
    assert np.isnan(detect(frame(cam, edge[None, :]), 1, uv[None, :]).cues_uv).all()


def test_colour_frames_give_the_same_result():
    rng = np.random.default_rng(19)
    cam = CAMS[1]
    P = cues_at(0.2)
    B_K, n_K = random_target(rng)
    grey = frame(cam, P, B_K, n_K, V.pixel_noise, rng)
    uv, _ = project(cam, P)
    a = detect(grey, 3, uv + 1.0)
    b = detect(np.repeat(grey[..., None], 4, axis=2), 3, uv + 1.0)
    np.testing.assert_array_equal(a.cues_uv, b.cues_uv)
    np.testing.assert_array_equal(a.target_uv, b.target_uv)


def test_empty_frame_finds_nothing():
    d = detect(np.full((960, 1280), 110, np.uint8), 3)
    assert d.blobs == () and np.isnan(d.cues_uv).all() and np.isnan(d.target_uv).all()


@pytest.mark.parametrize(
    "image, pred",
    [
        (np.zeros((960, 1280), np.float32), None),
        (np.zeros((960, 1280, 2), np.uint8), None),
        (np.zeros((960, 1280), np.uint8), np.zeros((2, 2))),
        (np.zeros((960, 1280), np.uint8), np.array([[1.0, np.nan], [0.0, 0.0], [0.0, 0.0]])),
        (np.zeros((960, 1280), np.uint8), np.array([[1.0, np.inf], [0.0, 0.0], [0.0, 0.0]])),
    ],
)
def test_bad_inputs_raise(image, pred):
    with pytest.raises(VisionError):
        detect(image, 3, pred)


def test_target_prediction_must_be_finite():
    with pytest.raises(VisionError):
        detect(np.zeros((960, 1280), np.uint8), 3, None, np.array([np.nan, np.nan]))


def test_draw_detections_marks_cues_and_target():
    rng = np.random.default_rng(20)
    cam = CAMS[0]
    P = cues_at(np.radians(45.0))
    B_K, n_K = random_target(rng)
    image = frame(cam, P, B_K, n_K, V.pixel_noise, rng)
    d = detect(image, 3)
    picture = draw_detections(image, d, scale=2)
    assert picture.shape == (1920, 2560, 3) and picture.dtype == np.uint8
    green = (picture[..., 1] > 200) & (picture[..., 0] < 80) & (picture[..., 2] < 80)
    magenta = (picture[..., 0] > 200) & (picture[..., 2] > 200) & (picture[..., 1] < 80)
    assert green.sum() > 100 and magenta.sum() > 30
    changed = np.any(picture[::2, ::2] != image[..., None], axis=-1)
    assert changed.mean() < 0.01  # the frame itself is left as it was


def test_chain_association_is_never_wrong_over_the_joint_range():
    """Without predictions the cues are found where their image is a clean chain (θ3 ≥ 15° here) and refused elsewhere."""
    rng = np.random.default_rng(21)
    for theta3_deg in range(-20, 51, 5):
        P = cues_at(np.radians(theta3_deg))
        for cam in CAMS:
            d = detect(frame(cam, P, noise=V.pixel_noise, rng=rng), 3, config=ARM_CONFIG)
            error = np.linalg.norm(d.cues_uv - project(cam, P)[0], axis=1)
            if theta3_deg >= 15:
                assert np.all(error < 0.06)
            else:
                assert np.all(np.isnan(error) | (error < 0.06)) and (np.isnan(error).all() or np.isfinite(error).all())


def test_a_chain_longer_than_the_arm_is_not_the_cues():
    """Three bright discs in a line, alike and spaced like a chain but 3.5× the arm's cue span (wall decals far
    apart): any chain without the arm's bound, and none with it (``chain_span_radii``, 24.4 cue radii)."""
    cam = CAMS[0]
    centre = cam.p_KO + 1.5 * cam.R_KC[:, 2]
    step = 3.5 * 0.065 * (cam.R_KC[:, 0] + 0.3 * cam.R_KC[:, 1])  # the default cues are 0.13 m apart end to end
    P = centre + np.outer([-1.0, 0.1, 1.0], step)
    image = frame(cam, P, noise=V.pixel_noise)
    assert np.isfinite(detect(image, 3).cues_uv).all()
    assert np.isnan(detect(image, 3, config=ARM_CONFIG).cues_uv).all()
    P = centre + np.outer([-1.0, 0.1, 1.0], step / 3.5)  # the arm's own span: found
    assert np.isfinite(detect(frame(cam, P, noise=V.pixel_noise), 3, config=ARM_CONFIG).cues_uv).all()


def test_non_uniform_background_wall_ground_and_link():
    """MuJoCo-like surroundings: a darker ground below a wall edge and a grey link behind the cues."""
    rng = np.random.default_rng(22)
    cam = CAMS[0]
    P = cues_at(np.radians(40.0))
    B_K, n_K = random_target(rng)
    uv, _ = project(cam, P)
    tuv, _ = project(cam, B_K)
    rows = np.arange(960)[:, None] * np.ones((1, 1280))
    scene = np.where(rows > tuv[1] + 30.0, 70.0, 150.0)  # wall above a horizon line, ground below (off the cues)
    # The link runs through the cues and on past both end cues (where it ends at a cue, it pulls that cue's
    # centroid by 0.1–0.2 px: the window's background is then lopsided).
    start, end = uv[2] + 0.5 * (uv[2] - uv[0]), uv[0] + 6.0 * (uv[0] - uv[2])
    link = np.zeros((960, 1280), np.uint8)
    cv2.line(link, tuple(np.rint(start).astype(int)), tuple(np.rint(end).astype(int)), 1, 4)
    scene = np.where(link > 0, 105.0, scene)
    # Composite: the marker on the wall and the cues in front of everything, as the renderer's coverage α.
    E = Exposure()
    cues = render_optical(cam, P, V.cue_radius, None, NORMAL, V.target_radius, V.blur_px)
    alpha = (cues - E.background) / (E.cue - E.background)
    marker = render_optical(cam, np.zeros((0, 3)), V.cue_radius, B_K, n_K, V.target_radius, V.blur_px)
    picture = scene + (marker - E.background) * (150.0 / E.background)
    picture = picture * (1.0 - alpha) + 255.0 * alpha + rng.normal(0.0, V.pixel_noise, picture.shape)
    image = np.clip(np.rint(picture), 0, 255).astype(np.uint8)
    for pred_cues, pred_target in ((uv + 1.0, tuv + 3.0), (None, None)):
        d = detect(image, 3, pred_cues, pred_target)
        np.testing.assert_allclose(d.cues_uv, uv, atol=0.05)  # measured 0.02 px at most
        np.testing.assert_allclose(d.target_uv, tuv, atol=0.05)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 58), st.integers(0, 43), st.integers(1, 20), st.integers(1, 20)),
                min_size=1, max_size=40))
def test_search_regions_are_the_connected_unions_of_their_boxes(raw):
    """``_union_boxes`` (box graph) equals labelling the boxes' pixels 4-connected, bounding boxes and order
    included, repeated until the boxes are disjoint (its definition)."""
    W, H = 60, 45
    boxes = [(x, y, min(x + w, W), min(y + h, H)) for x, y, w, h in raw]
    expected = list(boxes)
    while len(expected) > 1:
        mask = np.zeros((H, W), np.uint8)
        for x0, y0, x1, y1 in expected:
            mask[y0:y1, x0:x1] = 1
        n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=4)
        merged = [(int(x), int(y), int(x + w), int(y + h)) for x, y, w, h, _ in stats[1:n]]
        done, expected = len(merged) == len(expected), merged
        if done:
            break
    assert _union_boxes(boxes, W, H) == expected


@given(st.lists(st.integers(-255, 255), min_size=1, max_size=400))
@settings(max_examples=200, deadline=None)
def test_window_medians_by_counting_are_numpys(values):
    """The detector's median and MAD of an integer window (counting, O(n)) are np.median's, to the bit."""
    a = np.array(values, dtype=np.int16)
    median, mad = _mad(a)
    assert median == float(np.median(a))
    assert mad == float(np.median(np.abs(a - np.median(a))))
