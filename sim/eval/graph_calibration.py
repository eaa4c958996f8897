"""A physics-calibrated graph world: the graph world's transition model measured in the physical world.

`measure_graph_parameters(trials_per_cell, seed)` drives, for each obstacle state × visibility, that
many crossings *as in missions*: the EKF-driven `PhysicalWorld` (slipping odometry, landmark and wall
sensing in the node's smoke) is reset at a node of a uniform scenario (every corridor the same obstacle
state, every node the same visibility, on the Linear_Corridor layout, corridors taken in turn in both
directions, debris drawn per trial) and steps one FOLLOW_PLANNER move to a neighbour. Each cell reports
the success rate (Wilson 95 % interval), the energy ratio (realized units of an attempt over the
corridor's clear-air prediction, the edge's `battery_cost` in the induced graph), the energy per unit
(realized units over the scenario's own `battery_cost`, the cost the graph world's edges carry: the
graph world's energy multiplier; the induced prediction is ~4 % above it on these corridors), the sim time and the confidence change of an attempt, and whether attempts are
independent: after a failure the same corridor is attempted again in the same trial, and
`retry_success_rate` (P(success | the previous attempt failed)) is reported beside `success_rate`.
The cells' crossings start at confidence 1.0 (a well-localized robot), where the EKF's confidence
cannot rise, so their confidence change is not the graph world's: the table's "confidence" holds, per
visibility, that many clear crossings started from the scenarios' own start confidences (every
family's `confidence_choices`, in turn), each followed by a wait and an inspection attempt, steps that
drive nothing (`idle_confidence_change`; the EKF is not updated while the robot stands still). Their
success by the start's confidence level ("by_start_level") is the crossing's localization factor
(`crossing_localization_success`: each level's success rate over the high level's, pooled over the
visibilities; a level no scenario starts in keeps the paper's).
The table's "fallback_call" is what one fallback call (the paper's `SimConfig.llm_call_latency_s` /
`llm_call_energy_j`) costs the battery by the physical world's own accounting: the robot is reset at a
node away from the charger and at the Safe_WP charger, makes the call on a step that drives nothing, and
the step's `reasoning_cost` is read (the computer's energy plus the hotel load idling through the
latency, less what the pad puts back meanwhile on the charger).
The table (its format: `sim.worlds.graph_params`) is cached as `<default_cache_dir()>/graph-<model_hash>.json`
(the hash of `sim.physics.calibrate.model_hash`'s scenes and driving code, the physical world's settings, the
plan and the code of this measurement and of the loader that reads it). `memoguard calibrate-graph --trials N
--out FILE` writes one; the graph world's `--world-config FILE` takes it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path
from typing import Any, Iterable

from memoguard.codehash import code_fingerprint
from memoguard.config import OBSTACLES, VISIBILITIES, SimConfig
from memoguard.errors import MemoGuardError
from memoguard.sim.worlds.graph_params import FORMAT, VERSION
from memoguard.sim.worlds.settings import PhysicalWorldConfig
from memoguard.stats import wilson
from memoguard.vocabulary import Obstacle

FAMILY = "Linear_Corridor"
COST = 3.0
"""Graph cost of the calibration corridors (the families use 1-7); the energy ratio is per unit of it."""
CELL_FIELDS = ("attempts", "success_rate", "success_ci95", "energy_ratio", "energy_per_unit", "time_s",
               "confidence_change",
               "retry_success_rate")
CONFIDENCE_FIELDS = ("attempts", "start_confidences", "confidence_change", "idle_steps", "idle_confidence_change",
                     "by_start_level")
CALL_FIELDS = ("latency_s", "energy_j", "node", "units", "charger", "charger_units")
_SOURCES = ("memoguard.sim.eval.graph_calibration", "memoguard.sim.worlds.graph_params", "memoguard.stats",
            "memoguard.sim.worlds.physical_world", "memoguard.sim.physics.ekf",
            "memoguard.sim.physics.sensing", "memoguard.sim.physics.sensing_config", "memoguard.sim.worlds.settings",
            "memoguard.sim.physics.scene", "memoguard.sim.physics.drive", "memoguard.sim.physics.drive_control",
            "memoguard.sim.physics.drive_localize", "memoguard.sim.physics.drive_map", "memoguard.sim.physics.drive_outcome",
            "memoguard.sim.physics.drive_plan", "memoguard.sim.physics.drive_recovery")
"""The modules a graph-parameters table depends on beyond the calibration's, fingerprinted by code."""


def _ci95(successes: int, n: int) -> list[float] | None:
    """The Wilson 95 % interval of a success rate as the table holds it: 4 decimals (None: no attempt)."""
    interval = wilson(successes, n)
    return None if interval is None else [round(x, 4) for x in interval]


def _cells(cells: Iterable[tuple[str, str]] | None) -> list[tuple[str, str]]:
    out = [(o, v) for o in OBSTACLES for v in VISIBILITIES] if cells is None else [(str(o), str(v)) for o, v in cells]
    for o, v in out:
        if o not in OBSTACLES or v not in VISIBILITIES:
            raise MemoGuardError(f"graph parameters: unknown cell {o}/{v}; obstacles {', '.join(OBSTACLES)}, "
                                 f"visibilities {', '.join(VISIBILITIES)}")
    return out


def parameters_hash(trials_per_cell: int, seed: int, world_config: PhysicalWorldConfig,
                    cells: list[tuple[str, str]]) -> str:
    from memoguard.sim.physics.calibrate import model_hash
    h = hashlib.sha256()
    h.update(model_hash(trials_per_cell, seed, (FAMILY,), (COST,), world_config.physics).encode())
    h.update(json.dumps({"format": FORMAT, "version": VERSION, "cells": cells, "world": repr(world_config),
                         "start_confidences": start_confidences()}).encode())
    h.update(code_fingerprint(_SOURCES))
    return h.hexdigest()[:20]


def _measure_cell(world, obstacle: str, visibility: str, trials: int, seed: int) -> dict[str, Any]:
    from memoguard.actions import Action, Command
    from memoguard.sim.physics.calibrate import uniform_scenario
    from memoguard.sim.geometry.layout import LAYOUTS
    layout = LAYOUTS[FAMILY]
    base = uniform_scenario(layout, COST, obstacle, visibility)
    base = replace(base, id=f"{base.id}_{visibility}")  # the world caches its smoke field per scenario id
    legs = [(c.a, c.b) for c in layout.corridors] + [(c.b, c.a) for c in layout.corridors]
    first, retry = [], []
    outcomes: dict[str, int] = {}
    for i in range(trials):
        here, there = legs[i % len(legs)]
        world.reset(replace(base, start_node=here), seed + i)
        clear_units = world.graph().edge(here, there).battery_cost
        ex = world.step(Command(Action.FOLLOW_PLANNER, there), None).execution
        reason = "success" if ex.success else str(ex.failure_reason)
        outcomes[reason] = outcomes.get(reason, 0) + 1
        first.append((ex.success, ex.action_cost / clear_units, ex.physics.sim_time_s,
                      ex.confidence_after - ex.confidence_before, ex.action_cost / COST))
        if not ex.success and ex.result_node == here and ex.battery_after > 0:
            again = world.step(Command(Action.FOLLOW_PLANNER, there), None).execution
            retry.append(again.success)
    n, wins = len(first), sum(s for s, *_ in first)
    per_unit = [u for *_, u in first]
    first = [f[:4] for f in first]
    mean = lambda xs: round(sum(xs) / len(xs), 4) if xs else None  # noqa: E731
    return {"attempts": n, "successes": wins, "success_rate": round(wins / n, 4), "success_ci95": _ci95(wins, n),
            "energy_ratio": mean([e for _, e, _, _ in first]), "energy_per_unit": mean(per_unit), "time_s": mean([t for _, _, t, _ in first]),
            "confidence_change": mean([c for *_, c in first]), "retry_attempts": len(retry),
            "retry_success_rate": mean([float(s) for s in retry]), "outcomes": dict(sorted(outcomes.items()))}


def start_confidences() -> tuple[float, ...]:
    """The confidences scenarios start from: every family's `confidence_choices`."""
    from memoguard.sim.scenarios.families import FAMILIES
    return tuple(sorted({float(c) for f in FAMILIES.values() for c in f.confidence_choices}))


def _measure_confidence(world, visibility: str, trials: int, seed: int) -> dict[str, Any]:
    """Confidence change of clear crossings from the scenarios' start confidences, and of standing still."""
    from memoguard.actions import Action, Command
    from memoguard.sim.physics.calibrate import uniform_scenario
    from memoguard.sim.geometry.layout import LAYOUTS
    layout = LAYOUTS[FAMILY]
    base = uniform_scenario(layout, COST, Obstacle.NONE, visibility)
    base = replace(base, id=f"{base.id}_{visibility}")  # the same scene and smoke as the none × visibility cell
    legs = [(c.a, c.b) for c in layout.corridors] + [(c.b, c.a) for c in layout.corridors]
    starts = start_confidences()
    moved, idle = [], []
    levels: dict[str, list[int]] = {}
    paper = SimConfig()
    for i in range(trials):
        here, there = legs[i % len(legs)]
        start = starts[i % len(starts)]
        world.reset(replace(base, start_node=here, confidence=start), seed + i)
        ex = world.step(Command(Action.FOLLOW_PLANNER, there), None).execution
        moved.append(ex.confidence_after - ex.confidence_before)
        tally = levels.setdefault(str(paper.confidence_level(start)), [0, 0])
        tally[0] += 1
        tally[1] += int(ex.success)
        for action in (Action.WAIT_FOR_RECOVERY, Action.INSPECT_TARGET):  # drive nothing
            still = world.step(Command(action, ex.result_node), None).execution
            idle.append(still.confidence_after - still.confidence_before)
    mean = lambda xs: round(sum(xs) / len(xs), 6)  # noqa: E731
    return {"attempts": len(moved), "start_confidences": list(starts), "confidence_change": mean(moved),
            "idle_steps": len(idle), "idle_confidence_change": mean(idle),
            "by_start_level": {level: {"attempts": n, "successes": k, "success_ci95": _ci95(k, n)}
                               for level, (n, k) in sorted(levels.items())}}


def _measure_call(world, seed: int) -> dict[str, Any]:
    """Battery units of one fallback call in the physical world, away from the charger and on it."""
    from memoguard.actions import Action, Command
    from memoguard.step import FallbackCharge
    from memoguard.sim.physics.calibrate import uniform_scenario
    from memoguard.sim.geometry.layout import LAYOUTS
    from memoguard.vocabulary import Visibility
    layout, paper = LAYOUTS[FAMILY], SimConfig()
    charge = FallbackCharge(paper.llm_call_latency_s, paper.llm_call_energy_j)
    base = uniform_scenario(layout, COST, Obstacle.NONE, Visibility.HIGH)
    base = replace(base, id=f"{base.id}_call")

    def call_at(node: str) -> tuple[float, float]:
        world.reset(replace(base, start_node=node), seed)
        ex = world.step(Command(Action.FOLLOW_PLANNER, node), charge).execution  # drives nothing
        assert ex.action_cost == 0.0 and ex.result_node == node
        return ex.reasoning_cost, ex.physics.fallback_energy_j

    away = next(n for n in layout.positions if n != layout.charger)
    units, spent_j = call_at(away)
    out: dict[str, Any] = {"latency_s": charge.latency_s, "energy_j": charge.energy_j, "node": away,
                           "units": round(units, 6), "spent_j": round(spent_j, 4),
                           "charger": layout.charger, "charger_units": None}
    if layout.charger is not None:
        out["charger_units"] = round(call_at(layout.charger)[0], 6)
    return out


def measure_graph_parameters(trials_per_cell: int, seed: int, world_config: PhysicalWorldConfig | None = None, *,
                             cells: Iterable[tuple[str, str]] | None = None, cache_dir: Path | None = None,
                             progress: bool = True) -> dict[str, Any]:
    """The graph-parameters table (module docstring) of `cells` (default: all nine), cached by model hash."""
    from memoguard.config import DEFAULT
    from memoguard.sim.physics.calibrate import default_cache_dir
    from memoguard.sim.progress import announce
    from memoguard.sim.scenarios.scenario import write_json_atomic
    if trials_per_cell < 1:
        raise MemoGuardError(f"--trials: {trials_per_cell} must be >= 1")
    world_config = world_config if world_config is not None else PhysicalWorldConfig()
    plan = _cells(cells)
    key = parameters_hash(trials_per_cell, seed, world_config, plan)
    path = (cache_dir or default_cache_dir()) / f"graph-{key}.json"
    if path.is_file():
        from memoguard.jsonfile import read_json
        return read_json(path, "graph parameters")
    from memoguard.sim.worlds.physical_world import PhysicalWorld
    world = PhysicalWorld(SimConfig(), DEFAULT, world_config)
    table: dict[str, Any] = {"format": FORMAT, "version": VERSION, "model_hash": key,
                             "plan": {"family": FAMILY, "cost": COST, "trials_per_cell": trials_per_cell,
                                      "seed": seed},
                             "cells": {}}
    for k, (obstacle, visibility) in enumerate(plan):
        if progress:
            announce(f"graph parameters: {obstacle} × {visibility} ({k + 1}/{len(plan)}, {trials_per_cell} crossings)")
        table["cells"].setdefault(obstacle, {})[visibility] = _measure_cell(
            world, obstacle, visibility, trials_per_cell, seed * 1_000_003 + 7919 * k)
    table["confidence"] = {}
    for j, visibility in enumerate(VISIBILITIES):
        if progress:
            announce(f"graph parameters: confidence × {visibility} ({trials_per_cell} crossings from "
                     f"{', '.join(f'{c:g}' for c in start_confidences())})")
        table["confidence"][str(visibility)] = _measure_confidence(
            world, visibility, trials_per_cell, seed * 1_000_003 + 7919 * (len(plan) + j))
    table["fallback_call"] = _measure_call(world, seed)
    write_json_atomic(path, table)
    return table
