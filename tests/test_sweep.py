"""`ncsm sweep`: trial seeds, bad input, the store, resume after Ctrl-C and `kill -9`, 1 vs 2 workers.

Trials are short (the scripted `open-loop` base for 1 s of simulated time, ≈ 0.2 s wall each).
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ncsm.cli import main
from ncsm.experiments.errors import SweepError
from ncsm.experiments.progress import Progress, format_duration, render_progress, render_summary
from ncsm.experiments.runner import run_trial
from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.experiments.store import STORE_FILE, SUMMARY_FILE, SweepStore, read_records, read_runs, read_sweep
from ncsm.experiments.table import COLUMN_NAMES, table_row
from ncsm.scenario import load_scenario, scenario_from_dict

NCSM = str(Path(sys.executable).with_name("ncsm"))
QUICK = """
[start]
distance = [2.0, 5.0]
bearing_deg = [-30.0, 30.0]
heading_deg = [-15.0, 15.0]
[target]
height = [0.25, 0.60]
[control]
base = "open-loop"
[run]
duration_s = 1.0
seed = 7
"""


@pytest.fixture
def quick(tmp_path: Path) -> Path:
    p = tmp_path / "quick.toml"
    p.write_text(QUICK, encoding="utf-8")
    return p


def _sweep(*args: str | Path) -> int:
    return main(["sweep", *map(str, args)])


def _assert_same_sweep(a: Path, b: Path) -> None:
    """Exact equality of the stored records and of every column of the analysis table."""
    assert read_records(a) == read_records(b)
    ta, tb = read_sweep(a).table, read_sweep(b).table
    for name in COLUMN_NAMES:
        np.testing.assert_array_equal(ta[name], tb[name], err_msg=name)


def _stored(out: Path) -> int:
    """Trials committed so far in ``out`` (0 before the store exists); never creates anything."""
    if not (out / STORE_FILE).is_file():
        return 0
    con = sqlite3.connect(out / STORE_FILE, timeout=10)
    try:
        return con.execute("SELECT COUNT(*) FROM trials").fetchone()[0]
    except sqlite3.OperationalError:  # store being created
        return 0
    finally:
        con.close()


# ---------------------------------------------------------------- trials and seeds


def test_trial_k_depends_only_on_template_base_seed_and_k(quick):
    spec = load_spec(quick, trials=20, base_seed=None, overrides=())
    assert spec.base_seed == 7  # default: the scenario's [run] seed
    everything = dict(trial_scenarios(spec, range(20)))
    alone = dict(trial_scenarios(spec, [13, 2]))
    assert alone[13] == everything[13] and alone[2] == everything[2]
    # the seed sequence is SeedSequence(base).spawn(N): child k is the same for any N >= k + 1
    longer = dict(trial_scenarios(replace(spec, trials=50), [13]))
    assert longer[13] == everything[13]
    # trials differ, draws stay in their ranges, each trial has its own run seed
    seeds = {sc.run.seed for sc in everything.values()}
    assert len(seeds) == 20
    distances = np.array([sc.start.distance for sc in everything.values()])
    heights = np.array([sc.target.height for sc in everything.values()])
    assert np.all((distances >= 2.0) & (distances <= 5.0)) and np.ptp(distances) > 1.0
    assert np.all((heights >= 0.25) & (heights <= 0.60))
    assert all(sc.ranges == () for sc in everything.values())
    other = dict(trial_scenarios(load_spec(quick, trials=20, base_seed=8, overrides=()), [13]))
    assert other[13] != everything[13]


def test_set_overrides_fields_and_keeps_the_draw_order(quick):
    spec = load_spec(quick, 5, None, ("control.base=arc", "run.duration_s=2", "start.distance=[3.0, 4.0]"))
    assert spec.template.control.base == "arc"
    assert spec.template.run.duration_s == 2.0
    assert [path for path, _, _ in spec.template.ranges] == [
        "start.distance", "start.bearing_deg", "start.heading_deg", "target.height"
    ]
    assert spec.template.ranges[0] == ("start.distance", 3.0, 4.0)
    plain = load_spec(quick, 5, None, ())
    same = load_spec(quick, 5, None, ("control.base=open-loop",))
    assert dict(trial_scenarios(same, range(5))) == dict(trial_scenarios(plain, range(5)))


def test_stored_record_reruns_to_the_same_record(quick, tmp_path):
    out = tmp_path / "s"
    assert _sweep(quick, "--trials", 2, "--out", out) == 0
    for k, rec in read_records(out).items():
        assert rec["seed"] == read_sweep(out).table["seed"][k]
        assert run_trial(scenario_from_dict(rec["scenario"])) == rec


# ---------------------------------------------------------------- bad input: exit 2, one line


@pytest.mark.parametrize(
    ("text", "args", "message"),
    [
        ("[start]\ndistanse = [2.0, 5.0]\n", (), "start.distanse: unknown key"),
        ("[start]\ndistance = [5.0, 2.0]\n", (), "start.distance: range [5.0, 2.0] has min > max"),
        ("[start]\ndistance = [-1.0, 5.0]\n", (), "start.distance: must be > 0, got -1.0"),
        ("[run]\nduration_s = [1.0, 2.0]\n", (), "run.duration_s: expected a number"),
        ('[ranges]\n"start.distance" = [2.0, 5.0]\n', (), "[ranges]: unknown table"),
        ("[start]\npose = [1, 2, 0]\nbearing_deg = [-5.0, 5.0]\n", (), "start.bearing_deg: a range has no effect"),
        ("", ("--trials", "0"), "--trials: must be >= 1, got 0"),
        ("", ("--trials", "-3"), "--trials: must be >= 1, got -3"),
        ("", ("--seed", "-1"), "--seed: must be in [0, "),
        ("", ("--workers", "0"), "--workers: must be >= 1, got 0"),
        ("", ("--set", "control.base=warp"), "--set control.base=warp: control.base: must be one of"),
        ("", ("--set", "camera.focal_px=900"), "--set camera.focal_px=900: [[camera]] entries cannot be set"),
        ("", ("--set", "nonsense"), "--set nonsense: expected TABLE.KEY=VALUE"),
        ("", ("--set", "bogus.x=1"), "--set bogus.x=1: [bogus]: unknown table"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, text, args, message):
    scenario = tmp_path / "bad.toml"
    scenario.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    argv = [scenario, "--out", out, *args]
    if "--trials" not in args:
        argv += ["--trials", "3"]
    assert _sweep(*argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_missing_scenario_file_exits_2(tmp_path, capsys):
    assert _sweep(tmp_path / "nope.toml", "--trials", 3, "--out", tmp_path / "out") == 2
    assert "nope.toml: file not found" in capsys.readouterr().err


def test_resume_with_other_inputs_is_refused(quick, tmp_path, capsys):
    out = tmp_path / "s"
    assert _sweep(quick, "--trials", 2, "--out", out) == 0
    before = read_records(out)
    for args, message in [
        (("--trials", 3), "a different --trials (2 then, 3 now)"),
        (("--trials", 2, "--seed", 8), "a different --seed (7 then, 8 now)"),
        (("--trials", 2, "--set", "run.duration_s=1.5"), "a different scenario"),
    ]:
        capsys.readouterr()
        assert _sweep(quick, "--out", out, *args) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err
    other = tmp_path / "other.toml"
    other.write_text(QUICK.replace("[2.0, 5.0]", "[2.0, 4.0]"), encoding="utf-8")
    assert _sweep(other, "--trials", 2, "--out", out) == 2
    assert "a different scenario" in capsys.readouterr().err
    assert read_records(out) == before  # nothing was touched


def test_same_inputs_from_another_path_resume(quick, tmp_path, capsys):
    out = tmp_path / "s"
    assert _sweep(quick, "--trials", 2, "--out", out) == 0
    copy = tmp_path / "copy.toml"
    copy.write_text(quick.read_text(encoding="utf-8"), encoding="utf-8")
    capsys.readouterr()
    assert _sweep(copy, "--trials", 2, "--out", out) == 0
    assert "(0 run now, 2 stored before)" in capsys.readouterr().out


def test_a_directory_that_is_not_a_sweep_is_refused(quick, tmp_path, capsys):
    out = tmp_path / "s"
    out.mkdir()
    (out / STORE_FILE).write_text("not a database at all, just text" * 100, encoding="utf-8")
    assert _sweep(quick, "--trials", 2, "--out", out) == 2
    assert "not a sweep store" in capsys.readouterr().err


def test_a_second_sweep_cannot_write_into_a_running_one(quick, tmp_path):
    spec = load_spec(quick, 2, None, ())
    with SweepStore(tmp_path / "s", spec.manifest()):
        with pytest.raises(SweepError, match="another `ncsm sweep` is writing here"):
            SweepStore(tmp_path / "s", spec.manifest())
    with SweepStore(tmp_path / "s", spec.manifest()) as store:  # free again once closed
        assert store.finished() == {}


# ---------------------------------------------------------------- the store and the table


def test_table_is_one_pandas_line_and_matches_the_records(quick, tmp_path):
    out = tmp_path / "s"
    assert _sweep(quick, "--trials", 4, "--out", out) == 0
    df = pd.read_sql("SELECT * FROM trials", sqlite3.connect(out / STORE_FILE))
    assert list(df.columns) == list(COLUMN_NAMES)
    assert df["trial"].tolist() == [0, 1, 2, 3]
    records = read_records(out)
    for k, rec in records.items():
        assert df.loc[k, "error_normal_mm"] == rec["error_mm"]["normal"]
        assert df.loc[k, "status"] == rec["status"]
        sc = scenario_from_dict(rec["scenario"])
        assert df.loc[k, "start_distance_m"] == sc.start.distance
        # start position in the target frame: back to W gives the start pose
        n_h = sc.target.frame[0, :2] / np.linalg.norm(sc.target.frame[0, :2])
        t1 = sc.target.frame[1, :2]
        p = sc.target.B[:2] + df.loc[k, "start_n_m"] * n_h + df.loc[k, "start_t1_m"] * t1
        np.testing.assert_allclose(p, sc.start_pose[:2], atol=1e-12)
        assert np.hypot(df.loc[k, "start_n_m"], df.loc[k, "start_t1_m"]) == pytest.approx(sc.start.distance)
    assert tuple(table_row(0, records[0])) == COLUMN_NAMES
    manifest = read_sweep(out).manifest
    assert manifest["identity"]["trials"] == 4 and manifest["identity"]["base_seed"] == 7
    assert manifest["source"] == str(quick)
    assert load_scenario(quick, allow_ranges=True).ranges == tuple(tuple(r) for r in manifest["identity"]["ranges"])


def test_one_and_two_workers_give_identical_trials(quick, tmp_path):
    assert _sweep(quick, "--trials", 6, "--out", tmp_path / "w1") == 0
    assert _sweep(quick, "--trials", 6, "--workers", 2, "--out", tmp_path / "w2") == 0
    _assert_same_sweep(tmp_path / "w1", tmp_path / "w2")


def _start(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_for_stored(out: Path, proc: subprocess.Popen, at_least: int) -> None:
    deadline = time.monotonic() + 60.0
    while _stored(out) < at_least:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the sweep stored nothing in 60 s"
        time.sleep(0.02)


def test_ctrl_c_and_kill_9_then_resume_lose_nothing_and_repeat_nothing(quick, tmp_path):
    n = 40
    out = tmp_path / "interrupted"
    cmd = [NCSM, "sweep", str(quick), "--trials", str(n), "--workers", "2", "--out", str(out)]

    proc = _start(cmd)  # Ctrl-C: SIGINT to the whole process group, as a terminal sends it
    try:
        _wait_for_stored(out, proc, 3)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "ncsm: interrupted" in err and "Traceback" not in err
    after_ctrl_c = _stored(out)
    assert 3 <= after_ctrl_c < n

    proc = _start(cmd)  # kill -9 of the sweep and its workers, mid-run
    try:
        _wait_for_stored(out, proc, after_ctrl_c + 3)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
    after_kill = _stored(out)
    assert after_ctrl_c + 3 <= after_kill < n

    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"sweep: {n}/{n} trials in {out} ({n - after_kill} run now, {after_kill} stored before)" in done.stdout

    reference = tmp_path / "uninterrupted"
    assert _sweep(quick, "--trials", n, "--out", reference) == 0
    _assert_same_sweep(out, reference)
    assert sorted(read_records(out)) == list(range(n))
    # The runs log counts each stored trial once, in the run that stored it, even across kill -9.
    runs = read_runs(out)
    assert [r["trials_run"] for r in runs] == [after_ctrl_c, after_kill - after_ctrl_c, n - after_kill]
    assert all(r["backend"] == "2 local worker processes" and r["wall_s"] > 0 for r in runs)


# ---------------------------------------------------------------- terminal output


def test_progress_line_shows_count_success_rate_and_eta():
    p = Progress(total=200, done=50, engaged=45, ran_now=40, elapsed_s=120.0)
    assert p.trials_per_min == pytest.approx(20.0)
    assert p.eta_s == pytest.approx(450.0)  # 150 trials left at 20 per minute
    line = render_progress(p, width=20)
    assert line == " 50/200 [#####...............]  25%  engaged 45/50 (90.0%)  20.0 trials/min  ETA 7m30s"
    first = render_progress(Progress(total=10, done=0, engaged=0, ran_now=0, elapsed_s=0.0), width=4)
    assert first == " 0/10 [....]   0%  engaged 0/0 (--)  -- trials/min  ETA --"
    assert [format_duration(s) for s in (42.4, 185.0, 3725.0)] == ["42s", "3m05s", "1h02m"]


def test_summary_line_gives_the_wilson_interval():
    p = Progress(total=263, done=263, engaged=81, ran_now=263, elapsed_s=600.0)
    line = render_summary(p, "DIR", "2 local worker processes")
    assert line == (
        "sweep: 263/263 trials in DIR (263 run now, 0 stored before); engaged 81/263 = 30.8% "
        "(95% CI 25.5–36.6%); 10m00s on 2 local worker processes, 26.3 trials/min"
    )


def test_sweep_prints_progress_and_summary(quick, tmp_path):
    out = tmp_path / "s"
    res = subprocess.run([NCSM, "sweep", str(quick), "--trials", "3", "--out", str(out)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("\n") == 1 and res.stdout.startswith("sweep: 3/3 trials")
    assert "3/3 [########################] 100%  engaged 0/3 (0.0%)" in res.stderr
    summary = json.loads((out / SUMMARY_FILE).read_text(encoding="utf-8"))
    assert (summary["finished"], summary["engaged"], summary["statuses"]) == (3, 0, {"timeout": 3})
    assert summary["tolerance_mm"]["normal"]["mean"] is None  # no engaged trial


def test_runs_log_times_each_invocation_and_the_report_shows_it(quick, tmp_path):
    out = tmp_path / "s"
    t0 = time.monotonic()
    assert _sweep(quick, "--trials", 4, "--out", out) == 0
    elapsed = time.monotonic() - t0
    assert _sweep(quick, "--trials", 4, "--out", out) == 0  # nothing left to run: no row
    (run,) = read_runs(out)
    assert run["trials_run"] == 4 and run["backend"] == "1 process (this one)"
    assert 0 < run["wall_s"] <= elapsed
    assert main(["report", str(out)]) == 0
    text = (out / "report.md").read_text(encoding="utf-8")
    per_min = f"{60.0 * 4 / run['wall_s']:.1f}"
    assert f"| {run['started_utc']} | 1 process (this one) | 4 | {format_duration(run['wall_s'])} | {per_min} |" in text


def test_docs_describe_every_column():
    docs = (Path(__file__).resolve().parents[1] / "docs" / "sweep.md").read_text(encoding="utf-8")
    assert [name for name in COLUMN_NAMES if f"`{name}`" not in docs] == []
