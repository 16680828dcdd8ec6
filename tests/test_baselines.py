"""The baselines (``[control] method = "calibrated"`` and ``"ibvs"``): their geometry, and what trusting the
nominal model costs."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncsm.belief import make_belief
from ncsm.control.calibrated import NominalCameraModels
from ncsm.control.ibvs import adaptive_gain, interaction_matrix, tip_images
from ncsm.geometry import world_to_cart_point
from ncsm.kinematics import arc_step
from ncsm.record import result_record
from ncsm.scenario import Scenario
from ncsm.sensors.camera import camera_table, project
from ncsm.sim import seed_streams, simulate

METHODS = ("csm", "calibrated", "ibvs")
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
    assert np.allclose(p_KB, P, atol=1e-9) and np.allclose(closest, b_uv, atol=1e-5)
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


@pytest.mark.parametrize("method", METHODS)
def test_with_exact_nominal_models_every_method_engages_within_a_tenth_of_a_millimetre(method):
    """Default scenario, σ = 0, every model error 0. Measured |A − B|: csm 0.017 mm, calibrated 0.017 mm,
    ibvs 0.016 mm."""
    rec = result_record(simulate(_scenario(method)))
    assert rec["status"] == "engaged", rec["message"]
    assert rec["error_mm"]["norm"] < 0.1


def test_a_one_degree_camera_error_ruins_the_calibrated_baseline_but_not_csm():
    """Cameras rotated by uniform ±1° about each axis (seed 0), nothing else wrong, σ = 0. Measured |A − B|:
    calibrated 110.1 mm (normal 98.9 mm), ibvs 0.696 mm, csm 0.022 mm. Bounds: calibrated > 1 mm as the issue
    asks and above 50 mm (half the measured miss: the geometry, not the noise, sets it); csm inside 0.1 mm;
    ibvs between them (its tip feature leans on the nominal cameras), within 2× of its measured value."""
    err = {m: result_record(simulate(_scenario(m, camera_rotation_error_deg=1.0))) for m in METHODS}
    assert all(rec["status"] == "engaged" for rec in err.values()), {m: r["message"] for m, r in err.items()}
    assert err["calibrated"]["error_mm"]["norm"] > 50.0
    assert err["csm"]["error_mm"]["norm"] < 0.1
    assert 0.35 < err["ibvs"]["error_mm"]["norm"] < 1.4


@pytest.mark.parametrize(("method", "last"), [("calibrated", "engage"), ("ibvs", "ibvs")])
def test_the_baselines_neither_sweep_nor_probe_nor_estimate(method, last):
    res = simulate(_scenario(method))
    labels = [p for _, p in res.phases]
    assert labels[0] == "approach" and labels[-1] == last
    assert "sweep" not in labels and "probe" not in labels
    assert res.diagnostics["C"] is None


# ---------------------------------------------------------------- IBVS


def _exact_belief():
    return make_belief(replace(Scenario(), model=replace(Scenario().model, **EXACT)), seed_streams(0)[0])


@settings(max_examples=30, deadline=None)
@given(x=st.floats(0.8, 3.0), y=st.floats(-0.5, 0.5), z=st.floats(0.2, 0.7), theta3=st.floats(-0.3, 0.8))
def test_the_interaction_matrix_is_the_derivative_of_the_projected_error(x, y, z, theta3):
    """L = ∂(s_tip − s_B)/∂(θ_left, θ_right, θ3) against central differences of the pinhole projection of B
    (after the wheels turn by ±h, the cart moving on its arc) and of the tip (θ3 ± h): 1e-4 relative."""
    belief = _exact_belief()
    cams, arm = camera_table(belief.cameras), belief.arm
    r, b = belief.wheel_radius, belief.track
    p_KB = np.array([x, y, z])
    dtip = arm.length * np.array([-math.sin(theta3), 0.0, math.cos(theta3)])
    L = interaction_matrix(cams, p_KB, arm.tip(theta3), dtip, r, b)

    def e(q: np.ndarray) -> np.ndarray:
        dx, dy, dphi = arc_step(0.0, 0.0, 0.0, q[0], q[1], r, b)
        B_now = world_to_cart_point(dx, dy, dphi, p_KB)
        return np.concatenate([project(cam, arm.tip(theta3 + q[2]))[0] - project(cam, B_now)[0]
                               for cam in belief.cameras])

    h = 1e-6
    numeric = np.column_stack([(e(h * k) - e(-h * k)) / (2 * h) for k in np.eye(3)])
    assert np.allclose(L, numeric, rtol=1e-4, atol=1e-4 * np.abs(numeric).max())


def test_the_tip_image_is_exact_with_exact_cameras_and_arm():
    belief = _exact_belief()
    arm, theta3 = belief.arm, 0.27
    cues_uv = np.stack([project(cam, arm.cues(theta3))[0] for cam in belief.cameras])
    truth = np.stack([project(cam, arm.tip(theta3))[0] for cam in belief.cameras])
    assert np.allclose(tip_images(belief.cameras, cues_uv, arm.cues(theta3), arm.tip(theta3)), truth, atol=1e-9)


def test_the_adaptive_gain_runs_from_its_value_at_zero_to_its_value_far_away_with_its_slope():
    gain = (0.5, 2.0, 1.0)
    assert adaptive_gain(0.0, gain) == pytest.approx(0.5)
    assert adaptive_gain(1e3, gain) == pytest.approx(2.0)
    h = 1e-7
    assert (adaptive_gain(h, gain) - adaptive_gain(0.0, gain)) / h == pytest.approx(1.0, rel=1e-5)
    assert adaptive_gain(3.0, (2.0, 2.0, 1.0)) == 2.0  # constant gain: exactly λ
