"""Terminal output of a sweep: the progress bar (ETA, running success rate) and the final summary line.

``render_progress`` and ``render_summary`` are pure; ``ProgressBar`` only decides when to write:
on a terminal it redraws one line after every trial, elsewhere (a log file, CI) it writes a line
every 5 % of the trials.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TextIO

from ncsm.experiments.stats import wilson_interval


@dataclass(frozen=True)
class Progress:
    """Where a sweep stands. ``ran_now`` and ``elapsed_s`` count this invocation only (not resumed trials)."""

    total: int
    done: int  # stored trials, resumed ones included
    engaged: int  # of ``done``
    ran_now: int
    elapsed_s: float  # wall time since this invocation started, s
    infeasible: int = 0  # of ``done``: draws that could not see their task (not counted in the success rate)

    @property
    def feasible(self) -> int:
        """Stored trials the success rate counts."""
        return self.done - self.infeasible

    @property
    def infeasible_text(self) -> str:
        """``, 2 infeasible`` when some draws were infeasible, else empty."""
        return f", {self.infeasible} infeasible" if self.infeasible else ""

    @property
    def trials_per_min(self) -> float:
        """Throughput of this invocation, trials per minute (NaN before the first trial)."""
        return 60.0 * self.ran_now / self.elapsed_s if self.ran_now and self.elapsed_s > 0 else math.nan

    @property
    def eta_s(self) -> float:
        """Estimated wall time to finish at this invocation's throughput, s (NaN before the first trial)."""
        return (self.total - self.done) * 60.0 / self.trials_per_min


def format_duration(seconds: float) -> str:
    """``1h02m``, ``3m05s``, ``42s``; ``--`` if unknown."""
    if not math.isfinite(seconds):
        return "--"
    s = round(seconds)
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


def render_progress(p: Progress, width: int = 24) -> str:
    """One line: count, bar, percentage, running success rate (over the feasible draws), throughput, ETA."""
    filled = round(width * p.done / p.total)
    rate = f"{100.0 * p.engaged / p.feasible:.1f}%" if p.feasible else "--"
    per_min = f"{p.trials_per_min:.1f}" if math.isfinite(p.trials_per_min) else "--"
    return (
        f"{p.done:>{len(str(p.total))}}/{p.total} [{'#' * filled}{'.' * (width - filled)}] "
        f"{100.0 * p.done / p.total:3.0f}%  engaged {p.engaged}/{p.feasible} ({rate}){p.infeasible_text}  "
        f"{per_min} trials/min  ETA {format_duration(p.eta_s)}"
    )


def render_summary(p: Progress, where: str, backend: str) -> str:
    """The line printed when a sweep ends: counts, success rate with its 95 % Wilson interval, wall time."""
    resumed = p.done - p.ran_now
    per_min = f", {p.trials_per_min:.1f} trials/min" if math.isfinite(p.trials_per_min) else ""
    if p.feasible:
        lo, hi = wilson_interval(p.engaged, p.feasible)
        rate = (f"engaged {p.engaged}/{p.feasible} = {100.0 * p.engaged / p.feasible:.1f}% "
                f"(95% CI {100.0 * lo:.1f}–{100.0 * hi:.1f}%){p.infeasible_text}")
    else:
        rate = f"all {p.done} draws infeasible"
    return (
        f"sweep: {p.done}/{p.total} trials in {where} ({p.ran_now} run now, {resumed} stored before); "
        f"{rate}; {format_duration(p.elapsed_s)} on {backend}{per_min}"
    )


class ProgressBar:
    """Writes ``render_progress`` lines to ``stream``."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self._tty = stream.isatty()
        self._drawn = False

    def update(self, p: Progress) -> None:
        """Show ``p`` (on a non-terminal only at each 5 % step and at the end)."""
        if self._tty:
            self._stream.write("\r" + render_progress(p))
            self._drawn = True
        elif p.ran_now == 0 or p.done == p.total or (20 * p.done) // p.total != (20 * (p.done - 1)) // p.total:
            self._stream.write(render_progress(p) + "\n")
        self._stream.flush()

    def close(self) -> None:
        """End the redrawn line, if any."""
        if self._drawn:
            self._stream.write("\n")
            self._stream.flush()
            self._drawn = False
