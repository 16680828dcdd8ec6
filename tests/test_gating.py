"""The controller's cue gate (control/gating.py): spurious blobs out, a moved camera noticed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ncsm.control.gating import CueGate
from ncsm.sensors.vision import Encoders, VisualSample

N_CAM, N_CUES = 2, 3
F_PX, R_M, Z_M = 1000.0, (0.36, 0.43, 0.49), 1.5  # a cue on a circle of radius R seen from Z, f px


def _true_cues(theta3: float) -> np.ndarray:
    """(n_cam, n_cues, 2): each cue's image on its circle about the pivot (a side view, both cameras alike
    but for an offset)."""
    uv = np.empty((N_CAM, N_CUES, 2))
    for j in range(N_CAM):
        for m, r in enumerate(R_M):
            uv[j, m] = [600.0 + 80.0 * j + F_PX * r * math.cos(theta3) / Z_M, 500.0 - F_PX * r * math.sin(theta3) / Z_M]
    return uv


def _sample(t: float, theta3: float, cues: np.ndarray) -> VisualSample:
    enc = Encoders(t=t, wheel_angles=np.zeros(2), theta3=theta3)
    return VisualSample(t, t + 0.1, cues, np.full((N_CAM, 2), 300.0), enc, True)


def _sweep(n: int = 120) -> list[tuple[float, float]]:
    """(t, θ3) of a sweep from 50° to −20° at 30 Hz (a quintic's speed profile, peak ≈ 0.55 rad/s)."""
    out = []
    for k in range(n):
        s = k / (n - 1)
        out.append((k / 30.0, math.radians(50.0 - 70.0 * (10 * s**3 - 15 * s**4 + 6 * s**5))))
    return out


def test_clean_detections_of_a_sweeping_arm_all_pass_and_the_prediction_is_sub_pixel():
    """σ = 0.2 px noise on a 4 s sweep: nothing is rejected (3 px gate), and the prediction from the last two
    sightings stays within 2 px of the next true image (measured 1.56 px: the two sightings' noise over a
    small Δθ3 where the sweep starts and ends, extrapolated over a larger one)."""
    rng = np.random.default_rng(0)
    gate = CueGate(N_CAM, N_CUES, 3.0, 5)
    worst = 0.0
    for t, th in _sweep():
        if t > 0.1:
            worst = max(worst, float(np.nanmax(np.abs(gate.predict(th) - _true_cues(th)))))
        out, moved = gate.filter(_sample(t, th, _true_cues(th) + rng.normal(0.0, 0.2, (N_CAM, N_CUES, 2))))
        assert moved == [] and np.isfinite(out.cues_uv).all()
    assert gate.rejections == 0 and worst < 2.0


def test_spurious_blobs_beyond_the_gate_are_rejected_and_the_rest_kept():
    """5 % of the detections replaced by a blob 5–15 px away: every one of them rejected, no clean one."""
    rng = np.random.default_rng(1)
    gate = CueGate(N_CAM, N_CUES, 3.0, 5)
    planted = caught = wrongly = 0
    for t, th in _sweep(300):
        cues = _true_cues(th) + rng.normal(0.0, 0.1, (N_CAM, N_CUES, 2))
        bad = rng.random((N_CAM, N_CUES)) < 0.05
        if t < 0.2:
            bad[:] = False  # the tracks start on clean sightings
        angle = rng.uniform(0, 2 * math.pi, bad.shape)
        r = rng.uniform(5.0, 15.0, bad.shape)
        cues[bad] += np.stack([r * np.cos(angle), r * np.sin(angle)], axis=-1)[bad]
        out, _ = gate.filter(_sample(t, th, cues))
        rejected = np.isnan(out.cues_uv[..., 0])
        planted += int(bad.sum())
        caught += int((rejected & bad).sum())
        wrongly += int((rejected & ~bad).sum())
    assert planted > 50 and caught == planted and wrongly == 0


def test_a_cue_rejected_reset_frames_in_a_row_restarts_where_it_is_seen():
    """A first sighting 20 px off (nothing to tell it from the truth yet) is accepted; the true images after
    it are rejected 4 times; the 5th (reset_frames) restarts the track on them, and it follows the truth."""
    gate = CueGate(N_CAM, N_CUES, 3.0, 5)
    th = math.radians(30.0)
    first = _true_cues(th)
    first[0, 1] += [20.0, 0.0]
    gate.filter(_sample(0.0, th, first))
    kept = []
    for k in range(1, 9):
        out, _ = gate.filter(_sample(k / 30.0, th, _true_cues(th)))
        kept.append(bool(np.isfinite(out.cues_uv[0, 1, 0])))
    assert kept == [False] * 4 + [True] * 4


def test_a_camera_moved_when_its_cues_and_b_jumped_alike_and_only_then():
    """At t = 2 s camera 1's images shift by (0, 35) px (a 2° bump at f = 1000 px) while the arm sweeps and B
    jumps alike: reported at that frame, once, camera 0 never, and the cue tracks follow (nothing rejected
    after). The same cue jump with B where it was (e.g. frames lost while the arm swung on): not a move;
    independent blobs at every cue of a camera with B jumping: not a move either."""
    def run(shift_b: bool, blobs: bool) -> tuple[list, int]:
        rng = np.random.default_rng(2)
        gate = CueGate(N_CAM, N_CUES, 3.0, 5)
        reports = []
        for t, th in _sweep():
            cues = _true_cues(th)
            jump = np.zeros((N_CAM, 2))
            if t >= 2.0:
                if blobs:  # every cue of camera 1 replaced by a blob 5–15 px away, each its own way
                    a, r = rng.uniform(0, 2 * math.pi, N_CUES), rng.uniform(5.0, 15.0, N_CUES)
                    cues[1] += np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
                else:
                    cues[1] += [0.0, 35.0]
                if shift_b and t < 2.0 + 1 / 60:
                    jump[1] = [0.0, 35.0]  # B's jump shows once: the next frames' expectation includes it
            _, moved = gate.filter(_sample(t, th, cues), lambda jump=jump: jump)
            reports += moved
        return reports, gate.rejections

    reports, rejections = run(shift_b=True, blobs=False)
    assert reports == [(1, pytest.approx(2.0, abs=1 / 30))] and rejections == 0
    reports, rejections = run(shift_b=False, blobs=False)
    assert reports == [] and rejections == 4 * N_CUES  # rejected until the tracks restart on the 5th frame
    assert run(shift_b=True, blobs=True)[0] == []
