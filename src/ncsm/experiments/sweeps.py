"""Sweep directories as one report reads them: short unique labels, and each sweep's outcome in numbers."""

from __future__ import annotations

import math
import re
import shlex
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ncsm.experiments.errors import SweepError
from ncsm.experiments.stats import status_counts, success_rate, wilson_interval, within_paper_tolerance
from ncsm.experiments.store import SweepData, check_store, read_runs, read_sweep


@dataclass(frozen=True)
class Sweep:
    """One sweep directory, read for a report (a snapshot: the sweep may still be running)."""

    label: str  # short name, unique among the sweeps of one report (tables, legends, file prefixes)
    directory: Path  # as given on the command line
    data: SweepData
    runs: tuple[dict[str, Any], ...]  # the store's runs log (``read_runs``)

    @property
    def finished(self) -> int:
        """Trials stored so far."""
        return int(self.data.table["trial"].size)

    @property
    def trials(self) -> int:
        """Trials the sweep was started with (``--trials``)."""
        return int(self.data.manifest["identity"]["trials"])

    @property
    def complete(self) -> bool:
        """Every trial is stored."""
        return self.finished == self.trials

    @property
    def slug(self) -> str:
        """The label made safe for a file name."""
        return re.sub(r"[^A-Za-z0-9._-]+", "-", self.label).strip("-") or "sweep"


@dataclass(frozen=True)
class Outcome:
    """How the finished trials of one sweep ended. Times in s (simulated); NaN when no trial engaged."""

    finished: int
    feasible: int  # finished trials but the infeasible draws: the success rate's denominator
    engaged: int
    rate: float  # engaged / feasible (NaN if none is)
    wilson_95: tuple[float, float]  # 95 % Wilson score interval of the rate (NaN, NaN if no trial is feasible)
    statuses: dict[str, int]  # trials per status, most frequent first
    within_paper: int  # engaged trials inside the paper's Table 1 in all three directions
    engage_s: tuple[float, float, float]  # time to engage: median, 95th percentile, max


def read_sweeps(directories: Sequence[str | Path]) -> tuple[Sweep, ...]:
    """Read each sweep directory. Raises SweepError (one line) for a directory given twice or holding no sweep."""
    paths = [Path(d) for d in directories]
    seen: dict[Path, Path] = {}
    for p in paths:
        if p.resolve() in seen:
            raise SweepError(f"{p}: given twice (as {seen[p.resolve()]} before)")
        seen[p.resolve()] = p
    return tuple(
        Sweep(label=label, directory=p, data=_read_checked(p), runs=tuple(read_runs(p)))
        for label, p in zip(sweep_labels(paths), paths, strict=True)
    )


def _read_checked(directory: Path) -> SweepData:
    """The sweep in ``directory`` after ``check_store`` (a damaged store is refused, not half read)."""
    check_store(directory)
    return read_sweep(directory)


def sweep_labels(paths: Sequence[Path]) -> tuple[str, ...]:
    """The shortest trailing parts of the resolved paths that tell them apart (``arc``, ``a/run`` vs ``b/run``)."""
    parts = [p.resolve().parts for p in paths]
    for depth in range(1, max(len(p) for p in parts) + 1):
        labels = tuple("/".join(p[-depth:]) for p in parts)
        if len(set(labels)) == len(labels):
            return labels
    raise ValueError(f"paths are not distinct: {paths}")  # read_sweeps refuses duplicates first


def outcome(table: dict[str, np.ndarray]) -> Outcome:
    """The ``Outcome`` of a sweep's trials table."""
    engaged = table["engaged"].astype(bool)
    k, n = success_rate(table)
    t = table["time_s"][engaged]
    return Outcome(
        finished=int(table["trial"].size),
        feasible=n,
        engaged=k,
        rate=k / n if n else math.nan,
        wilson_95=wilson_interval(k, n) if n else (math.nan, math.nan),
        statuses=status_counts(table),
        within_paper=within_paper_tolerance(table),
        engage_s=(float(np.median(t)), float(np.percentile(t, 95)), float(np.max(t))) if t.size else (math.nan,) * 3,
    )


def rerun_command(directory: Path, trial: int) -> str:
    """The shell command that re-runs trial ``trial`` of the sweep in ``directory`` alone (absolute path)."""
    return f"ncsm rerun {shlex.quote(str(directory.resolve()))} --trial {trial}"
