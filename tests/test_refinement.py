"""On-line refinement of the base's image Jacobian (control/refinement.py): a Broyden update with safeguards.

Synthetic look-then-move iterations on a linear camera-space error e(θ) = e0 + J_true θ, with the
steps Δθ = −(P J)⁺ P e of a strategy that inverts the projection P of J (here the trace-normal rows of
two cameras, as servo-trace does: one 2×2 with rows 8.5° apart, condition number 13, so a 20 % error in
the nominal J makes the steps overshoot for 27 % of random draws)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncsm.control.refinement import SecantJacobian, SecantStep
from ncsm.smallmat import lstsq

P_KB = np.array([0.7, 0.0, 0.4])
I4 = np.eye(4)  # a strategy that inverts all of J (servo-trace's pinv reduction)


def _problem(rng: np.random.Generator, wrong: float):
    """A true 4×2 J (px/rad, the scale of the default platform's), a nominal one 20 % off, trace normals."""
    J_true = np.array([[-30.0, 28.0], [60.0, 61.0], [-27.0, 31.0], [58.0, 59.0]])
    J_nom = J_true * (1.0 + wrong * rng.uniform(-1.0, 1.0, size=J_true.shape))
    P = np.zeros((2, 4))
    P[0, 0:2] = np.array([0.996, 0.087]) / np.hypot(0.996, 0.087)  # camera 0's trace normal (unit)
    P[1, 2:4] = np.array([0.999, -0.035]) / np.hypot(0.999, -0.035)
    return J_true, J_nom, P


def _iterate(J_true, J_nom, P, refine: bool, steps: int, noise_px: float = 0.0, rng=None):
    """Look-then-move on the linear model; returns the |Pe| after each step."""
    ref = SecantJacobian() if refine else None
    theta = np.zeros(2)
    e0 = np.array([3.0, -2.0, 2.5, -1.5])
    b = e0 + J_true @ theta
    out = []
    for _ in range(steps):
        J = ref.jacobian(J_nom, P_KB) if ref else J_nom
        d = -lstsq(P @ J, P @ b)
        theta = theta + d
        b_new = e0 + J_true @ theta
        if noise_px and rng is not None:
            b_new = b_new + rng.normal(0.0, noise_px, 4)
        if ref:
            ref.update(J_nom, P_KB, SecantStep(d, b_new - b, np.sqrt(2) * noise_px), P)
        b = b_new
        out.append(float(np.max(np.abs(P @ (e0 + J_true @ theta)))))
    return out, ref


def test_refinement_converges_where_a_20_percent_wrong_nominal_jacobian_does_not():
    """With the nominal J 20 % off, the steps' error map I − PJ_true(PJ_nom)⁻¹ has spectral radius > 1 for
    this draw (2.1, checked): without refinement the error grows; with it, |Pe| falls below 1e-6 px in ≤ 8 steps."""
    rng = np.random.default_rng(5)
    J_true, J_nom, P = _problem(rng, 0.2)
    M = np.eye(2) - (P @ J_true) @ np.linalg.inv(P @ J_nom)
    assert max(abs(np.linalg.eigvals(M))) > 1.0  # the case the issue describes: steps overshoot
    plain, _ = _iterate(J_true, J_nom, P, refine=False, steps=8)
    refined, ref = _iterate(J_true, J_nom, P, refine=True, steps=8)
    assert plain[-1] > plain[0]
    assert refined[-1] < 1e-6
    assert ref.updates >= 2


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_refinement_never_does_worse_than_nominal_over_random_20_percent_errors(seed):
    """Over random 20 % errors, refined look-then-move reaches 1e-3 px within 10 steps whenever the nominal
    one reaches it at all."""
    J_true, J_nom, P = _problem(np.random.default_rng(seed), 0.2)
    plain, _ = _iterate(J_true, J_nom, P, refine=False, steps=10)
    refined, _ = _iterate(J_true, J_nom, P, refine=True, steps=10)
    if plain[-1] < 1e-3:
        assert refined[-1] < 1e-3


def test_secant_condition_holds_after_an_update():
    """Broyden's update makes the refined J map the step onto the measured image change exactly."""
    J_true, J_nom, _ = _problem(np.random.default_rng(1), 0.1)
    ref = SecantJacobian()
    s = np.array([0.02, -0.01])
    assert ref.update(J_nom, P_KB, SecantStep(s, J_true @ s, 0.01), I4)
    np.testing.assert_allclose(ref.jacobian(J_nom, P_KB) @ s, J_true @ s, rtol=1e-12)


def test_only_the_rows_the_strategy_inverts_are_learned():
    """With the trace-normal projection, image motion along the traces (large, but not what the strategy
    inverts) leaves P J as it was when the normal components match; a normal mismatch is corrected in P's
    rows and nothing else changes (the secant condition holds in P's rows)."""
    J_true, J_nom, P = _problem(np.random.default_rng(2), 0.2)
    along = np.zeros(4)
    along[0:2] = [-P[0, 1], P[0, 0]]  # camera 0's trace direction
    ref = SecantJacobian()
    s = np.array([0.02, -0.01])
    y = J_nom @ s + 5.0 * along  # the normals saw exactly what the nominal J predicted
    assert ref.update(J_nom, P_KB, SecantStep(s, y, 0.001), P)
    np.testing.assert_allclose(P @ ref.jacobian(J_nom, P_KB), P @ J_nom, atol=1e-12)
    ref = SecantJacobian()
    assert ref.update(J_nom, P_KB, SecantStep(s, J_true @ s, 0.001), P)
    J = ref.jacobian(J_nom, P_KB)
    np.testing.assert_allclose(P @ J @ s, P @ J_true @ s, rtol=1e-12)
    residual_space = np.eye(4) - P.T @ P  # directions P does not see
    np.testing.assert_allclose(residual_space @ J, residual_space @ J_nom, atol=1e-12)


def test_a_step_lost_in_the_noise_is_refused():
    """A step whose predicted image motion is below min_snr × its noise teaches nothing: J stays nominal."""
    J_true, J_nom, _ = _problem(np.random.default_rng(1), 0.1)
    ref = SecantJacobian(min_snr=20.0)
    s = np.array([1e-4, 1e-4])  # ≈ 0.01 px of image motion
    assert not ref.update(J_nom, P_KB, SecantStep(s, J_true @ s + 0.05, 0.01), I4)
    assert ref.refused == 1 and ref.jacobian(J_nom, P_KB) is J_nom


def test_a_step_of_few_encoder_counts_is_refused():
    """Quantised wheel encoders (2048 counts: 3.07 mrad) know a step's wheel turns to within a count: a step
    of 10 counts is refused (min_snr 20), one of 40 counts is used, whatever the images say. Platform-free
    case of `[faults] encoder_counts = 2048`, where 10 of 200 default trials ended `unconverged` before."""
    J_true, J_nom, _ = _problem(np.random.default_rng(1), 0.1)
    count = 2.0 * np.pi / 2048
    for n_counts, used in ((10, False), (40, True)):
        s = np.array([n_counts * count, n_counts * count])
        ref = SecantJacobian(min_snr=20.0)
        assert ref.update(J_nom, P_KB, SecantStep(s, J_true @ s, 0.001, count_rad=count), I4) is used


def test_correction_is_bounded_and_degenerate_updates_are_refused():
    """A wild measurement moves J by at most max_correction·‖J_nom‖; one that would make J's columns
    parallel (condition number up more than tenfold) is refused."""
    _, J_nom, _ = _problem(np.random.default_rng(1), 0.1)
    ref = SecantJacobian(max_correction=0.5)
    s = np.array([0.02, 0.0])
    assert ref.update(J_nom, P_KB, SecantStep(s, np.array([1e3, -1e3, 1e3, -1e3]), 0.01), I4)
    assert ref.correction == pytest.approx(0.5 * np.linalg.norm(J_nom), rel=1e-12)
    ref2 = SecantJacobian()
    J_close = np.array([[50.0, 45.0], [10.0, 12.0], [48.0, 44.0], [11.0, 13.0]])  # columns 5° apart
    s2 = np.array([0.01, 0.0])
    y_parallel = J_close[:, 1] * 0.01  # column 0 would become column 1: singular
    assert not ref2.update(J_close, P_KB, SecantStep(s2, y_parallel, 1e-4), I4)
    assert ref2.refused == 1


def test_correction_is_forgotten_far_from_where_it_was_learned():
    """After B moved more than reset_distance_m in K, the nominal J is the better prior: E is dropped."""
    J_true, J_nom, _ = _problem(np.random.default_rng(1), 0.1)
    ref = SecantJacobian(reset_distance_m=0.1)
    s = np.array([0.02, -0.01])
    ref.update(J_nom, P_KB, SecantStep(s, J_true @ s, 0.01), I4)
    assert ref.jacobian(J_nom, P_KB + 0.05) is not J_nom
    assert ref.jacobian(J_nom, P_KB + np.array([0.2, 0.0, 0.0])) is J_nom
    assert ref.correction == 0.0
