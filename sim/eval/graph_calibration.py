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

The table is JSON {"format": "memoguard.graph_parameters", "version": 1, "model_hash", "cells":
{obstacle: {visibility: {...}}}, "confidence": {visibility: {...}}, "fallback_call": {...}}, cached as `<default_cache_dir()>/graph-<model_hash>.json` (the hash
of `sim.physics.calibrate.model_hash`'s scenes and driving code, the physical world's settings, the plan and
this measurement's code). `memoguard calibrate-graph --trials N --out FILE` writes one.

Using it needs no new flag: the graph world's `--world-config FILE` takes either a TOML/JSON table of
`GraphWorldConfig` fields or such a graph-parameters file, recognised by its "format"
(`load_graph_world_config`): `memoguard eval … --world graph --world-config FILE`. `graph_world_config`
turns the cells into a `GraphWorldConfig` (success per cell; energy multiplier = energy_per_unit,
energy_ratio in a table written before it was;
confidence change per visibility pooled over the obstacles, weighted by attempts; cells the table does
not hold keep the paper's values; the table's "confidence", when present, sets the confidence change
per visibility instead, and that of steps that drive nothing; inspections stay the paper's; a call costs the measured "fallback_call"
units, `charger_units` at Safe_WP — a table without it keeps the paper's flat 1.0; `source` = the model
hash). The
supervisor keeps believing the paper's `SimConfig`; the paper profile is untouched.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, Iterable, Mapping

from memoguard.codehash import code_fingerprint
from memoguard.config import OBSTACLES, VISIBILITIES, SimConfig
from memoguard.errors import MemoGuardError
from memoguard.overrides import with_overrides
from memoguard.sim.worlds.settings import GraphWorldConfig, PhysicalWorldConfig
from memoguard.vocabulary import Obstacle

FORMAT = "memoguard.graph_parameters"
VERSION = 1
FAMILY = "Linear_Corridor"
COST = 3.0
"""Graph cost of the calibration corridors (the families use 1-7); the energy ratio is per unit of it."""
CELL_FIELDS = ("attempts", "success_rate", "success_ci95", "energy_ratio", "energy_per_unit", "time_s",
               "confidence_change",
               "retry_success_rate")
CONFIDENCE_FIELDS = ("attempts", "start_confidences", "confidence_change", "idle_steps", "idle_confidence_change",
                     "by_start_level")
CALL_FIELDS = ("latency_s", "energy_j", "node", "units", "charger", "charger_units")
_SOURCES = ("memoguard.sim.eval.graph_calibration", "memoguard.sim.worlds.physical_world", "memoguard.sim.physics.ekf",
            "memoguard.sim.physics.sensing", "memoguard.sim.physics.sensing_config", "memoguard.sim.worlds.settings",
            "memoguard.sim.physics.scene", "memoguard.sim.physics.drive")
"""The modules a graph-parameters table depends on beyond the calibration's, fingerprinted by code."""


def wilson(successes: int, n: int, z: float = 1.96) -> list[float]:
    """The Wilson score 95 % interval of a success rate."""
    if n == 0:
        return [0.0, 1.0]
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [round(max(0.0, centre - half), 4), round(min(1.0, centre + half), 4)]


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
    return {"attempts": n, "successes": wins, "success_rate": round(wins / n, 4), "success_ci95": wilson(wins, n),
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
            "by_start_level": {level: {"attempts": n, "successes": k, "success_ci95": wilson(k, n)}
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


# --- the table as the graph world's transition model ---------------------------------------------
def _number(cell: Mapping[str, Any], name: str, where: str, lo: float | None = 0.0) -> float:
    value = cell.get(name)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (
            lo is not None and value < lo):
        raise MemoGuardError(f"{where}.{name}: expected a finite number{'' if lo is None else f' >= {lo:g}'}, "
                             f"got {value!r}")
    return float(value)


def graph_world_config(table: Any, where: str = "graph parameters") -> GraphWorldConfig:
    """The `GraphWorldConfig` a graph-parameters table describes (cells it lacks: the paper's values)."""
    if not isinstance(table, Mapping) or table.get("format") != FORMAT:
        raise MemoGuardError(f"{where}: not a graph-parameters table (format {FORMAT!r})")
    if table.get("version") != VERSION:
        raise MemoGuardError(f"{where}: graph-parameters version {table.get('version')!r}, this code reads {VERSION}")
    cells = table.get("cells")
    if not isinstance(cells, Mapping) or not cells:
        raise MemoGuardError(f"{where}.cells: expected a table of obstacle → visibility → cell")
    paper = SimConfig()
    success = {(o, v): paper.visibility_success[v] * paper.obstacle_success[o] for o in OBSTACLES for v in VISIBILITIES}
    energy = {(o, v): paper.visibility_cost[v] * paper.obstacle_cost[o] for o in OBSTACLES for v in VISIBILITIES}
    change: dict[str, list[tuple[float, float]]] = {v: [] for v in VISIBILITIES}
    for o, row in cells.items():
        if o not in OBSTACLES or not isinstance(row, Mapping):
            raise MemoGuardError(f"{where}.cells.{o}: unknown obstacle state; known: {', '.join(OBSTACLES)}")
        for v, cell in row.items():
            w = f"{where}.cells.{o}.{v}"
            if v not in VISIBILITIES or not isinstance(cell, Mapping):
                raise MemoGuardError(f"{w}: unknown visibility; known: {', '.join(VISIBILITIES)}")
            attempts = _number(cell, "attempts", w, 1)
            rate = _number(cell, "success_rate", w)
            if rate > 1:
                raise MemoGuardError(f"{w}.success_rate: {rate} is above 1")
            success[o, v] = rate
            energy[o, v] = _number(cell, "energy_per_unit" if "energy_per_unit" in cell else "energy_ratio", w)
            change[v].append((attempts, _number(cell, "confidence_change", w, None)))
    source = table.get("model_hash")
    if not isinstance(source, str) or not source:
        raise MemoGuardError(f"{where}.model_hash: expected the table's hash, got {source!r}")
    measured = table.get("confidence")
    localization = None
    idle = None  # none measured (a table written before it was): the paper's, every step
    if measured is not None:
        if not isinstance(measured, Mapping) or any(v not in measured for v in VISIBILITIES):
            raise MemoGuardError(f"{where}.confidence: expected a table per visibility "
                                 f"({', '.join(VISIBILITIES)})")
        for v in VISIBILITIES:
            if not isinstance(measured[v], Mapping):
                raise MemoGuardError(f"{where}.confidence.{v}: expected a table")
        change = {v: [(1.0, _number(measured[v], "confidence_change", f"{where}.confidence.{v}", None))]
                  for v in VISIBILITIES}
        idle = {v: _number(measured[v], "idle_confidence_change", f"{where}.confidence.{v}", None)
                for v in VISIBILITIES}
        localization = _localization(measured, where, paper)
    call = table.get("fallback_call")
    calls: dict[str, float] = {}  # none measured (a table written before calls were): the paper's flat cost
    if call is not None:
        w = f"{where}.fallback_call"
        if not isinstance(call, Mapping):
            raise MemoGuardError(f"{w}: expected a table of the measured call cost")
        calls["reasoning_cost"] = _number(call, "units", w)
        if call.get("charger_units") is not None:
            calls["charger_reasoning_cost"] = _number(call, "charger_units", w, None)

    def factored(values: dict[tuple[str, str], float]) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
        clear = {v: values[Obstacle.NONE, v] for v in VISIBILITIES}
        factor = {o: {v: (values[o, v] / clear[v] if clear[v] > 0 else 0.0) for v in VISIBILITIES} for o in OBSTACLES}
        return clear, factor

    vis_success, obstacle_success = factored(success)
    vis_cost, obstacle_cost = factored(energy)
    confidence = {v: (sum(n * c for n, c in change[v]) / sum(n for n, _ in change[v]) if change[v]
                      else paper.confidence_change[v]) for v in VISIBILITIES}
    frozen = MappingProxyType
    return GraphWorldConfig(visibility_success=frozen(vis_success),
                            obstacle_success=frozen({o: frozen(r) for o, r in obstacle_success.items()}),
                            visibility_cost=frozen(vis_cost),
                            obstacle_cost=frozen({o: frozen(r) for o, r in obstacle_cost.items()}),
                            confidence_change=frozen(confidence), source=source,
                            idle_confidence_change=None if idle is None else frozen(idle),
                            crossing_localization_success=None if localization is None else frozen(localization),
                            **calls)


def _localization(measured: Mapping[str, Any], where: str, paper: SimConfig) -> dict[str, float] | None:
    """Crossing success by start confidence level over the high level's, pooled over the visibilities."""
    from memoguard.config import CONFIDENCE_LEVELS
    from memoguard.vocabulary import ConfidenceLevel
    pooled: dict[str, list[float]] = {}
    for v in VISIBILITIES:
        rows = measured[v].get("by_start_level")
        if rows is None:
            return None  # measured before it was: the paper's
        if not isinstance(rows, Mapping):
            raise MemoGuardError(f"{where}.confidence.{v}.by_start_level: expected a table per confidence level")
        for level, row in rows.items():
            w = f"{where}.confidence.{v}.by_start_level.{level}"
            if level not in CONFIDENCE_LEVELS or not isinstance(row, Mapping):
                raise MemoGuardError(f"{w}: unknown confidence level; known: {', '.join(CONFIDENCE_LEVELS)}")
            n, k = _number(row, "attempts", w, 1), _number(row, "successes", w)
            if k > n:
                raise MemoGuardError(f"{w}.successes: {k:g} is above attempts {n:g}")
            total = pooled.setdefault(str(level), [0.0, 0.0])
            total[0], total[1] = total[0] + n, total[1] + k
    high = pooled.get(ConfidenceLevel.HIGH)
    if high is None or high[1] == 0:
        return None  # no well-localized reference: the paper's factor
    return {c: (min(1.0, (pooled[c][1] / pooled[c][0]) / (high[1] / high[0])) if c in pooled
                else paper.localization_success[c]) for c in CONFIDENCE_LEVELS}


def load_graph_world_config(table: Any, where: str) -> GraphWorldConfig:
    """The graph world's `--world-config`: a graph-parameters file, or a table of `GraphWorldConfig` fields."""
    if isinstance(table, Mapping) and "format" in table:
        return graph_world_config(table, where)
    return with_overrides(GraphWorldConfig(), table, where)
