"""The `ncsm` command line's contract under bad or odd input: exit 2 and one line, or exit 1 saying it is a bug.

Each test names the issue-14 item it covers. In-process (``ncsm.cli.main``) unless a real process is the point.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import ncsm.cli
from ncsm import __version__
from ncsm.cli import main
from ncsm.scenario import Scenario
from ncsm.sim import simulate

NCSM = str(Path(sys.executable).with_name("ncsm"))


@pytest.fixture
def short(tmp_path: Path) -> Path:
    p = tmp_path / "short.toml"
    p.write_text("[run]\nduration_s = 0.1\n", encoding="utf-8")
    return p


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if a simulation starts (a bad input must be refused before any work is done)."""
    def refuse(*args, **kwargs):
        raise AssertionError("simulate() was called")

    monkeypatch.setattr(ncsm.cli, "simulate", refuse)


def _one_error_line(capsys) -> str:
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1 and captured.err.startswith("ncsm: error: "), captured.err
    return captured.err.strip()


def test_version_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out == f"ncsm {__version__}\n"


# ---------------------------------------------------------------- --out that cannot be written (item 4)


def test_out_that_is_a_file_is_refused_before_the_run(short, tmp_path, capsys, no_simulation):
    f = tmp_path / "afile"
    f.write_text("x", encoding="utf-8")
    assert main(["run", str(short), "--out", str(f)]) == 2
    assert _one_error_line(capsys) == f"ncsm: error: --out {f}: exists and is not a directory"
    assert main(["demo", "--out", str(f)]) == 2
    assert _one_error_line(capsys) == f"ncsm: error: --out {f}: exists and is not a directory"


def test_out_under_a_file_is_refused_before_the_run(short, tmp_path, capsys, no_simulation):
    f = tmp_path / "afile"
    f.write_text("x", encoding="utf-8")
    assert main(["run", str(short), "--out", str(f / "sub")]) == 2
    assert _one_error_line(capsys) == f"ncsm: error: --out {f / 'sub'}: cannot write there (Not a directory)"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into any directory")
def test_out_in_a_read_only_directory_is_refused_before_the_run(short, tmp_path, capsys, no_simulation):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert main(["run", str(short), "--out", str(ro / "x")]) == 2
        assert "cannot write there (Permission denied)" in _one_error_line(capsys)
    finally:
        ro.chmod(0o700)


def test_an_output_file_that_cannot_be_written_after_the_run_exits_2(short, tmp_path, capsys):
    out = tmp_path / "o"
    (out / "result.json").mkdir(parents=True)  # the directory is writable, the file's place is taken
    assert main(["run", str(short), "--out", str(out)]) == 2
    assert _one_error_line(capsys) == f"ncsm: error: --out {out}: cannot write {out / 'result.json'} (Is a directory)"


def test_out_in_a_new_nested_directory_is_made(short, tmp_path, capsys):
    out = tmp_path / "a" / "b"
    assert main(["run", str(short), "--out", str(out)]) == 0
    assert json.loads((out / "result.json").read_text(encoding="utf-8"))["status"] == "timeout"


# ---------------------------------------------------------------- records are JSON, whatever happened (item 8)


def test_json_output_is_valid_json_when_the_state_is_not_finite(short, monkeypatch, capsys):
    res = simulate(replace(Scenario(), run=replace(Scenario().run, duration_s=0.1)))
    diverged = replace(res, final=replace(res.final, pose=np.full(3, np.nan), theta3=math.inf))
    monkeypatch.setattr(ncsm.cli, "simulate", lambda sc: diverged)
    assert main(["run", str(short), "--json"]) == 0
    text = capsys.readouterr().out
    rec = json.loads(text, parse_constant=lambda name: pytest.fail(f"{name} in --json output"))
    assert rec["final_state"]["pose"] == [None, None, None] and "final_state.theta3" in rec["non_finite"]
    assert main(["run", str(short)]) == 0  # the human summary prints them as null, too
    out = capsys.readouterr().out
    assert "x=null m" in out and "non-finite values, recorded as null: final_state.pose[0]" in out


# ---------------------------------------------------------------- exit 1 only for a bug, and saying so


def test_an_internal_error_exits_1_and_says_it_is_a_bug(short, monkeypatch, capsys):
    def broken(sc):
        raise RuntimeError("boom")

    monkeypatch.setattr(ncsm.cli, "simulate", broken)
    assert main(["run", str(short)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err  # what a bug report needs ...
    assert err.strip().splitlines()[-1] == (  # ... and a last line that says what happened
        "ncsm: internal error (a bug in ncsm, not in your input; please report it with the traceback above): "
        "RuntimeError: boom"
    )


# ---------------------------------------------------------------- one line means one line (item 10)


def test_a_file_name_with_a_newline_is_echoed_escaped(tmp_path, capsys):
    assert main(["run", str(tmp_path / "two\nlines.toml")]) == 2
    assert _one_error_line(capsys).endswith("two\\nlines.toml: file not found")


def test_an_option_value_with_a_newline_is_echoed_escaped(short, capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", str(short), "--seed", "1\n2"])
    assert e.value.code == 2
    assert "invalid int value: '1\\n2'" in _one_error_line(capsys)


def test_a_huge_value_is_not_echoed_whole(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('[control]\nbase = "' + "x" * 900_000 + '"\n', encoding="utf-8")
    assert main(["run", str(f)]) == 2
    line = _one_error_line(capsys)
    assert line.startswith("ncsm: error: control.base: must be one of 'servo-trace'") and len(line) < 400, len(line)


# ---------------------------------------------------------------- seeds: one range, the right name (item 11)


def test_seeds_out_of_range_name_their_source_in_run_and_sweep(tmp_path, capsys):
    big = 2**70
    f = tmp_path / "s.toml"
    f.write_text(f"[run]\nseed = {big}\n", encoding="utf-8")
    expected = f"must be in [0, 9223372036854775807], got {big}"
    assert main(["run", str(f)]) == 2
    assert _one_error_line(capsys) == f"ncsm: error: run.seed: {expected}"
    assert main(["sweep", str(f), "--trials", "2", "--out", str(tmp_path / "o")]) == 2
    assert _one_error_line(capsys) == f"ncsm: error: run.seed: {expected}"  # the file's seed, not --seed
    g = tmp_path / "g.toml"
    g.write_text("", encoding="utf-8")
    for command in (["run", str(g)], ["sweep", str(g), "--trials", "2", "--out", str(tmp_path / "o")]):
        assert main([*command, "--seed", str(big)]) == 2
        assert _one_error_line(capsys) == f"ncsm: error: --seed: {expected}"
        assert main([*command, "--seed", "-1"]) == 2
        assert _one_error_line(capsys) == "ncsm: error: --seed: must be in [0, 9223372036854775807], got -1"
    assert not (tmp_path / "o").exists()


def test_the_installed_command_obeys_the_same_contract(tmp_path):
    """A real process: the console script, its exit status and its single line."""
    f = tmp_path / "s.toml"
    f.write_bytes("[run]\nseed = 1\n".encode("utf-16"))
    r = subprocess.run([NCSM, "run", str(f)], capture_output=True, text=True, timeout=120)
    assert (r.returncode, r.stdout) == (2, "")
    assert r.stderr == f"ncsm: error: {f}: UTF-16 text; save it as UTF-8\n"
