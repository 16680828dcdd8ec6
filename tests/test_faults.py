"""Sensor faults (sensors/faults.py): each fault model on its own, against what it must do."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncsm.control.interface import Command
from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.record import result_record
from ncsm.scenario import Faults, Scenario, ScenarioError, parse_scenario
from ncsm.sensors.camera import CameraModel, to_camera_frame
from ncsm.sensors.faults import SensorFaults, fault_rng, read_encoder
from ncsm.sensors.vision import IdealImager, VisionSensor
from ncsm.sim import Simulation, seed_streams, simulate

SC = Scenario()
DT = SC.run.dt


def _faults(**kw) -> SensorFaults:
    return SensorFaults(replace(Faults(), **kw), SC.cameras, DT, fault_rng(0))


def _exact_imager() -> IdealImager:
    return IdealImager(SC.cameras, replace(SC.vision, noise_px=0.0), np.random.default_rng(0))


def test_a_bump_turns_exactly_one_camera_at_its_time_by_its_angle():
    """A point on camera 0's optical axis images at the principal point; after a 2° bump about the camera's x
    axis it images f·tan 2° lower (v grows: the view tilts up), and camera 1's image of every point is
    unchanged to the bit (the bump replaces one row of the camera table)."""
    cam0 = CameraModel.from_config(SC.cameras[0])
    on_axis = cam0.p_KO + 2.0 * cam0.R_KC[:, 2]
    points = np.vstack([on_axis, [1.6, 0.1, 0.4], [1.2, -0.2, 0.3]])
    imager = _exact_imager()
    faults = _faults(camera_bump_deg=2.0, camera_bump_at_s=10.0, camera_bump_camera=0)
    before, _ = imager.image(points)
    faults.before_frame(9.999, imager)
    np.testing.assert_array_equal(imager.image(points)[0], before)  # not yet
    faults.before_frame(10.0, imager)
    after, _ = imager.image(points)
    np.testing.assert_allclose(before[0, 0], SC.cameras[0].principal_px, atol=1e-9)
    np.testing.assert_allclose(after[0, 0] - before[0, 0], [0.0, cam0.focal_px * math.tan(math.radians(2.0))],
                               atol=1e-9)
    np.testing.assert_array_equal(after[1], before[1])
    assert np.all(after[0, 1:, 1] - before[0, 1:, 1] > 30.0)  # camera 0's other points moved down ≈ 35 px too


def test_a_bumped_camera_is_a_rotation_about_its_own_x_axis():
    """The bumped axes are orthonormal, x is unchanged and z turned by the angle."""
    from ncsm.sensors.faults import bumped_camera

    R0 = SC.cameras[1].R_KC
    R = bumped_camera(SC.cameras[1], -3.0).R_KC
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R[:, 0], R0[:, 0], atol=1e-12)
    assert math.degrees(math.acos(float(R[:, 2] @ R0[:, 2]))) == pytest.approx(3.0)
    p = np.array([2.0, 0.0, 0.3])
    assert to_camera_frame(bumped_camera(SC.cameras[1], 0.0), p) == pytest.approx(
        to_camera_frame(CameraModel.from_config(SC.cameras[1]), p))


@given(angle=st.floats(-50.0, 50.0, allow_nan=False), counts=st.sampled_from([1, 360, 4096, 100_000]))
@settings(max_examples=200, deadline=None)
def test_an_encoder_reads_the_nearest_whole_count(angle, counts):
    q = 2.0 * math.pi / counts
    r = read_encoder(angle, counts)
    assert abs(angle - r) <= 0.5 * q + 1e-12
    assert abs(r / q - round(r / q)) < 1e-6
    assert read_encoder(angle, 0) == angle  # exact encoders: a copy of the angle (the algorithm's guarantee)


def test_dropped_frames_come_in_bursts_of_the_stated_mean_length_and_fraction():
    """A Gilbert chain set for 20 % in bursts of 5: over 50 000 seeded frames the fraction is 0.20 ± 0.015 and
    the mean burst 5 ± 0.5 frames (standard errors ≈ 0.005 and 0.1 here)."""
    faults = _faults(frame_drop=0.2, frame_drop_burst=5.0)
    dropped = np.array([faults.drops_frame() for _ in range(50_000)])
    assert dropped.mean() == pytest.approx(0.2, abs=0.015)
    starts = np.flatnonzero(np.diff(dropped.astype(int)) == 1)
    assert dropped.sum() / len(starts) == pytest.approx(5.0, abs=0.5)


def test_outliers_move_the_stated_fraction_of_seen_cues_within_the_radius_and_never_invent_one():
    faults = _faults(outlier_rate=0.05, outlier_radius_px=15.0)
    cues = np.tile(np.array([[100.0, 200.0], [300.0, 400.0], [np.nan, np.nan]]), (2, 1, 1))
    target = np.array([[640.0, 480.0], [600.0, 470.0]])
    moved, seen = [], 0
    for _ in range(4000):
        out, b = faults.corrupt(0.0, cues, target)
        assert np.all(np.isnan(out[:, 2]))  # a missed cue stays missed
        np.testing.assert_array_equal(b, target)  # B is not an outlier's business
        d = np.hypot(*(out[:, :2] - cues[:, :2]).transpose(2, 0, 1))
        assert d.max() <= 15.0
        moved.append(d > 0)
        seen += 4
    assert np.sum(moved) / seen == pytest.approx(0.05, abs=0.01)  # 16 000 draws: standard error 0.0017


def test_the_occlusion_hides_b_in_every_camera_exactly_inside_its_window():
    faults = _faults(occlusion_s=(5.0, 6.0))
    cues, target = np.zeros((2, 3, 2)), np.ones((2, 2))
    for t, hidden in ((4.999, False), (5.0, True), (5.999, True), (6.0, False)):
        c, b = faults.corrupt(t, cues, target)
        assert bool(np.isnan(b).all()) is hidden and bool(np.isnan(b).any()) is hidden
        np.testing.assert_array_equal(c, cues)


def test_jittered_samples_arrive_late_by_at_most_the_jitter_and_in_order():
    """Latency 0.1 s + U(0, 0.05 s) on a 1 ms grid, frames every 33 ms: delays in [100, 150] steps, arrivals
    never decreasing, and both ends of the range reached."""
    faults = _faults(latency_jitter_s=0.05)
    steps = np.arange(0, 30_000, 33)
    arrive = np.array([faults.delivery_step(int(s), 100) for s in steps])
    delay = arrive - steps
    assert delay.min() >= 100 and delay.max() <= 150 + 33  # in order: at most one frame period more
    assert np.all(np.diff(arrive) >= 0)
    own = np.array([d for d, a, prev in zip(delay[1:], arrive[1:], arrive[:-1], strict=True) if a > prev])
    assert own.min() <= 102 and own.max() >= 148


def test_the_sensor_takes_dropped_frames_out_and_keeps_the_frame_clock():
    """20 % dropped frames: the samples are a subset of the fault-free sensor's frames (same times, same
    images: the exact imager), about 80 % of them (1800 frames in bursts of 5: ≈ 70 bursts, a standard
    deviation of the fraction ≈ 0.03; the chain's own test above pins it to 0.015)."""
    sc = replace(SC, faults=replace(Faults(), frame_drop=0.2))

    def frames(faults: SensorFaults | None) -> dict[float, np.ndarray]:
        vision = VisionSensor(_exact_imager(), sc.arm, sc.vision, sc.target, DT, faults)
        pose, out = np.array([-3.0, 0.0, 0.0]), {}
        for step in range(60_000):
            if vision.next_capture_step == step:
                vision.capture(step, pose, np.zeros(2), 0.5)
            out.update({s.t_taken: s.target_uv for s in vision.deliver(step)})
        return out

    every = frames(None)
    kept = frames(SensorFaults(sc.faults, sc.cameras, DT, fault_rng(1)))
    assert set(kept) <= set(every)
    for t, b in kept.items():
        np.testing.assert_array_equal(b, every[t])
    assert len(kept) / len(every) == pytest.approx(0.8, abs=0.08)


def test_the_controller_reads_quantised_encoders_in_every_call_and_sample():
    """4096 counts per revolution: every wheel angle and θ3 the controller is given is a whole count."""
    sc = replace(SC, faults=replace(Faults(), encoder_counts=4096))
    q = 2.0 * math.pi / 4096
    sim = Simulation(sc, seed_streams(0)[1])
    readings = []
    for _ in range(200):
        t, enc, samples = sim.next_call()
        readings += [enc.wheel_angles, [enc.theta3]] + [s.encoders.wheel_angles for s in samples]
        sim.apply(Command(t, (1.0, 1.2), math.radians(40.0), 0.0))
    values = np.concatenate([np.ravel(r) for r in readings])
    assert np.abs(values).max() > 10 * q  # the wheels turned
    np.testing.assert_allclose(values / q, np.round(values / q), atol=1e-6)


def test_faults_are_off_by_default_and_a_bad_one_is_one_clear_error():
    assert not Faults().any and Simulation(SC, seed_streams(0)[1]).faults is None
    with pytest.raises(ScenarioError, match=r"faults.occlusion_s: element 0 must not exceed element 1"):
        parse_scenario("[faults]\nocclusion_s = [7.0, 6.0]\n")
    with pytest.raises(ScenarioError, match=r"faults.camera_bump_camera: no camera 2; there are 2"):
        parse_scenario("[faults]\ncamera_bump_deg = 1.0\ncamera_bump_camera = 2\n")


FAULTS = {  # the realistic magnitudes, each on its own, on trial 0 of the default sweep
    "camera bump 2° at 10 s": {"camera_bump_deg": 2.0, "camera_bump_at_s": 10.0},
    "5 % outlier blobs": {"outlier_rate": 0.05},
    "20 % dropped frames": {"frame_drop": 0.2},
    "B hidden 8–9 s (approach)": {"occlusion_s": (8.0, 9.0)},
    "2048-count encoders": {"encoder_counts": 2048},
    "latency jitter 50 ms": {"latency_jitter_s": 0.05},
}


@pytest.mark.parametrize("name", list(FAULTS))
def test_the_maneuver_copes_with_each_fault_on_its_own(name):
    """Before the controller coped (same trial): the bump aborted (C could not be refitted: 'focal length not
    observable'), 1 s of B hidden ended lost-target, quantised encoders timed out (a step's wheel feedback
    hunted within a count; the engage tolerance was below one count), dropped frames started a re-sweep by
    the wall (a first gate, without B's jump, took the arm's move during a gap for a bump: 9 mm into the
    surface). Now each engages inside half of Table 1, off the surface; the bump with one extra sweep, the
    outliers rejected by the gate."""
    spec = load_spec(Path(__file__).parents[1] / "scenarios" / "sweep_default.toml", 1, None, [])
    ((_, sc),) = list(trial_scenarios(spec, [0]))
    sc = replace(sc, faults=replace(Faults(), **FAULTS[name]))
    result = simulate(sc)
    rec = result_record(result)
    assert rec["status"] == "engaged", rec["message"]
    e = rec["error_mm"]
    assert abs(e["normal"]) < 1.0 and abs(e["tangent_h"]) < 0.25 and abs(e["tangent_v"]) < 0.25, e
    assert rec["penetration_mm"] < 0.5
    d = result.diagnostics
    assert d["resweeps"] == (1 if "bump" in name else 0)
    if "outlier" in name:
        assert d["cue_rejections"] > 100  # measured 289 of ≈ 6000 cue detections (5 %: ≈ 300)
    if "encoder" in name or "jitter" in name:
        assert d["cue_rejections"] == 0  # a clean run: the gate must not bite


def test_a_late_re_solve_does_not_carry_the_arm_past_its_goal():
    """Trial 109 of the 20 % dropped-frames sweep: a re-solve arrived late in the engagement, nearer than the
    plan's goal, while the arm still moved toward it; the upgraded quintic, keeping its remaining time, passed
    θ3* and put the tip 13.5 mm into the surface (``unsafe``; 1.02 mm on trial 43). The upgrade now stops in
    time (``Quintic.replan``): engaged, 0.05 mm deep (measured)."""
    spec = load_spec(Path(__file__).parents[1] / "scenarios" / "sweep_default.toml", 110, 0,
                     ["faults.frame_drop=0.2"])
    ((_, sc),) = list(trial_scenarios(spec, [109]))
    rec = result_record(simulate(sc))
    assert rec["status"] == "engaged", rec["message"]
    assert rec["penetration_mm"] < 0.2
