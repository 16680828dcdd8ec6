"""Scenario loading and validation: every bad input gets one line naming the field, exit 2."""

from __future__ import annotations

import codecs
import dataclasses
import json
import math
import re
import subprocess
import sys
import typing
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncsm.errors import ScenarioError
from ncsm.scenario import (
    TABLES,
    Scenario,
    Start,
    draw_trial,
    load_scenario,
    parse_scenario,
    reference_markdown,
    scenario_from_dict,
    start_clearance_m,
)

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
    with pytest.raises(ScenarioError, match=r"start\.distance: must be in \[0\.1, 100\] m, got -1\.0"):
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
        ("[platform]\nmass = 0\n", "platform.mass: must be in [0.5, 2000] kg, got 0.0"),
        ("[platform]\nwheel_radius = -0.1\n", "platform.wheel_radius: must be in [0.01, 1] m"),
        ("[arm]\nlength = 0.0\n", "arm.length: must be in [0.05, 5] m"),
        ("[motors]\nresistance = -1\n", "motors.resistance: must be in [0.01, 100] Ω"),
        ("[arm]\nlimits_deg = [50, -20]\n", "arm.limits_deg: must be in increasing order"),
        ("[arm]\nlimits_deg = [10]\n", "arm.limits_deg: expected 2 elements"),
        ('[[camera]]\nname = "only"\n', "[[camera]]: between 2 and 8 cameras are required, got 1"),
        ("[[camera]]\n" * 9, "[[camera]]: between 2 and 8 cameras are required, got 9"),
        (
            "[[camera]]\nposition = [0, 0, 1]\nlook_at = [0, 0, 1]\n[[camera]]\n",
            "camera[0].look_at: equals position",
        ),
        ("[target]\nnormal = [0, 0, 0]\n", "target.normal: must have non-zero length"),
        ("[target]\nnormal = [0, 0, 1]\n", "target.normal: must not be vertical"),
        ("[vision]\ndropout = 1.5\n", "vision.dropout: must be in [0, 1], got 1.5"),
        ("[vision]\nnoise_px = -0.1\n", "vision.noise_px: must be in [0, 100] px"),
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
    sc2 = replace(sc, start=Start(distance=3.0, bearing_deg=90.0, heading_deg=10.0))
    x2, y2, phi2 = sc2.start_pose
    # bearing 90° from n = −x_W about z puts the cart at −y_W; facing B means +90°, plus 10°.
    assert (x2, y2) == pytest.approx((B[0], -3.0), abs=1e-12)
    assert phi2 == pytest.approx(math.radians(100.0))
    # ... which stands on the plane of the wall: half of the cart inside it, so a file cannot ask for it
    with pytest.raises(ScenarioError, match=r"start\.distance: the cart's outline .* beyond the target's surface"):
        parse_scenario("[start]\ndistance = 3.0\nbearing_deg = 90\nheading_deg = 10\n")


def test_reference_markdown_is_in_the_docs():
    """docs/scenario.md's field reference is the generated one (so docs cannot go stale; `make docs` fixes it)."""
    assert reference_markdown() in (ROOT / "docs" / "scenario.md").read_text(encoding="utf-8")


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
    assert r.stderr.strip() == "ncsm: error: platform.mass: must be in [0.5, 2000] kg, got -1.0"


# ---------------------------------------------------------------- field bounds (issue 14, items 2, 8, 9)


def _numeric_fields() -> list[tuple[str, str, dataclasses.Field]]:
    """(table, field name, field) of every field holding numbers, arrays of numbers included."""
    out = []
    for table, cls in TABLES.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if "float" in str(hints[f.name]) or "int" in str(hints[f.name]):
                out.append((table, f.name, f))
    return out


def _toml_table(table: str, body: str) -> str:
    return f"[[camera]]\n{body}\n[[camera]]\n" if table == "camera" else f"[{table}]\n{body}\n"


def _reference_rows(table: str) -> dict[str, list[str]]:
    """The generated reference's rows of one table: field name → cells."""
    header = "#### `[[camera]]`" if table == "camera" else f"#### `[{table}]`"
    section = reference_markdown().split(header)[1].split("#### ")[0]
    rows = [[c.strip() for c in line.split(" | ")] for line in section.splitlines() if line.startswith("| `")]
    return {cells[0].strip("|` "): cells for cells in rows}


@pytest.mark.parametrize(("table", "name", "f"), _numeric_fields(), ids=lambda x: x if isinstance(x, str) else "")
def test_every_number_has_a_range_that_holds_its_default_and_is_documented(table, name, f):
    bounds = f.metadata["bounds"]
    assert bounds is not None, f"{table}.{name} has no bounds"
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    if default is not None:  # written out, the default passes the loader's own checks
        parse_scenario(_toml_table(table, f"{name} = {json.dumps(_plain(default))}"))
    cell = _reference_rows(table)[name][3]  # "[lo, hi]", or "[lo, hi] × [lo, hi] × …" per element
    if name == "seed":
        assert cell == "[0, 2⁶³ − 1]"
        return
    documented = [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", cell)]
    assert documented == list(np.ravel(bounds)), cell


def _plain(v):
    return [_plain(x) for x in v] if isinstance(v, tuple) else v


def _scalar_fields() -> list[tuple[str, str, tuple]]:
    return [(t, n, f.metadata["bounds"]) for t, n, f in _numeric_fields() if not isinstance(f.default, tuple)
            and f.default is not None]


@pytest.mark.parametrize(("table", "name", "bounds"), _scalar_fields(), ids=lambda x: x if isinstance(x, str) else "")
def test_a_range_is_closed_and_the_next_number_outside_is_refused(table, name, bounds):
    lo, hi = bounds
    path = f"camera[0].{name}" if table == "camera" else f"{table}.{name}"
    outside = (lo - 1, hi + 1) if isinstance(lo, int) else (math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf))
    for value in (lo, hi):  # the ends are valid values (some are refused by a check across fields, not by the range)
        try:
            parse_scenario(_toml_table(table, f"{name} = {value!r}"))
        except ScenarioError as e:
            assert not str(e).startswith(f"{path}: must be in ["), e
    for value in outside:
        with pytest.raises(ScenarioError) as info:
            parse_scenario(_toml_table(table, f"{name} = {value!r}"))
        assert str(info.value).startswith(f"{path}: must be in [")


@pytest.mark.parametrize(
    ("text", "expected"),
    [  # the values of issue 14 that overflowed, stalled or diverged the simulation
        ("[vision]\nlatency_s = 1e308\n", "vision.latency_s: must be in [0, 10] s, got 1e+308"),
        ("[run]\ndt = 5e-324\n", "run.dt: must be in [1e-5, 0.01] s, got 5e-324"),
        ("[run]\nduration_s = 1e308\n", "run.duration_s: must be in [0.001, 3600] s"),
        ("[run]\nduration_s = 1e12\n", "run.duration_s: must be in [0.001, 3600] s"),
        ("[platform]\nmass = 1e308\n", "platform.mass: must be in [0.5, 2000] kg"),
        ("[platform]\nwheel_damping = 1e308\n", "platform.wheel_damping: must be in [0, 10] N·m·s/rad"),
        ("[motors]\ninductance = 1e-300\n", "motors.inductance: must be in [1e-6, 1] H"),
        ("[control]\ngain = 1e308\n", "control.gain: must be in [0.01, 20] 1/s"),
        ("[control]\nsweep_s = 1e-300\n", "control.sweep_s: must be in [0.5, 600] s"),
        ("[arm]\nlength = 1e308\n", "arm.length: must be in [0.05, 5] m"),
        ("[model]\nfocal_error = 1e308\n", "model.focal_error: must be in [0, 0.5], got"),
        ("[model]\ncamera_rotation_error_deg = 1e308\n", "model.camera_rotation_error_deg: must be in [0, 30] deg"),
        ("[[camera]]\nposition = [1e308, 0.25, 0.9]\n[[camera]]\n", "camera[0].position[0]: must be in [-10, 10] m"),
        ("[vision]\nblur_px = 1e6\n", "vision.blur_px: must be in [0, 20] px"),
        ("[[camera]]\nresolution = [128000, 96000]\n[[camera]]\n", "camera[0].resolution[0]: must be in [16, 4096] px"),
        ("[plant]\nfriction = 1e308\n", "plant.friction: must be in [0.01, 10], got"),
        ("[target]\nposition = [1e308, 0.0, 0.42]\n", "target.position[0]: must be in [-1000, 1000], got 1e+308"),
        ("[target]\nposition = [0.0, 1000.5, 0.42]\n", "target.position[1]: must be in [-1000, 1000]"),
        ("[start]\npose = [2000.0, 0.0, 0.0]\n", "start.pose[0]: must be in [-1000, 1000]"),
        ("[platform]\nmass = 1" + "0" * 400 + "\n", "platform.mass: must be finite, got an integer of 401 digits"),
        ("[arm]\ncues = [[0.4, 0.0, 9.0]]\n", "arm.cues[0][2]: must be in [-5, 5] m, got 9.0"),
    ],
)
def test_values_that_broke_the_simulation_are_refused(text: str, expected: str):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text)
    assert str(info.value).startswith(expected), str(info.value)


def test_a_far_but_sane_target_is_accepted_and_its_errors_resolve_microns():
    sc = parse_scenario("[target]\nposition = [999.0, -999.0, 0.42]\n")
    assert np.spacing(np.abs(sc.target.B).max()) < 1e-12  # 1e-13 m: floats still resolve the error in mm


# ---------------------------------------------------------------- the start in front of the target (item 12)


def _corner_clearance(sc: Scenario) -> float:
    """Least normal coordinate of the outline's corners at ``sc.start_pose`` (direct, for one start)."""
    x, y, phi = sc.start_pose
    xr, xf, w = sc.platform.outline
    n = np.asarray(sc.target.normal[:2]) / np.linalg.norm(sc.target.normal[:2])
    c, s = math.cos(phi), math.sin(phi)
    corners = [(x + c * a - s * b, y + s * a + c * b) for a in (xr, xf) for b in (-w, w)]
    return min(float(np.dot(np.subtract(p, sc.target.B[:2]), n)) for p in corners)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[start]\npose = [0.2, 0.0, 0.0]\n", "start.pose"),  # K beyond the wall (B at x = 0, n = −x)
        ("[start]\npose = [-0.1, 0.0, 0.0]\n", "start.pose"),  # facing the wall, its front 0.05 m inside
        ("[start]\npose = [-0.5, 0.0, 0.0]\n[platform]\noutline = [-0.55, 0.6, 0.25]\n", "start.pose"),
        ("[start]\ndistance = 0.3\nbearing_deg = 0\nheading_deg = 180\n", "start.distance"),  # backing in: rear 0.25 m in
        ("[start]\ndistance = 2.0\nbearing_deg = 100\n", "start.distance"),  # behind the wall's plane
    ],
)
def test_a_start_inside_the_wall_is_refused(text: str, field: str):
    with pytest.raises(ScenarioError, match=rf"^{re.escape(field)}: the cart's outline .* beyond the target's surface"):
        parse_scenario(text)


def test_a_start_touching_nothing_is_accepted_right_up_to_the_wall():
    sc = parse_scenario("[start]\npose = [-0.16, 0.0, 0.0]\n")  # the front edge (x_front = 0.15) 1 cm from B's plane
    assert _corner_clearance(sc) == pytest.approx(0.01, abs=1e-12)


def test_a_sweep_whose_ranges_reach_into_the_wall_is_refused_though_its_midpoint_is_fine():
    ok = parse_scenario("[start]\ndistance = [2.0, 5.0]\nbearing_deg = [-30.0, 30.0]\n", allow_ranges=True)
    assert _corner_clearance(ok) > 1.0
    with pytest.raises(ScenarioError, match=r"start\.distance: .* beyond the target's surface, for some start its ranges"):
        parse_scenario("[start]\ndistance = [2.0, 5.0]\nbearing_deg = [-100.0, 100.0]\n", allow_ranges=True)
    with pytest.raises(ScenarioError, match=r"beyond the target's surface, for some start"):  # reversing in, close
        parse_scenario("[start]\ndistance = [0.3, 3.0]\nheading_deg = [-180.0, 180.0]\n", allow_ranges=True)


@settings(max_examples=60, deadline=None)
@given(
    d=st.tuples(st.floats(0.1, 3.0), st.floats(0.0, 2.0)),
    b=st.tuples(st.floats(-180.0, 180.0), st.floats(0.0, 120.0)),
    h=st.tuples(st.floats(-180.0, 180.0), st.floats(0.0, 200.0)),
    outline=st.tuples(st.floats(-1.0, -0.05), st.floats(0.0, 1.0), st.floats(0.05, 0.5)),
    normal_deg=st.floats(-180.0, 180.0),
)
def test_the_least_clearance_over_a_sweep_box_equals_a_dense_search(d, b, h, outline, normal_deg):
    """The closed form (sinusoids minimised over intervals) against brute force on a fine grid of starts."""
    lo_d, hi_d = d[0], min(d[0] + d[1], 100.0)
    lo_b, hi_b = b[0], min(b[0] + b[1], 180.0)
    lo_h, hi_h = h[0], min(h[0] + h[1], 180.0)
    n = (math.cos(math.radians(normal_deg)), math.sin(math.radians(normal_deg)), 0.0)
    base = replace(Scenario(), platform=replace(Scenario().platform, outline=outline),
                   target=replace(Scenario().target, normal=n))
    template = replace(base, ranges=(("start.distance", lo_d, hi_d), ("start.bearing_deg", lo_b, hi_b),
                                     ("start.heading_deg", lo_h, hi_h)))
    exact = start_clearance_m(template)
    # brute force: every start of a 2 × 61 × 61 grid, every corner, straight from the geometry of Start's docs
    dd, bb, hh = np.meshgrid([lo_d, hi_d], np.radians(np.linspace(lo_b, hi_b, 61)), np.radians(np.linspace(lo_h, hi_h, 61)))
    nu = math.radians(normal_deg)
    p = dd[..., None] * np.stack([np.cos(nu + bb), np.sin(nu + bb)], -1)  # K's origin, B at the origin
    phi = nu + bb + math.pi + hh  # facing B, turned by the heading
    grid = np.inf
    for cx in outline[:2]:
        for cy in (-outline[2], outline[2]):
            corner = p + np.stack([cx * np.cos(phi) - cy * np.sin(phi), cx * np.sin(phi) + cy * np.cos(phi)], -1)
            grid = min(grid, float(np.min(corner @ np.array(n[:2]))))
    # the grid never goes below the exact minimum; a grid step moves a corner by at most (d + its radius) · step
    step = math.radians(max(hi_b - lo_b, hi_h - lo_h) / 60)
    slack = (hi_d + math.hypot(max(-outline[0], outline[1]), outline[2])) * 2 * step
    assert exact <= grid + 1e-9
    assert grid - exact <= slack + 1e-9
    one = replace(base, start=Start(distance=lo_d, bearing_deg=lo_b, heading_deg=lo_h))
    assert start_clearance_m(one) == pytest.approx(_corner_clearance(one), abs=1e-9)


# ---------------------------------------------------------------- files that are not UTF-8 TOML (item 3)


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (bytes(range(256)) * 8, "a NUL byte at offset 0: not a text file"),
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "a NUL byte at offset 8: not a text file"),
        (b"# caf\xe9 (Latin-1)\n", "not UTF-8 text (byte 0xe9 at offset 5)"),
        (b"[run]\n\xff\xfeseed = 1\n", "not UTF-8 text (byte 0xff at offset 6)"),
        ("[run]\nseed = 1\n".encode("utf-16"), "UTF-16 text; save it as UTF-8"),
        ("[run]\nseed = 1\n".encode("utf-16-le"), "a NUL byte at offset 1: not a text file"),
        ("[run]\nseed = 1\n".encode("utf-32"), "UTF-32 text; save it as UTF-8"),
        (b"a = " + b"[" * 1000 + b"]" * 1000 + b"\n", "arrays or tables nested too deep"),
        (b"a = " + b"{b = " * 1000 + b"1" + b"}" * 1000 + b"\n", "arrays or tables nested too deep"),
        (b"[run]\nseed = " + b"7" * 5000 + b"\n", "unreadable value (Exceeds the limit (4300 digits)"),
        (b"# padding\n" * 110_000, "larger than 1 MiB"),
    ],
)
def test_a_file_that_is_not_utf8_toml_is_refused_in_one_line(tmp_path: Path, content: bytes, expected: str):
    f = tmp_path / "s.toml"
    f.write_bytes(content)
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    msg = str(info.value)
    assert msg.startswith(f"{f}: ") and expected in msg and "\n" not in msg, msg


def test_a_utf8_byte_order_mark_is_accepted():
    assert load_scenario_bytes(codecs.BOM_UTF8 + b"[run]\nseed = 4\n").run.seed == 4


def load_scenario_bytes(content: bytes) -> Scenario:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "s.toml"
        p.write_bytes(content)
        return load_scenario(p)


def test_endless_and_special_files_are_refused_without_reading_them_whole(tmp_path: Path):
    with pytest.raises(ScenarioError, match=r"^/dev/zero: larger than 1 MiB"):
        load_scenario("/dev/zero")
    with pytest.raises(ScenarioError, match=r"cannot read \(Is a directory\)"):
        load_scenario(tmp_path)


# ---------------------------------------------------------------- one line means one line (item 10)


def test_echoed_keys_values_and_file_names_stay_on_one_short_line(tmp_path: Path):
    with pytest.raises(ScenarioError) as info:
        parse_scenario('[platform]\n"a\\nb" = 1\n')
    assert str(info.value).startswith("platform.a\\nb: unknown key")
    huge = "x" * 1_000_000
    with pytest.raises(ScenarioError) as info:
        parse_scenario(f'[platform]\nmass = "{huge}"\n')
    msg = str(info.value)
    assert msg.startswith("platform.mass: expected a number, got str 'xxx") and len(msg) < 200, len(msg)
    assert "characters cut" in msg
    odd = tmp_path / "two\nlines.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(odd)
    assert "\n" not in str(info.value) and str(info.value).endswith("two\\nlines.toml: file not found")


# ---------------------------------------------------------------- seeds (item 11)


def test_seeds_have_one_range():
    assert parse_scenario(f"[run]\nseed = {2**63 - 1}\n").run.seed == 2**63 - 1
    for seed in (2**63, 2**70, -1):
        with pytest.raises(ScenarioError, match=rf"^run\.seed: must be in \[0, 9223372036854775807\], got {seed}$"):
            parse_scenario(f"[run]\nseed = {seed}\n")


def test_negative_zero_is_read_as_zero():
    """A model error of -0.0 (found by the fuzzer) drew from uniform(+0.0, -0.0): numpy refuses high < low."""
    from ncsm.belief import make_belief

    sc = parse_scenario("[model]\ncamera_rotation_error_deg = -0.0\ncamera_position_error = -0.0\n")
    assert math.copysign(1.0, sc.model.camera_rotation_error_deg) == 1.0  # +0.0, exactly (a conversion)
    belief = make_belief(sc, np.random.default_rng(0))  # raised ValueError before
    for nominal, true in zip(belief.cameras, sc.cameras, strict=True):  # no pose error: the true pose
        assert np.allclose(nominal.R_KC, true.R_KC, rtol=0, atol=1e-15)
        assert np.allclose(nominal.p_KO, true.position, rtol=0, atol=1e-15)


# ---------------------------------------------------------------- ranges on every number (issue 11)

SWEEP_DEFAULT_DRAWS = {  # (run seed, distance, bearing_deg, heading_deg, height) of trials of sweep_default.toml,
    # as main drew them before ranges covered every field (commit 95cace9); trial 448 is docs/sweep.md's failure
    0: (8697063857760222071, 2.9490114571564945, 13.340555318989523, -11.231907437019203, 0.39804172688023953),
    1: (6246038554070098266, 2.7289602456284636, 6.705827779308713, -2.307005105365956, 0.5382228112600805),
    448: (987014534700487636, 4.809446244991939, 25.977700956392212, -3.5614114313642187, 0.28752432629815716),
    999: (5988877290145238547, 2.355153110698239, -18.90273438073364, -7.430882890381891, 0.4044290252188433),
}


def test_an_existing_sweep_file_draws_exactly_what_it_drew_before():
    from ncsm.experiments.spec import load_spec, trial_scenarios

    spec = load_spec(ROOT / "scenarios" / "sweep_default.toml", 1000, None, ())
    for k, sc in trial_scenarios(spec, SWEEP_DEFAULT_DRAWS):
        got = (sc.run.seed, sc.start.distance, sc.start.bearing_deg, sc.start.heading_deg, sc.target.height)
        assert got == SWEEP_DEFAULT_DRAWS[k], k  # the same generator calls in the same order: bit for bit


def _ranges(text: str) -> dict[str, tuple[float, float]]:
    return {p: (lo, hi) for p, lo, hi in parse_scenario(text, allow_ranges=True).ranges}


def test_the_type_says_where_a_number_goes_so_a_vector_is_never_a_range():
    cams = '[[camera]]\nname = "a"\n{}\n[[camera]]\nname = "b"\n[sweep]\nsymmetric_cameras = false\n'
    assert _ranges(cams.format("position = [-0.35, 0.25, 0.9]")) == {}  # a fixed vector
    assert _ranges(cams.format("position = [[-0.45, -0.2], 0.25, 0.9]")) == {"camera[0].position[0]": (-0.45, -0.2)}
    assert _ranges(cams.format("focal_px = [850, 1400]")) == {"camera[0].focal_px": (850.0, 1400.0)}
    assert _ranges("[arm]\nlimits_deg = [-20, 50]\n") == {}  # two numbers of a 2-vector, not a range
    assert _ranges("[arm]\nlimits_deg = [[-30, -10], [40, 60]]\n") == {"arm.limits_deg[0]": (-30.0, -10.0),
                                                                       "arm.limits_deg[1]": (40.0, 60.0)}
    assert _ranges("[arm]\ncues = [[0.36, 0, 0.02], [[0.4, 0.45], 0, -0.02]]\n") == {"arm.cues[1][0]": (0.4, 0.45)}
    for text, message in [
        (cams.format("position = [-0.45, -0.2]"), r"camera\[0\]\.position: expected 3 elements, got 2"),
        (cams.format("principal_px = [[600, 680], [479.5]]"), r"principal_px\[1\]: a range is \[lo, hi\], got 1"),
        (cams.format("focal_px = [[850, 900], [1000, 1400]]"), r"focal_px\[0\]: expected a number"),
        ("[arm]\nlimits_deg = [[-30, 60], 50]\n", r"arm\.limits_deg: must be in increasing order"),  # at an end
        ("[run]\nseed = [1, 2]\n", r"run\.seed: not sweepable"),
        ("[motors]\nservo_rate_hz = [500, 1000]\n", r"motors\.servo_rate_hz: not sweepable"),
        ("[vision]\nlatency_s = [0.05, 0.2005]\n", r"vision\.latency_s: both ends of a range must be whole multiples"),
        ("[sweep]\nsymmetric_cameras = 1\n", r"sweep\.symmetric_cameras: expected true or false"),
    ]:
        with pytest.raises(ScenarioError, match=message):
            parse_scenario(text, allow_ranges=True)
    with pytest.raises(ScenarioError, match=r"camera\[0\]\.position\[0\]: a range \[lo, hi\] is only allowed in `ncsm sweep`"):
        parse_scenario(cams.format("position = [[-0.45, -0.2], 0.25, 0.9]"))


def test_integer_ranges_draw_integers_over_both_ends_and_latency_lands_on_the_dt_grid():
    sc = parse_scenario("[control]\naverage_frames = [5, 8]\n[vision]\nlatency_s = [0.05, 0.2]\n", allow_ranges=True)
    assert sc.control.average_frames == 6 and sc.vision.latency_s == pytest.approx(0.125)  # the midpoints
    draws = [draw_trial(sc, np.random.default_rng(k)) for k in range(200)]
    frames = [d.control.average_frames for d in draws]
    assert set(frames) == {5, 6, 7, 8} and all(isinstance(f, int) for f in frames)
    steps = np.array([d.vision.latency_s / d.run.dt for d in draws])
    assert np.abs(steps - np.round(steps)).max() < 1e-6 and steps.min() >= 50 - 1e-6 and steps.max() <= 200 + 1e-6
    assert len(set(np.round(steps))) > 100  # rounded, not collapsed onto a few values


def test_the_second_camera_mirrors_the_first_unless_the_file_says_otherwise():
    two = '[[camera]]\nname = "l"\n{}\n[[camera]]\nname = "r"\n{}'
    left = "position = [[-0.45, -0.2], [0.15, 0.35], [0.8, 1.1]]\nlook_at = [1.6, [-0.1, 0.1], 0.4]\nfocal_px = [850, 1400]"
    sc = parse_scenario(two.format(left, ""), allow_ranges=True)
    assert [p for p, _, _ in sc.ranges] == ["camera[0].position[0]", "camera[0].position[1]", "camera[0].position[2]",
                                            "camera[0].look_at[1]", "camera[0].focal_px"]  # one draw each, for both
    for k in range(20):
        d = draw_trial(sc, np.random.default_rng(k))
        a, b = d.cameras
        assert b.position == (a.position[0], -a.position[1], a.position[2]) and a.position[1] > 0.0
        assert b.look_at == (a.look_at[0], -a.look_at[1], a.look_at[2]) and b.focal_px == a.focal_px
        assert b.name == "r"
        # the mirror image in K's x–z plane, its image x axis flipped to stay right-handed (x right, y down)
        np.testing.assert_allclose(b.R_KC, np.diag([1.0, -1.0, 1.0]) @ a.R_KC @ np.diag([-1.0, 1.0, 1.0]), atol=1e-12)
    rot = parse_scenario(two.format("rotation_deg = [[5, 15], 20, [-2, 2]]", ""), allow_ranges=True)
    d = draw_trial(rot, np.random.default_rng(3))
    assert d.cameras[1].rotation_deg == (-d.cameras[0].rotation_deg[0], 20.0, -d.cameras[0].rotation_deg[2])
    np.testing.assert_allclose(d.cameras[1].R_KC, np.diag([1.0, -1.0, 1.0]) @ d.cameras[0].R_KC @ np.diag([-1.0, 1.0, 1.0]),
                               atol=1e-12)  # negating yaw and roll is the same mirror image
    with pytest.raises(ScenarioError, match=r"camera\[1\]\.focal_px: camera\[1\] mirrors camera\[0\]'s ranges .* "
                                            r"symmetric_cameras = false"):
        parse_scenario(two.format("", "focal_px = [850, 1400]"), allow_ranges=True)
    independent = parse_scenario(two.format(left, "focal_px = [850, 1400]") + "\n[sweep]\nsymmetric_cameras = false\n",
                                 allow_ranges=True)
    d = draw_trial(independent, np.random.default_rng(0))
    assert d.cameras[1].position == (-0.35, 0.25, 0.9)  # its own (default) value: nothing mirrored
    assert d.cameras[1].focal_px != d.cameras[0].focal_px  # its own draw
    assert scenario_from_dict(sc.to_dict(), allow_ranges=True) == sc  # the template round-trips with its ranges


def test_ranges_on_an_absolute_start_keep_every_start_out_of_the_wall():
    ok = parse_scenario("[start]\npose = [[-3.0, -2.0], [-1.0, 1.0], [-30, 30]]\n", allow_ranges=True)
    assert start_clearance_m(ok) == pytest.approx(2.0 - 0.15 * math.cos(math.radians(30)) - 0.25 * math.sin(math.radians(30)))
    with pytest.raises(ScenarioError, match=r"start\.pose: .* beyond the target's surface, for some start"):
        parse_scenario("[start]\npose = [[-3.0, -0.1], 0.0, 0.0]\n", allow_ranges=True)
