"""Clean scenario generation with the reference distributions and RNG order (spec §5), and the
success-band filter that keeps only informative scenarios (spec §6)."""

from __future__ import annotations

import json
import random
from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

from memoguard.graph import Edge, Node
from memoguard.sim.scenarios.families import FamilySpec
from memoguard.sim.scenarios.scenario import Scenario, instruction_for


def generate_scenario(family: FamilySpec, index: int, rng: random.Random) -> Scenario:
    """Draws in the reference order: target, alt, inspect cost, per edge (level, cost, obstacle),
    battery, confidence, per non-fixed node visibility."""
    target = rng.choice(family.target_candidates)
    alt = rng.choice(family.alt_viewpoint_candidates)
    inspect_cost = float(rng.choice(family.inspect_costs))
    edges = []
    for a, b in family.edges:
        level = rng.choices(family.cost_level.labels, family.cost_level.weights, k=1)[0]
        cost = float(rng.choice(family.cost_levels[level]))
        obstacle = rng.choices(family.obstacle.labels, family.obstacle.weights, k=1)[0]
        edges.append(Edge(a, b, cost, obstacle))
    battery = float(rng.choice(family.battery_choices))
    confidence = float(rng.choice(family.confidence_choices))
    nodes = []
    for nid in family.nodes:
        vis = family.fixed_visibility.get(nid) or rng.choices(family.visibility.labels, family.visibility.weights,
                                                               k=1)[0]
        nodes.append(Node(nid, vis, has_alt_viewpoint=nid == alt, has_target=nid == target))
    safe_adjacent = tuple(e.other("Safe_WP") for e in edges if "Safe_WP" in (e.a, e.b))
    return Scenario(
        id=f"{family.scenario_type}_{index}", instruction=instruction_for(target), start_node="Base",
        battery=battery, confidence=confidence, target_node=target, safe_waypoint_adjacent_nodes=safe_adjacent,
        alt_viewpoints=(alt,), inspect_target_cost=inspect_cost, map_id=family.map_id,
        map_class=family.map_class, nodes=tuple(nodes), edges=tuple(edges))


def generate_family(family: FamilySpec, count: int, rng: random.Random) -> list[Scenario]:
    return [generate_scenario(family, i, rng) for i in range(count)]


@dataclass(frozen=True)
class FilterResult:
    kept: tuple[Scenario, ...]
    success_rate: dict[str, float]
    """Mission-success rate measured for every candidate scenario."""


def _payload_without_id(s: Scenario) -> str:
    data = s.to_json()
    data.pop("id")
    return json.dumps(data, sort_keys=True, separators=(",", ":"))


def filter_by_success(scenarios: Sequence[Scenario], success_rate: Callable[[Scenario], float],
                      lo: float, hi: float) -> FilterResult:
    """Keep scenarios whose success rate lies in [lo, hi] (inclusive), dropping exact duplicates."""
    kept, rates, seen = [], {}, set()
    for s in scenarios:
        rate = rates[s.id] = success_rate(s)
        payload = _payload_without_id(s)
        if lo <= rate <= hi and payload not in seen:
            seen.add(payload)
            kept.append(s)
    return FilterResult(tuple(kept), rates)


def scenario_file_name(s: Scenario) -> str:
    """`scenario_<index>.json` from the id's trailing index (ids end in _<index>[_<trap>])."""
    core = s.trap.source_id if s.trap else s.id
    return f"scenario_{core.rsplit('_', 1)[-1]}.json"


def write_scenarios(scenarios: Iterable[Scenario], folder) -> list:
    from pathlib import Path
    from memoguard.sim.scenarios.scenario import save_scenario
    paths = []
    for s in scenarios:
        path = Path(folder) / scenario_file_name(s)
        save_scenario(s, path)
        paths.append(path)
    return paths
