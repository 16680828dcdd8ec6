"""The result record is valid JSON whatever the run did: non-finite numbers become null, and the record lists them."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from ncsm.record import finite_record, result_record, write_record
from ncsm.scenario import Scenario
from ncsm.sim import SimResult, simulate

SHORT = replace(Scenario(), run=replace(Scenario().run, duration_s=0.2))


def _strict_loads(text: str) -> dict:
    """json.loads that refuses NaN and ±Infinity (Python's accepts them; JSON does not)."""
    def refuse(name: str) -> None:
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def diverged() -> SimResult:
    """A real short run whose final state is then made non-finite, as a diverging plant leaves it."""
    res = simulate(SHORT)
    nan3 = np.full(3, np.nan)
    return replace(res, final=replace(res.final, pose=nan3, tip=np.array([np.inf, 0.0, np.nan]), theta3=math.nan))


def test_non_finite_values_become_null_and_are_listed(diverged: SimResult):
    rec = result_record(diverged)
    assert rec["final_state"]["pose"] == [None, None, None] and rec["final_state"]["theta3"] is None
    assert rec["final_state"]["tip"] == [None, 0.0, None]
    assert rec["error_mm"] == {"normal": None, "tangent_h": None, "tangent_v": None, "norm": None}
    assert rec["non_finite"] == [
        "error_mm.normal", "error_mm.tangent_h", "error_mm.tangent_v", "error_mm.norm",
        "final_state.pose[0]", "final_state.pose[1]", "final_state.pose[2]", "final_state.theta3",
        "final_state.tip[0]", "final_state.tip[2]",
    ]
    assert _strict_loads(json.dumps(rec, allow_nan=False)) == rec


def test_a_finite_record_is_unchanged_and_has_no_non_finite_key():
    rec = result_record(simulate(SHORT))
    assert "non_finite" not in rec
    assert finite_record(rec) == rec


def test_writing_a_record_with_nan_fails_loudly_instead_of_writing_invalid_json(tmp_path):
    with pytest.raises(ValueError, match="Out of range float values are not JSON compliant"):
        write_record({"x": math.nan}, tmp_path / "r.json")
    assert not (tmp_path / "r.json").exists()
