"""The simulation loop: what reaches a controller, determinism, immutability, records, CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ncsm.control.interface import Command
from ncsm.geometry import cart_to_world
from ncsm.kinematics import tip_point
from ncsm.plant.builtin import BuiltinPlant
from ncsm.record import engagement_error_m, result_record
from ncsm.scenario import Scenario, Vision, scenario_from_dict
from ncsm.sensors.vision import Encoders, VisualSample
from ncsm.sim import simulate
from ncsm.trajectory import Quintic, WheelPlan
from reachability import reachable

SHORT = replace(Scenario(), run=replace(Scenario().run, duration_s=3.0))


class SpyController:
    """Records everything it is handed, then hunts for truth in it."""

    def __init__(self, belief):
        self.belief = belief
        self.inputs: list = []

    def update(self, t, encoders, samples):
        self.inputs.append((t, encoders, tuple(samples)))
        return Command(t, (2.0, 2.5), 0.5, 0.0, phase="spy")


def test_controller_receives_only_measurements_and_belief():
    spies = []

    def factory(belief):
        spies.append(SpyController(belief))
        return spies[-1]

    sc = SHORT
    simulate(sc, controller_factory=factory)
    spy = spies[0]
    assert len(spy.inputs) > 100
    for _, enc, samples in spy.inputs:
        assert type(enc) is Encoders and all(type(s) is VisualSample for s in samples)
    reach = reachable((spy.belief, spy.inputs))
    # No plant, no scenario table, no true camera object is reachable from what the controller got.
    assert not any(isinstance(o, BuiltinPlant) for o in reach.values())
    truth = [sc, sc.platform, sc.motors, sc.arm, sc.target, sc.vision, *sc.cameras]
    assert not any(id(o) in reach for o in truth)


def test_same_seed_same_run_and_results_are_read_only():
    a, b = simulate(SHORT), simulate(SHORT)
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.samples[-1].cues_uv, b.samples[-1].cues_uv)
    with pytest.raises(ValueError):
        a.pose[0, 0] = 1.0
    c = simulate(replace(SHORT, run=replace(SHORT.run, seed=1)))
    assert not np.array_equal(a.samples[0].cues_uv, c.samples[0].cues_uv)


def test_samples_and_recording_timing():
    sc = replace(SHORT, vision=Vision(rate_hz=30.0, latency_s=0.1))
    res = simulate(sc)
    taken = np.array([s.t_taken for s in res.samples])
    # 3 s run: frames at ceil(k/30 / 1 ms) ms, delivered 100 ms later, so those taken up to 2.9 s.
    assert len(taken) == int(np.floor(2.9 * 30)) + 1
    np.testing.assert_allclose(np.diff(res.t), 0.01, atol=1e-12)


def test_record_error_recomputes_from_final_state():
    res = simulate(SHORT)
    rec = result_record(res)
    sc = scenario_from_dict(rec["scenario"])
    assert sc == SHORT
    tip = cart_to_world(
        np.array(rec["final_state"]["pose"]), tip_point(rec["final_state"]["theta3"], sc.arm.pivot, sc.arm.length)
    )
    np.testing.assert_allclose(tip, rec["final_state"]["tip"], atol=1e-12)
    e = engagement_error_m(tip, sc.target.B, sc.target.frame) * 1e3
    assert [rec["error_mm"][k] for k in ("normal", "tangent_h", "tangent_v")] == pytest.approx(list(e))


def test_open_loop_sweep_tracks_arm_reference():
    sc = Scenario()
    res = simulate(replace(sc, control=replace(sc.control, base="open-loop"), run=replace(sc.run, duration_s=4.0)))
    assert res.phases[0][1] == "sweep"
    err = np.abs(res.theta3 - res.theta3_ref)
    assert err[50:].max() < np.radians(1.0)  # the joint loop follows the smooth sweep within 1°


def test_cli_run_json_round_trip(tmp_path: Path):
    f = tmp_path / "s.toml"
    f.write_text("[run]\nduration_s = 2.0\nseed = 3\n")
    cmd = [sys.executable, "-m", "ncsm.cli", "run", str(f), "--json"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout)  # only the record on stdout
    assert rec["seed"] == 3 and rec["status"] == "timeout"
    # Re-running the record's own scenario reproduces it.
    g = tmp_path / "again.json"
    g.write_text(json.dumps(rec["scenario"]))
    again = result_record(simulate(scenario_from_dict(json.loads(g.read_text()))))
    assert again["final_state"] == rec["final_state"]


def test_estimation_failure_ends_the_run_as_aborted_with_a_record():
    from ncsm.errors import EstimationError

    class Failing:
        def __init__(self, belief):
            pass

        def update(self, t, encoders, samples):
            if t >= 0.5:
                raise EstimationError("no usable samples")
            return Command(t, (1.0, 1.0), 0.5, 0.0, phase="x")

    res = simulate(SHORT, controller_factory=Failing)
    rec = result_record(res)
    assert rec["status"] == "aborted" and not rec["engaged"]
    assert rec["message"].startswith("estimation failed at t = 0.500 s")
    assert res.time_s == pytest.approx(0.5)


def test_a_held_command_samples_its_plan_at_the_tick_or_ramps_its_own_reference():
    plan = Quintic.between(1.0, 2.0, 0.1, 0.0, 0.0, 0.5)
    cmd = Command(1.0, (2.0, 3.0), 0.1, 0.0, phase="engage", plan=plan, hold_until=3.0)
    q, v, t_ref = cmd.reference(2.0)  # the plan's midpoint: halfway, at its peak rate 1.875·Δθ/T
    assert t_ref == 2.0 and abs(q - 0.3) < 1e-12 and abs(v - 1.875 * 0.4 / 2.0) < 1e-12
    assert Command(1.0, (2.0, 3.0), 0.1, 0.25).reference(2.0) == (0.1, 0.25, 1.0)  # no plan: a copy of its own


class WheelPlanController:
    """Drives both wheels along one quintic each with encoder feedback (a look-then-move step's law): with
    ``promise`` the command hands the loop the ``WheelPlan`` until the plans end, else the controller itself
    is called at every tick."""

    def __init__(self, belief, promise: bool):
        self.promise = promise
        self.wheels = None

    def update(self, t, encoders, samples):
        if self.wheels is None:
            start = encoders.wheel_angles
            plans = [Quintic.between(t, 1.5, start[i], 0.0, 0.0, start[i] + turn) for i, turn in enumerate((6.0, 9.0))]
            self.wheels = WheelPlan(np.stack([p.coefficients for p in plans]), 8.0, 1e-3)
        rates = self.wheels.rates(t, encoders.wheel_angles)
        held = self.promise and t < 1.5
        return Command(t, rates, 0.5, 0.0, phase="move", hold_until=1.5 if held else -math.inf,
                       wheels=self.wheels if held else None)


@pytest.mark.parametrize("counts", [0, 512])
def test_a_wheel_plan_held_by_the_loop_runs_as_the_controller_would_at_every_tick(counts):
    sc = replace(SHORT, faults=replace(SHORT.faults, encoder_counts=counts))
    held = simulate(sc, controller_factory=lambda b: WheelPlanController(b, True))
    called = simulate(sc, controller_factory=lambda b: WheelPlanController(b, False))
    assert len(held.t) == len(called.t) == 301  # every control tick recorded, 0 … 3 s at 100 Hz
    # The same arithmetic on the same readings (``tracked_rates``), in the plant or in the controller.
    assert np.abs(held.wheel_rate_cmd - called.wheel_rate_cmd).max() <= 1e-12
    assert np.abs(held.pose - called.pose).max() <= 1e-12
    moving = held.wheel_rate_cmd[(held.t > 0.2) & (held.t < 1.3)]
    assert np.all(moving > 0.1) and len(np.unique(moving[:, 0])) > 100  # tracked at each tick, not held
