"""The built-in renderer: exact images, perspective offset, occlusion, exposure, determinism, errors."""

from __future__ import annotations

import numpy as np
import pytest

from ncsm.sensors.camera import project
from ncsm.vision import Exposure, NoiseField, VisionError, expose, render_frame, render_optical
from test_vision_scenes import CAMS, LIMITS, V, circle_image_centroid, cues_at, random_target, sphere_image_centre

EXPOSURE = Exposure()
NO_CUES = np.zeros((0, 3))
NORMAL = np.array([-1.0, 0.0, 0.0])


def centroid(image: np.ndarray, level: float) -> tuple[np.ndarray, float]:
    """Intensity centroid (px) and flux (grey levels · px²) of image − level over the whole frame."""
    w = image.astype(float) - level
    v, u = np.mgrid[: image.shape[0], : image.shape[1]]
    return np.array([(w * u).sum(), (w * v).sum()]) / w.sum(), float(w.sum())


def test_sphere_image_is_exact():
    """Noise-free blurred image of one cue: centroid = exact ellipse centre, flux = contrast × ellipse area."""
    rng = np.random.default_rng(0)
    errors, area_errors = [], []
    for k in range(24):
        cam = CAMS[k % 2]
        p = cues_at(rng.uniform(*LIMITS))[k % 3]
        image = render_optical(cam, p, V.cue_radius, None, NORMAL, V.target_radius, V.blur_px)
        c, flux = centroid(image, EXPOSURE.background)
        errors.append(np.linalg.norm(c - sphere_image_centre(cam, p, V.cue_radius)))
        # Area of the silhouette ellipse: the projected tangent circle's polygon area, via a fine polygon.
        d = np.linalg.norm(p - cam.p_KO)
        beta = np.arcsin(V.cue_radius / d)
        m = np.linalg.norm((p - cam.p_KO) @ cam.R_KC[:, :2]) / ((p - cam.p_KO) @ cam.R_KC[:, 2])
        cos_t = 1.0 / np.sqrt(1.0 + m * m)
        a = cam.focal_px * np.sin(beta) * np.cos(beta) / (cos_t**2 - np.sin(beta) ** 2)
        b = cam.focal_px * np.sin(beta) / np.sqrt(cos_t**2 - np.sin(beta) ** 2)
        area_errors.append(flux / (EXPOSURE.cue - EXPOSURE.background) / (np.pi * a * b) - 1.0)
    errors = np.array(errors)
    assert errors.mean() < 0.002 and errors.max() < 0.004  # measured 0.0011 / 0.0022 px
    assert np.abs(area_errors).max() < 2e-3  # measured 5e-4


def test_marker_image_is_exact():
    """A dark disc on the wall (dot drawn at the ring level): centroid = the exact projected circle's centroid."""
    rng = np.random.default_rng(1)
    flat = Exposure(dot=EXPOSURE.ring)
    errors = []
    for k in range(16):
        cam = CAMS[k % 2]
        B_K, n_K = random_target(rng)
        image = render_optical(cam, NO_CUES, V.cue_radius, B_K, n_K, V.target_radius, V.blur_px, flat)
        errors.append(np.linalg.norm(centroid(image, flat.background)[0] - circle_image_centroid(cam, B_K, n_K, V.target_radius)))
    assert np.mean(errors) < 0.003 and np.max(errors) < 0.006  # measured 0.0018 / 0.0038 px


def test_perspective_offset_of_sphere_images():
    """The image centre of a cue is not the projection of its centre: measured over random poses, both cameras."""
    rng = np.random.default_rng(2)
    offsets = []
    for cam in CAMS:
        for theta3 in rng.uniform(*LIMITS, size=40):
            for p in cues_at(theta3):
                offsets.append(np.linalg.norm(sphere_image_centre(cam, p, V.cue_radius) - project(cam, p)[0]))
    offsets = np.array(offsets)
    assert 0.006 < offsets.mean() < 0.016 and offsets.max() < 0.025  # measured mean 0.011, max 0.018 px


def test_cue_occludes_marker_and_nearer_cue_occludes_farther():
    cam = CAMS[0]
    rng = np.random.default_rng(3)
    B_K, n_K = random_target(rng)
    ray = (B_K - cam.p_KO) / np.linalg.norm(B_K - cam.p_KO)
    near, far = cam.p_KO + 1.0 * ray, cam.p_KO + 1.6 * ray  # on the line of sight to B
    image = render_optical(cam, np.array([far, near]), V.cue_radius, B_K, n_K, V.target_radius, 0.0)
    u, v = np.rint(project(cam, B_K)[0]).astype(int)
    assert image[v, u] == pytest.approx(EXPOSURE.cue)
    tinted = Exposure(cue=200.0)
    only_far = render_optical(cam, far, V.cue_radius, None, n_K, V.target_radius, 0.0, tinted)
    both = render_optical(cam, np.array([near, far]), V.cue_radius, None, n_K, V.target_radius, 0.0, tinted)
    # The near sphere's image covers the far one's wholly: the picture is the near sphere alone.
    only_near = render_optical(cam, near, V.cue_radius, None, n_K, V.target_radius, 0.0, tinted)
    np.testing.assert_allclose(both, only_near, atol=1e-4)
    assert not np.array_equal(only_far, only_near)


def test_exposure_avoids_saturation_and_levels_are_as_documented():
    rng = np.random.default_rng(4)
    B_K, n_K = random_target(rng)
    P = cues_at(0.5)
    clean = render_optical(CAMS[0], P, V.cue_radius, B_K, n_K, V.target_radius, 0.0)
    assert EXPOSURE.ring <= clean.min() < EXPOSURE.background and clean.max() == pytest.approx(EXPOSURE.cue)
    frame = render_frame(CAMS[0], P, V.cue_radius, B_K, n_K, V.target_radius, V.blur_px, V.pixel_noise, rng)
    assert frame.dtype == np.uint8 and frame.shape == (960, 1280)
    assert 0 < frame.min() and frame.max() < 255
    background = frame[:200, :200].astype(float)
    assert background.mean() == pytest.approx(EXPOSURE.background, abs=0.05)
    assert background.std() == pytest.approx(V.pixel_noise, rel=0.05)


def test_blur_keeps_flux_and_leaves_background_alone():
    P = cues_at(0.3)
    sharp = render_optical(CAMS[1], P, V.cue_radius, None, NORMAL, V.target_radius, 0.0)
    blurred = render_optical(CAMS[1], P, V.cue_radius, None, NORMAL, V.target_radius, 1.5)
    assert centroid(blurred, EXPOSURE.background)[1] == pytest.approx(centroid(sharp, EXPOSURE.background)[1], rel=1e-4)
    v, u = np.mgrid[:960, :1280]
    far = np.all([np.hypot(u - cu, v - cv) > 25.0 for cu, cv in project(CAMS[1], P)[0]], axis=0)
    assert np.abs(blurred[far] - EXPOSURE.background).max() < 1e-3


def test_quantisation_rounds_to_nearest():
    P = cues_at(0.3)
    clean = render_optical(CAMS[0], P, V.cue_radius, None, NORMAL, V.target_radius, V.blur_px)
    frame = render_frame(CAMS[0], P, V.cue_radius, None, NORMAL, V.target_radius, V.blur_px, 0.0, np.random.default_rng(0))
    assert np.abs(frame - clean).max() <= 0.5 + 1e-4


def test_same_seed_same_frame_other_seed_other_noise():
    B_K, n_K = random_target(np.random.default_rng(5))
    P = cues_at(0.2)

    def frame(seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        return render_frame(CAMS[0], P, V.cue_radius, B_K, n_K, V.target_radius, V.blur_px, V.pixel_noise, rng)

    np.testing.assert_array_equal(frame(7), frame(7))
    assert np.count_nonzero(frame(7) != frame(8)) > 0.5 * 1280 * 960


def test_noise_field_frames_are_independent_gaussian_noise():
    """A camera's NoiseField: each frame's window is N(½, σ²) per pixel, uncorrelated with its neighbours and with
    the same pixel in the other frames, the same for the same seed; the frame is the optical image plus it."""
    sigma = V.pixel_noise
    field = NoiseField((96, 128), sigma, np.random.default_rng(3))
    rng = np.random.default_rng(4)
    windows = np.stack([field.window(rng) for _ in range(40)]).astype(float)  # (frames, H, W)
    n = windows.size
    assert windows.mean() == pytest.approx(0.5, abs=4.0 * sigma / np.sqrt(n))
    assert windows.std() == pytest.approx(sigma, rel=0.02)
    z = (windows - 0.5) / sigma
    bound = 4.0 / np.sqrt(n)  # 4σ of a sample correlation of n independent pairs
    assert abs(np.mean(z[:, :, 1:] * z[:, :, :-1])) < bound  # neighbours in a row
    assert abs(np.mean(z[:, 1:] * z[:, :-1])) < bound  # neighbours in a column
    assert abs(np.mean(z[1:] * z[:-1])) < bound  # the same pixel in consecutive frames
    again = NoiseField((96, 128), sigma, np.random.default_rng(3)).window(np.random.default_rng(4))
    np.testing.assert_array_equal(again, windows[0])
    optical = np.full((96, 128), 110.0, np.float32)
    image = expose(optical.copy(), sigma, np.random.default_rng(4), noise_field=field)
    first = field.window(np.random.default_rng(4))  # float32, added in float32: the same sums exactly
    np.testing.assert_array_equal(image, (optical + first).clip(0, 255).astype(np.uint8))
    with pytest.raises(VisionError, match="noise_field"):
        expose(np.zeros((96, 64), np.float32), sigma, rng, noise_field=field)


def test_features_behind_or_outside_are_not_drawn():
    cam = CAMS[0]
    behind = cam.p_KO - 2.0 * cam.R_KC[:, 2]
    outside = cam.p_KO + 2.0 * cam.R_KC[:, 2] + 3.0 * cam.R_KC[:, 0]
    image = render_optical(cam, np.array([behind, outside]), V.cue_radius, behind, NORMAL, V.target_radius, V.blur_px)
    assert np.all(image == EXPOSURE.background)


def test_partly_visible_cue_is_clipped_at_the_edge():
    cam = CAMS[0]
    edge = cam.p_KO + 1.2 * (cam.R_KC[:, 2] + (639.5 / cam.focal_px) * cam.R_KC[:, 0])  # centre on the right edge
    image = render_optical(cam, edge, V.cue_radius, None, NORMAL, V.target_radius, 0.0)
    assert image[:, -1].max() == pytest.approx(EXPOSURE.cue) and image[:, 0].max() == EXPOSURE.background


@pytest.mark.parametrize(
    "kwargs",
    [dict(sphere_radius=0.0), dict(ring_radius=-1.0), dict(blur_px=-0.1), dict(pixel_noise=-1.0), dict(supersample=6)],
)
def test_bad_arguments_raise(kwargs):
    args = dict(
        cam=CAMS[0],
        spheres_K=cues_at(0.0),
        sphere_radius=V.cue_radius,
        ring_center_K=None,
        ring_normal_K=NORMAL,
        ring_radius=V.target_radius,
        blur_px=V.blur_px,
        pixel_noise=V.pixel_noise,
        rng=np.random.default_rng(0),
    )
    with pytest.raises(VisionError):
        render_frame(**{**args, **kwargs})


def test_zero_normal_raises():
    B_K, _ = random_target(np.random.default_rng(6))
    with pytest.raises(VisionError):
        render_optical(CAMS[0], NO_CUES, V.cue_radius, B_K, np.zeros(3), V.target_radius, V.blur_px)
