"""`ncsm rerun DIR --trial K`: the command the reports print re-runs one stored trial to the same record."""

from __future__ import annotations

import json
import shlex
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from ncsm.cli import main
from ncsm.experiments.store import STORE_FILE, read_records
from ncsm.experiments.sweeps import rerun_command
from report_helpers import QUICK_SWEEP_TOML

NCSM = str(Path(sys.executable).with_name("ncsm"))


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    """A real 3-trial sweep of short runs."""
    d = tmp_path_factory.mktemp("rerun")
    (d / "quick.toml").write_text(QUICK_SWEEP_TOML, encoding="utf-8")
    assert main(["sweep", str(d / "quick.toml"), "--trials", "3", "--out", str(d / "s")]) == 0
    return d / "s"


def test_the_printed_command_reruns_the_trial_to_its_stored_record(sweep):
    argv = shlex.split(rerun_command(sweep, 1))
    assert argv[:2] == ["ncsm", "rerun"] and Path(argv[2]).is_absolute()
    done = subprocess.run([NCSM, *argv[1:], "--json"], capture_output=True, text=True, timeout=120, check=True)
    assert json.loads(done.stdout) == read_records(sweep)[1]
    assert done.stderr.count("\n") == 1 and done.stderr.rstrip().endswith("identical to the stored record")


def test_rerun_out_writes_the_record_and_figures(sweep, tmp_path, capsys):
    assert main(["rerun", str(sweep), "--trial", "2", "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert f"trial 2 of {sweep} re-run: " in out and "identical to the stored record" in out
    assert json.loads((tmp_path / "r" / "result.json").read_text(encoding="utf-8")) == read_records(sweep)[2]
    for png in ("top_view.png", "camera_space.png", "history.png"):
        assert (tmp_path / "r" / png).read_bytes()[:4] == b"\x89PNG"


def test_rerun_names_what_differs_from_the_stored_record(sweep, tmp_path, capsys):
    copy = tmp_path / "s"
    copy.mkdir()
    (copy / STORE_FILE).write_bytes((sweep / STORE_FILE).read_bytes())
    stored = read_records(copy)[0]
    changed = {**stored, "time_s": stored["time_s"] + 1.0, "ncsm_version": "0.0.1"}  # as if stored by another version
    with sqlite3.connect(copy / STORE_FILE) as con:
        con.execute("UPDATE records SET record = ? WHERE trial = 0", (json.dumps(changed),))
    con.close()
    assert main(["rerun", str(copy), "--trial", "0"]) == 0
    out = capsys.readouterr().out
    assert "differs from the stored record in ncsm_version, time_s (stored by ncsm 0.0.1, re-run by " in out


def test_rerun_of_a_trial_not_stored_exits_2_with_one_line(sweep, tmp_path, capsys):
    for args, message in [
        ([str(sweep), "--trial", "3"], f"--trial: trial 3 is not stored in {sweep} (3 stored, 0 … 2)"),
        ([str(sweep), "--trial", "-1"], "--trial: trial -1 is not stored"),
        ([str(tmp_path), "--trial", "0"], "no sweep store (sweep.sqlite) here"),
    ]:
        assert main(["rerun", *args]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err
