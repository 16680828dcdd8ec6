"""The scenario-file fuzzer shared by tests/test_fuzz.py (a fast run in CI) and benchmarks/fuzz.py (10 000 cases).

``scenario_files()`` draws the bytes of a scenario file, in three families:

- **valid**: tables with a random subset of fields, each drawn inside its documented range (read from
  the field metadata, so the fuzzer follows the scenario reference), with a short ``[run] duration_s``;
- **mutated**: a valid file with one to three fields (or keys, tables, cameras) replaced by hostile
  values: extreme magnitudes, NaN and ±inf, huge integers, wrong types, wrong lengths, deep arrays,
  long or multi-line strings and keys;
- **hostile bytes**: random binary, other encodings (UTF-16, UTF-32, Latin-1, byte-order marks), NUL
  bytes, deep nesting, a file over the size limit, random text, a valid file with bytes flipped.

``run_case`` runs ``ncsm run FILE --json`` in this process (``ncsm.cli.main``) under a wall-clock
alarm, in an empty working directory, capturing what Python prints and what reaches the file
descriptors from C libraries; ``failure`` says how the outcome breaks the contract (None if it keeps
it): exit 0 with one finite JSON record on standard output, or exit 2 with exactly one
``ncsm: error:`` line; never exit 1, an escaping exception, a traceback, a hang, native output on
standard output or files left behind. Files that load as runs longer than MAX_DURATION_S (the empty
file: the default 60 s) are not drawn, so every case stays short.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import io
import json
import math
import os
import signal
import tempfile
import time
import types
import typing
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from hypothesis import strategies as st

from ncsm.cli import main
from ncsm.errors import LINE_CHARS, ScenarioError
from ncsm.scenario import MAX_FILE_BYTES, TABLES, decode_text, parse_scenario

DURATION_S = (0.05, 0.3)  # simulated time of a valid case: the start of the arm sweep, a fraction of a second of wall
HEAVY_DURATION_S = 0.1  # rendered frames or the MuJoCo plant: at most HEAVY_RATE_HZ · 0.1 s + 1 frames per camera
HEAVY_RATE_HZ = 30.0
DTS = (1e-3, 5e-4, 2.5e-4, 2e-4, 1e-4)  # steps that divide the default 1 ms servo period
MAX_DURATION_S = 1.0  # longest simulated time of any case (a mutation may lengthen a valid one)
TIMEOUT_S = 120.0  # wall time after which a case counts as a hang


# ---------------------------------------------------------------- valid tables, from the field metadata


def _number(lo: float, hi: float, is_int: bool) -> st.SearchStrategy:
    if is_int:
        return st.integers(int(lo), int(hi))
    if lo > 0 and hi / lo > 100:  # wide positive ranges: uniform in the exponent, so small values come up too
        return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: min(max(10.0**e, lo), hi))
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _value(tp: Any, bounds: Any) -> st.SearchStrategy:
    """A valid value of type ``tp`` within ``bounds`` (the field metadata's), as TOML data."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return _value(next(a for a in args if a is not type(None)), bounds)
    if origin is Literal:
        return st.sampled_from(args)
    if tp is str:
        return st.text(max_size=12)
    if tp is bool:
        return st.booleans()
    if tp in (int, float):
        return _number(*bounds, is_int=tp is int)
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        return st.lists(_value(args[0], bounds), min_size=1, max_size=5)
    if origin is tuple:
        per = isinstance(bounds[0], tuple)
        return st.tuples(*(_value(a, bounds[i] if per else bounds) for i, a in enumerate(args))).map(list)
    raise TypeError(tp)


@st.composite
def _table(draw: st.DrawFn, cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    chosen = draw(st.lists(st.sampled_from(dataclasses.fields(cls)), max_size=4, unique_by=lambda f: f.name))
    return {f.name: draw(_value(hints[f.name], f.metadata["bounds"])) for f in chosen}


@st.composite
def valid_scenarios(draw: st.DrawFn) -> dict[str, Any]:
    """Nested TOML data of a scenario whose every field is in range (cross-field checks may still refuse it)."""
    data: dict[str, Any] = {}
    for name in draw(st.lists(st.sampled_from([t for t in TABLES if t != "camera"]), max_size=4, unique=True)):
        data[name] = draw(_table(TABLES[name]))
    if draw(st.booleans()):
        data["camera"] = draw(st.lists(_table(TABLES["camera"]), min_size=2, max_size=3))
    heavy = data.get("vision", {}).get("mode") == "rendered" or data.get("plant", {}).get("engine") == "mujoco"
    run = data.setdefault("run", {})
    run["duration_s"] = HEAVY_DURATION_S if heavy else draw(st.floats(*DURATION_S))
    if heavy:  # a few frames per camera: a 4096² frame costs about a second to render and detect
        data["vision"] = {**data.get("vision", {}), "rate_hz": draw(st.floats(0.1, HEAVY_RATE_HZ))}
    run["dt"] = draw(st.sampled_from(DTS))
    if "vision" in data and "latency_s" in data["vision"]:  # mostly a whole number of steps, as the loader asks
        data["vision"]["latency_s"] = round(data["vision"]["latency_s"] / run["dt"]) * run["dt"]
    return data


# ---------------------------------------------------------------- hostile values


HOSTILE_VALUES = st.one_of(
    st.sampled_from([1e308, -1e308, 5e-324, -5e-324, 1e-300, 0.0, -0.0, math.nan, math.inf, -math.inf, 1e16, -1.0]),
    st.sampled_from([0, -1, 2**63 - 1, 2**63, 2**70, 10**400, -(10**400)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(),
    st.booleans(),
    st.text(max_size=30),
    st.sampled_from(["", "a\nb", "x" * 100_000, "\u202e", "\x00", "é" * 1000]),
    st.just(datetime.datetime(2020, 1, 1, 12, 0)),
    st.lists(st.floats(allow_nan=True), max_size=6),
    st.lists(st.integers(-(2**70), 2**70), max_size=4),
    st.lists(st.lists(st.floats(-1e3, 1e3), max_size=3), max_size=3),
    st.integers(1, 60).map(lambda depth: _nested(depth)),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
)
HOSTILE_KEYS = st.one_of(st.text(max_size=20), st.sampled_from(["a\nb", "k" * 5000, "ranges", "__class__", "0"]))


def _table_in(data: dict[str, Any], name: str) -> dict[str, Any]:
    """``data[name]``, made a table first if an earlier mutation left something else there."""
    if not isinstance(data.get(name), dict):
        data[name] = {}
    return data[name]


def _nested(depth: int) -> list:
    out: list = [1.0]
    for _ in range(depth):
        out = [out]
    return out


@st.composite
def mutated_scenarios(draw: st.DrawFn) -> dict[str, Any]:
    """A valid scenario with one to three hostile changes."""
    data = draw(valid_scenarios())
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["field", "field", "field", "key", "table", "cameras", "table type"]))
        if kind == "field":  # any field of any table (existing or not) gets a hostile value
            name = draw(st.sampled_from(list(TABLES)))
            key = draw(st.sampled_from([f.name for f in dataclasses.fields(TABLES[name])]))
            value = draw(HOSTILE_VALUES)
            if name == "camera":
                cams = data.get("camera")
                if not (isinstance(cams, list) and cams and all(isinstance(c, dict) for c in cams)):
                    data["camera"] = [{}, {}]
                cams = data["camera"]
                cams[draw(st.integers(0, len(cams) - 1))][key] = value
            else:
                _table_in(data, name)[key] = value
        elif kind == "key":
            _table_in(data, draw(st.sampled_from([t for t in TABLES if t != "camera"])))[draw(HOSTILE_KEYS)] = 1
        elif kind == "table":
            data[draw(HOSTILE_KEYS)] = {"x": 1}
        elif kind == "cameras":
            data["camera"] = [{} for _ in range(draw(st.sampled_from([0, 1, 9, 50])))]
        else:
            data[draw(st.sampled_from(list(TABLES)))] = draw(HOSTILE_VALUES)
    return data


# ---------------------------------------------------------------- TOML text of any data (hostile data included)


def _toml_string(text: str) -> str:
    """A TOML basic string: JSON's escapes are TOML's, but TOML wants astral characters raw (not as surrogate
    pairs) and DEL escaped."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_key(key: str) -> str:
    return _toml_string(key)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, datetime.datetime):
        return v.isoformat()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(data: dict[str, Any]) -> str:
    """TOML text for nested data; tables as [name], a list of tables as [[name]], anything else as key = value."""
    top, tables = [], []
    for name, body in data.items():
        if isinstance(body, dict):
            tables.append(f"[{_toml_key(name)}]")
            tables += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in body.items()]
        elif isinstance(body, list) and body and all(isinstance(b, dict) for b in body):
            for entry in body:
                tables.append(f"[[{_toml_key(name)}]]")
                tables += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in entry.items()]
        else:
            top.append(f"{_toml_key(name)} = {_toml_value(body)}")
    return "\n".join([*top, *tables]) + "\n"


# ---------------------------------------------------------------- hostile bytes


@st.composite
def _flipped(draw: st.DrawFn) -> bytes:
    data = bytearray(to_toml(draw(valid_scenarios())).encode())
    for _ in range(draw(st.integers(1, 8))):
        i = draw(st.integers(0, len(data) - 1))
        op = draw(st.sampled_from(["flip", "insert", "delete"]))
        if op == "flip":
            data[i] = draw(st.integers(0, 255))
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=4))
        else:
            del data[i]
    return bytes(data)


def hostile_bytes() -> st.SearchStrategy[bytes]:
    text = valid_scenarios().map(to_toml)
    return st.one_of(
        st.binary(max_size=2000),
        st.sampled_from([b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", b"\x7fELF\x02\x01\x01", b"PK\x03\x04", b"\xff\xd8\xff"]),
        st.tuples(text, st.sampled_from(["utf-16", "utf-16-le", "utf-16-be", "utf-32", "latin-1", "utf-8-sig"])).map(
            lambda te: te[0].encode(te[1], errors="replace")),
        st.tuples(text, st.integers(0, 200)).map(lambda ti: ti[0][: ti[1]].encode() + b"\x00" + ti[0][ti[1]:].encode()),
        st.integers(200, 3000).map(lambda n: b"a = " + b"[" * n + b"]" * n + b"\n"),
        st.integers(200, 3000).map(lambda n: b"a = " + b"{b = " * n + b"1" + b"}" * n + b"\n"),
        st.integers(MAX_FILE_BYTES + 1, MAX_FILE_BYTES + 100).map(lambda n: b"#" * n),
        st.text(max_size=300).map(lambda t: t.encode("utf-8", errors="surrogatepass")),
        _flipped(),
    )


def _short(content: bytes) -> bool:
    """False for a file that loads as a run longer than MAX_DURATION_S (the empty file, say: the default 60 s), so
    that every case stays short; anything the loader refuses is short."""
    try:
        sc = parse_scenario(decode_text(content, "fuzz.toml"))
    except ScenarioError:
        return True
    return sc.run.duration_s <= MAX_DURATION_S


def scenario_files() -> st.SearchStrategy[bytes]:
    """The bytes of one scenario file: valid, mutated or hostile (and short, if it loads at all)."""
    valid = valid_scenarios().map(lambda d: to_toml(d).encode())
    mutated = mutated_scenarios().map(lambda d: to_toml(d).encode("utf-8", errors="surrogatepass"))
    return st.one_of(valid, valid, mutated, hostile_bytes()).filter(_short)  # half of the cases run a simulation


# ---------------------------------------------------------------- running a case and judging it


class Hang(BaseException):
    """The case ran past TIMEOUT_S (a BaseException, so ncsm's own handlers cannot swallow it)."""


@dataclass(frozen=True)
class Outcome:
    """What ``ncsm run FILE --json`` did with one file."""

    returncode: int | None  # None: it raised instead of returning
    stdout: str  # what Python code printed
    stderr: str
    native_stdout: str  # what reached file descriptors 1 and 2 past Python (C libraries: MuJoCo, OpenCV …)
    native_stderr: str
    files: tuple[str, ...]  # files the run left in its working directory
    exception: str  # type and message of what escaped ncsm.cli.main, "" if nothing
    seconds: float


def _raise_hang(signum: int, frame: Any) -> None:
    raise Hang


@contextlib.contextmanager
def _native_output() -> Iterator[tuple[typing.BinaryIO, typing.BinaryIO]]:
    """File descriptors 1 and 2 redirected into two temporary files for the duration."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        saved = os.dup(1), os.dup(2)
        os.dup2(out.fileno(), 1)
        os.dup2(err.fileno(), 2)
        try:
            yield out, err
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def run_case(content: bytes, timeout_s: float = TIMEOUT_S) -> Outcome:
    """Write ``content`` to a file and run ``ncsm run FILE --json`` on it in this process, in an empty directory."""
    out, err = io.StringIO(), io.StringIO()
    rc, escaped = None, ""
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory() as d, _native_output() as (native_out, native_err):
        path = Path(d) / "fuzz.toml"
        path.write_bytes(content)
        previous = signal.signal(signal.SIGALRM, _raise_hang)
        signal.setitimer(signal.ITIMER_REAL, timeout_s)
        start = time.perf_counter()
        try:
            os.chdir(d)
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                rc = main(["run", str(path), "--json"])
        except Hang:
            escaped = f"hang: still running after {timeout_s:g} s"
        except BaseException as e:  # anything escaping main breaks the contract: report it
            escaped = f"{type(e).__name__}: {e}"
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, previous)
            os.chdir(cwd)
        seconds = time.perf_counter() - start
        files = tuple(sorted(p.name for p in Path(d).iterdir() if p != path))
        native = [f.seek(0) or f.read().decode("utf-8", errors="replace") for f in (native_out, native_err)]
    return Outcome(rc, out.getvalue(), err.getvalue(), native[0], native[1], files, escaped, seconds)


def _refuse_constant(name: str) -> None:
    raise ValueError(f"{name} is not JSON")


def failure(o: Outcome) -> str | None:
    """How ``o`` breaks the CLI contract, or None if it keeps it."""
    if o.exception:
        return f"escaped ncsm.cli.main: {o.exception[:300]}"
    if o.native_stdout:  # breaks --json for whoever reads standard output
        return f"exit {o.returncode}, native output on stdout: {o.native_stdout[:300]!r}"
    if o.files:
        return f"exit {o.returncode}, left files in the working directory: {', '.join(o.files)}"
    if "Traceback" in o.stderr:
        return f"exit {o.returncode} with a traceback: {o.stderr[-600:]}"
    if o.returncode == 0:
        try:
            record = json.loads(o.stdout, parse_constant=_refuse_constant)
        except ValueError as e:
            return f"exit 0 without a JSON record on stdout ({e}): {o.stdout[:200]!r}"
        if not isinstance(record, dict) or "status" not in record:
            return f"exit 0, but stdout is not a result record: {o.stdout[:200]!r}"
        return None
    if o.returncode == 2:
        lines = o.stderr.split("\n")
        if o.stdout or len(lines) != 2 or lines[1] or not lines[0].startswith("ncsm: error: "):
            return f"exit 2 without exactly one error line: stdout {o.stdout[:100]!r}, stderr {o.stderr[:300]!r}"
        if len(lines[0]) > LINE_CHARS + len("ncsm: error: "):
            return f"exit 2 with an error line of {len(lines[0])} characters"
        return None
    return f"exit {o.returncode}: {o.stderr[-600:]!r}"
