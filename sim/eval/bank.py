"""Building a memory bank from rollouts (spec §14.2): every step of a successful mission becomes
(or updates) a memory; outcome counts are mission-level."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Iterable, Sequence

from memoguard.actions import Action
from memoguard.config import SimConfig
from memoguard.errors import bounded
from memoguard.memory import EpisodicMemory, Intent, MemoryBank, Outcome, RetrievalKey, battery_range
from memoguard.pathrisk import path_risk_profile
from memoguard.records import TrialResult
from memoguard.sim.scenarios.scenario import Scenario


@dataclass(frozen=True)
class _Key:
    scenario_id: str
    node: str
    visibility: str
    obstacle: str
    level: str
    battery_range: tuple[int, int]
    action: Action


def extract_memories(rollouts: Iterable[tuple[Scenario, TrialResult]], config: SimConfig,
                     recipe: dict | None = None) -> MemoryBank:
    """Memories from rollouts in the given order (the order decides which failures are counted)."""
    memories: dict[_Key, EpisodicMemory] = {}
    graphs: dict[str, object] = {}
    for scenario, trial in rollouts:
        graph = graphs.get(scenario.id) or graphs.setdefault(scenario.id, scenario.graph(config))
        mission = scenario.mission
        success = trial.metrics.mission_success
        for step in trial.steps:
            ex, action = step.execution, step.decision.command.action
            node = ex.from_node
            edge = graph.edge(node, ex.to_node) if ex.to_node not in (None, node) else None
            low, high = battery_range(ex.battery_before)
            visibility = graph.nodes[node].visibility
            key = _Key(scenario.id, node, visibility, edge.obstacle if edge else "none",
                       config.confidence_level(ex.confidence_before), (low, high), action)
            memory = memories.get(key)
            if memory is None:
                if not success:
                    continue
                memory = EpisodicMemory(
                    intent=Intent(scenario.id, mission.target, mission.alt_viewpoints, mission.inspect_cost,
                                  mission.map_id, mission.map_class),
                    key=RetrievalKey(node, visibility, key.obstacle, edge.battery_cost if edge else None,
                                     key.level, low, high),
                    action=action, to_node=ex.to_node, reasoning=step.decision.fallback_call,
                    contract=path_risk_profile(graph, node, mission), outcome=Outcome(0, 0))
            elif memory.to_node is None and ex.to_node is not None:
                memory = replace(memory, to_node=ex.to_node)
            memories[key] = memory.with_outcome(success)
    kept = [m for m in memories.values() if m.outcome.successes > 0]
    kept.sort(key=lambda m: (m.intent.scenario_id, m.action.value, m.key.node,
                             f"[{m.key.battery_low}, {m.key.battery_high}]"))
    return MemoryBank(kept, recipe)


def no_memory_cause(rollouts: Sequence[tuple[Scenario, TrialResult]], policies: Sequence[str],
                    nominal: bool) -> str:
    """Why rollouts left no memory, for a bank that is not worth writing: the missions' success per
    scenario, the worst first (a bank remembers successful missions only)."""
    done: dict[str, list[bool]] = {}
    for scenario, trial in rollouts:
        done.setdefault(scenario.id, []).append(trial.metrics.mission_success)
    shares = sorted(done.items(), key=lambda item: (sum(item[1]) / len(item[1]), item[0]))
    missions = "nominal mission" if nominal else f"mission of {', '.join(policies)}"
    what = (f"no {missions} succeeded" if not any(any(v) for v in done.values())
            else f"the successful {missions}s left no step")
    return (f"no memory to write: {what} (success per scenario: "
            f"{bounded(f'{sid} {sum(v)}/{len(v)}' for sid, v in shares)}); nothing written")
