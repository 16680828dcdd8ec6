"""The calibrated baseline (``[control] method = "calibrated"``): its geometry, and what trusting the model costs."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncsm.belief import make_belief
from ncsm.control.calibrated import NominalCameraModels
from ncsm.record import result_record
from ncsm.scenario import Scenario
from ncsm.sensors.camera import project
from ncsm.sim import seed_streams, simulate

EXACT = {"arm_length_error": 0.0, "pivot_error": (0.0, 0.0, 0.0), "focal_error": 0.0,
         "camera_position_error": 0.0, "camera_rotation_error_deg": 0.0}


def _scenario(method: str, **model) -> Scenario:
    """The default scenario with noise-free vision and the given nominal-model errors (the rest exact)."""
    sc = Scenario()
    return replace(sc, control=replace(sc.control, method=method), vision=replace(sc.vision, noise_px=0.0),
                   model=replace(sc.model, **{**EXACT, **model}))


def _models(distortion: tuple[float, float] = (0.0, 0.0)) -> NominalCameraModels:
    sc = Scenario()
    sc = replace(sc, cameras=tuple(replace(c, distortion=distortion) for c in sc.cameras))
    return NominalCameraModels(make_belief(sc, seed_streams(0)[0]))


@settings(max_examples=40, deadline=None)
@given(x=st.floats(1.0, 2.5), y=st.floats(-0.3, 0.3), z=st.floats(0.2, 0.7), k1=st.floats(-0.2, 0.0))
def test_triangulation_inverts_the_nominal_projection(x, y, z, k1):
    """locate(project(P)) = P through the nominal cameras, with radial distortion too (round trip, 1 µm)."""
    models = _models((k1, 0.0))
    P = np.array([x, y, z])
    b_uv = np.array([project(cam, P)[0] for cam in models.b.cameras])
    assert np.allclose(models.locate(b_uv), P, atol=1e-6)


def test_a_point_on_the_nominal_trace_has_no_trace_distance_and_its_joint_angle():
    """B's image exactly on the nominal tip's image at θ3 = 0.3 rad: δ = 0 (to the polyline's sag) and θ = 0.3;
    moved 0.5 px along the image normal of the trace: |δ| = 0.5 px."""
    models = _models()
    theta = 0.3
    P = models.b.arm.tip(theta)
    b_uv = np.array([project(cam, P)[0] for cam in models.b.cameras])
    p_KB, closest, delta, th, row = models.perceive(b_uv, with_rows=True)
    assert np.allclose(p_KB, P, atol=1e-9)
    assert np.all(np.abs(delta) < 1e-6) and np.allclose(th, theta, atol=1e-7)
    assert np.allclose(row, b_uv, atol=1e-5)  # the trace crosses B's row at B itself
    tangent = np.array([project(cam, models.b.arm.tip(theta + 1e-6))[0] for cam in models.b.cameras]) - b_uv
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1) / np.hypot(tangent[:, 0], tangent[:, 1])[:, None]
    _, _, delta, _, _ = models.perceive(b_uv + 0.5 * normal, with_rows=False)
    assert np.allclose(np.abs(delta), 0.5, atol=1e-6)


def test_the_baseline_takes_theta3_from_the_nominal_inverse_kinematics():
    models = _models()
    P = np.array([1.6, 0.0, 0.45])
    b_uv = np.array([project(cam, P)[0] for cam in models.b.cameras])
    arm = models.b.arm
    assert models.solve_joint(b_uv) == pytest.approx(math.asin((0.45 - arm.pivot[2]) / arm.length), abs=1e-9)


@pytest.mark.parametrize("method", ["csm", "calibrated"])
def test_with_exact_nominal_models_every_method_engages_within_a_tenth_of_a_millimetre(method):
    """Default scenario, σ = 0, every model error 0. Measured |A − B|: csm 0.017 mm, calibrated 0.017 mm."""
    rec = result_record(simulate(_scenario(method)))
    assert rec["status"] == "engaged", rec["message"]
    assert rec["error_mm"]["norm"] < 0.1


def test_a_one_degree_camera_error_ruins_the_calibrated_baseline_but_not_csm():
    """Cameras rotated by uniform ±1° about each axis (seed 0), nothing else wrong, σ = 0. Measured |A − B|:
    calibrated 110.1 mm (normal 98.9 mm), csm 0.022 mm. Bounds: calibrated > 1 mm as the issue asks and
    above 50 mm (half the measured miss: the geometry, not the noise, sets it); csm inside 0.1 mm."""
    calibrated = result_record(simulate(_scenario("calibrated", camera_rotation_error_deg=1.0)))
    csm = result_record(simulate(_scenario("csm", camera_rotation_error_deg=1.0)))
    assert calibrated["status"] == "engaged" and csm["status"] == "engaged"
    assert calibrated["error_mm"]["norm"] > 50.0
    assert csm["error_mm"]["norm"] < 0.1


def test_the_calibrated_baseline_neither_sweeps_nor_probes():
    res = simulate(_scenario("calibrated"))
    labels = [p for _, p in res.phases]
    assert labels[0] == "approach" and labels[-1] == "engage"
    assert "sweep" not in labels and "probe" not in labels
    assert res.diagnostics["C"] is None
