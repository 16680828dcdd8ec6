"""RenderedImager: the Imager contract in rendered mode, tracking without truth, a maneuver-like sequence, dropout."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ncsm.geometry import rot_z, world_to_cart
from ncsm.sensors.camera import project
from ncsm.vision import RenderedImager, VisionError, detect, draw_detections, render_frame
from ncsm.vision.detect import Blob, Detection
from ncsm.vision.imager import Tracking, _predict, _Track, _update
from test_vision_scenes import CAMS, LIMITS, SC, V, cues_at

N_CAM = len(CAMS)


def sequence(n: int, rate_hz: float = 30.0):
    """(cues_K, B_K, normal_K) per frame: the arm sweeps down from its upper limit and back while the cart creeps and yaws."""
    pose0 = SC.start_pose
    n_W = np.array(SC.target.normal, dtype=float)
    for k in range(n):
        t = k / rate_hz
        theta3 = LIMITS[1] - (LIMITS[1] - LIMITS[0]) * 0.5 * (1.0 - np.cos(0.8 * t))  # peak 0.49 rad/s
        pose = pose0 + np.array([0.2 * t * np.cos(pose0[2]), 0.2 * t * np.sin(pose0[2]), 0.15 * np.sin(1.5 * t)])
        yield cues_at(theta3), world_to_cart(pose, SC.target.B), rot_z(-pose[2]) @ n_W


def truth(cues_K, B_K):
    return np.stack([project(c, cues_K)[0] for c in CAMS]), np.stack([project(c, B_K)[0] for c in CAMS])


def test_measure_shapes_and_no_aliasing():
    imager = RenderedImager(SC.cameras, V, np.random.default_rng(0))
    assert imager.last_frames == ()
    cues_K, B_K, n_K = next(sequence(1))
    cues_uv, target_uv = imager.measure(cues_K, B_K, n_K)
    assert cues_uv.shape == (N_CAM, 3, 2) and target_uv.shape == (N_CAM, 2)
    frames = imager.last_frames
    assert len(frames) == N_CAM and frames[0].image.shape == (960, 1280) and frames[0].image.dtype == np.uint8
    kept = frames[0].detection.target_uv.copy()
    cues_uv[:] = 0.0
    target_uv[:] = 0.0
    np.testing.assert_array_equal(frames[0].detection.target_uv, kept)
    assert np.all(frames[0].cues_uv != 0.0)


def test_same_seed_same_measurements_other_seed_other_noise():
    def run(seed: int):
        imager = RenderedImager(SC.cameras, V, np.random.default_rng(seed))
        out = [imager.measure(*scene) for scene in sequence(4)]
        return np.array([c for c, _ in out]), np.array([t for _, t in out]), imager.last_frames[0].image

    a, b, c = run(3), run(3), run(4)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[2], c[2])


def test_gates_come_from_past_detections_not_from_the_truth():
    imager = RenderedImager(SC.cameras, V, np.random.default_rng(5))
    scenes = list(sequence(3))
    seen = []
    for scene in scenes:
        imager.measure(*scene)
        seen.append(imager.last_frames)
    first, second, third = ([f.detection for f in frames] for frames in seen)
    for k in range(N_CAM):
        assert np.isnan(first[k].predicted_cues_uv).all() and np.isnan(first[k].predicted_target_uv).all()
        # After a geometric association the cue tracks restart at rest; the target had no track yet.
        np.testing.assert_array_equal(second[k].predicted_cues_uv, first[k].cues_uv)
        np.testing.assert_array_equal(second[k].predicted_target_uv, first[k].target_uv)
        # Then constant velocity from the detections themselves.
        np.testing.assert_allclose(third[k].predicted_cues_uv, 2.0 * second[k].cues_uv - first[k].cues_uv, rtol=0, atol=1e-9)
        true_cues, _ = truth(*scenes[2][:2])
        assert np.all(np.abs(third[k].predicted_cues_uv - true_cues[k]) > 1e-6)


def test_maneuver_like_sequence_keeps_identities():
    """4 s at 30 Hz: the arm sweeps over its whole range and back, the target moves in the image."""
    imager = RenderedImager(SC.cameras, V, np.random.default_rng(6))
    cue_errors, target_errors = [], []
    for scene in sequence(120):
        cues_uv, target_uv = imager.measure(*scene)
        true_cues, true_target = truth(*scene[:2])
        cue_errors.append(np.linalg.norm(cues_uv - true_cues, axis=-1))
        target_errors.append(np.linalg.norm(target_uv - true_target, axis=-1))
    cue_errors, target_errors = np.array(cue_errors), np.array(target_errors)
    found = np.isfinite(cue_errors)
    assert found.mean() > 0.8  # measured 0.92: cues 1 and 2 touch in the image near θ3 ≈ 0 (reported missing)
    assert cue_errors[found].max() < 0.1  # no cue ever reported as another
    assert cue_errors[found].mean() < 0.02  # measured 0.011 px (perspective-corrected)
    assert np.isfinite(target_errors).all() and target_errors.mean() < 0.06  # measured 0.036 px


def test_perspective_correction_reduces_the_error():
    errors = {}
    for correct in (False, True):
        imager = RenderedImager(SC.cameras, replace(V, pixel_noise=0.0), np.random.default_rng(7), correct_perspective=correct)
        e = []
        for scene in sequence(12):
            cues_uv, _ = imager.measure(*scene)
            e.append(np.linalg.norm(cues_uv - truth(*scene[:2])[0], axis=-1))
        errors[correct] = np.nanmean(e)
    assert errors[True] < 0.6 * errors[False]


def test_dropout_removes_features_from_the_frames():
    imager = RenderedImager(SC.cameras, replace(V, dropout=1.0), np.random.default_rng(8))
    cues_uv, target_uv = imager.measure(*next(sequence(1)))
    assert np.isnan(cues_uv).all() and np.isnan(target_uv).all()
    assert np.all(imager.last_frames[0].image < 140)  # nothing bright was drawn
    imager = RenderedImager(SC.cameras, replace(V, dropout=0.2), np.random.default_rng(9))
    missed, wrong = [], []
    for scene in sequence(45):
        cues_uv, target_uv = imager.measure(*scene)
        true_cues, _ = truth(*scene[:2])
        missed.append(np.isnan(target_uv[:, 0]))
        e = np.linalg.norm(cues_uv - true_cues, axis=-1)
        wrong.append(e[np.isfinite(e)] > 0.1)
    assert 0.08 < np.mean(missed) < 0.35  # the target is missed about as often as it is dropped
    assert not np.concatenate(wrong).any()


def test_target_lost_and_found_again():
    imager = RenderedImager(SC.cameras, V, np.random.default_rng(10))
    scenes = list(sequence(12))
    for k, (cues_K, B_K, n_K) in enumerate(scenes):
        away = 3 <= k < 10  # the target out of view for 7 frames (longer than the tracks coast)
        _, target_uv = imager.measure(cues_K, -B_K if away else B_K, n_K)
        assert np.isnan(target_uv).all() == away
    np.testing.assert_allclose(target_uv, truth(*scenes[-1][:2])[1], atol=0.2)


def test_last_frames_can_be_drawn():
    imager = RenderedImager(SC.cameras, V, np.random.default_rng(11))
    imager.measure(*next(sequence(1)))
    frame = imager.last_frames[1]
    assert draw_detections(frame.image, frame.detection).shape == (960, 1280, 3)


def test_bad_cue_array_raises():
    imager = RenderedImager(SC.cameras, V, np.random.default_rng(12))
    _, B_K, n_K = next(sequence(1))
    with pytest.raises(VisionError):
        imager.measure(np.zeros(3), B_K, n_K)


def test_a_target_found_again_by_search_restarts_its_track():
    """B lost for longer than ``max_coast`` is searched for without a prediction while its old estimate coasts
    on; when the search finds it, the track restarts there at rest, as a geometrically found cue's does: a step
    from the coasted estimate is no velocity. (Default-sweep trial 100, realistic scene: a 2000 px step became
    the target's velocity, its prediction and search window ran off to 1e75 px, and B stayed lost.)"""
    tracking = Tracking()
    coasted = _Track(uv=np.array([[100.0, 100.0], [2117.0, 1844.0]]), velocity=np.array([[0.0, 0.0], [260.0, 190.0]]),
                     age=np.array([0, tracking.max_coast + 1]))
    _, _, predicted_target = _predict(coasted, 1, tracking)
    assert predicted_target is None  # lost: searched for
    found = Detection(cues_uv=np.array([[100.0, 100.0]]), target_uv=np.array([560.5, 705.5]), cue_blobs=(0,),
                      target_blob=-1, blobs=(blob_at((100.0, 100.0), 5.0),), predicted_cues_uv=np.array([[100.0, 100.0]]),
                      predicted_target_uv=np.full(2, np.nan), noise_sigma=2.0)
    track = _update(coasted, found, True, predicted_target is not None)
    np.testing.assert_array_equal(track.uv[1], [560.5, 705.5])  # a copy of the sighting
    np.testing.assert_array_equal(track.velocity[1], [0.0, 0.0])
    _, _, predicted_target = _predict(track, 1, tracking)
    np.testing.assert_array_equal(predicted_target, [560.5, 705.5])  # where it was found, not 1e3 px beyond
    # Tracked (gated) sightings keep the constant-velocity step.
    moved = replace(found, target_uv=np.array([563.5, 709.5]))
    np.testing.assert_allclose(_update(track, moved, True, True).velocity[1], [3.0, 4.0])


def blob_at(uv, radius_px: float) -> Blob:
    """A bright cue-like blob at ``uv`` (px) of ``radius_px``."""
    u, v = (round(float(x)) for x in uv)
    r = int(np.ceil(radius_px))
    return Blob(uv=np.asarray(uv, dtype=float), polarity=1, flux=1e3, peak=100.0, radius_px=radius_px, aspect=1.0,
                fill=1.0, centre_contrast=100.0, box=(u - r, v - r, u + r + 1, v + r + 1), truncated=False)


def test_a_cue_seen_again_after_coasting_moves_with_the_others_and_keeps_its_size():
    """Two cues merged for some frames (both unseen) and coasted; seen again 12 px from where they coasted to, they
    take the mean velocity of the cue seen in consecutive frames, not that 12 px step (trial 59 of the realistic
    sweep: the step sent one cue's gate past its own blob onto its neighbour's). Each cue's radius when last seen
    is kept for the next frame's size test."""
    coasted = _Track(uv=np.array([[100.0, 200.0], [120.0, 210.0], [110.0, 150.0], [400.0, 300.0]]),
                     velocity=np.array([[0.0, -10.0], [0.0, -10.0], [0.0, -10.0], [0.0, 0.0]]),
                     age=np.array([4, 4, 0, 0]), radius=np.array([7.0, 6.7, 6.3]))
    seen = np.array([[100.0, 212.0], [120.0, 214.0], [110.0, 141.0]])  # cue 2 moved 9 px up since last frame
    found = Detection(cues_uv=seen, target_uv=np.array([400.0, 300.0]), cue_blobs=(0, 1, 2), target_blob=-1,
                      blobs=(blob_at(seen[0], 7.1), blob_at(seen[1], 6.6), blob_at(seen[2], 6.3)),
                      predicted_cues_uv=coasted.uv[:3] + coasted.velocity[:3], predicted_target_uv=coasted.uv[3],
                      noise_sigma=2.0)
    track = _update(coasted, found, True, True)
    np.testing.assert_allclose(track.velocity[:3], [[0.0, -9.0]] * 3)  # cue 2's step, for all three
    np.testing.assert_allclose(track.radius, [7.1, 6.6, 6.3])
    predicted, _, _ = _predict(track, 3, Tracking())
    np.testing.assert_allclose(predicted, seen + np.array([0.0, -9.0]))


def test_a_blob_of_another_size_is_not_the_cue_it_is_near():
    """Tracked with each cue's expected radius, a fragment of half a cue's size beside its prediction is not that
    cue (it is missing); a blob of its size is, and without expected radii the fragment is taken."""
    cam = CAMS[0]
    P = cues_at(0.4)[:1]
    uv = project(cam, P)[0]
    image = render_frame(cam, P, V.cue_radius, None, None, V.target_radius, V.blur_px, 0.0, np.random.default_rng(0))
    radius = detect(image, 1, uv + 0.5).cues_radius_px[0]
    small = render_frame(cam, P, 0.5 * V.cue_radius, None, None, V.target_radius, V.blur_px, 0.0,
                         np.random.default_rng(0))
    assert np.isfinite(detect(small, 1, uv + 0.5).cues_uv).all()  # no size expected: taken
    assert np.isnan(detect(small, 1, uv + 0.5, cue_radii_px=[radius]).cues_uv).all()
    np.testing.assert_allclose(detect(image, 1, uv + 0.5, cue_radii_px=[radius]).cues_uv, uv, atol=0.1)
