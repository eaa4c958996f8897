"""The data pipeline behind `memoguard scenarios` and `memoguard memory build`.

Clean scenarios are generated per family, filtered to those whose mission-success rate (under a
given policy, spec §6) lies inside the informative band, and turned into their three trap variants.
A memory bank is extracted from rollouts of the clean scenarios.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from memoguard.memory import MemoryBank
from memoguard.sim.eval.bank import extract_memories
from memoguard.sim.eval.evaluate import rollouts
from memoguard.sim.scenarios.families import FAMILIES, FamilySpec, family_of
from memoguard.sim.scenarios.generate import filter_by_success, generate_family, write_scenarios
from memoguard.sim.scenarios.scenario import Scenario
from memoguard.sim.scenarios.traps import trap_variants
from memoguard.sim.eval.runspec import RunSpec

NOMINAL_BANK_POLICIES = ("inspect_alternate_viewpoint", "follow_planner")
"""Default bank recipe: the robot's nominal, planner-flown missions (see README, 'The memory bank')."""


@dataclass(frozen=True)
class GeneratedSet:
    clean: tuple[Scenario, ...]
    filtered: tuple[Scenario, ...]
    traps: tuple[Scenario, ...]


def make_traps(scenarios: Sequence[Scenario], seed: int) -> list[Scenario]:
    rng = random.Random(seed)
    return [v for s in scenarios for v in trap_variants(s, rng)]


def generate_set(per_family: int, seed: int, spec: RunSpec, filter_policy: str = "always_reasoning",
                 filter_trials: int = 20, workers: int = 1, progress: bool = True,
                 families: Sequence[FamilySpec] | None = None) -> GeneratedSet:
    """`families` (registered ones: traps and folders look them up by map_class) default to every registered one."""
    rng = random.Random(seed)
    clean = [s for fam in (FAMILIES.values() if families is None else families)
             for s in generate_family(fam, per_family, rng)]
    runs = rollouts(clean, filter_policy, filter_trials, seed, spec, workers, progress)
    rate: dict[str, list[bool]] = {}
    for scenario, trial in runs:
        rate.setdefault(scenario.id, []).append(trial.metrics.mission_success)
    c = spec.config
    kept = filter_by_success(clean, lambda s: sum(rate[s.id]) / len(rate[s.id]),
                             c.filter_min_success, c.filter_max_success).kept
    return GeneratedSet(tuple(clean), kept, tuple(make_traps(kept, seed)))


def family_folder(s: Scenario) -> str:
    """The reference folder name of a scenario's family, e.g. clean_linear_corridor_0."""
    return family_of(s.map_class).scenario_type


def write_trap_tree(traps: Sequence[Scenario], out: Path) -> None:
    """`out/<family>/<trap>/scenario_*.json`, the reference layout."""
    by_folder: dict[Path, list[Scenario]] = {}
    for t in traps:
        by_folder.setdefault(out / family_folder(t) / t.trap_type, []).append(t)
    for folder, items in by_folder.items():
        write_scenarios(items, folder)


def write_generated_set(gen: GeneratedSet, out: Path) -> None:
    for name, items in (("clean", gen.clean), ("filtered", gen.filtered)):
        by_family: dict[str, list[Scenario]] = {}
        for s in items:
            by_family.setdefault(family_folder(s), []).append(s)
        for fam, group in by_family.items():
            write_scenarios(group, out / name / fam)
    write_trap_tree(gen.traps, out / "traps")


def build_bank(scenarios: Sequence[Scenario], policies: Sequence[str], trials: int, seed: int, spec: RunSpec,
               workers: int = 1, progress: bool = True) -> MemoryBank:
    runs = []
    for policy in policies:
        runs += rollouts(scenarios, policy, trials, seed, spec, workers, progress)
    recipe = {"policies": list(policies), "trials": trials, "seed": seed, "profile": spec.profile,
              "world": spec.world, "scenarios": len(scenarios)}
    return extract_memories(runs, spec.config, recipe)
