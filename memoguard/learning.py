"""Outcome statistics learned from execution: did a reused memory's own step do what it promised?

Credit goes to the reuse, not to the mission. In a trap scenario most missions fail for reasons the
reused memory had no part in (a corridor that closes later, a battery drained by the fallback's own
thinking), so a mission-level outcome credits every memory reused on the way with a failure that is
not its doing, and the records add noise. A reuse's outcome is therefore its own step: the world
could execute its hop (not refused, not found impassable, affordable) and the step did not drain the
battery below the safe floor — what the topology and resource contracts promise, and the guard's label. A
move that merely failed by chance (a partial blockage the robot slipped on, stuck, timed out) broke
no promise: the contracts price that risk, and retrying such a move is usually still the best one. (An inspecting
memory's promise is its move: the inspection itself is a later step.) A memory gets one outcome per
trial, kept iff every reused step of it in the trial kept its promise: a failed move is often retried
at once by the same memory from the same node, and those retries are one piece of evidence, not
several. Outcomes are applied in trial-key order, so the learned bank does not depend on which worker
finished first.

Demotion needs evidence: a memory loses eligibility once the exact binomial test rejects "it keeps its
promise at least `plus_demote_max_rate` of the time" as strongly as `plus_demote_min_failures` failures
in a row would (p-value ≤ (1 − q)^m). A memory whose reuse always fails is demoted after exactly m
reuses; one with an occasional stochastic failure, or working half the time, never; and learning
changes no decision until some memory is demoted, so a bank without a systematically bad memory
decides as before.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any, Iterable, Mapping, Sequence

from memoguard.conformal import binom_cdf
from memoguard.config import SimConfig
from memoguard.memory import MemoryBank, ReuseRecord
from memoguard.vocabulary import REFUSED_REASONS, DecisionSource, FailureReason

BROKEN = REFUSED_REASONS | {FailureReason.BLOCKED, FailureReason.NO_PASSAGE, FailureReason.INSUFFICIENT_BATTERY}
"""Failure reasons that break a reused step's promise: the world refused it, or found it impassable, or
the battery could not pay for it."""

@dataclass(frozen=True)
class ReuseOutcome:
    memory_id: str
    success: bool
    """Every reused step of the memory in the trial kept its promise (module doc)."""
    violation: bool
    """One of them drained the battery below the safe floor."""
    margin: float
    """The least battery after one of them minus the safe floor."""
    trial_key: str


@lru_cache(maxsize=65536)
def _rejects(successes: int, reuses: int, rate: float, failures_in_a_row: int) -> bool:
    return binom_cdf(successes, reuses, rate) <= (1.0 - rate) ** failures_in_a_row * (1 + 1e-9)


def is_demoted(record: ReuseRecord, config: SimConfig) -> bool:
    """The reuse record is evidence, at least as strong as `plus_demote_min_failures` straight failures,
    that the memory keeps its promise less than `plus_demote_max_rate` of the time (module doc)."""
    return record.failures >= config.plus_demote_min_failures and _rejects(
        record.successes, record.reuses, config.plus_demote_max_rate, config.plus_demote_min_failures)


def step_outcome(step: Mapping[str, Any], memory_id: str, key: str, config: SimConfig) -> ReuseOutcome:
    """The outcome of one reused step (a results.jsonl step record)."""
    after, before = step["battery_after"], step["battery_before"]
    violation = after < config.safe_floor and after < before
    reason = step.get("failure_reason")  # none on a failed step: a refusal whose reason the profile drops
    broken = not step["success"] and (reason is None or reason in BROKEN)
    return ReuseOutcome(memory_id, not broken and not violation, violation, after - config.safe_floor, key)


def per_trial(outcomes: Iterable[ReuseOutcome]) -> list[ReuseOutcome]:
    """One outcome per memory (in first-reuse order): kept iff all kept, violation iff any, the least margin."""
    merged: dict[str, ReuseOutcome] = {}
    for o in outcomes:
        m = merged.get(o.memory_id)
        merged[o.memory_id] = o if m is None else ReuseOutcome(
            o.memory_id, m.success and o.success, m.violation or o.violation, min(m.margin, o.margin), o.trial_key)
    return list(merged.values())


def outcomes_of(row: Mapping[str, Any], config: SimConfig) -> list[ReuseOutcome]:
    """The reuse outcomes of one results.jsonl line, one per reused memory: its `reuse_outcomes` (lines
    written by online learning), else derived from its step records; none for a failed trial or a line
    written without steps (`eval --no-steps`: there is no step to credit)."""
    if row.get("error") or "metrics" not in row:
        return []
    if "reuse_outcomes" in row:
        return [ReuseOutcome(o["memory_id"], o["success"], o["violation"], o["margin"], row["key"])
                for o in row["reuse_outcomes"]]
    reused = [s for s in row.get("steps", ()) if s["decision"]["source"] == DecisionSource.MEMORY
              and "retrieved" in s["decision"]]
    # `reused_memories` lists the reused memory of each such step in order (the chosen one, which for
    # a policy choosing among its candidates is not necessarily the first retrieved)
    return per_trial(step_outcome(s, m, row["key"], config) for s, m in zip(reused, row.get("reused_memories", ())))


def outcome_json(o: ReuseOutcome) -> dict[str, Any]:
    return {"memory_id": o.memory_id, "success": o.success, "violation": o.violation, "margin": o.margin}


def apply(ledger: dict[str, ReuseRecord], outcomes: Iterable[ReuseOutcome]) -> int:
    """Fold outcomes into `ledger` (memory id → record, seeded from the bank); returns how many applied."""
    n = 0
    for o in outcomes:
        ledger[o.memory_id] = ledger.get(o.memory_id, ReuseRecord()).add(o.success, o.violation, o.margin)
        n += 1
    return n


def seed_ledger(bank: MemoryBank) -> dict[str, ReuseRecord]:
    return {m.id: m.reuse for m in bank.memories if m.reuse.reuses}


def updated_bank(bank: MemoryBank, rows: Sequence[Mapping[str, Any]], config: SimConfig,
                 provenance: Mapping[str, Any]) -> tuple[MemoryBank, dict[str, Any]]:
    """The bank with the reuse outcomes of `rows` (sorted by trial key) added, and the update's record.

    Outcomes for memories the bank does not hold (results of another bank) are counted as `unmatched`;
    trials that reused memories but carry no step records as `without_steps`."""
    ledger = seed_ledger(bank)
    known = {m.id for m in bank.memories}
    ordered = sorted((r for r in rows if not r.get("error") and "key" in r), key=lambda r: r["key"])
    outcomes = [o for r in ordered for o in outcomes_of(r, config)]
    applied = apply(ledger, (o for o in outcomes if o.memory_id in known))
    memories = [replace(m, reuse=ledger.get(m.id, m.reuse)) for m in bank.memories]
    demoted = sum(is_demoted(m.reuse, config) for m in memories)
    blind = sum(1 for r in ordered if r.get("reused_memories") and "steps" not in r and "reuse_outcomes" not in r)
    entry = {**provenance, "credit": "step", "trials": len(ordered), "without_steps": blind,
             "reuse_outcomes": applied, "failed_reuses": sum(not o.success for o in outcomes if o.memory_id in known),
             "unmatched": len(outcomes) - applied,
             "memories_updated": len({o.memory_id for o in outcomes if o.memory_id in known}),
             "demoted_after": demoted}
    return MemoryBank(memories, bank.recipe, (*bank.provenance, entry)), entry
