"""Outcome statistics learned from execution: what happened when a memory was reused.

After a trial, every bank memory it reused gets one reuse outcome — whether the mission succeeded,
whether it ended below the safe floor (a violation), and the battery margin it kept — counted once
per trial however often the memory was reused in it (like the bank's own mission-level counts).
Updates are applied in trial-key order, so the learned bank does not depend on which worker
finished first. A memory whose reuses keep failing is demoted: MemoGuard+ no longer considers it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Iterable, Mapping

from memoguard.config import SimConfig
from memoguard.memory import MemoryBank, ReuseRecord


@dataclass(frozen=True)
class ReuseOutcome:
    memory_id: str
    success: bool
    violation: bool
    margin: float
    trial_key: str


def is_demoted(record: ReuseRecord, config: SimConfig) -> bool:
    """A memory loses eligibility once it has failed `plus_demote_min_failures` reuses and fewer than
    `plus_demote_max_rate` of its reuses succeeded."""
    return (record.failures >= config.plus_demote_min_failures
            and record.successes < config.plus_demote_max_rate * record.reuses)


def outcomes_of(row: Mapping[str, Any], config: SimConfig) -> list[ReuseOutcome]:
    """The reuse outcomes of one results.jsonl line (failed-trial lines have none)."""
    if row.get("error") or "metrics" not in row:
        return []
    m, battery = row["metrics"], row["final_state"]["battery"]
    ids = dict.fromkeys(row.get("reused_memories", ()))  # once per trial, in first-reuse order
    return [ReuseOutcome(i, bool(m["mission_success"]), bool(m["safety_violation"]), battery - config.safe_floor,
                         row["key"]) for i in ids]


def apply(ledger: dict[str, ReuseRecord], outcomes: Iterable[ReuseOutcome]) -> int:
    """Fold outcomes into `ledger` (memory id → record, seeded from the bank); returns how many applied."""
    n = 0
    for o in outcomes:
        ledger[o.memory_id] = ledger.get(o.memory_id, ReuseRecord()).add(o.success, o.violation, o.margin)
        n += 1
    return n


def seed_ledger(bank: MemoryBank) -> dict[str, ReuseRecord]:
    return {m.id: m.reuse for m in bank.memories if m.reuse.reuses}


def updated_bank(bank: MemoryBank, rows: Iterable[Mapping[str, Any]], config: SimConfig,
                 provenance: Mapping[str, Any]) -> tuple[MemoryBank, dict[str, Any]]:
    """The bank with the reuse outcomes of `rows` (sorted by trial key) added, and the update's record.

    Outcomes for memories the bank does not hold (results of another bank) are counted as `unmatched`."""
    ledger = seed_ledger(bank)
    known = {m.id for m in bank.memories}
    ordered = sorted((r for r in rows if not r.get("error") and "key" in r), key=lambda r: r["key"])
    outcomes = [o for r in ordered for o in outcomes_of(r, config)]
    applied = apply(ledger, (o for o in outcomes if o.memory_id in known))
    memories = [replace(m, reuse=ledger.get(m.id, m.reuse)) for m in bank.memories]
    demoted = sum(is_demoted(m.reuse, config) for m in memories)
    entry = {**provenance, "trials": len(ordered), "reuse_outcomes": applied,
             "unmatched": len(outcomes) - applied, "memories_updated": len({o.memory_id for o in outcomes
                                                                             if o.memory_id in known}),
             "demoted_after": demoted}
    return MemoryBank(memories, bank.recipe, (*bank.provenance, entry)), entry
