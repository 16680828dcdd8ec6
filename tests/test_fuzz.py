"""Fuzzing `ncsm run` with scenario files, valid, mutated and hostile (tests/fuzz_scenarios.py).

Whatever the file, `ncsm run FILE --json` exits 0 with one finite JSON record or exits 2 with exactly
one error line: never exit 1, a traceback, an escaping exception, a hang, native output on standard
output or a file left behind. CI runs a fast profile (FUZZ_EXAMPLES cases, set NCSM_FUZZ_EXAMPLES to
change it; under a minute); `benchmarks/fuzz.py` runs 10 000 and counts the failures.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, given, settings

from fuzz_scenarios import failure, run_case, scenario_files, to_toml, valid_scenarios
from ncsm.errors import ScenarioError
from ncsm.scenario import parse_scenario

FUZZ_EXAMPLES = int(os.environ.get("NCSM_FUZZ_EXAMPLES", "200"))  # ≈ 25 s here
# derandomize: CI draws the same cases every run (a red CI is then reproducible); benchmarks/fuzz.py explores
FAST = settings(max_examples=FUZZ_EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.large_base_example])


@FAST
@given(content=scenario_files())
def test_ncsm_run_exits_0_with_a_json_record_or_2_with_one_line(content: bytes):
    problem = failure(run_case(content))
    assert problem is None, problem


@settings(max_examples=30, deadline=None)
@given(data=valid_scenarios())
def test_the_fuzzer_writes_toml_the_loader_reads_back(data):
    """The generator's TOML writer is faithful: the loader sees the data as drawn (or refuses it on a
    check across fields, never on syntax)."""
    text = to_toml(data)
    try:
        sc = parse_scenario(text)
    except ScenarioError as e:
        assert "syntax" not in str(e), (e, text)
        return
    assert sc.run.duration_s == data["run"]["duration_s"] and sc.run.dt == data["run"]["dt"]
