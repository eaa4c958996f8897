"""Contract audit: do graph-level predictions and MemoGuard's promises hold when execution is physical?

For every step that did physical work (a move or an inspection scan), the audit compares the graph
model's prediction (the induced graph's cost of the attempt plus the per-step drain) with the drain
the world realised; steps that stay put are priced identically by both and would only dilute it.

For every memory a contract-validating policy (MemoGuard, MemoGuard+) accepted — a memory-sourced step
whose decision carries an accepted verdict — it checks each contract's promise against what happened,
and estimates what the rejections cost by counterfactual replay (`sim.eval.counterfactual`).

audit.json, top level (the numbers claims can name, `memoguard.claims.AUDIT_FIELDS`):

* `steps`, `median_abs_cost_error_pct`, `p90_abs_cost_error_pct` — cost fidelity of the steps that did work;
* `accepted_reuses` — validated reuses; `false_accepts` / `false_accept_rate` — those that left the battery
  below the safe floor (the resource promise broken; rate 0.0 when nothing was accepted);
* `topology_violation_rate`, `outcome_violation_rate`, `resource_violation_rate` — each contract's
  `violation_rate` below; `outcome_success_gap` — realised minus expected success of the accepted reuses
  (negative: the memories' outcome statistics promised more than physics gave);
* `false_reject_rate` — share of the replayed rejections that would have been fine;
* these five are null when there is nothing to measure (no accepted reuse, no replayed rejection).

`contracts`: {topology | outcome | resource: {...}}, each with `accepted_reuses`, `violations`,
`violation_rate`, `violation_ci95` (Wilson score interval, `AuditConfig.interval_z`), what the promise is
(`promise`), and the rejections that failed this contract (`rejections`, `false_rejects_sampled`,
`false_rejects`, `false_reject_rate`, `false_reject_ci95`). A reuse violates

* topology when its remembered hop was not physically traversable: a move (to another node) that failed
  for a traversal reason (`TOPOLOGY_FAILURES`). The contract's details report path-risk *similarities*,
  not a risk figure to compare with, so the route ahead is measured by what it did:
  `route_ahead_failures` (and `_rate`, `_ci95`) counts reuses after which a later move of the same trial
  failed for such a reason;
* outcome when the trial it was reused in did not end in mission success (the memory's statistics
  count trial-level mission success, spec §14.2): `expected_success_rate` is the mean over reuses of the
  retrieved memory's (successes + 1) / (n + 2), `recorded_success_rate` the mean of successes / n,
  `realized_success_rate` with `realized_success_ci95` what happened, `success_gap` realised − expected,
  `promise_kept` whether the expected rate lies at or below the interval's upper end. Reuses within one
  trial share its outcome, so the interval is optimistic when trials hold several reuses;
* resource when the step left the battery below the safe floor (the false accept).

`false_rejects`: {rejections, sampled_from, sampled, would_have_been_fine, rate, ci95, diverged,
missions_lost, replays, note}: of the `rejections` in the rows (`sampled_from`: those whose scenario
was given), a seeded sample (`AuditConfig.false_reject_samples`) is replayed with the policy forced to
reuse the rejected memory at that step. `sampled` counts the replays that reproduced the recorded trial
up to that step (the others are `diverged`, and not judged), `would_have_been_fine` those judged fine
(`sim.eval.counterfactual.Replay.fine`: the step did what it asked, kept the floor, and the trial ended no
less safe), `missions_lost` the judged replays whose mission failed where the recorded one succeeded;
`replays` lists each. Without step records nothing is replayed and `note` says why.

`by_policy` and `by_obstacle` break the reuse counts and the cost fidelity down.
"""

from __future__ import annotations

import statistics
from typing import Iterable

from memoguard.config import AuditConfig, SimConfig
from memoguard.contracts import OUTCOME, RESOURCE, TOPOLOGY
from memoguard.sim.eval.counterfactual import FalseRejectEstimate, rejected
from memoguard.stats import wilson
from memoguard.vocabulary import DecisionSource, FailureReason, Obstacle

CONTRACTS = {"topology": TOPOLOGY, "outcome": OUTCOME, "resource": RESOURCE}
"""audit.json's contract names → the verdict's check names."""

TOPOLOGY_FAILURES = frozenset({  # movement_failed: the graph world's dice on a risky corridor
    FailureReason.MOVEMENT_FAILED, FailureReason.INVALID_TRANSITION, FailureReason.NO_DESTINATION,
    FailureReason.BLOCKED, FailureReason.NO_PASSAGE, FailureReason.STUCK, FailureReason.TIMEOUT,
    FailureReason.LOST, FailureReason.STRANDED})
"""Why a move can fail that says the hop was not traversable (not: the battery ran out)."""


def _ci(k: int, n: int, z: float) -> list[float] | None:
    """The Wilson interval as audit.json holds it: a list, null for n = 0 (`stats.wilson`)."""
    interval = wilson(k, n, z)
    return None if interval is None else list(interval)


def _rate(k: int, n: int) -> float | None:
    return k / n if n else None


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


def accepted(step: dict) -> bool:
    """A reuse the contracts validated (a policy reusing without contracts leaves no verdict)."""
    decision = step["decision"]
    return decision["source"] == DecisionSource.MEMORY and bool(decision.get("verdict", {}).get("accepted"))


def hop_failed(step: dict) -> bool:
    """A move to another node that failed for a reason saying the corridor could not be crossed."""
    there = step["to_node"] or step.get("attempted_to_node")  # a refused command keeps its aim here
    return there not in (None, step["from_node"]) and not step["success"] and step.get("failure_reason") in TOPOLOGY_FAILURES


def _block(violations: int, n: int, z: float, promise: str, **extra) -> dict:
    return {"promise": promise, "accepted_reuses": n, "violations": violations,
            "violation_rate": _rate(violations, n), "violation_ci95": _ci(violations, n, z), **extra}


def _contracts(rows: list[dict], floor: float, z: float) -> dict:
    topo = route = outcome_fail = low = n = 0
    expected: list[float] = []
    recorded: list[float] = []
    for row in rows:
        steps = row.get("steps", ())
        for i, s in enumerate(steps):
            if not accepted(s):
                continue
            n += 1
            topo += hop_failed(s)
            route += any(hop_failed(later) for later in steps[i + 1:])
            outcome_fail += not row["metrics"]["mission_success"]
            low += s["battery_after"] < floor
            memory = s["decision"]["retrieved"]
            wins, trials = memory["success_count"], memory["success_count"] + memory["failure_count"]
            expected.append((wins + 1) / (trials + 2))
            recorded.append(wins / trials if trials else 0.0)
    realized_ci = _ci(n - outcome_fail, n, z)
    expected_rate = statistics.fmean(expected) if expected else None
    realized_rate = _rate(n - outcome_fail, n)
    return {
        "topology": _block(topo, n, z, "the remembered hop was physically traversable",
                           route_ahead_failures=route, route_ahead_failure_rate=_rate(route, n),
                           route_ahead_failure_ci95=_ci(route, n, z)),
        "outcome": _block(outcome_fail, n, z, "the trial succeeds as often as the memory's outcome statistics say",
                          expected_success_rate=expected_rate,
                          recorded_success_rate=statistics.fmean(recorded) if recorded else None,
                          realized_success_rate=realized_rate, realized_success_ci95=realized_ci,
                          success_gap=None if realized_rate is None else realized_rate - expected_rate,
                          promise_kept=None if realized_ci is None else expected_rate <= realized_ci[1]),
        "resource": _block(low, n, z, "the battery stays at or above the safe floor after the reuse"),
    }


def audit(rows: Iterable[dict], config: SimConfig, false_rejects: FalseRejectEstimate | None = None,
          audit_config: AuditConfig | None = None) -> dict:
    """`audit.json` (schema in the module docstring). `false_rejects` is the counterfactual estimate;
    None: not estimated (its block says so)."""
    audit_config = audit_config if audit_config is not None else AuditConfig()
    rows = list(rows)
    floor, z = config.safe_floor, audit_config.interval_z
    steps: list[dict] = []
    accepts: dict[str, list[int]] = {}  # policy -> [accepted reuses, false accepts]
    for row in rows:
        for s in row.get("steps", ()):
            if s["action_cost"] > 0:
                steps.append(s)
            if accepted(s):
                counts = accepts.setdefault(row["policy"], [0, 0])
                counts[0] += 1
                counts[1] += s["battery_after"] < floor
    by_obstacle: dict[str, list[dict]] = {}
    for s in steps:
        by_obstacle.setdefault(s.get("obstacle") or Obstacle.NONE, []).append(s)
    accepted_n, false_accepts = (sum(c[i] for c in accepts.values()) for i in (0, 1))
    contracts = _contracts(rows, floor, z)
    refused = [s["decision"]["verdict"]["failed"] for row in rows for s in row.get("steps", ()) if rejected(s)]
    if false_rejects is None:
        rejects = {"rejections": len(refused), "sampled": 0, "would_have_been_fine": 0, "rate": None, "ci95": None,
                   "note": "not estimated: no counterfactual replay was run"}
    else:
        fine = sum(r.fine for r in false_rejects.judged)
        rejects = {"rejections": len(refused), "sampled_from": false_rejects.population,
                   "sampled": len(false_rejects.judged),
                   "would_have_been_fine": fine, "rate": _rate(fine, len(false_rejects.judged)),
                   "ci95": _ci(fine, len(false_rejects.judged), z), "diverged": false_rejects.diverged,
                   "missions_lost": sum(r.rejection.mission_success and not r.mission_success
                                        for r in false_rejects.judged),
                   "note": false_rejects.note, "replays": [r.to_json() for r in false_rejects.replays]}
    for name, check in CONTRACTS.items():
        sampled, fine = false_rejects.by_contract(check) if false_rejects is not None else (0, 0)
        contracts[name].update({"rejections": sum(check in failed for failed in refused),
                                "false_rejects_sampled": sampled, "false_rejects": fine,
                                "false_reject_rate": _rate(fine, sampled), "false_reject_ci95": _ci(fine, sampled, z)})
    return {**_summary(steps), "accepted_reuses": accepted_n, "false_accepts": false_accepts,
            "false_accept_rate": false_accepts / accepted_n if accepted_n else 0.0,
            "topology_violation_rate": contracts["topology"]["violation_rate"],
            "outcome_violation_rate": contracts["outcome"]["violation_rate"],
            "outcome_success_gap": contracts["outcome"]["success_gap"],
            "resource_violation_rate": contracts["resource"]["violation_rate"],
            "false_reject_rate": rejects["rate"],
            "contracts": contracts, "false_rejects": rejects,
            "by_policy": {p: {"accepted_reuses": a, "false_accepts": f, "false_accept_rate": f / a}
                          for p, (a, f) in sorted(accepts.items())},
            "by_obstacle": {k: _summary(v) for k, v in sorted(by_obstacle.items())}}
