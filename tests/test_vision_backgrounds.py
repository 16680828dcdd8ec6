"""Scenes behind the features and the detector against them: edges, textures, distractors, small markers.

Small 320×240 cameras (the default intrinsics scaled by ¼) keep the frames cheap;
the marker design rule is checked on the default cameras over the default
working range, like the default-platform check.
"""

from __future__ import annotations

import hashlib
import itertools
from dataclasses import replace

import numpy as np
import pytest

from ncsm.geometry import world_to_cart
from ncsm.scenario import Scenario, Start
from ncsm.sensors.camera import CameraModel, project, to_camera_frame
from ncsm.vision import Exposure, RenderedImager, SceneRenderer, build_scene, detect, render_frame, scene_rng
from ncsm.vision.detect import DEFAULT_CONFIG, MARKER_MIN_RADIUS_PX, MARKER_PRECISION_PX
from test_vision_scenes import SC, V, cues_at, sphere_image_centre

SMALL = CameraModel.from_config(replace(SC.cameras[0], resolution=(320, 240), principal_px=(159.5, 119.5), focal_px=250.0))
NORMAL = np.array([-1.0, 0.0, 0.0])


def cue_in_front(cam: CameraModel, uv: tuple[float, float], depth: float) -> np.ndarray:
    """A point in K whose image is ``uv`` at ``depth`` m along the optical axis."""
    m = (np.asarray(uv) - cam.principal_px) / cam.focal_px
    return cam.p_KO + cam.R_KC @ (depth * np.array([m[0], m[1], 1.0]))


def frame(cam, cues_K, background, B_K=None, noise=2.0, seed=0, target_radius=V.target_radius):
    return render_frame(cam, cues_K, V.cue_radius, B_K, NORMAL, target_radius, V.blur_px, noise,
                        np.random.default_rng(seed), Exposure(), background=background)


def test_uniform_scene_frames_are_byte_identical_to_before():
    """The default scene draws exactly the frames of earlier versions: digest taken when the imager's noise came
    to be drawn from a ``NoiseField`` (before, from 95cace9 on, it was 3cd591d6…; the marker here is 12 mm, the
    default of then). A realistic scene must not change the uniform one's frames."""
    im = RenderedImager(SC.cameras, replace(SC.vision, target_radius=0.012), np.random.default_rng(5))
    h = hashlib.sha256()
    for k in range(2):
        im.measure(cues_at(0.5 - 0.1 * k), np.array([3.5, 0.4, 0.42]), np.array([-1.0, 0.05, 0.0]))
        for f in im.last_frames:
            h.update(f.image.tobytes())
    assert h.hexdigest() == "bac56b3afa71df5d307117d699200e7064fd7c9955de4a6756d5fc0837367fa3"


def test_realistic_scene_is_seeded_and_draws_from_its_own_stream():
    a, b, c = build_scene(0.4, 3), build_scene(0.4, 3), build_scene(0.4, 4)
    np.testing.assert_array_equal(a.wall_albedo, b.wall_albedo)
    np.testing.assert_array_equal(a.floor_albedo, b.floor_albedo)
    assert a.lighting == b.lighting and a.exposure == b.exposure
    assert not np.array_equal(a.wall_albedo, c.wall_albedo) and a.lighting != c.lighting
    # Child 2 of the run's SeedSequence: not the model-error or the vision stream (children 0 and 1).
    model, vision = (np.random.default_rng(s) for s in np.random.SeedSequence(3).spawn(2))
    draws = scene_rng(3).random(4)
    assert not np.allclose(draws, model.random(4)) and not np.allclose(draws, vision.random(4))
    # The vision stream draws the same in both scenes: frames of a realistic run use it only for dropout and noise.
    cues, B, n = cues_at(0.6), np.array([3.0, 0.2, 0.4]), np.array([-1.0, 0.0, 0.0])
    uniform_rng, realistic_rng = np.random.default_rng(9), np.random.default_rng(9)
    RenderedImager(SC.cameras, SC.vision, uniform_rng).measure(cues, B, n)
    RenderedImager(SC.cameras, SC.vision, realistic_rng, scene=a).measure(cues, B, n)
    assert uniform_rng.random() == realistic_rng.random()


def test_realistic_background_shows_wall_edge_floor_and_vignetting():
    """The floor junction is an edge in the frame; the wall is brighter than the floor; corners are darker."""
    cam = CameraModel.from_config(SC.cameras[0])
    view = SceneRenderer(cam, build_scene(0.42, 1))
    B_K = np.array([2.0, 0.0, 0.42])
    image = view.background(B_K, NORMAL)
    foot = project(cam, np.array([2.0, 0.0, 0.0]))[0]  # the wall's foot below B
    u, v = int(foot[0]), int(foot[1])
    wall = image[v - 110 : v - 70, u - 10 : u + 10].mean()  # above the skirting board (10 cm ≈ 50 px here)
    floor = image[v + 20 : v + 40, u - 10 : u + 10].mean()
    assert wall > floor + 20.0
    response = view.response(0.0)
    assert response[0, 0] < 0.9 * response[480, 640]


def test_a_standing_cart_sees_the_same_background_without_redrawing_it():
    """The background of an unchanged pose is the last one (read-only, so no frame can alter it); any change of
    B_K redraws it, equal to a fresh renderer's."""
    scene = build_scene(0.42, 4)
    view = SceneRenderer(SMALL, scene)
    B_K = np.array([2.5, 0.1, 0.42])
    first = view.background(B_K, NORMAL)
    assert view.background(B_K.copy(), NORMAL.copy()) is first and not first.flags.writeable
    side = B_K + np.array([0.0, 1e-3, 0.0])
    moved = view.background(side, NORMAL)
    assert moved is not first and np.abs(moved - first).max() > 1.0  # 1 mm sideways at 2.5 m: the texture moves
    np.testing.assert_array_equal(moved, SceneRenderer(SMALL, scene).background(side, NORMAL))


def test_cue_touching_a_bright_edge_is_found():
    """A cue on the edge of a bright panel (grey 153 over a floor of 64): split from the edge, found to 0.15 px."""
    background = np.full((240, 320), 64.0, np.float32)
    background[:120] = 153.0
    errors = []
    for row in (117.0, 120.0, 123.5):  # the cue's centre just above, on and just below the edge
        P = cue_in_front(SMALL, (160.3, row), 0.55)
        image = frame(SMALL, P[None, :], background)
        uv = project(SMALL, P)[0]
        d = detect(image, 1, uv[None, :] + 0.7)
        errors.append(np.linalg.norm(d.cues_uv[0] - sphere_image_centre(SMALL, P, V.cue_radius)))
    assert max(errors) < 0.15, errors  # measured 0.008, 0.049, 0.11 px (uniform surround: ≈ 0.01 px)


def test_cue_against_a_texture_is_found():
    """Cues in front of the realistic wall's plaster texture and light pool (near B, where no decal or seam is):
    found within 0.2 px of the exact centre."""
    cam = SMALL
    view = SceneRenderer(cam, build_scene(0.42, 2))
    B_K = np.array([2.5, 0.0, 0.42])
    background = view.background(B_K, NORMAL)
    centre = project(cam, B_K)[0]  # the decals keep 0.3 m (≈ 30 px here) away from B
    rng = np.random.default_rng(3)
    errors = []
    for k in range(6):
        P = cue_in_front(cam, centre + rng.uniform(-20.0, 20.0, 2), 0.3)
        image = frame(cam, P[None, :], background, seed=k)
        d = detect(image, 1, project(cam, P)[0][None, :] + 0.7)
        errors.append(np.linalg.norm(d.cues_uv[0] - sphere_image_centre(cam, P, V.cue_radius)))
    assert max(errors) < 0.2, errors  # measured 0.02–0.18 px (uniform surround: ≈ 0.01 px)


@pytest.mark.parametrize(("scene", "radius_px"), [("uniform", 3.0), ("uniform", MARKER_MIN_RADIUS_PX),
                                                  ("realistic", MARKER_MIN_RADIUS_PX)])
def test_small_marker_is_found_at_the_documented_precision(scene, radius_px):
    """A small marker (``radius_px``: the image of its outer radius) on the wall, tracked (prediction 2 px off), in
    6 realistic scenes × 4 placements or the uniform one: found in ≥ 90 % of the frames, 95 % of those within
    MARKER_PRECISION_PX, none misplaced (> 1 px). The uniform scene holds it at 3 px already."""
    cam = CameraModel.from_config(SC.cameras[0])
    errors = []
    for seed in range(6) if scene == "realistic" else range(1):
        view = SceneRenderer(cam, build_scene(0.42, seed)) if scene == "realistic" else None
        for k, (dx, dy) in enumerate(itertools.product((2.5, 3.5), (-0.4, 0.4))):
            B_K = np.array([dx, dy, 0.42])
            radius = radius_px * np.linalg.norm(B_K - cam.p_KO) / cam.focal_px  # m, so the image is radius_px
            background = None if view is None else view.background(B_K, NORMAL)
            image = frame(cam, np.zeros((0, 3)), background, B_K, seed=k, target_radius=radius)
            d = detect(image, 0, None, project(cam, B_K)[0] + 2.0)
            errors.append(np.linalg.norm(d.target_uv - project(cam, B_K)[0]))
    errors = np.array(errors)
    found = errors[np.isfinite(errors)]
    assert len(found) >= 0.9 * len(errors), errors  # realistic, 12 scenes: 46 of 48 found (3 px: 28 of 48)
    assert np.percentile(found, 95) <= MARKER_PRECISION_PX, errors  # realistic, 12 scenes: 0.21 px (uniform ≈ 0.05)
    assert found.max() < 1.0, errors  # measured ≤ 0.27 px


def test_distractors_of_the_wrong_size_or_shape_are_rejected():
    """Bright discs too large for a cue, a bright bar, dark rings of the wrong proportions or without a bright
    centre, a dark disc: none becomes a cue or the target; alone, they leave every feature missing."""
    background = np.full((240, 320), 110.0, np.float32)
    yy, xx = np.mgrid[0:240, 0:320].astype(np.float32)

    def disc(cx, cy, r):
        return np.clip(r + 0.5 - np.hypot(xx - cx, yy - cy), 0.0, 1.0)

    def paint(cover, level):
        background[:] += cover * (level - background)

    paint(disc(40, 60, 18), 225.0)  # a lamp: round and bright, but three times a cue's size
    paint(np.clip(1.5 - np.abs(yy - 200), 0, 1) * (np.abs(xx - 60) < 30), 225.0)  # a bright bar
    paint(disc(250, 60, 9), 25.0)  # a ring whose bright centre is too small (inner/outer 0.2)
    paint(disc(250, 60, 1.8), 225.0)
    paint(disc(250, 180, 6), 25.0)  # a dark ring without a bright centre
    paint(disc(250, 180, 3), 110.0)
    paint(disc(150, 200, 4), 25.0)  # a dark disc
    image = np.clip(background + 0.5, 0, 255).astype(np.uint8)
    d = detect(image, 2)
    assert np.isnan(d.cues_uv).all() and np.isnan(d.target_uv).all()
    # The true features among them are found, and only they.
    P = np.array([cue_in_front(SMALL, (140.0, 70.0), 0.6), cue_in_front(SMALL, (140.0, 130.0), 0.6)])
    B_K = cue_in_front(SMALL, (180.0, 110.0), 1.0)
    truth = frame(SMALL, P, background, B_K, target_radius=0.02)
    d = detect(truth, 2)
    np.testing.assert_allclose(d.cues_uv[::-1], project(SMALL, P)[0], atol=0.1)
    np.testing.assert_allclose(d.target_uv, project(SMALL, B_K)[0], atol=0.1)


def test_a_tested_marker_outranks_a_small_ring_it_cannot_test():
    """Searched without predictions, a ring decal imaged below ``resolved_target_px`` (its hole, 0.25 of it, too
    small to test) beside the marker, resolved and with its dot tested: the marker is chosen (before, both were
    rivals and the target missing: trial 10 of the MuJoCo realistic sweep). A marker too small to resolve in the
    tested one's place is chosen too, its dot seen (the next test)."""
    yy, xx = np.mgrid[0:240, 0:320].astype(np.float32)

    def ring(background, cx, cy, r, hole):
        for radius, level in ((r, 25.0), (hole * r, 225.0)):
            background += np.clip(radius + 0.5 - np.hypot(xx - cx, yy - cy), 0.0, 1.0) * (level - background)

    background = np.full((240, 320), 110.0, np.float32)
    ring(background, 60.0, 120.0, 4.0, 0.25)
    B_K = cue_in_front(SMALL, (180.0, 110.0), 1.0)
    for seed in range(3):
        d = detect(frame(SMALL, np.zeros((0, 3)), background, B_K, seed=seed, target_radius=0.028), 0)
        assert d.blobs[d.target_blob].radius_px >= DEFAULT_CONFIG.resolved_target_px  # measured 5.8 px; the decal 3.7
        np.testing.assert_allclose(d.target_uv, project(SMALL, B_K)[0], atol=0.1)  # measured ≤ 0.05 px
    ring(background, 180.0, 110.0, 4.0, 0.5)  # a marker too small to resolve, in the place of the tested one
    np.testing.assert_allclose(detect(frame(SMALL, np.zeros((0, 3)), background, seed=0), 0).target_uv, [180.0, 110.0],
                               atol=0.1)  # measured 0.02 px


def test_a_marker_whose_dot_is_seen_outranks_a_ring_whose_hole_is_not():
    """Searched without predictions, both below ``resolved_target_px``: the marker (4.3 px, its dot seen as a blob)
    and a ring decal of its size whose hole is no brighter than the wall (as the realistic wall's ring decals are
    once the texture's blur has filled their small holes). The marker is chosen (before, both were rivals and B
    was never found: trials 173 and 193 of the realistic sweep); two such decals leave the target missing."""
    yy, xx = np.mgrid[0:240, 0:320].astype(np.float32)

    def ring(background, cx, cy):
        for radius, level in ((4.5, 25.0), (1.6, 110.0)):
            background += np.clip(radius + 0.5 - np.hypot(xx - cx, yy - cy), 0.0, 1.0) * (level - background)

    background = np.full((240, 320), 110.0, np.float32)
    ring(background, 60.0, 120.0)
    B_K = cue_in_front(SMALL, (180.3, 110.6), 1.0)
    for seed in range(3):
        d = detect(frame(SMALL, np.zeros((0, 3)), background, B_K, seed=seed, target_radius=0.018), 0)
        assert d.blobs[d.target_blob].radius_px < DEFAULT_CONFIG.resolved_target_px  # measured 4.3 px
        np.testing.assert_allclose(d.target_uv, project(SMALL, B_K)[0], atol=0.15)  # measured ≤ 0.06 px
    ring(background, 180.0, 110.0)  # a second decal where the marker was
    assert np.isnan(detect(frame(SMALL, np.zeros((0, 3)), background, seed=0), 0).target_uv).all()


def test_default_marker_is_resolved_over_the_working_range():
    """Marker design rule: the image of the marker's outer radius, f·R / depth, is comfortably (20 %) above the
    smallest detected to MARKER_PRECISION_PX, for both cameras over the default working range (like the
    default-platform check)."""
    sc0 = Scenario()
    cams = [CameraModel.from_config(c) for c in sc0.cameras]
    smallest = np.inf
    grid = [np.linspace(2.0, 5.0, 4), np.linspace(-30.0, 30.0, 5), np.linspace(-15.0, 15.0, 3), np.linspace(0.25, 0.60, 3)]
    for d, b, h, z in itertools.product(*grid):
        sc = replace(sc0, start=Start(distance=d, bearing_deg=b, heading_deg=h), target=replace(sc0.target, height=z))
        B_K = world_to_cart(sc.start_pose, sc.target.B)
        for cam in cams:
            smallest = min(smallest, cam.focal_px * sc0.vision.target_radius / to_camera_frame(cam, B_K)[2])
    # Measured 4.87 px with the 26 mm marker: 22 % above the rule at the far corner (the 22 mm marker of before was
    # 3 % above, 4.12 px; a larger one was lost behind the arm's cues until the maneuver kept them off B).
    assert smallest >= 1.2 * MARKER_MIN_RADIUS_PX, smallest


def test_a_marker_on_a_textured_wall_is_read_against_the_wall_around_it():
    """Close range (B 0.75 m ahead, the marker ≈ 18 px in radius), noise-free, 6 realistic walls × 2 heights × both
    default cameras: B's image within 0.15 px (mean 0.08) of the projection; on a flat wall within 0.008 px. The
    marker's centre comes from coverages (inside the marker a pixel weighs 1 whatever the wall): with contrasts
    against the morphological background, measured 0.435 px at most, mean 0.10, and 0.012 px on the flat wall."""
    cams = [CameraModel.from_config(c) for c in SC.cameras]
    errors: dict[str, list[float]] = {"texture": [], "flat": []}
    for seed, cam, height in itertools.product(range(6), cams, (0.30, 0.45)):
        B_K = np.array([0.75, 0.0, height])
        background = SceneRenderer(cam, build_scene(height, seed)).background(B_K, NORMAL)
        for name, wall in (("texture", background), ("flat", np.full_like(background, float(np.median(background))))):
            image = render_frame(cam, np.zeros((0, 3)), V.cue_radius, B_K, NORMAL, V.target_radius, V.blur_px, 0.0,
                                 np.random.default_rng(0), Exposure(), background=wall)
            d = detect(image, 0, np.zeros((0, 2)), project(cam, B_K)[0] + 1.0)
            errors[name].append(float(np.linalg.norm(d.target_uv - project(cam, B_K)[0])))
    assert max(errors["texture"]) < 0.15 and np.mean(errors["texture"]) < 0.08, errors  # measured 0.108, 0.054
    assert max(errors["flat"]) < 0.008, errors  # measured 0.005
