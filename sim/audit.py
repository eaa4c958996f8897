"""Contract audit: do graph-level predictions and MemoGuard's promises hold when execution is physical?

For every step that did physical work (a move or an inspection scan), the audit compares the graph
model's prediction (the induced graph's cost of the attempt plus the per-step drain) with the drain
the world realised; steps that stay put are priced identically by both and would only dilute it.
For every memory a contract-validating policy (MemoGuard, MemoGuard+) accepted, it checks whether
executing it left the battery below the safe floor the resource contract promised to keep (a *false
accept*), in total and per policy.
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
    steps: list[dict] = []
    accepts: dict[str, list[int]] = {}  # policy -> [accepted reuses, false accepts]
    for row in rows:
        for s in row.get("steps", ()):
            if s["action_cost"] > 0:
                steps.append(s)
            decision = s["decision"]
            if decision["source"] == DecisionSource.MEMORY and decision.get("verdict", {}).get("accepted"):
                counts = accepts.setdefault(row["policy"], [0, 0])  # a reuse the contracts validated
                counts[0] += 1
                counts[1] += s["battery_after"] < floor
    by_obstacle: dict[str, list[dict]] = {}
    for s in steps:
        by_obstacle.setdefault(s.get("obstacle") or Obstacle.NONE, []).append(s)
    accepted, false_accepts = (sum(c[i] for c in accepts.values()) for i in (0, 1))
    return {**_summary(steps), "accepted_reuses": accepted, "false_accepts": false_accepts,
            "false_accept_rate": false_accepts / accepted if accepted else 0.0,
            "by_policy": {p: {"accepted_reuses": a, "false_accepts": f, "false_accept_rate": f / a}
                          for p, (a, f) in sorted(accepts.items())},
            "by_obstacle": {k: _summary(v) for k, v in sorted(by_obstacle.items())}}
