"""`ncsm report`: Wilson interval, tolerance table and report.md against direct numpy computations."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import numpy as np
import pytest

from ncsm.cli import main
from ncsm.experiments.runner import run_trial
from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.experiments.stats import (
    agreement,
    sweep_summary,
    tolerance,
    tolerance_table,
    wilson_interval,
    within_paper_tolerance,
)
from ncsm.experiments.store import SweepStore, read_sweep
from report_helpers import QUICK_SWEEP_TOML, synthetic_sweep

N = 40


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    # Newcombe (1998), Stat. Med. 17:857–872, method 3 (Wilson score interval, no continuity correction)
    [(81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611), (1, 29, 0.0061, 0.1718),
     (29, 29, 0.8830, 1.0)],
)
def test_wilson_interval_matches_published_values(k, n, lo, hi):
    assert wilson_interval(k, n) == pytest.approx((lo, hi), abs=5e-5)


@pytest.mark.parametrize("n", [1, 7, 205, 1000, 123457])
def test_wilson_interval_of_all_or_none_ends_exactly_at_the_bound(n):
    assert wilson_interval(n, n)[1] == 1.0 and wilson_interval(0, n)[0] == 0.0  # a clamp: exact by construction
    assert 0.0 < wilson_interval(n, n)[0] < 1.0 and 0.0 < wilson_interval(0, n)[1] < 1.0


def test_wilson_interval_rejects_impossible_counts():
    for k, n in [(3, 2), (-1, 5), (0, 0)]:
        with pytest.raises(ValueError):
            wilson_interval(k, n)


def test_tolerance_of_known_values():
    t = tolerance(np.array([-1.0, 2.0, -3.0, 4.0]))
    assert (t.n, t.mean, t.max) == (4, 2.5, 4.0)  # sums of small integers: exact in any order
    assert t.std == pytest.approx(np.sqrt(5.0 / 3.0))  # sample std of 1, 2, 3, 4
    assert t.p95 == pytest.approx(3.85)  # 3 + 0.95 · (4 − 3) at rank 0.95 · 3 = 2.85
    empty = tolerance(np.array([]))
    assert empty.n == 0 and np.isnan(empty.mean)


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> tuple[Path, np.ndarray, np.ndarray]:
    """A sweep directory of N trials: real records of short runs, with outcomes and errors set by a known draw."""
    d = tmp_path_factory.mktemp("report")
    scenario = d / "quick.toml"
    scenario.write_text(QUICK_SWEEP_TOML, encoding="utf-8")
    spec = load_spec(scenario, N, None, ())
    rng = np.random.default_rng(2024)
    engaged = rng.random(N) < 0.8
    errors = rng.normal(0.0, [0.8, 0.2, 0.3], size=(N, 3))
    times = rng.uniform(15.0, 40.0, size=N)
    out = d / "sweep"
    with SweepStore(out, spec.manifest()) as store:
        for k, sc in trial_scenarios(spec, range(N)):
            rec = copy.deepcopy(run_trial(sc))
            rec["status"] = "engaged" if engaged[k] else ("timeout" if k % 2 else "lost-target")
            rec["engaged"] = bool(engaged[k])
            rec["time_s"] = float(times[k])
            e = errors[k]
            rec["error_mm"] = {"normal": e[0], "tangent_h": e[1], "tangent_v": e[2], "norm": float(np.linalg.norm(e))}
            store.add(k, rec)
    return out, engaged, errors


def test_tolerance_table_equals_numpy_over_engaged_trials(sweep_dir):
    out, engaged, errors = sweep_dir
    tol = tolerance_table(read_sweep(out).table)
    for j, label in enumerate(("normal", "tangent_h", "tangent_v")):
        a = np.abs(errors[engaged, j])
        t = tol[label]
        assert (t.n, t.max) == (engaged.sum(), np.max(a))  # a count and a copy: exact
        # sums: numpy's SIMD reduction may group terms by memory alignment, so agree to rounding, not bit for bit
        assert (t.mean, t.std, t.p95) == pytest.approx((np.mean(a), np.std(a, ddof=1), np.percentile(a, 95)), rel=1e-12)
    inside = engaged & (np.abs(errors) <= [2.0, 0.5, 0.5]).all(axis=1)
    assert within_paper_tolerance(read_sweep(out).table) == inside.sum()
    summary = sweep_summary(read_sweep(out).table, N)
    assert (summary["finished"], summary["engaged"], summary["within_paper_tolerance"]) == (N, engaged.sum(), inside.sum())
    assert summary["success_rate_wilson_95"] == list(wilson_interval(int(engaged.sum()), N))
    assert summary["tolerance_mm"]["tangent_v"]["max"] == np.max(np.abs(errors[engaged, 2]))  # a copy: exact


def _row(text: str, label: str) -> list[str]:
    (line,) = [ln for ln in text.splitlines() if ln.startswith(f"| {label} ")]
    return [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]  # cells; "\\|" is a literal bar


def test_report_states_the_numbers_and_embeds_readable_figures(sweep_dir, capsys):
    out, engaged, errors = sweep_dir
    assert main(["report", str(out)]) == 0
    assert "report.md" in capsys.readouterr().out
    text = (out / "report.md").read_text(encoding="utf-8")
    k = int(engaged.sum())
    lo, hi = wilson_interval(k, N)
    assert (f"Success rate (engaged): {k}/{N} = {100 * k / N:.1f} %; 95 % Wilson score interval "
            f"[{100 * lo:.1f} %, {100 * hi:.1f} %]") in text
    assert "**40 of 40 trials finished** (complete)" in text
    for j, label in enumerate(("\\|normal\\| (n)", "\\|tangent_h\\| (t1)", "\\|tangent_v\\| (t2)")):
        a = np.abs(errors[engaged, j])
        expected = [f"{v:.3f}" for v in (np.mean(a), np.std(a, ddof=1), np.percentile(a, 95), np.max(a))]
        assert _row(text, label)[2:] == expected
    timeouts = sum(1 for i in range(N) if not engaged[i] and i % 2)
    assert _row(text, "timeout") == ["timeout", str(timeouts), f"{100 * timeouts / N:.1f} %"]
    assert "| `start.distance` | 2 | 5 |" in text
    table = read_sweep(out).table
    failed = np.flatnonzero(~engaged)
    assert text.count(" | timeout | ") + text.count(" | lost-target | ") == min(len(failed), 25)
    i = failed[0]
    assert (f"| {i} | {table['status'][i]} | {table['start_distance_m'][i]:.3f} | {table['start_bearing_deg'][i]:.2f} | "
            f"{table['start_heading_deg'][i]:.2f} | {table['target_height_m'][i]:.3f} | {table['time_s'][i]:.1f} |") in text
    for png in re.findall(r"!\[[^]]*\]\(([^)]+)\)", text):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, png


def test_report_of_a_missing_sweep_exits_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no sweep store (sweep.sqlite) here" in err


def test_report_of_an_unstarted_sweep_says_so(tmp_path):
    scenario = tmp_path / "quick.toml"
    scenario.write_text(QUICK_SWEEP_TOML, encoding="utf-8")
    spec = load_spec(scenario, 5, None, ())
    SweepStore(tmp_path / "s", spec.manifest()).close()
    assert main(["report", str(tmp_path / "s")]) == 0
    text = (tmp_path / "s" / "report.md").read_text(encoding="utf-8")
    assert "**0 of 5 trials finished**" in text and "No trial has finished yet." in text


def test_agreement_of_one_distribution_and_of_a_shifted_one(tmp_path):
    a = read_sweep(synthetic_sweep(tmp_path / "a", 400, draw_seed=1)).table
    same = read_sweep(synthetic_sweep(tmp_path / "b", 400, draw_seed=2)).table
    worse = read_sweep(synthetic_sweep(tmp_path / "c", 400, draw_seed=3, failure_rate=0.4, error_scale_mm=0.4)).table
    alike = agreement(a, same)
    # Two draws of one distribution: the rates overlap and no KS test rejects at 1 % (the draw seeds are fixed;
    # with 400 trials each, p < 0.01 would need a sizeable difference).
    assert alike.rates_overlap and min(alike.ks_p.values()) > 0.01
    apart = agreement(a, worse)
    assert not apart.rates_overlap and max(apart.ks_p.values()) < 1e-3  # twice the spread: every KS test rejects (p ≈ 5e-5 here)
    assert agreement(a, a).ks_p == dict.fromkeys(alike.ks_p, 1.0)  # identical samples: p = 1 exactly


def test_a_comparison_report_states_the_agreement(tmp_path):
    a, b = synthetic_sweep(tmp_path / "a", 30, draw_seed=1), synthetic_sweep(tmp_path / "b", 30, draw_seed=2)
    assert main(["report", str(a), str(b), "--out", str(tmp_path / "o")]) == 0
    text = (tmp_path / "o" / "report.md").read_text(encoding="utf-8")
    section = text[text.index("## Agreement with a"):]
    row = next(line for line in section.splitlines() if line.startswith("| b | "))
    expected = agreement(read_sweep(a).table, read_sweep(b).table)
    assert row == "| b | " + ("yes" if expected.rates_overlap else "no") + " | " + " | ".join(
        f"{p:.3f}" for p in expected.ks_p.values()) + " |"
