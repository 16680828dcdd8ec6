"""The model h*(P, C) (paper §3, Skaar et al.): formula, Jacobians, geometry, camera conversion."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ncsm.csm import (
    initial_from_camera,
    jacobian_C,
    jacobian_P,
    model_matrix,
    optical_axis,
    project,
    quaternion_from_rotation,
    rotation,
    scale,
)
from ncsm.geometry import look_at_rotation
from ncsm.sensors.camera import CameraModel, to_camera_frame
from ncsm.sensors.camera import project as pinhole

finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
C_strategy = arrays(np.float64, 6, elements=finite).filter(lambda C: np.linalg.norm(C[:4]) > 0.1)
P_strategy = arrays(np.float64, (5, 3), elements=finite)
SETTINGS = settings(max_examples=40, deadline=None)


def paper_formula(C, P):
    """h* exactly as printed in the paper / Skaar et al."""
    c1, c2, c3, c4, c5, c6 = C
    X, Y, Z = P[..., 0], P[..., 1], P[..., 2]
    x = (c1**2 + c2**2 - c3**2 - c4**2) * X + 2 * (c2 * c3 + c1 * c4) * Y + 2 * (c2 * c4 - c1 * c3) * Z + c5
    y = 2 * (c2 * c3 - c1 * c4) * X + (c1**2 - c2**2 + c3**2 - c4**2) * Y + 2 * (c3 * c4 + c1 * c2) * Z + c6
    return np.stack([x, y], axis=-1)


@SETTINGS
@given(C_strategy, P_strategy)
def test_project_is_the_paper_formula(C, P):
    np.testing.assert_allclose(project(C, P), paper_formula(C, P), rtol=1e-12, atol=1e-12)


@SETTINGS
@given(C_strategy, P_strategy)
def test_jacobians_match_central_differences(C, P):
    h = 1e-6
    num_C = np.stack([(project(C + h * e, P) - project(C - h * e, P)) / (2 * h) for e in np.eye(6)], axis=-1)
    num_P = np.stack(
        [(project(C, P + h * e) - project(C, P - h * e)) / (2 * h) for e in np.eye(3)], axis=-1
    )
    np.testing.assert_allclose(jacobian_C(C, P), num_C, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(jacobian_P(C, P), num_P, rtol=1e-6, atol=1e-7)


@SETTINGS
@given(C_strategy)
def test_matrix_is_scaled_rotation_rows_and_sign_of_q_is_irrelevant(C):
    R = rotation(C)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(model_matrix(C), scale(C) * R[:, :2].T, atol=1e-12 * scale(C))
    A = model_matrix(C)
    r3 = np.cross(A[0], A[1])
    np.testing.assert_allclose(optical_axis(C), r3 / np.linalg.norm(r3), atol=1e-12)
    C_neg = np.concatenate([-C[:4], C[4:]])
    np.testing.assert_allclose(model_matrix(C_neg), A, atol=1e-12)


@SETTINGS
@given(arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 0.1))
def test_quaternion_round_trip(q):
    q = q / np.linalg.norm(q)
    back = quaternion_from_rotation(rotation(q))
    assert back[0] >= 0
    assert abs(back @ q) == pytest.approx(1.0, abs=1e-12)  # ±q: the same rotation
    np.testing.assert_allclose(rotation(back), rotation(q), atol=1e-12)


@pytest.mark.parametrize("angle", [np.pi, np.pi - 1e-9, 1e-12, 2.0])
def test_quaternion_near_half_turn_and_identity(angle):
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    q = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
    np.testing.assert_allclose(rotation(quaternion_from_rotation(rotation(q))), rotation(q), atol=1e-12)


def test_batched_shapes_broadcast():
    rng = np.random.default_rng(0)
    C = rng.normal(size=(4, 1, 6))
    P = rng.normal(size=(7, 3))
    assert project(C, P).shape == (4, 7, 2)
    assert jacobian_C(C, P).shape == (4, 7, 2, 6)
    assert jacobian_P(C, P).shape == (4, 7, 2, 3)
    np.testing.assert_allclose(project(C, P)[2, 5], project(C[2, 0], P[5]), atol=1e-12)
    np.testing.assert_allclose(jacobian_C(C, P)[1, 3], jacobian_C(C[1, 0], P[3]), atol=1e-12)


def test_initial_from_camera_is_the_pinhole_on_the_reference_depth_plane():
    p_KO = np.array([-0.35, 0.25, 0.9])
    R_KC = look_at_rotation(p_KO, [1.6, 0.0, 0.4])
    cam = CameraModel(R_KC, p_KO, 1000.0, np.array([639.5, 479.5]), (1280, 960))
    Z_r = 1.7
    C = initial_from_camera(R_KC, p_KO, 1000.0, Z_r)
    rng = np.random.default_rng(1)
    p_C = np.column_stack([rng.uniform(-0.6, 0.6, 20), rng.uniform(-0.4, 0.4, 20), np.full(20, Z_r)])
    P = p_C @ R_KC.T + p_KO
    np.testing.assert_allclose(to_camera_frame(cam, P)[:, 2], Z_r, atol=1e-12)
    np.testing.assert_allclose(project(C, P), pinhole(cam, P)[0] - cam.principal_px, atol=1e-9)
    np.testing.assert_allclose(optical_axis(C), R_KC[:, 2], atol=1e-12)
    assert scale(C) == pytest.approx(1000.0 / Z_r)
    off_plane = P[:1] + 0.3 * R_KC[:, 2]  # deeper: the orthographic model is no longer the pinhole
    assert np.linalg.norm(project(C, off_plane) - (pinhole(cam, off_plane)[0] - cam.principal_px)) > 1.0
    with pytest.raises(ValueError):
        initial_from_camera(R_KC, p_KO, 1000.0, 0.0)
