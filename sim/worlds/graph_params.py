"""The graph world's measured transition model: reading a graph-parameters table into a `GraphWorldConfig`.

A table (written by the physical measurement campaign, `sim.eval.graph_calibration`) is JSON {"format":
"memoguard.graph_parameters", "version": 1, "model_hash", "cells": {obstacle: {visibility: {...}}},
"confidence": {visibility: {...}}, "fallback_call": {...}}.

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

import math
from types import MappingProxyType
from typing import Any, Mapping

from memoguard.config import OBSTACLES, VISIBILITIES, SimConfig
from memoguard.errors import MemoGuardError
from memoguard.overrides import with_overrides
from memoguard.sim.worlds.settings import GraphWorldConfig
from memoguard.vocabulary import Obstacle

FORMAT = "memoguard.graph_parameters"
VERSION = 1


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
