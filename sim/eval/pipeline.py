"""The data pipeline behind `memoguard scenarios`, `memoguard memory build` and `memoguard demo`.

Clean scenarios are generated per family, filtered to those whose mission-success rate (under a
given policy, spec §6) lies inside the informative band, and turned into their three trap variants.
A memory bank is extracted from rollouts of the clean scenarios. The demo chains the three and an
evaluation. The families come in a `FamilySet` (default: the shipped ones), never from global state.
"""

from __future__ import annotations

import itertools
import random
import shutil
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Callable, Sequence

from memoguard.errors import MemoGuardError
from memoguard.memory import MemoryBank
from memoguard.policies import PAPER_POLICIES
from memoguard.registry import Registry
from memoguard.sim.eval.bank import extract_memories, no_memory_cause
from memoguard.sim.eval.check import SweepSettings
from memoguard.sim.eval.evaluate import EvalOutcome, rollouts
from memoguard.sim.scenarios.families import FamilySet, FamilySpec, family_of, family_set
from memoguard.sim.progress import Progress
from memoguard.sim.scenarios.generate import (BandFilter, FilterReport, check_generable, generate_stream,
                                              scenario_file_name)
from memoguard.sim.scenarios.scenario import Scenario, save_scenario
from memoguard.sim.scenarios.traps import trap_variants
from memoguard.sim.eval.runspec import RunSpec

NOMINAL_BANK_POLICIES = ("inspect_alternate_viewpoint", "follow_planner")
"""Default bank recipe: the robot's nominal, planner-flown missions (see README, 'The memory bank')."""


@dataclass(frozen=True)
class GeneratedSet:
    clean: tuple[Scenario, ...]
    filtered: tuple[Scenario, ...]
    traps: tuple[Scenario, ...]


def make_traps(scenarios: Sequence[Scenario], seed: int, known: Registry[FamilySpec] | None = None) -> list[Scenario]:
    """The three trap variants of each scenario, its family looked up among `known` (default: the shipped ones)."""
    return [v for s in scenarios for v in trap_variants(s, seed, known)]


FILTER_CHUNK = 200
"""Clean scenarios rolled out by the filter at a time: their trial records are all a generation holds."""

Stage = str
"""Where a generated scenario goes: "clean", "filtered" or "traps"."""


@dataclass(frozen=True)
class Generation:
    """How many scenarios a generation made, and what its filter removed."""

    clean: int
    traps: int
    filter: FilterReport


def generate(per_family: int, seed: int, spec: RunSpec, sink: Callable[[Stage, Scenario], None],
             filter_policy: str = "always_reasoning", filter_trials: int = 20, workers: int = 1,
             progress: bool = True, families: FamilySet | None = None) -> Generation:
    """`families.generated` drawn in order, each scenario handed to `sink` as it is made (clean, then filtered
    and its traps if the filter keeps it), the traps' families looked up in `families.known` (default: the
    shipped set). A family that can generate nothing is refused before the first draw."""
    families = family_set() if families is None else families
    for family in families.generated:
        check_generable(family, family.scenario_type)
    c = spec.config
    band = BandFilter(c.filter_min_success, c.filter_max_success)
    stream = generate_stream(families.generated, per_family, random.Random(seed))
    bar = Progress(per_family * len(families.generated), "scenarios", enabled=progress)
    clean = traps = 0
    while chunk := list(itertools.islice(stream, FILTER_CHUNK)):
        for s in chunk:
            sink("clean", s)
        successes: dict[str, list[bool]] = {}
        for scenario, trial in rollouts(chunk, filter_policy, filter_trials, seed, spec, workers, progress=False):
            successes.setdefault(scenario.id, []).append(trial.metrics.mission_success)
        for s in chunk:
            if band.keep(s, sum(successes[s.id]) / len(successes[s.id])):
                sink("filtered", s)
                for t in trap_variants(s, seed, families.known):
                    sink("traps", t)
                    traps += 1
        clean += len(chunk)
        bar.advance(len(chunk))
    return Generation(clean, traps, band.report())


def family_folder(s: Scenario, known: Registry[FamilySpec] | None = None) -> str:
    """The reference folder name of a scenario's family, e.g. clean_linear_corridor_0."""
    return family_of(s.map_class, known).scenario_type


def trap_path(t: Scenario, folder: Path, known: Registry[FamilySpec] | None = None) -> Path:
    """`folder/<family>/<trap>/scenario_*.json`, the reference layout of traps."""
    return folder / family_folder(t, known) / t.trap_type / scenario_file_name(t)


def scenario_path(stage: Stage, s: Scenario, out: Path, known: Registry[FamilySpec] | None = None) -> Path:
    """Where a generated scenario goes: `out/clean|filtered/<family>/` or `out/traps/<family>/<trap>/`."""
    if stage == "traps":
        return trap_path(s, out / "traps", known)
    return out / stage / family_folder(s, known) / scenario_file_name(s)


def folder_sink(out: Path, known: Registry[FamilySpec] | None = None) -> Callable[[Stage, Scenario], None]:
    """A `generate` sink that writes each scenario (atomically) where `scenario_path` puts it."""
    return lambda stage, s: save_scenario(s, scenario_path(stage, s, out, known))


def generate_set(per_family: int, seed: int, spec: RunSpec, filter_policy: str = "always_reasoning",
                 filter_trials: int = 20, workers: int = 1, progress: bool = True,
                 families: FamilySet | None = None) -> GeneratedSet:
    """`generate` held in memory, for sets small enough to keep (the demo's)."""
    kept: dict[Stage, list[Scenario]] = {"clean": [], "filtered": [], "traps": []}
    generate(per_family, seed, spec, lambda stage, s: kept[stage].append(s), filter_policy, filter_trials, workers,
             progress, families)
    return GeneratedSet(tuple(kept["clean"]), tuple(kept["filtered"]), tuple(kept["traps"]))


def write_trap_tree(traps: Sequence[Scenario], out: Path, known: Registry[FamilySpec] | None = None) -> None:
    """`out/<family>/<trap>/scenario_*.json`, the reference layout."""
    for t in traps:
        save_scenario(t, trap_path(t, out, known))


def write_generated_set(gen: GeneratedSet, out: Path, known: Registry[FamilySpec] | None = None) -> None:
    write = folder_sink(out, known)
    for stage, items in (("clean", gen.clean), ("filtered", gen.filtered), ("traps", gen.traps)):
        for s in items:
            write(stage, s)


def build_bank(scenarios: Sequence[Scenario], policies: Sequence[str], trials: int, seed: int, spec: RunSpec,
               workers: int = 1, progress: bool = True) -> MemoryBank:
    """The bank of the rollouts of `policies`; one that would hold no memory is refused, saying why."""
    runs = []
    for policy in policies:
        runs += rollouts(scenarios, policy, trials, seed, spec, workers, progress)
    recipe = {"policies": list(policies), "trials": trials, "seed": seed, "profile": spec.profile,
              "world": spec.world, "scenarios": len(scenarios)}
    bank = extract_memories(runs, spec.config, recipe)
    if not len(bank):
        raise MemoGuardError(no_memory_cause(runs, policies, tuple(policies) == NOMINAL_BANK_POLICIES))
    return bank


# --- the demo ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DemoSettings:
    """The demo's sizes (`memoguard demo`'s options); `steps` counts its announced steps, 3 or 4."""

    out: Path
    per_family: int
    bank_trials: int
    trials: int
    seed: int
    profile: str
    workers: int
    steps: int


@dataclass(frozen=True)
class DemoRun:
    generated: GeneratedSet
    results: Path
    outcome: EvalOutcome


def run_demo(d: DemoSettings, render_table: Callable, say: Callable[[str], None] = print) -> DemoRun:
    """The demo's first three steps, announced through `say`: generate (into out/scenarios), build the bank
    (out/bank.json), evaluate the paper policies on the traps (out/eval, started afresh)."""
    from memoguard.sim.eval.evaluate import evaluate
    spec = RunSpec(profile=d.profile)
    say(f"1/{d.steps} generating {d.per_family} clean scenarios per family, filtering, making traps …")
    gen = generate_set(d.per_family, d.seed, spec, workers=d.workers, progress=False)
    write_generated_set(gen, d.out / "scenarios")
    say(f"    {len(gen.clean)} clean → {len(gen.filtered)} filtered → {len(gen.traps)} traps")
    say(f"2/{d.steps} building the memory bank from {d.bank_trials} nominal missions per filtered scenario …")
    bank = build_bank(gen.filtered, NOMINAL_BANK_POLICIES, d.bank_trials, d.seed, spec, d.workers, progress=False)
    bank_path = d.out / "bank.json"
    bank.save(bank_path)
    say(f"    {len(bank)} memories → {bank_path}")
    say(f"3/{d.steps} evaluating {', '.join(PAPER_POLICIES)} on the traps, {d.trials} trials each …")
    results = d.out / "eval"
    if results.exists():
        shutil.rmtree(results)
    outcome = evaluate(gen.traps, PAPER_POLICIES, d.trials, d.seed,
                       RunSpec(profile=d.profile, bank_path=str(bank_path)), results, d.workers,
                       with_steps=False, progress=False, render_table=render_table)
    return DemoRun(gen, results, outcome)


def demo_traps(traps: Sequence[Scenario], n: int) -> list[Scenario]:
    """`n` traps, taking each trap type in turn (so a handful covers all three) in a fixed order."""
    by_type: dict[str, list[Scenario]] = {}
    for t in sorted(traps, key=lambda t: (t.trap_type, t.id)):
        by_type.setdefault(t.trap_type, []).append(t)
    picked: list[Scenario] = []
    while len(picked) < n and any(by_type.values()):
        for items in by_type.values():
            if items and len(picked) < n:
                picked.append(items.pop(0))
    return picked


DEMO_SETTINGS = SweepSettings(audit_replays=2, record_failed=1)
"""The demo check's sweep settings (a check in CI takes the defaults): two counterfactual replays, one failed
trial recorded per policy and world. Recorded in its sweep.json, so its resume command needs no flag."""


@dataclass(frozen=True)
class DemoCheck:
    """The demo's check folder, made afresh: its picked traps (folder/traps), the embedded claims file, and
    the check's results folder."""

    folder: Path
    traps: tuple[Scenario, ...]
    claims: Path

    @property
    def results(self) -> Path:
        return self.folder / "results"

    @property
    def resume_command(self) -> str:
        """The command that resumes (or re-judges) the demo's check: no flag, the sweep keeps its settings."""
        return f"memoguard check {self.claims} --out {self.results}"


def demo_check_of(out: Path) -> DemoCheck:
    """Where the demo run into `out` keeps its check (no traps picked yet)."""
    folder = out / "check"
    return DemoCheck(folder, (), folder / "claims.toml")


def prepare_demo_check(out: Path, traps: Sequence[Scenario], n: int) -> DemoCheck:
    """out/check with `n` of the traps and a copy of models/claims/demo.toml, ready for the claims check."""
    folder = demo_check_of(out).folder
    if folder.exists():
        shutil.rmtree(folder)
    picked = demo_traps(traps, n)
    write_trap_tree(picked, folder / "traps")
    claims = demo_check_of(out).claims
    claims.write_text((resources.files("memoguard.models") / "claims" / "demo.toml").read_text(encoding="utf-8"),
                      encoding="utf-8")
    return DemoCheck(folder, tuple(picked), claims)
