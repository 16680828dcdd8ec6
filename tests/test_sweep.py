"""`ncsm sweep`: trial seeds, bad input, the store, resume after Ctrl-C and `kill -9`, 1 vs 2 workers.

Trials are short (the scripted `open-loop` base for 1 s of simulated time, ≈ 0.2 s wall each).
"""

from __future__ import annotations

import json
import os
import shutil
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
from ncsm.errors import ScenarioError
from ncsm.experiments.backends import max_local_workers
from ncsm.experiments.errors import SweepError
from ncsm.experiments.progress import Progress, format_duration, render_progress, render_summary
from ncsm.experiments.runner import run_trial
from ncsm.experiments.spec import load_spec, trial_scenarios, trial_seed_sequence, with_fields
from ncsm.experiments.store import (
    STORE_FILE,
    SUMMARY_FILE,
    SweepStore,
    check_store,
    read_records,
    read_runs,
    read_sweep,
)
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


def test_trial_seed_sequence_is_the_spawned_child():
    children = np.random.SeedSequence(7).spawn(20)
    for k in (0, 13, 19):
        assert np.array_equal(trial_seed_sequence(7, k).generate_state(8), children[k].generate_state(8))
    assert not np.array_equal(trial_seed_sequence(7, 1).generate_state(8), children[0].generate_state(8))


def test_with_fields_replaces_tables_keeps_the_draw_order_and_fails_like_a_file(quick):
    spec = load_spec(quick, 5, None, ())
    sc = with_fields(spec.template, {"target": {"height": [0.3, 0.4]}, "control": {"base": "arc"}})
    assert sc.control.base == "arc" and sc.start.distance == spec.template.start.distance
    assert [path for path, _, _ in sc.ranges] == [path for path, _, _ in spec.template.ranges]
    assert sc.ranges[-1] == ("target.height", 0.3, 0.4)
    bad = quick.with_name("bad.toml")
    bad.write_text(quick.read_text() + "\n[vision]\nnoise_px = -1.0\n")
    with pytest.raises(ScenarioError) as from_file:
        load_spec(bad, 5, None, ())
    with pytest.raises(ScenarioError) as from_fields:
        with_fields(spec.template, {"vision": {"noise_px": -1.0}})
    assert str(from_fields.value) == str(from_file.value)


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
        ("[start]\ndistance = [-1.0, 5.0]\n", (), "start.distance: must be in [0.1, 100] m, got -1.0"),
        ("[start]\nbearing_deg = [-1e308, 1e308]\n", (), "start.bearing_deg: must be in [-180, 180] deg, got -1e+308"),
        ("[start]\nbearing_deg = [-100.0, 100.0]\n", (), "start.distance: the cart's outline (platform.outline) starts"),
        ("[run]\ndt = [0.001, 0.002]\n", (), "run.dt: not sweepable"),
        ("[vision]\nrate_hz = [15.0, 1000.0]\n", (), "(with every range at its upper end)"),
        ('[ranges]\n"start.distance" = [2.0, 5.0]\n', (), "[ranges]: unknown table"),
        ("[start]\npose = [-2, 1, 0]\nbearing_deg = [-5.0, 5.0]\n", (), "start.bearing_deg: a range has no effect"),
        ("[target]\nheight = 0.4\nposition = [0, 0, [0.3, 0.5]]\n", (), "target.position[2]: a range has no effect"),
        ("", ("--trials", "0"), "--trials: must be in [1, 100000], got 0"),
        ("", ("--trials", "-3"), "--trials: must be in [1, 100000], got -3"),
        ("", ("--trials", "1000000000000"), "--trials: must be in [1, 100000], got 1000000000000"),
        ("", ("--seed", "-1"), "--seed: must be in [0, "),
        ("", ("--workers", "0"), f"--workers: must be in [1, {max_local_workers()}] (4 per CPU of this machine), got 0"),
        ("", ("--workers", "1000000"), "--workers: must be in [1, "),
        ("", ("--connect-timeout", "nan"), "--connect-timeout: must be in (0, 3600] s, got nan"),
        ("", ("--connect-timeout", "inf"), "--connect-timeout: must be in (0, 3600] s, got inf"),
        ("", ("--set", "run.seed=1180591620717411303424"), "run.seed: must be in [0, 9223372036854775807]"),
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


def _rewrite_manifest(con: sqlite3.Connection, change) -> None:
    manifest = json.loads(con.execute("SELECT value FROM meta").fetchone()[0])
    change(manifest)
    con.execute("UPDATE meta SET value = ?", (json.dumps(manifest),))


def _damage_page(path: Path, table: str) -> None:
    """Overwrite the root page of ``table``'s b-tree with garbage (the database file stays a database)."""
    con = sqlite3.connect(path)
    (root,) = con.execute("SELECT rootpage FROM sqlite_master WHERE name = ?", (table,)).fetchone()
    (size,) = con.execute("PRAGMA page_size").fetchone()
    con.close()
    data = bytearray(path.read_bytes())
    data[(root - 1) * size : root * size] = bytes(range(256)) * (size // 256)
    path.write_bytes(bytes(data))


STORE_DAMAGE = {  # what was done to a finished 3-trial store → why it is not a sweep store any more
    "manifest not JSON": (lambda con: con.execute("UPDATE meta SET value = '{\"identity\": '"), "its manifest is not JSON"),
    "manifest lacks a key": (lambda con: _rewrite_manifest(con, lambda m: m["identity"].pop("trials")),
                             "its manifest lacks identity.trials"),
    "manifest's scenario bad": (lambda con: _rewrite_manifest(con, lambda m: m["identity"]["template"]["run"].update(dt=-1)),
                                "the scenario in its manifest: run.dt: must be in"),
    "trials table dropped": (lambda con: con.execute("DROP TABLE trials"), "no trials table"),
    "records table dropped": (lambda con: con.execute("DROP TABLE records"), "no records table"),
    "record not JSON": (lambda con: con.execute("UPDATE records SET record = substr(record, 1, 500) WHERE trial = 1"),
                        "damaged: the record of trial 1 is not JSON"),
    "record altered": (lambda con: con.execute("UPDATE records SET record = replace(record, '\"timeout\"', '\"engaged\"') "
                                               "WHERE trial = 2"),
                       "damaged: the record of trial 2 disagrees with its row"),
    "record lost": (lambda con: con.execute("DELETE FROM records WHERE trial = 0"), "damaged: trial 0 lacks its row or record"),
    "records page damaged": (None, "damaged: "),
}


@pytest.fixture(scope="module")
def finished_store(tmp_path_factory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("finished")
    scenario = d / "quick.toml"
    scenario.write_text(QUICK, encoding="utf-8")
    assert _sweep(scenario, "--trials", 3, "--out", d / "s") == 0
    return scenario, d / "s"


@pytest.mark.parametrize("damage", list(STORE_DAMAGE))
def test_a_damaged_store_is_refused_by_report_and_resume(finished_store, tmp_path, capsys, damage):
    scenario, original = finished_store
    out = tmp_path / "s"
    shutil.copytree(original, out)
    change, why = STORE_DAMAGE[damage]
    if change is None:
        _damage_page(out / STORE_FILE, "records")
    else:
        con = sqlite3.connect(out / STORE_FILE, isolation_level=None)
        change(con)
        con.close()
    before = (out / STORE_FILE).read_bytes()
    capsys.readouterr()
    for argv in (["report", str(out)], ["sweep", str(scenario), "--trials", "3", "--out", str(out)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{out / STORE_FILE}: not a sweep store ({why}" in err, err
    assert (out / STORE_FILE).read_bytes() == before  # neither touched it
    assert not (out / "report.md").exists()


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


def _default_sigint() -> None:
    """In the child before exec: Ctrl-C acts as on a terminal even if the test runner was started with it ignored
    (as a shell does for a background job), which the child would otherwise inherit."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_default_sigint)


def _children(pid: int) -> list[int]:
    """Live (not zombie) child processes of ``pid``, from /proc."""
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()  # after "pid (comm)": state, ppid, ...
        except OSError:  # gone meanwhile
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            kids.append(int(stat.parent.name))
    return kids


def _alive(pids: list[int]) -> list[int]:
    live = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            live.append(pid)
    return live


def _wait_gone(pids: list[int], timeout_s: float = 30.0) -> list[int]:
    """Wait until none of ``pids`` lives; return those still alive after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while _alive(pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return _alive(pids)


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


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_workers_die_with_the_sweep_when_it_is_killed(quick, tmp_path):
    """kill -9 of the sweep process alone (not its group): its workers must not live on as orphans."""
    out = tmp_path / "s"
    proc = _start([NCSM, "sweep", str(quick), "--trials", "400", "--workers", "2", "--out", str(out)])
    try:
        _wait_for_stored(out, proc, 2)
        workers = _children(proc.pid)
        assert len(workers) >= 2, workers  # two workers (and multiprocessing's resource tracker)
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
        assert _wait_gone(workers) == []
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def test_sigterm_stops_a_sweep_as_ctrl_c_does(quick, tmp_path):
    out = tmp_path / "s"
    proc = _start([NCSM, "sweep", str(quick), "--trials", "400", "--workers", "2", "--out", str(out)])
    try:
        _wait_for_stored(out, proc, 3)
        workers = _children(proc.pid)
        proc.terminate()  # SIGTERM to the sweep process only, as a batch system or `kill` sends it
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.endswith("ncsm: terminated\n") and "Traceback" not in err, err
    assert _wait_gone(workers, 10.0) == []
    assert 3 <= _stored(out) < 400
    check_store(out)  # whole: it resumes like any interrupted sweep


@pytest.mark.parametrize("delay_s", [0.0, 0.3])
def test_ctrl_c_while_the_workers_start_prints_no_traceback(quick, tmp_path, delay_s):
    """Ctrl-C (SIGINT to the whole process group) just as the worker processes are being started."""
    proc = _start([NCSM, "sweep", str(quick), "--trials", "40", "--workers", "2", "--out", str(tmp_path / "s")])
    try:
        assert proc.stderr.readline().startswith("ncsm sweep: 40 trials")  # the store is open, workers come next
        time.sleep(delay_s)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert err.endswith("ncsm: interrupted\n") and "Traceback" not in err, err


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


def test_kernels_compile_in_the_parent_once_per_version(tmp_path, monkeypatch):
    """``compile_kernels`` runs a maneuver of every base strategy and a short drive on slipping and on uneven
    ground, and marks the cache warm; a warm cache makes it return without running anything (so sweep
    workers never each compile)."""
    from ncsm import jit
    from ncsm.experiments import runner

    monkeypatch.setattr(jit, "cache_dir", lambda: tmp_path / "numba-test")
    ran: list[str] = []
    monkeypatch.setattr(runner, "simulate", lambda sc: ran.append(
        "slip" if sc.plant.slips else "terrain" if sc.plant.terrain_amplitude_m > 0 else sc.control.base))
    lines: list[str] = []
    runner.compile_kernels(lines.append)
    assert sorted(ran) == ["arc", "csm", "open-loop", "servo-horizontal", "servo-trace", "slip", "terrain"]
    assert len(lines) == 1
    assert jit.compiled() and (tmp_path / "numba-test" / jit.WARM_MARKER).exists()
    runner.compile_kernels(lines.append)
    assert len(ran) == 7 and len(lines) == 1  # warm: nothing run, nothing said
