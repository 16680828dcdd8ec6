"""The sweep store: one SQLite database, ``DIR/sweep.sqlite``, written as trials finish.

Tables:
  ``meta``    key ``manifest``: the sweep's inputs (JSON; ``SweepSpec.manifest``);
  ``trials``  the analysis table, one row per finished trial (``ncsm.experiments.table.COLUMNS``);
  ``records`` trial → its full result record (JSON text, DESIGN.md §3);
  ``runs``    one row per invocation: start (UTC), backend, trials it stored and the wall time from
              its start to its last stored trial (throughput; not part of any result; ``read_runs``
              skips invocations that stored nothing).
Beside it, ``summary.json`` (``stats.sweep_summary``) is rewritten at the end of every completed run.

Each trial's row and record go in one transaction, so after any interruption (Ctrl-C, ``kill -9``,
power loss) a trial is either wholly stored or absent; a resumed sweep runs exactly the absent ones.
Only the sweep process writes (workers return records to it); ``DIR/sweep.lock`` keeps a second
sweep out of the same directory while one runs. The database is in WAL mode, so ``ncsm report``
and pandas can read it while the sweep is writing.

Every reader checks that the file is a sweep store (its tables, their columns, a well-formed
manifest); a resumed sweep and ``ncsm report`` also check its integrity (``check_store``: SQLite's
own check, and every record against its row of the trials table), so a damaged store is refused
with "not a sweep store (why)" instead of being extended or reported.
"""

from __future__ import annotations

import fcntl
import json
import math
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from ncsm.errors import ScenarioError
from ncsm.experiments.errors import SweepError
from ncsm.experiments.table import COLUMN_NAMES, COLUMNS, record_columns, table_row
from ncsm.record import write_record
from ncsm.scenario import scenario_from_dict

STORE_FILE = "sweep.sqlite"
LOCK_FILE = "sweep.lock"
SUMMARY_FILE = "summary.json"
_RUNS_TABLE = (
    "CREATE TABLE IF NOT EXISTS runs (run INTEGER PRIMARY KEY, started_utc TEXT NOT NULL, backend TEXT NOT NULL, "
    "trials_run INTEGER NOT NULL, wall_s REAL NOT NULL)"
)
_NUMPY_TYPES = {"INTEGER": np.int64, "REAL": np.float64, "TEXT": np.str_}
_MANIFEST_KEYS = {"identity": dict, "source": str, "overrides": list}
_IDENTITY_TYPES = {"template": dict, "ranges": list, "trials": int, "base_seed": int, "ncsm_version": str}
_IDENTITY_NAMES = {
    "template": "a different scenario (file content or --set options)",
    "ranges": "different ranges",
    "trials": "a different --trials",
    "base_seed": "a different --seed",
    "ncsm_version": "a different ncsm version",
}


@dataclass(frozen=True)
class SweepData:
    """What a sweep directory holds, for analysis: its manifest and the trials table by column."""

    manifest: dict[str, Any]
    table: dict[str, np.ndarray]  # column name → (n,) array, rows ordered by trial


class SweepStore:
    """The store of one sweep directory, open for writing by this process (use as a context manager)."""

    def __init__(self, directory: Path, manifest: dict[str, Any]) -> None:
        """Create the store for ``manifest`` in ``directory``, or reopen it if it holds the same sweep.

        Raises SweepError if the directory holds a different sweep, something that is not a sweep
        store, or a sweep that another process is writing.
        """
        self.directory = directory
        self.path = directory / STORE_FILE
        self._con: sqlite3.Connection | None = None
        self._run: tuple[int, float] | None = None  # this invocation's runs row and its monotonic start
        try:
            directory.mkdir(parents=True, exist_ok=True)
            self._lock = _acquire_lock(directory / LOCK_FILE)
        except OSError as e:
            raise SweepError(f"--out {directory}: cannot use it ({e.strerror})") from None
        try:
            self._con = _connect(self.path, create=True)
            self._con.execute("PRAGMA journal_mode=WAL")
            self._con.execute("PRAGMA synchronous=FULL")
            self._adopt(_json_plain(manifest))
            self._con.execute(_RUNS_TABLE)  # also adds it to stores written before the runs log existed
        except BaseException:
            self.close()
            raise

    def _adopt(self, manifest: dict[str, Any]) -> None:
        tables = {name for (name,) in self._con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not tables:
            columns = ", ".join(f"{name} {sql_type}" for name, sql_type, _ in COLUMNS)
            with _transaction(self._con):
                self._con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
                self._con.execute(f"CREATE TABLE trials ({columns})")
                self._con.execute("CREATE TABLE records (trial INTEGER PRIMARY KEY, record TEXT NOT NULL)")
                self._con.execute("INSERT INTO meta VALUES ('manifest', ?)", (json.dumps(manifest),))
            return
        _check_integrity(self._con, self.path)
        stored = _read_manifest(self._con, self.path)["identity"]
        for key, what in _IDENTITY_NAMES.items():
            was, now = stored.get(key), manifest["identity"][key]
            if was != now:
                values = "" if isinstance(now, (dict, list)) else f" ({was} then, {now} now)"
                raise SweepError(
                    f"{self.path}: holds a sweep with {what}{values}; resume with the same inputs or use another --out"
                )

    def finished(self) -> dict[int, str]:
        """Trials already stored: index → status."""
        return {k: s for k, s in self._con.execute("SELECT trial, status FROM trials")}

    def begin_run(self, backend: str) -> None:
        """Start this invocation's row of the runs log; later ``add`` calls update its count and wall time."""
        started = datetime.now(UTC).isoformat(timespec="seconds")
        with _transaction(self._con):
            cur = self._con.execute("INSERT INTO runs (started_utc, backend, trials_run, wall_s) VALUES (?, ?, 0, 0.0)",
                                    (started, backend))
        self._run = (int(cur.lastrowid), time.monotonic())

    def add(self, trial: int, record: dict[str, Any]) -> None:
        """Store one finished trial (its analysis row and its full record) atomically, with the run's tally."""
        row = table_row(trial, record)
        marks = ", ".join("?" for _ in COLUMN_NAMES)
        with _transaction(self._con):
            self._con.execute(f"INSERT INTO trials ({', '.join(COLUMN_NAMES)}) VALUES ({marks})", tuple(row.values()))
            self._con.execute("INSERT INTO records VALUES (?, ?)", (trial, json.dumps(record, allow_nan=False)))
            if self._run is not None:
                run, start = self._run
                self._con.execute("UPDATE runs SET trials_run = trials_run + 1, wall_s = ? WHERE run = ?",
                                  (time.monotonic() - start, run))

    def write_summary(self, summary: dict[str, Any]) -> None:
        """Write ``DIR/summary.json`` (atomically; replaced at the end of every completed run)."""
        write_record(summary, self.directory / SUMMARY_FILE)

    def close(self) -> None:
        """Close the database and release the directory's lock."""
        if self._con is not None:
            self._con.close()
            self._con = None
        self._lock.close()

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_sweep(directory: str | Path) -> SweepData:
    """Manifest and trials table of a sweep directory (the sweep may still be running or incomplete)."""
    with _reading(directory) as (con, path):
        manifest = _read_manifest(con, path)
        rows = con.execute(f"SELECT {', '.join(COLUMN_NAMES)} FROM trials ORDER BY trial").fetchall()
    columns = list(zip(*rows, strict=True)) if rows else [()] * len(COLUMNS)
    try:
        table = {
            name: np.array(values, dtype=_NUMPY_TYPES[sql_type.split()[0]])
            for (name, sql_type, _), values in zip(COLUMNS, columns, strict=True)
        }
    except (TypeError, ValueError) as e:  # a NULL or a text where a number belongs
        raise SweepError(f"{path}: not a sweep store (a trials column holds a value of the wrong type: {e})") from None
    return SweepData(manifest=manifest, table=table)


def read_records(directory: str | Path) -> dict[int, dict[str, Any]]:
    """Every stored result record, by trial index (ascending)."""
    with _reading(directory) as (con, path):
        return {k: _parse_record(k, text, path) for k, text in con.execute("SELECT trial, record FROM records ORDER BY trial")}


def read_runs(directory: str | Path) -> list[dict[str, Any]]:
    """The runs log (oldest first) of the invocations that stored at least one trial; [] for older stores."""
    with _reading(directory) as (con, _):
        if con.execute("SELECT name FROM sqlite_master WHERE name = 'runs'").fetchone() is None:
            return []
        rows = con.execute("SELECT started_utc, backend, trials_run, wall_s FROM runs WHERE trials_run > 0 ORDER BY run")
        return [{"started_utc": t, "backend": b, "trials_run": n, "wall_s": w} for t, b, n, w in rows]


def check_store(directory: str | Path) -> None:
    """Raise SweepError ("not a sweep store (why)") unless the directory's store is whole: SQLite's integrity
    check passes and every stored record parses and agrees with its row of the trials table."""
    with _reading(directory) as (con, path):
        _check_integrity(con, path)


@contextmanager
def _reading(directory: str | Path) -> Iterator[tuple[sqlite3.Connection, Path]]:
    """An open connection to an existing store whose tables are a sweep store's; SQLite errors become SweepError."""
    path = Path(directory) / STORE_FILE
    con = _connect(path, create=False)
    try:
        _check_schema(con, path)
        yield con, path
    except sqlite3.DatabaseError as e:
        raise SweepError(f"{path}: not a sweep store ({e})") from None
    finally:
        con.close()


def _connect(path: Path, create: bool) -> sqlite3.Connection:
    if not create and not path.is_file():
        raise SweepError(f"{path.parent}: no sweep store ({STORE_FILE}) here; run `ncsm sweep ... --out DIR` first")
    try:
        con = sqlite3.connect(path, isolation_level=None, timeout=30.0)  # autocommit; explicit transactions
        con.execute("SELECT name FROM sqlite_master").fetchall()  # fails here if the file is not a database
    except sqlite3.DatabaseError as e:
        raise SweepError(f"{path}: not a sweep store ({e})") from None
    return con


def _check_schema(con: sqlite3.Connection, path: Path) -> None:
    tables = {name for (name,) in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    for name in ("meta", "trials", "records"):
        if name not in tables:
            raise SweepError(f"{path}: not a sweep store (no {name} table)")
    columns = tuple(row[1] for row in con.execute("PRAGMA table_info(trials)"))
    if columns != COLUMN_NAMES:
        raise SweepError(f"{path}: not a sweep store (its trials table has other columns than this ncsm's)")


def _check_integrity(con: sqlite3.Connection, path: Path) -> None:
    """SQLite's integrity check, then every record against its row of the trials table (damage to either shows):
    the columns read straight from the record, so no record's scenario need be loaded (1000 trials: ≈ 0.2 s)."""
    _check_schema(con, path)
    try:
        problems = [line for (msg,) in con.execute("PRAGMA integrity_check(5)") for line in msg.splitlines()
                    if not line.startswith("***")]
        if problems != ["ok"]:
            raise SweepError(f"{path}: not a sweep store (damaged: {problems[0]})")
        rows = {row[0]: dict(zip(COLUMN_NAMES, row, strict=True))
                for row in con.execute(f"SELECT {', '.join(COLUMN_NAMES)} FROM trials")}
        trials = set()
        for k, text in con.execute("SELECT trial, record FROM records"):
            trials.add(k)
            record = _parse_record(k, text, path)
            try:
                columns = record_columns(k, record)
            except (KeyError, TypeError, ValueError, IndexError):
                raise SweepError(f"{path}: not a sweep store (damaged: the record of trial {k} is not a result record)") from None
            if k not in rows or not all(_same_value(v, rows[k][name]) for name, v in columns.items()):
                raise SweepError(f"{path}: not a sweep store (damaged: the record of trial {k} disagrees with its row)")
    except sqlite3.DatabaseError as e:
        raise SweepError(f"{path}: not a sweep store (damaged: {e})") from None
    if trials != set(rows):
        raise SweepError(f"{path}: not a sweep store (damaged: trial {min(set(rows) ^ trials)} lacks its row or record)")


def _same_value(x: Any, y: Any) -> bool:
    """A record's value and the stored one agree: a NaN is stored as NULL, and floats recomputed on another
    machine may differ in their last bits (its libm), so they agree to 1e-9 relative."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return y is None
    if isinstance(x, float) and isinstance(y, float):
        return math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-12)
    return x == y


def _parse_record(trial: int, text: str, path: Path) -> dict[str, Any]:
    try:
        record = json.loads(text)
    except (TypeError, ValueError):
        raise SweepError(f"{path}: not a sweep store (damaged: the record of trial {trial} is not JSON)") from None
    if not isinstance(record, dict):
        raise SweepError(f"{path}: not a sweep store (damaged: the record of trial {trial} is not a JSON object)")
    return record


def _read_manifest(con: sqlite3.Connection, path: Path) -> dict[str, Any]:
    """The stored manifest, checked to have the keys and types ``SweepSpec.manifest`` writes."""
    try:
        (text,) = con.execute("SELECT value FROM meta WHERE key = 'manifest'").fetchone()
    except (sqlite3.DatabaseError, TypeError):
        raise SweepError(f"{path}: not a sweep store (no manifest)") from None
    try:
        manifest = json.loads(text)
    except (TypeError, ValueError):
        raise SweepError(f"{path}: not a sweep store (its manifest is not JSON)") from None
    kinds = {**_MANIFEST_KEYS, **{f"identity.{k}": t for k, t in _IDENTITY_TYPES.items()}}
    for key, kind in kinds.items():
        parent, _, leaf = key.rpartition(".")
        holder = manifest.get(parent) if parent else manifest
        if not isinstance(holder, dict) or not isinstance(holder.get(leaf), kind):
            raise SweepError(f"{path}: not a sweep store (its manifest lacks {key})")
    identity = manifest["identity"]
    try:
        scenario_from_dict(identity["template"], allow_ranges=True)
    except ScenarioError as e:
        raise SweepError(f"{path}: not a sweep store (the scenario in its manifest: {e})") from None
    for r in identity["ranges"]:
        if not (isinstance(r, list) and len(r) == 3 and isinstance(r[0], str)
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in r[1:])):
            raise SweepError(f"{path}: not a sweep store (its manifest's ranges are not [field, lo, hi])")
    return manifest


@contextmanager
def _transaction(con: sqlite3.Connection) -> Iterator[None]:
    con.execute("BEGIN IMMEDIATE")
    try:
        yield
    except BaseException:
        con.execute("ROLLBACK")
        raise
    con.execute("COMMIT")


def _acquire_lock(path: Path) -> TextIO:
    """An exclusive advisory lock on ``path``, held while the returned file stays open (freed on any exit)."""
    f = path.open("a")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        raise SweepError(f"{path.parent}: another `ncsm sweep` is writing here") from None
    return f


def _json_plain(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` as it reads back from JSON (tuples become lists), so comparisons are like for like."""
    return json.loads(json.dumps(data))
