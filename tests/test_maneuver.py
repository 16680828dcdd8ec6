"""The CSM maneuver: geometry of the base laws, smooth plan upgrades, camera-space ⇒ physical success,
and end-to-end engagement with the three base strategies."""

from __future__ import annotations

import gc
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncsm.belief import make_belief
from ncsm.control import phases
from ncsm.control.base_geometry import arc_to_target, image_jacobian
from ncsm.control.base_strategies import saturate
from ncsm.control.camera_models import CameraSpaceEstimator
from ncsm.control.maneuver import CSMManeuver
from ncsm.csm import distance_to_trace
from ncsm.errors import EstimationError
from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.geometry import world_to_cart
from ncsm.kinematics import advance_pose, arm_points, body_rates, tip_point, wheel_rates
from ncsm.plant.builtin import BuiltinPlant
from ncsm.record import result_record
from ncsm.scenario import Model, Scenario
from ncsm.sensors.camera import CameraModel, camera_table, project
from ncsm.sensors.vision import Encoders, VisualSample
from ncsm.sim import simulate
from ncsm.trajectory import MIN_PLAN_S, Quintic, no_overshoot_duration

ROOT = Path(__file__).resolve().parents[1]
SC = Scenario()
R, B_TRACK = SC.platform.wheel_radius, SC.platform.track
CAMS = tuple(CameraModel.from_config(c) for c in SC.cameras)
EXACT = Model(arm_length_error=0.0, pivot_error=(0.0, 0.0, 0.0), focal_error=0.0,
              camera_position_error=0.0, camera_rotation_error_deg=0.0)


@settings(max_examples=80, deadline=None)
@given(x=st.floats(1.0, 5.0), y=st.floats(-2.0, 2.0), reach=st.floats(0.6, 0.9))
def test_arc_puts_target_straight_ahead_at_reach(x, y, reach):
    """Driving the arc (a constant wheel-rate ratio) ends with B on the x axis at distance ``reach``."""
    arc = arc_to_target(np.array([x, y, 0.4]), reach)
    d_theta = wheel_rates(arc.length, arc.alpha, R, B_TRACK)  # wheel turns for that arc
    pose = advance_pose(np.zeros(3), d_theta, R, B_TRACK)
    B_after = world_to_cart(pose, np.array([x, y, 0.4]))
    assert B_after[0] == pytest.approx(reach, abs=1e-9)
    assert B_after[1] == pytest.approx(0.0, abs=1e-9)
    assert pose[2] == pytest.approx(arc.alpha, abs=1e-12)


def test_image_jacobian_matches_finite_differences():
    B_W = np.array([2.0, 0.3, 0.45])
    for d_theta in (np.array([1e-4, 1e-4]), np.array([1e-4, -1e-4]), np.array([0.0, 2e-4])):
        J = image_jacobian(camera_table(CAMS), B_W, R, B_TRACK)  # cart at the origin: K = W
        moved = world_to_cart(advance_pose(np.zeros(3), d_theta, R, B_TRACK), B_W)
        fd = np.concatenate([project(c, moved)[0] - project(c, B_W)[0] for c in CAMS])
        np.testing.assert_allclose(J @ d_theta, fd, rtol=2e-3, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(
    q0=st.floats(-0.3, 0.8), v0=st.floats(-0.5, 0.5), a0=st.floats(-2, 2), q1=st.floats(-0.3, 0.8),
    t_switch=st.floats(0.05, 0.95), q2=st.floats(-0.3, 0.8),
)
def test_plan_upgrade_is_continuous_to_second_derivative(q0, v0, a0, q1, t_switch, q2):
    plan = Quintic.between(0.0, 1.0, q0, v0, a0, q1)
    assert plan.evaluate(0.0) == pytest.approx((q0, v0, a0), abs=1e-12)
    assert plan.evaluate(1.0) == pytest.approx((q1, 0.0, 0.0), abs=1e-9)
    new = plan.replan(t_switch, q2, min_duration=0.2, max_rate=0.5)
    assert new.evaluate(t_switch) == pytest.approx(plan.evaluate(t_switch), abs=1e-9)
    assert new.evaluate(new.t0 + new.T) == pytest.approx((q2, 0.0, 0.0), abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(
    q0=st.floats(-0.3, 0.8), v0=st.floats(-0.5, 0.5), a0=st.floats(-2, 2), q1=st.floats(-0.3, 0.8),
    t_switch=st.floats(0.05, 0.95), dq=st.floats(-0.05, 0.05),
)
def test_plan_upgrade_never_passes_its_goal(q0, v0, a0, q1, t_switch, dq):
    """A goal re-solved nearer while the plan moves toward it (the engagement's upgrades) is met without passing
    it: past θ3* the tip is in the surface. Sampled at 1 ms over the new plan."""
    plan = Quintic.between(0.0, 1.0, q0, v0, a0, q1)
    q, _, _ = plan.evaluate(t_switch)
    goal = q + dq
    new = plan.replan(t_switch, goal, min_duration=0.0, max_rate=0.5)
    theta = np.array([new.evaluate(t)[0] for t in np.arange(new.t0, new.t0 + new.T + 1e-3, 1e-3)])
    h = goal - q  # dq as rounded
    if abs(h) <= 1e-12:  # the goal is where the plan is (to rounding; hypothesis found dq = 1.8e-17): moving, it
        h = 0.0  # must pass it, and which side is "past" is a rounding's choice
    beyond = (theta - goal) * np.sign(h) if h else np.zeros(1)
    _, v, a = plan.evaluate(t_switch)
    if no_overshoot_duration(h, v, a) >= MIN_PLAN_S:  # a stop in time is possible: no overshoot at all
        assert beyond.max() <= 1e-9 * max(abs(h), 1e-3)
    else:  # a goal almost reached at speed: passed by no more than the shortest plan's worth of motion
        assert beyond.max() <= abs(v) * MIN_PLAN_S + abs(a) * MIN_PLAN_S**2
    assert new.evaluate(new.t0 + new.T) == pytest.approx((goal, 0.0, 0.0), abs=1e-9)


def test_saturation_keeps_curvature_and_limits():
    w = np.array([30.0, 50.0])
    s = saturate(w, R, B_TRACK, speed=0.3, yaw_rate=0.5)
    v, om = body_rates(s, R, B_TRACK)
    assert abs(v) <= 0.3 + 1e-12 and abs(om) <= 0.5 + 1e-12
    assert s[0] / s[1] == pytest.approx(w[0] / w[1])
    np.testing.assert_array_equal(saturate(np.array([0.1, 0.2]), R, B_TRACK, 0.3, 0.5), [0.1, 0.2])


# ------------------------------------------------------------ camera-space success ⇒ physical success


def _true_trace_delta(cam: CameraModel, B_K: np.ndarray) -> float:
    """δ of B to the tip's *true* trace in one camera, through the exact CSM-free pinhole trace."""
    lo, hi = np.radians(SC.arm.limits_deg)
    theta = np.linspace(lo, hi, 4001)
    trace = project(cam, tip_point(theta, SC.arm.pivot, SC.arm.length))[0]
    b = project(cam, B_K)[0]
    return float(np.min(np.linalg.norm(trace - b, axis=1)))


@pytest.mark.parametrize("theta_deg", [-10.0, 5.0, 14.0, 30.0, 45.0])
def test_on_both_traces_implies_physical_coincidence_one_camera_is_not_enough(theta_deg):
    """Points on camera 1's viewing rays through the tip's trace satisfy camera 1 (δ1 = 0) anywhere
    along the ray; only the one on the tip's circle also has δ2 = 0."""
    cam1, cam2 = CAMS
    tip = tip_point(math.radians(theta_deg), SC.arm.pivot, SC.arm.length)
    for lam in (0.9, 0.95, 0.98, 1.0, 1.02, 1.05, 1.1):
        B_K = cam1.p_KO + lam * (tip - cam1.p_KO)  # on camera 1's ray through the tip
        d1, d2 = _true_trace_delta(cam1, B_K), _true_trace_delta(cam2, B_K)
        assert d1 < 0.05  # camera 1 alone cannot tell (the trace is sampled every 0.0175°)
        if lam == 1.0:
            assert d2 < 0.05
        else:
            # A 2 % slide along camera 1's ray (≈ 2.5 cm) is seen by camera 2 as px off its trace.
            assert d2 > 3.0 * abs(lam - 1.0) / 0.02, (lam, d2)  # measured ≈ 7.4–8.8 px per 2 %


def test_model_trace_delta_zero_when_b_is_the_tip():
    """With C fitted to exact data, the model trace passes through the true image of the tip."""
    sc = replace(SC, model=EXACT)
    belief = make_belief(sc, np.random.default_rng(0))
    est = CameraSpaceEstimator(belief)
    cues_L = np.array(sc.arm.cues)
    for k, th in enumerate(np.linspace(*np.radians(sc.arm.limits_deg), 60)):
        uv = np.stack([project(c, arm_points(th, sc.arm.pivot, cues_L))[0] for c in CAMS])
        est.add(VisualSample(k, k, uv, np.full((2, 2), np.nan), Encoders(k, np.zeros(2), float(th)), False))
    theta_t = math.radians(14.0)
    est.fit(theta_t)
    tip = tip_point(theta_t, sc.arm.pivot, sc.arm.length)
    for c, cam in enumerate(CAMS):
        x = project(cam, tip)[0] - cam.principal_px
        delta, th = distance_to_trace(est.C[c], belief.arm.pivot, belief.arm.length, est.limits, x)
        assert abs(delta) < 1e-3 and th == pytest.approx(theta_t, abs=1e-5)
    assert est.solve_joint(np.stack([project(c, tip)[0] for c in CAMS])) == pytest.approx(theta_t, abs=1e-6)


# ------------------------------------------------------------ end to end


def _run(sc: Scenario, capture: list | None = None):
    def factory(belief):
        ctl = CSMManeuver(belief)
        if capture is not None:
            capture.append(ctl)
        return ctl

    return simulate(sc, controller_factory=factory)


def test_no_bias_in_the_method_exact_models_no_noise():
    """σ = 0 and exact nominal models: the error is the method's own, < 0.05 mm (measured 0.019 mm: 0.017 / 0.002 / −0.008)."""
    sc = replace(SC, model=EXACT, vision=replace(SC.vision, noise_px=0.0))
    rec = result_record(_run(sc))
    assert rec["status"] == "engaged"
    assert rec["error_mm"]["norm"] < 0.05


def _platform_trial_972(noise_px: float | None, **control) -> dict:
    """Trial 972 of ``sweep_platforms.toml`` (arc; the nominal arm 1.94 % too long, σ = 0.26 px as drawn) with
    ``noise_px`` (None: as drawn) and ``[control]`` overrides; its record."""
    spec = load_spec(ROOT / "scenarios" / "sweep_platforms.toml", 973, 0, ["control.base=arc"])
    ((_, sc),) = list(trial_scenarios(spec, [972]))
    vision = sc.vision if noise_px is None else replace(sc.vision, noise_px=noise_px)
    return result_record(simulate(replace(sc, vision=vision, control=replace(sc.control, **control))))


def test_narrow_engagement_weighting_absorbs_the_arm_length_layout_error():
    """A nominal arm-length error stretches the cues along the link, not across it, and no C maps that layout
    exactly (docs/maneuver.md): a fit weighted over ±8° compromises and the tip comes out low. While the arm
    engages, the bell narrows to ``engage_width_deg`` (3°) so the probe's samples near θ3* decide. Platform
    trial 972, noise-free: |tangent_v| 0.232 mm with 8° throughout, 0.141 mm with 3°; as drawn (σ = 0.26 px)
    it had engaged outside Table 1 (−0.504 mm), now −0.379 mm."""
    wide = _platform_trial_972(0.0, engage_width_deg=8.0)["error_mm"]["tangent_v"]
    narrow = _platform_trial_972(0.0)["error_mm"]["tangent_v"]
    assert wide < -0.15  # the bias is there with the base's width (else this test shows nothing)
    assert abs(narrow) < 0.75 * abs(wide)
    drawn = _platform_trial_972(None)
    assert drawn["status"] == "engaged" and abs(drawn["error_mm"]["tangent_v"]) < 0.5  # Table 1


@pytest.mark.parametrize("base", ["servo-trace", "servo-horizontal", "arc"])
def test_each_strategy_engages_default_scenario_within_table_1(base):
    """Default scenario, σ = 0.1 px, default model errors: engaged inside the paper's Table 1.

    Measured (seed 0): servo-trace +0.182/+0.023/+0.056 mm, servo-horizontal +0.300/+0.028/+0.096,
    arc +0.005/+0.005/−0.011 (normal/tangent_h/tangent_v). Bounds: Table 1 (±2.0, ±0.5, ±0.5 mm).
    """
    capture: list = []
    res = _run(replace(SC, control=replace(SC.control, base=base)), capture)
    rec = result_record(res)
    assert rec["status"] == "engaged"
    e = rec["error_mm"]
    assert abs(e["normal"]) < 2.0 and abs(e["tangent_h"]) < 0.5 and abs(e["tangent_v"]) < 0.5
    # The plan upgrades during engagement are smooth: θ3_r moves at most arm_rate·10 ms per tick.
    engage_t = next(t for t, p in res.phases if p == "engage")
    ref = res.theta3_ref[res.t >= engage_t]
    assert np.max(np.abs(np.diff(ref))) <= SC.control.arm_rate * 0.01 * 1.01
    # Nothing of the truth is reachable from the controller after a whole run.
    ctl = capture[0]
    seen, stack = set(), [ctl]
    while stack:
        o = stack.pop()
        if id(o) in seen or isinstance(o, type):
            continue
        seen.add(id(o))
        assert not isinstance(o, BuiltinPlant | Scenario)
        stack.extend(gc.get_referents(o))
    truth = [SC.platform, SC.motors, SC.arm, SC.target, SC.vision, *SC.cameras]
    assert not any(id(t) in seen for t in truth)


def test_no_coincidence_at_the_end_is_not_engaged_and_the_arm_retracts(monkeypatch):
    """The engagement's last check, made to fail (no distance passes a bound of 0): the run ends ``unconverged``
    saying why, and only after the arm went back to its rest, away from the surface. On the default scenario
    the tip's image lies within 0.03 px of B's (measured 0.017 / 0.021 px), which passes the real bound."""
    res = _run(SC)
    ctl_rest = math.radians(SC.arm.limits_deg[1])  # B above the pivot: the raised rest
    assert res.status == "engaged"
    monkeypatch.setattr(phases, "COINCIDENCE_FACTOR", 0.0)
    failed = _run(SC)
    assert failed.status == "unconverged" and "no camera-space coincidence at the end" in failed.message
    assert [p for _, p in failed.phases][-2:] == ["engage", "retract"]
    assert failed.final.theta3 == pytest.approx(ctl_rest, abs=math.radians(0.05))
    assert failed.time_s > res.time_s  # the retraction took its time before the run ended
    assert failed.penetration_mm < 1.0


def test_an_estimate_that_fails_while_engaging_aborts_after_the_arm_retracts(monkeypatch):
    """An EstimationError in a phase (here the engagement's first call) is the maneuver's failure, not the
    simulation's: ``aborted`` with the estimator's reason, once the arm is back at its rest."""

    def fail(self, ctx, t, enc, samples):
        raise EstimationError("camera left: planted failure")

    monkeypatch.setattr(phases.Engage, "update", fail)
    res = _run(SC)
    assert res.status == "aborted" and "estimation failed at t = " in res.message and "planted" in res.message
    assert [p for _, p in res.phases][-1] == "retract"
    assert res.final.theta3 == pytest.approx(math.radians(SC.arm.limits_deg[1]), abs=math.radians(0.05))
