"""What a sweep is: a template scenario with ranges, a number of trials, a base seed; trial k's scenario.

Trial k's randomness comes from child k of ``numpy.random.SeedSequence(base_seed).spawn(trials)``
(``trial_seed_sequence``): its generator first draws the trial's ``[run] seed`` (which drives the nominal model's errors and
the image noise inside ``simulate``) and then the declared ranges, in declaration order (``draw_trial``:
camera[1]'s mirrored numbers draw nothing of their own). So trial k
depends only on (template, base_seed, k): not on the number of workers, nor on the order in which
trials finish, nor on which trials were run before an interruption.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ncsm import __version__
from ncsm.errors import ScenarioError, echo, echo_name
from ncsm.experiments.errors import SweepError
from ncsm.scenario import SEED_MAX, Scenario, draw_trial, load_scenario, parse_range_path, scenario_from_dict

MAX_TRIALS = 100_000  # SeedSequence.spawn and the queued trials are held in memory; 1000 trials take 40 min on 2 cores
RELATIVE_START_FIELDS = ("start.distance", "start.bearing_deg", "start.heading_deg")


@dataclass(frozen=True)
class SweepSpec:
    """The inputs of one sweep. ``template.ranges`` holds the declared ranges."""

    template: Scenario
    trials: int
    base_seed: int
    source: str  # the scenario file as given on the command line (informational)
    overrides: tuple[str, ...]  # the --set items, as given (informational; their effect is in template)

    def manifest(self) -> dict[str, Any]:
        """JSON-able description written into the sweep directory; ``identity`` is what a resume must match."""
        return {
            "identity": {
                "template": self.template.to_dict(),
                "ranges": [[path, lo, hi] for path, lo, hi in self.template.ranges],  # ordered: draw order
                "trials": self.trials,
                "base_seed": self.base_seed,
                "ncsm_version": __version__,
            },
            "source": self.source,
            "overrides": list(self.overrides),
        }


def load_spec(path: str | Path, trials: int, base_seed: int | None, overrides: Sequence[str]) -> SweepSpec:
    """Read and check the inputs of ``ncsm sweep``. Raises ScenarioError or SweepError (one line each)."""
    if not 1 <= trials <= MAX_TRIALS:
        raise SweepError(f"--trials: must be in [1, {MAX_TRIALS}], got {echo(trials)}")
    if base_seed is not None and not 0 <= base_seed <= SEED_MAX:
        raise SweepError(f"--seed: must be in [0, {SEED_MAX}], got {echo(base_seed)}")
    template = load_scenario(path, allow_ranges=True)
    for item in overrides:
        template = apply_override(template, item)
    check_ranges(template)
    seed = template.run.seed if base_seed is None else base_seed  # [run] seed: in range, checked by the loader
    return SweepSpec(template=template, trials=trials, base_seed=seed, source=str(path), overrides=tuple(overrides))


def apply_override(template: Scenario, item: str) -> Scenario:
    """``template`` with one ``TABLE.KEY=VALUE`` applied (VALUE in TOML syntax; a bare word is a string).

    Ranges keep their declared order (it is the draw order); a new range goes last.
    """
    shown = echo_name(item)
    name, sep, text = item.partition("=")
    table, dot, key = name.strip().partition(".")
    if not sep or not dot or not key:
        raise ScenarioError(f"--set {shown}: expected TABLE.KEY=VALUE, e.g. control.base=arc")
    if table == "camera":
        raise ScenarioError(f"--set {shown}: [[camera]] entries cannot be set from the command line; edit the file")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except (ValueError, RecursionError):  # not a TOML value (TOMLDecodeError is a ValueError): a bare word
        value = text.strip()
    try:
        return with_fields(template, {table: {key: value}})
    except ScenarioError as e:
        raise ScenarioError(f"--set {shown}: {e}") from None


def with_fields(template: Scenario, tables: Mapping[str, Any]) -> Scenario:
    """``template`` with some fields of some tables replaced (``{"control": {"base": "arc"}}``; ``camera``: the
    whole list of ``[[camera]]`` tables), validated like a file whose tables say so: ranges allowed, and a
    bad value raises the ScenarioError the same file would. Ranges keep their declared order (it is the
    draw order); a new range goes last."""
    data = template.to_dict()  # ranges written back into their fields as [lo, hi]
    for table, values in tables.items():
        current = data.get(table)
        if isinstance(values, Mapping) and isinstance(current, dict):
            data[table] = {**current, **values}
        else:  # a new table, the camera list, or not a table at all (then the loader says so)
            data[table] = values
    updated = scenario_from_dict(data, allow_ranges=True)
    order = [path for path, _, _ in template.ranges]
    ranges = sorted(updated.ranges, key=lambda r: order.index(r[0]) if r[0] in order else len(order))
    return replace(updated, ranges=tuple(ranges))


def check_ranges(template: Scenario) -> None:
    """Every range must have an effect (the loader already checked both ends of each)."""
    for path, _, _ in template.ranges:
        if template.start.pose is not None and path in RELATIVE_START_FIELDS:
            raise ScenarioError(f"{path}: a range has no effect when start.pose is set; remove one of them")
        if template.target.height is not None and path == "target.position[2]":
            raise ScenarioError(f"{path}: a range has no effect when target.height is set; range target.height instead")
        table, index, key, _ = parse_range_path(path)
        if table == "camera" and key == "look_at" and template.cameras[index].rotation_deg is not None:
            raise ScenarioError(f"{path}: a range has no effect when camera[{index}].rotation_deg is set; "
                                "remove one of them")


def trial_scenarios(spec: SweepSpec, trials: Iterable[int]) -> Iterator[tuple[int, Scenario]]:
    """(k, resolved scenario of trial k) for each k in ``trials``.

    Raises ScenarioError naming the trial if its draw breaks a check across fields that the template's midpoint
    and range ends passed (``ncsm.scenario.draw_trial``).
    """
    for k in trials:
        try:
            sc = trial_scenario(spec.template, trial_seed_sequence(spec.base_seed, k))
        except ScenarioError as e:
            raise ScenarioError(f"trial {k} draws an invalid scenario: {e}; narrow the ranges") from None
        yield k, sc


def trial_seed_sequence(base_seed: int, k: int) -> np.random.SeedSequence:
    """Child k of ``SeedSequence(base_seed).spawn(n)`` for any n > k, made directly (no k siblings made first)."""
    return np.random.SeedSequence(base_seed, spawn_key=(k,))


def trial_scenario(template: Scenario, seed_sequence: np.random.SeedSequence) -> Scenario:
    """The template resolved by the generator of ``seed_sequence``: run seed first, then the ranges."""
    rng = np.random.default_rng(seed_sequence)
    seed = int(rng.integers(0, SEED_MAX, endpoint=True))
    sc = draw_trial(template, rng)
    return replace(sc, run=replace(sc.run, seed=seed))
