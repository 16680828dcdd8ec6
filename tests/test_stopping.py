"""The base's stop rule (control/stopping.py): stop on evidence, with a physical tolerance."""

from __future__ import annotations

import numpy as np
import pytest

from ncsm.control.phases import next_step_scale
from ncsm.control.stopping import Evidence, StopRule, standard_error

LIMIT_MM = (1.0, 0.25)
MM_PER_PX = np.array([5.0, 0.5])  # (normal, tangent) mm per px of error: the default platform's order


def _look(error_px: float, se_px: float, rule: StopRule) -> Evidence:
    return Evidence(error_px, rule.resolution(se_px), MM_PER_PX * error_px)


def test_below_tolerance_px_converges_whatever_the_noise_if_it_maps_under_converged_mm():
    """0.005 px → 0.025 mm normal: converged at once, however noisy the frames. 0.02 px is below tolerance_px
    too but maps to 0.1 mm > converged_mm (0.05): the frames (σ 0.001 px) resolve it, so another step."""
    rule = StopRule(0.03, LIMIT_MM)
    assert rule.decide(_look(0.005, 1.0, rule)).kind == "converged"
    rule = StopRule(0.03, LIMIT_MM)
    assert rule.decide(_look(0.02, 0.001, rule)).kind == "continue"


def test_an_error_the_frames_cannot_resolve_converges_if_it_is_physically_small():
    """0.05 px with a standard error of 0.03 px (resolution 2.5σ = 0.075 px) → 0.375 mm normal: converged;
    the same with σ = 0.1 px (resolution 0.25 px → 1.25 mm normal > 1 mm): unconverged, and says why."""
    rule = StopRule(0.03, LIMIT_MM)
    assert rule.decide(_look(0.05, 0.03, rule)).kind == "converged"
    rule = StopRule(0.03, LIMIT_MM)
    v = rule.decide(_look(0.05, 0.1, rule))
    assert v.kind == "unconverged"
    assert "resolution" in v.reason and "stop_tolerance_mm" in v.reason


def test_a_resolvable_error_continues_then_a_stall_ends_the_steps_if_physically_small():
    """Resolvable errors that stop falling by 20 % end after stall_looks looks, judged where the cart is now;
    a stall that is physically too large is not the end: the steps go on, with a fresh stall count."""
    rule = StopRule(0.03, LIMIT_MM, stall_looks=2)
    assert rule.decide(_look(1.0, 0.01, rule)).kind == "continue"
    assert rule.decide(_look(0.1, 0.01, rule)).kind == "continue"  # improved: the stall count restarts
    assert rule.decide(_look(0.12, 0.01, rule)).kind == "continue"
    v = rule.decide(_look(0.11, 0.01, rule))
    assert v.kind == "converged" and "no improvement in 2 steps (best 0.1000 px, now 0.1100 px)" in v.reason
    rule = StopRule(0.03, LIMIT_MM, stall_looks=2)
    verdicts = [rule.decide(_look(e, 0.01, rule)).kind for e in (1.0, 0.3, 0.29, 0.31, 0.30, 0.12, 0.13, 0.125)]
    assert verdicts == ["continue"] * 7 + ["converged"]  # stalled at 0.31 px (1.55 mm): on; at 0.125 px: done
    rule = StopRule(0.03, LIMIT_MM, stall_looks=2)
    for e in (1.0, 0.1, 0.15, 0.25):  # best 0.1 px would pass, but the cart is now at 0.25 px (1.25 mm)
        v = rule.decide(_look(e, 0.01, rule))
    assert v.kind == "continue" and rule.since_best == 0


def test_reset_forgets_the_history():
    rule = StopRule(0.03, LIMIT_MM, stall_looks=1)
    rule.decide(_look(0.1, 0.01, rule))
    rule.reset()
    assert rule.decide(_look(0.12, 0.01, rule)).kind == "continue"  # no best to compare with any more


@pytest.mark.parametrize("sigma_px", [0.05, 0.2, 0.3])
def test_noisy_look_then_move_stops_near_the_truth_and_never_runs_on(sigma_px):
    """Synthetic look-then-move in one camera-space coordinate: each look averages n = 90 frames of noise σ,
    each step removes the measured error exactly. Over 2000 seeded runs from a 0.5 px start the rule stops
    within 6 looks every time, and the true error left is within 4 standard errors (2.5σ resolution plus
    the noise of the look it trusted)."""
    rng = np.random.default_rng(11)
    n = 90
    se = standard_error(sigma_px, n)
    looks, left = [], []
    rule = StopRule(0.03, (100.0, 100.0))
    for _ in range(2000):
        rule.reset()
        true, k, v = 0.5, 0, None
        while k < 50 and (v is None or v.kind == "continue"):
            k += 1
            measured = true + rng.normal(0.0, se)
            v = rule.decide(Evidence(abs(measured), rule.resolution(se), np.full(2, abs(measured))))
            if v.kind == "continue":
                true -= measured
        looks.append(k)
        left.append(abs(true))
    assert max(looks) <= 6
    assert max(left) <= 4.0 * se + 0.03


def test_standard_error_of_one_frame_claims_no_resolution():
    assert standard_error(0.3, 1) == 0.0
    assert standard_error(0.3, 9) == pytest.approx(0.1)


def test_at_the_deadline_the_error_now_is_judged_physically():
    """No time for another step: 0.06 px that the frames do resolve (0.02 px) is accepted if it maps inside
    the tolerance (0.3 mm normal), refused if not — with the reason in the message."""
    rule = StopRule(0.03, LIMIT_MM)
    look = _look(0.06, 0.008, rule)
    assert rule.decide(look).kind == "continue"
    v = rule.final(look, "no time for another step")
    assert v.kind == "converged" and v.reason.startswith("no time for another step")
    assert rule.final(_look(0.3, 0.008, rule), "no time").kind == "unconverged"  # 1.5 mm normal


def test_the_next_step_is_the_one_that_would_have_removed_the_last_steps_error():
    """A step at scale 1 that overshot to −77 % of the error (ρ = −0.77) → 1/1.77; one that left 10 % → full
    again (1/0.9 clipped to 1); one that made things worse along the same direction → halved; bounds [0.25, 1]."""
    before = np.array([0.3, -0.2])
    assert next_step_scale(1.0, before, -0.77 * before) == pytest.approx(1.0 / 1.77)
    assert next_step_scale(0.5, before, 0.1 * before) == pytest.approx(0.5 / 0.9)
    assert next_step_scale(1.0, before, 0.1 * before) == 1.0
    assert next_step_scale(0.4, before, 1.5 * before) == pytest.approx(0.25)
    assert next_step_scale(1.0, before, -9.0 * before) == 0.25
    # an error orthogonal to the last one: that step removed all of its own direction (ρ = 0), scale unchanged
    assert next_step_scale(0.6, before, np.array([0.2, 0.3])) == pytest.approx(0.6)


def test_the_error_a_look_can_vouch_for_is_the_tightest_tolerance_over_its_mm_per_px():
    """5 / 0.5 mm per px (normal / tangent) against 1.0 / 0.25 mm: 0.2 px (normal) and 0.5 px (tangent), so
    0.2 px; a look whose correction has no tangent part is held to the normal alone; one with no
    millimetres at all vouches for any error."""
    rule = StopRule(0.03, LIMIT_MM)
    assert rule.vouched_px(_look(0.1, 0.01, rule)) == pytest.approx(0.2)
    assert rule.vouched_px(Evidence(0.1, 0.02, np.array([0.25, 0.0]))) == pytest.approx(0.4)
    assert rule.vouched_px(Evidence(0.1, 0.02, np.zeros(2))) == float("inf")
