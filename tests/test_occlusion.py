"""The arm's cues hiding B: the ideal imager's rule, the cues' model images, the arm's rests, and the
maneuver's answer (the approach drives past the cue, a standing cart moves the arm's rest off it)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ncsm.belief import make_belief
from ncsm.control.calibrated import NominalCameraModels
from ncsm.control.camera_models import CameraSpaceEstimator
from ncsm.control.maneuver import CSMManeuver
from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.kinematics import arm_points, tip_point
from ncsm.record import result_record
from ncsm.scenario import Model, Scenario
from ncsm.sensors.camera import CameraModel, back_project, project, to_camera_frame
from ncsm.sensors.vision import OCCLUSION_OVERLAP_PX, Encoders, IdealImager, VisualSample
from ncsm.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
SC = Scenario()
CAMS = tuple(CameraModel.from_config(c) for c in SC.cameras)
EXACT = Model(arm_length_error=0.0, pivot_error=(0.0, 0.0, 0.0), focal_error=0.0,
              camera_position_error=0.0, camera_rotation_error_deg=0.0)
B_K = np.array([2.0, 0.1, 0.4])  # m in K: in front of both cameras
NORMAL_K = np.array([-1.0, 0.0, 0.0])


def _target_seen(cue_K: np.ndarray, **vision) -> np.ndarray:
    """(n_cam,) whether each camera reports B with one cue at ``cue_K`` (noise-free ideal imager)."""
    imager = IdealImager(SC.cameras, replace(SC.vision, noise_px=0.0, **vision), np.random.default_rng(0))
    _, target = imager.measure(cue_K[None], B_K, NORMAL_K)
    return np.isfinite(target).all(axis=1)


def test_a_cue_hides_b_where_their_image_discs_overlap_by_more_than_a_pixel():
    """Camera 0's image of B with a cue 1 m deep beside its line of sight: hidden while the discs (f·R/Z each:
    8 mm at 1 m, 26 mm at ≈ 2.3 m) overlap by more than 1 px, seen 0.3 px beyond; camera 1 sees B past it."""
    cam = CAMS[0]
    uv_b = project(cam, B_K)[0]
    depth_b = float(to_camera_frame(cam, B_K)[2])
    reach = cam.focal_px * (SC.vision.cue_radius / 1.0 + SC.vision.target_radius / depth_b) - OCCLUSION_OVERLAP_PX
    assert 15.0 < reach < 25.0  # the geometry the margins below are relative to
    for offset, hidden in ((0.0, True), (reach - 0.3, True), (reach + 0.3, False)):
        for direction in (np.array([1.0, 0.0]), np.array([0.6, -0.8])):  # the rule is a disc, not a box
            cue_K = back_project(cam, uv_b + offset * direction, 1.0)
            seen = _target_seen(cue_K, arm_occludes=True)
            assert seen[0] != hidden, (offset, direction)
            assert seen[1]
            assert _target_seen(cue_K).all()  # the default, the paper's idealisation: never hidden
    behind = back_project(cam, uv_b, depth_b + 0.5)  # on the same ray, beyond B: B is in front of it
    assert _target_seen(behind, arm_occludes=True).all()


def _fitted_estimator(model: Model, seed: int) -> tuple[CameraSpaceEstimator, object]:
    """The CSM estimator of a belief with ``model``'s errors (drawn with ``seed``), fitted at θ3* = 14° to a
    noise-free sweep of the true arm and cameras."""
    belief = make_belief(replace(SC, model=model), np.random.default_rng(seed))
    est = CameraSpaceEstimator(belief)
    cues_L = np.array(SC.arm.cues)
    for k, th in enumerate(np.linspace(*np.radians(SC.arm.limits_deg), 60)):
        uv = np.stack([project(c, arm_points(th, SC.arm.pivot, cues_L))[0] for c in CAMS])
        est.add(VisualSample(k, k, uv, np.full((2, 2), np.nan), Encoders(k, np.zeros(2), float(th)), False))
    est.fit(math.radians(14.0))
    return est, belief


@pytest.mark.parametrize(("model", "seed", "atol_px"), [(EXACT, 0, 1e-6), (Model(), 0, 2.5), (Model(), 2, 2.5)])
def test_the_cues_model_images_follow_the_true_ones_over_the_rests(model, seed, atol_px):
    """What ``keep_view_clear`` predicts for a rest is the cues' images moved by the model's change. Fitted at
    θ3* = 14° to a noise-free sweep, the flattened model's images of the nominal cues, as the pinhole it
    stands for, are the true images over the raised rests 20–50° (≈ 140 px of travel): to 1e-8 px with exact
    nominal models (measured), within 1.7 px, and their change from 50° within 1.8 px, with the default
    nominal errors (1 % arm length, 5 mm pivot, the cameras' pose and focal length; measured, seeds 0 and 2:
    1.7 / 1.8 and 1.3 / 1.3 px), against a clearance of 40 px. The nominal cameras' images (the calibrated
    baseline's) are exact with exact models."""
    est, belief = _fitted_estimator(model, seed)
    theta = np.radians(np.linspace(20.0, 50.0, 31))
    truth = np.stack([project(c, arm_points(theta, SC.arm.pivot, np.array(SC.arm.cues)))[0] for c in CAMS], axis=1)
    images = est.cue_images(theta)
    assert images.shape == truth.shape == (31, 2, 3, 2)
    travel = truth - truth[-1]
    assert np.hypot(*np.moveaxis(travel, -1, 0)).max() > 100.0
    assert np.abs(images - truth).max() < atol_px
    assert np.abs(images - images[-1] - travel).max() < atol_px
    if model == EXACT:
        np.testing.assert_allclose(NominalCameraModels(belief).cue_images(theta), truth, atol=1e-9)


@pytest.mark.parametrize("height", [0.55, 0.26])
def test_the_rests_keep_the_probe_and_the_tip_clear_of_the_surface(height):
    """``rest_range``: raised (B above the pivot), every rest lies ``probe_deg[0]`` (6°) or more above θ3* with
    the tip ≥ 2 cm short of its reach there; below (B under the pivot, ``stand_aside``), every rest is at or
    under ``rest_for``, which keeps the same 2 cm, and above the sweep's far end."""
    belief = make_belief(replace(SC, model=EXACT), np.random.default_rng(0))
    ctx = CSMManeuver(belief).ctx
    ctx.p_KB = np.array([0.8, 0.0, height])
    goal = belief.arm.theta3_for_height(height)
    ctx.stand_aside(0.0)
    low, high = ctx.rest_range()
    assert low < high
    reach = [float(tip_point(q, belief.arm.pivot, belief.arm.length)[0]) for q in (low, high, goal)]
    assert max(reach[:2]) <= reach[2] - 0.02 + 1e-12
    if height > belief.arm.pivot[2]:
        assert not ctx.below and high == belief.arm.limits[1]
        assert low >= goal + math.radians(SC.control.probe_deg[0]) - 1e-12
    else:
        assert ctx.below and low == ctx.sweep_low
        assert high == pytest.approx(ctx.rest_for(goal), abs=1e-12)


def _trial(k: int, **control) -> tuple[dict, dict]:
    """Trial k of the default sweep (ideal vision, the arm occluding), with ``[control]`` overrides: its
    record and the controller's diagnostics."""
    spec = load_spec(ROOT / "scenarios" / "sweep_default.toml", 200, None, ["vision.arm_occludes=true"])
    ((_, sc),) = list(trial_scenarios(spec, [k]))
    result = simulate(replace(sc, control=replace(sc.control, **control)))
    return result_record(result), result.diagnostics


@pytest.mark.parametrize(("trial", "phase"), [(35, "approach"), (14, "settle")])
def test_b_behind_the_resting_arm_is_passed_or_uncovered_not_waited_for(trial, phase):
    """Default-sweep trials whose arm, at rest, hides B in a camera: in 35 late in the approach (B's image
    crosses a cue's while the cart drives), in 14 at a look (the standing cart's B under a cue). Waiting for B
    (``cue_clearance_px = 0``: the former behaviour) ends ``lost-target`` in that phase after 150 frames; the
    approach now drives on past the cue, the look moves the arm's rest off B, and both engage inside Table 1
    (the same 15 approach failures as the realistic rendered study of 1d650eb, in ideal vision)."""
    waited, _ = _trial(trial, cue_clearance_px=0.0)
    assert waited["status"] == "lost-target" and f"({phase})" in waited["message"]
    rec, diagnostics = _trial(trial)
    assert rec["status"] == "engaged", rec["message"]
    e = rec["error_mm"]
    assert abs(e["normal"]) <= 2.0 and abs(e["tangent_h"]) <= 0.5 and abs(e["tangent_v"]) <= 0.5
    assert (diagnostics["asides"] >= 1) == (phase == "settle")
