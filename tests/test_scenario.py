"""Scenario loading and validation: every bad input gets one line naming the field, exit 2."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ncsm.errors import ScenarioError
from ncsm.scenario import Scenario, draw_trial, load_scenario, parse_scenario, reference_markdown, scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]


def test_empty_file_is_default_scenario():
    assert parse_scenario("") == Scenario()


def test_round_trip_through_dict_is_identity():
    sc = parse_scenario('[start]\ndistance = 4.2\n[[camera]]\nname="a"\n[[camera]]\nname="b"\nposition=[0,0,1]\n')
    assert scenario_from_dict(sc.to_dict()) == sc


def test_sweep_template_round_trips_with_its_ranges():
    sc = parse_scenario("[start]\ndistance = [2.0, 5.0]\n", allow_ranges=True)
    assert scenario_from_dict(sc.to_dict(), allow_ranges=True) == sc
    with pytest.raises(ScenarioError, match=r"\[ranges\]: unknown table"):
        scenario_from_dict({"ranges": {}})
    with pytest.raises(ScenarioError, match=r"start\.distance: must be > 0"):
        parse_scenario("[start]\ndistance = [-1.0, 5.0]\n", allow_ranges=True)


def test_fields_are_frozen():
    sc = Scenario()
    with pytest.raises(AttributeError):
        sc.platform.mass = 3.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[bogus]\nx = 1\n", "[bogus]: unknown table"),
        ("[platform]\nwheels = 3\n", "platform.wheels: unknown key"),
        ('[platform]\nmass = "heavy"\n', "platform.mass: expected a number"),
        ("[platform]\nmass = true\n", "platform.mass: expected a number"),
        ("[platform]\nmass = nan\n", "platform.mass: must be finite"),
        ("[platform]\nmass = inf\n", "platform.mass: must be finite"),
        ("[platform]\nmass = 0\n", "platform.mass: must be > 0"),
        ("[platform]\nwheel_radius = -0.1\n", "platform.wheel_radius: must be > 0"),
        ("[arm]\nlength = 0.0\n", "arm.length: must be > 0"),
        ("[motors]\nresistance = -1\n", "motors.resistance: must be > 0"),
        ("[arm]\nlimits_deg = [50, -20]\n", "arm.limits_deg: limits must be in increasing order"),
        ("[arm]\nlimits_deg = [10]\n", "arm.limits_deg: expected 2 elements"),
        ('[[camera]]\nname = "only"\n', "at least two cameras"),
        (
            "[[camera]]\nposition = [0, 0, 1]\nlook_at = [0, 0, 1]\n[[camera]]\n",
            "camera[0].look_at: equals position",
        ),
        ("[target]\nnormal = [0, 0, 0]\n", "target.normal: must have non-zero length"),
        ("[target]\nnormal = [0, 0, 1]\n", "target.normal: must not be vertical"),
        ("[vision]\ndropout = 1.5\n", "vision.dropout: must be in [0, 1]"),
        ("[vision]\nnoise_px = -0.1\n", "vision.noise_px: must be >= 0"),
        ('[control]\nbase = "teleport"\n', "control.base: must be one of"),
        ("[run]\nseed = 1.5\n", "run.seed: expected an integer"),
        ("[start]\ndistance = [2, 5]\n", "start.distance: a range [lo, hi] is only allowed in `ncsm sweep`"),
        ("[vision]\nlatency_s = 0.0005\n", "vision.latency_s: must be a whole multiple of run.dt"),
        ("platform = 3\n", "[platform]: must be a table"),
    ],
)
def test_bad_input_names_field(text: str, expected: str):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text)
    msg = str(info.value)
    assert expected in msg
    assert "\n" not in msg


def test_toml_syntax_error_reports_line():
    with pytest.raises(ScenarioError, match=r"TOML syntax error.*line 3"):
        parse_scenario("[run]\nseed = 1\nthis is not toml\n", source="x.toml")


def test_ranges_only_in_sweep_and_drawn_uniformly():
    sc = parse_scenario("[start]\ndistance = [2.0, 5.0]\n[target]\nheight = [0.25, 0.6]\n", allow_ranges=True)
    assert dict((p, (lo, hi)) for p, lo, hi in sc.ranges) == {"start.distance": (2.0, 5.0), "target.height": (0.25, 0.6)}
    draws = [draw_trial(sc, np.random.default_rng(k)) for k in range(200)]
    d = np.array([s.start.distance for s in draws])
    assert d.min() >= 2.0 and d.max() <= 5.0 and abs(d.mean() - 3.5) < 0.15
    assert all(s.ranges == () for s in draws)
    with pytest.raises(ScenarioError, match=r"start\.distance: range .* min > max"):
        parse_scenario("[start]\ndistance = [5.0, 2.0]\n", allow_ranges=True)


def test_start_pose_relative_to_target_geometry():
    sc = parse_scenario("[start]\ndistance = 3.0\nbearing_deg = 0\nheading_deg = 0\n")
    x, y, phi = sc.start_pose
    B = sc.target.B
    # Standing on the normal 3 m out, facing B.
    assert math.hypot(x - B[0], y - B[1]) == pytest.approx(3.0)
    assert x == pytest.approx(B[0] - 3.0) and y == pytest.approx(0.0)
    assert phi == pytest.approx(0.0, abs=1e-12)
    sc2 = parse_scenario("[start]\ndistance = 3.0\nbearing_deg = 90\nheading_deg = 10\n")
    x2, y2, phi2 = sc2.start_pose
    # bearing 90° from n = −x_W about z puts the cart at −y_W; facing B means +90°, plus 10°.
    assert (x2, y2) == pytest.approx((B[0], -3.0), abs=1e-12)
    assert phi2 == pytest.approx(math.radians(100.0))


def test_reference_markdown_is_in_readme():
    """The README's field reference is the generated one (so docs cannot go stale; `make docs` fixes it)."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert reference_markdown() in readme


def test_default_scenario_file_is_the_default():
    assert load_scenario(ROOT / "scenarios" / "default.toml") == Scenario()


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ncsm.cli", *args], capture_output=True, text=True, timeout=120)


def test_cli_missing_file_exit_2(tmp_path: Path):
    r = _run_cli("run", str(tmp_path / "nope.toml"))
    assert r.returncode == 2
    assert "file not found" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_cli_bad_field_exit_2(tmp_path: Path):
    f = tmp_path / "bad.toml"
    f.write_text("[platform]\nmass = -1\n")
    r = _run_cli("run", str(f))
    assert r.returncode == 2
    assert r.stderr.strip() == "ncsm: error: platform.mass: must be > 0, got -1.0"
