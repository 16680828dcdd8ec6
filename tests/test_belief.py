"""Truth and belief never touch: the nominal model is built from copies, and errors are applied."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ncsm.belief import make_belief
from ncsm.scenario import Scenario
from reachability import reachable


def _truth_objects(sc: Scenario) -> list:
    """The true tables and every mutable or composite object inside them."""
    objs = []
    for table in (sc.platform, sc.motors, sc.arm, sc.target, sc.start, sc.vision, sc.faults, sc.model, sc.run,
                  sc.plant, *sc.cameras):
        objs += [o for o in reachable(table).values() if not isinstance(o, (int, float, str, bool, type(None))) and o != ()]
    objs.append(sc)
    return objs


def test_no_truth_object_reachable_from_belief():
    sc = Scenario()
    sc = replace(sc, plant=replace(sc.plant, slip_mu=0.6, slip_burst_fraction=0.2))  # the slip model is truth too
    belief = make_belief(sc, np.random.default_rng(0))
    reach = set(reachable(belief))
    leaked = [o for o in _truth_objects(sc) if id(o) in reach]
    assert leaked == []


def test_belief_carries_no_target_and_errors_are_applied():
    sc = Scenario()
    b = make_belief(sc, np.random.default_rng(3))
    names = set(vars(b))
    assert not any("target" in n or "fault" in n for n in names)
    assert b.arm.length == pytest.approx(sc.arm.length * 1.01)
    np.testing.assert_allclose(b.arm.pivot, np.add(sc.arm.pivot, [0.005, 0, 0]))
    for cam_true, cam_nom in zip(sc.cameras, b.cameras, strict=True):
        assert abs(cam_nom.focal_px / cam_true.focal_px - 1.0) == pytest.approx(0.05)
        dp = cam_nom.p_KO - np.array(cam_true.position)
        assert np.all(np.abs(dp) <= 0.01) and np.linalg.norm(dp) > 0
        # rotation error: the angle between true and nominal axes is at most √3 · 1° and not zero
        cos = (np.trace(cam_nom.R_KC.T @ cam_true.R_KC) - 1) / 2
        angle = math.degrees(math.acos(min(1.0, cos)))
        assert 0 < angle <= math.sqrt(3) * 1.0 + 1e-9


def test_belief_is_deterministic_in_seed():
    sc = Scenario()
    a, b, c = (make_belief(sc, np.random.default_rng(s)) for s in (5, 5, 6))
    np.testing.assert_array_equal(a.cameras[0].R_KC, b.cameras[0].R_KC)
    assert not np.array_equal(a.cameras[0].p_KO, c.cameras[0].p_KO)


def test_leak_detector_detects_a_leak():
    """The reachability check above can fail: a belief holding a true camera array is caught."""
    sc = Scenario()
    belief = make_belief(sc, np.random.default_rng(0))
    leaky = (belief, sc.cameras[0].position)
    reach = set(reachable(leaky))
    assert any(id(o) in reach for o in _truth_objects(sc))
