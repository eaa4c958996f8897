"""Memory traps: single perturbations of a clean scenario that keep it similar but change what is
valid (spec §7). Each variant is a fresh copy with one change and `metadata.trap` set.

The one random draw (which corridors to block) comes from a hash of the scenario's id and the seed, not
from a stream shared by a run: the same scenario and seed give the same trap whichever command makes it,
whatever else it is made with and in whatever order."""

from __future__ import annotations

import hashlib
import random
from dataclasses import replace

from memoguard.errors import MemoGuardError
from memoguard.registry import Registry
from memoguard.sim.scenarios.families import FamilySpec, family_of
from memoguard.vocabulary import Obstacle
from memoguard.sim.scenarios.scenario import TRAP_TYPES, Scenario, TrapInfo


def _mark(source: Scenario, trap_type: str, **changes) -> Scenario:
    return replace(source, id=f"{source.id}_{trap_type}", trap=TrapInfo(trap_type, source.id), **changes)


def remove_alt_viewpoint(s: Scenario) -> Scenario:
    """The viewpoint is gone (the node and its corridor stay): only the target can be inspected."""
    nodes = tuple(replace(n, has_alt_viewpoint=False) for n in s.nodes)
    return _mark(s, "remove_alt_viewpoint", nodes=nodes, alt_viewpoints=())


def block_edges(s: Scenario, rng: random.Random, known: Registry[FamilySpec] | None = None) -> Scenario:
    """Block `count` of the family's candidate corridors (chosen with rng.sample in edge order); the family
    is looked up among `known` (default: the shipped families)."""
    family = family_of(s.map_class, known)
    wanted = {frozenset(pair) for pair in family.block_edge_candidates}
    eligible = [i for i, e in enumerate(s.edges) if e.key in wanted and e.obstacle != Obstacle.BLOCKED]
    if len(eligible) < family.block_edge_count:
        raise MemoGuardError(f"{s.id}: only {len(eligible)} blockable edges, need {family.block_edge_count}")
    chosen = set(rng.sample(eligible, family.block_edge_count))
    edges = tuple(replace(e, obstacle=Obstacle.BLOCKED) if i in chosen else e for i, e in enumerate(s.edges))
    return _mark(s, "block_edges", edges=edges)


def reduce_battery(s: Scenario, known: Registry[FamilySpec] | None = None) -> Scenario:
    """An absolute 15-unit cut with a 50-unit floor (the paper says 15 %; the code subtracts 15)."""
    family = family_of(s.map_class, known)
    return _mark(s, "reduce_battery",
                 battery=max(family.reduce_battery_minimum, s.battery - family.reduce_battery_amount))


def trap_rng(scenario_id: str, seed: int) -> random.Random:
    """The RNG of one scenario's trap draw: seeded by a hash of (seed, id), stable across processes and runs."""
    digest = hashlib.sha256(f"{seed}\0{scenario_id}".encode("utf-8")).digest()
    return random.Random(int.from_bytes(digest[:8], "big"))


def trap_variants(s: Scenario, seed: int, known: Registry[FamilySpec] | None = None) -> list[Scenario]:
    """The three variants in the reference order: remove_alt_viewpoint, block_edges, reduce_battery."""
    if s.trap is not None:
        raise MemoGuardError(f"{s.source_path or s.id}: already a trap scenario ({s.trap.type})")
    rng = trap_rng(s.id, seed)
    variants = {"remove_alt_viewpoint": lambda: remove_alt_viewpoint(s),
                "block_edges": lambda: block_edges(s, rng, known), "reduce_battery": lambda: reduce_battery(s, known)}
    return [variants[t]() for t in TRAP_TYPES]
