"""The sweep loop: run the trials the store lacks on a backend, store each as it finishes."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, get_args, get_type_hints

from ncsm import jit
from ncsm.experiments.backends import Backend
from ncsm.experiments.progress import Progress
from ncsm.experiments.spec import SweepSpec, trial_scenarios
from ncsm.experiments.stats import sweep_summary
from ncsm.experiments.store import SweepStore, read_sweep
from ncsm.record import ENGAGED_STATUSES, UNCOUNTED_STATUSES, result_record
from ncsm.scenario import Control, Scenario
from ncsm.sim import simulate


def compile_kernels(log: Callable[[str], None]) -> None:
    """Compile every kernel in this process, once per version of ncsm, so that the sweep's worker processes
    load them from the disk cache (``ncsm.jit``) instead of each compiling them at once.

    A maneuver of each base strategy, and a second of driving on slipping and on uneven ground, run every
    kernel of the built-in simulation; on a warm cache this returns at once.
    """
    if jit.compiled():
        return
    log("ncsm: compiling the simulation kernels (once per version of ncsm on this machine; a few minutes)")
    sc = Scenario()
    for base in get_args(get_type_hints(Control)["base"]):
        simulate(replace(sc, control=replace(sc.control, base=base)))
    short = replace(sc.run, duration_s=1.0)
    for ground in (replace(sc.plant, slip_mu=0.6, slip_burst_fraction=0.5), replace(sc.plant, terrain_amplitude_m=0.01)):
        simulate(replace(sc, plant=ground, run=short))
    jit.mark_compiled()


def run_trial(scenario: Scenario) -> dict[str, Any]:
    """One trial: simulate the resolved scenario, return its result record (runs in a worker)."""
    return result_record(simulate(scenario))


def run_sweep(
    spec: SweepSpec,
    store: SweepStore,
    backend: Backend,
    on_progress: Callable[[Progress], None],
) -> Progress:
    """Run every trial of ``spec`` not yet in ``store``, then write its summary; return where it stands.

    ``on_progress`` is called once before the first trial and after each stored trial.
    """
    finished = store.finished()
    pending = [k for k in range(spec.trials) if k not in finished]
    start = time.monotonic()
    store.begin_run(backend.description)
    statuses = list(finished.values())
    p = Progress(total=spec.trials, done=len(finished), engaged=sum(s in ENGAGED_STATUSES for s in statuses), ran_now=0,
                 elapsed_s=0.0, infeasible=sum(s in UNCOUNTED_STATUSES for s in statuses))
    on_progress(p)
    for k, record in backend.map_unordered(run_trial, trial_scenarios(spec, pending)):
        store.add(k, record)
        p = Progress(
            total=p.total,
            done=p.done + 1,
            engaged=p.engaged + int(record["engaged"]),
            ran_now=p.ran_now + 1,
            elapsed_s=time.monotonic() - start,
            infeasible=p.infeasible + int(record["status"] in UNCOUNTED_STATUSES),
        )
        on_progress(p)
    store.write_summary(sweep_summary(read_sweep(store.directory).table, spec.trials))
    return p
