"""Focal length from the sweep's perspective: the f0 error's effect on flattening removed."""

import math

import numpy as np
import pytest

from ncsm.csm import Flatten, Moments, estimate, estimate_focal, initial_from_camera, project
from ncsm.errors import EstimationError
from ncsm.kinematics import arm_points, tip_point
from ncsm.scenario import Scenario
from ncsm.sensors.camera import CameraModel
from ncsm.sensors.camera import project as pinhole

SC = Scenario()
ARM = SC.arm
CAM = CameraModel.from_config(SC.cameras[0])
THETA_T = math.asin((0.42 - ARM.pivot[2]) / ARM.length)
REF = tip_point(THETA_T, ARM.pivot, ARM.length)
TRUE_IMAGE = pinhole(CAM, REF)[0] - CAM.principal_px


def _samples(n=60, sigma=0.0, seed=0):
    theta = np.linspace(*np.radians(ARM.limits_deg), n)
    P = arm_points(theta, ARM.pivot, np.asarray(ARM.cues)).reshape(-1, 3)
    x = pinhole(CAM, P)[0] - CAM.principal_px
    return P, x + np.random.default_rng(seed).normal(0.0, sigma, x.shape)


INITIAL = initial_from_camera(CAM.R_KC, CAM.p_KO, CAM.focal_px, 1.2)


@pytest.mark.parametrize("f0_scale", [0.9, 1.1])
def test_ten_percent_f0_error_removed_noise_free(f0_scale):
    P, x = _samples()
    plain = estimate(P, x, initial=INITIAL, flatten=Flatten(CAM.focal_px * f0_scale, REF))
    plain_err = np.linalg.norm(project(plain.C, REF) - TRUE_IMAGE)
    res = estimate_focal(Moments.of(P, x), INITIAL, REF, CAM.focal_px * f0_scale)
    err = np.linalg.norm(project(res.fit.C, REF) - TRUE_IMAGE)
    assert res.focal_px == pytest.approx(CAM.focal_px, rel=1e-3)
    assert err < 0.02  # the requirement for a 10 % f0 error
    assert plain_err > 10 * err  # with the nominal f0 alone it is an order of magnitude worse (measured ~0.1-0.2 px)


def test_focal_estimate_with_noise_is_within_half_a_percent():
    P, x = _samples(n=120, sigma=0.1, seed=3)
    res = estimate_focal(Moments.of(P, x), INITIAL, REF, CAM.focal_px * 1.05)
    assert res.focal_px == pytest.approx(CAM.focal_px, rel=5e-3)


def test_focal_not_observable_without_depth_spread():
    # Samples all at one camera depth: flattening factors are all 1 whatever f is, so f is not observable.
    grid = np.array([[a, b] for a in (-0.1, 0.0, 0.1) for b in (-0.1, 0.05, 0.1)])
    P = CAM.p_KO + 1.2 * CAM.R_KC[:, 2] + grid @ CAM.R_KC[:, :2].T
    x = pinhole(CAM, P)[0] - CAM.principal_px
    with pytest.raises(EstimationError):
        estimate_focal(Moments.of(P, x), INITIAL, REF, CAM.focal_px)
