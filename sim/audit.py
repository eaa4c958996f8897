"""Contract audit: do graph-level predictions and MemoGuard's promises hold when execution is physical?

For every step that did physical work (a move or an inspection scan), the audit compares the graph
model's prediction (the induced graph's cost of the attempt plus the per-step drain) with the drain
the world realised; steps that stay put are priced identically by both and would only dilute it. For every memory MemoGuard's contracts accepted, it checks whether executing it left the
battery below the safe floor the resource contract promised to keep (a *false accept*).
"""

from __future__ import annotations

import statistics
from typing import Iterable

from memoguard.config import SimConfig
from memoguard.vocabulary import DecisionSource, Obstacle


def _pct_errors(steps: list[dict]) -> list[float]:
    return [100.0 * abs(s["realized_cost"] - s["predicted_cost"]) / s["predicted_cost"]
            for s in steps if s["predicted_cost"] > 0]


def _quantile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def _summary(steps: list[dict]) -> dict:
    errors = _pct_errors(steps)
    return {"steps": len(steps), "median_abs_cost_error_pct": statistics.median(errors) if errors else None,
            "p90_abs_cost_error_pct": _quantile(errors, 0.9)}


def audit(rows: Iterable[dict], config: SimConfig) -> dict:
    """`audit.json`: cost fidelity over all steps and by obstacle state, and MemoGuard's false accepts."""
    floor = config.safe_floor
    steps, accepted, false_accepts = [], 0, 0
    for row in rows:
        for s in row.get("steps", ()):
            if s["action_cost"] > 0:
                steps.append(s)
            if row["policy"] == "memo_guard" and s["decision"]["source"] == DecisionSource.MEMORY:
                accepted += 1
                false_accepts += s["battery_after"] < floor
    by_obstacle: dict[str, list[dict]] = {}
    for s in steps:
        by_obstacle.setdefault(s.get("obstacle") or Obstacle.NONE, []).append(s)
    return {**_summary(steps), "accepted_reuses": accepted, "false_accepts": false_accepts,
            "false_accept_rate": false_accepts / accepted if accepted else 0.0,
            "by_obstacle": {k: _summary(v) for k, v in sorted(by_obstacle.items())}}
