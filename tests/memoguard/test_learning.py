"""Reuse outcomes learned from results: credit goes to the reused step (not the mission), the bank file
keeps them (version 2) with its provenance, old banks still load, the update is ordered by trial key,
and demotion needs evidence."""

import json

import pytest

from memoguard.config import SimConfig
from memoguard.learning import is_demoted, outcomes_of, updated_bank
from memoguard.memory import MemoryBank, ReuseRecord
from memoguard.vocabulary import REFUSED_REASONS

from builders import memory


def _step(source, success=True, before=60.0, after=55.0, action="follow_planner", inspected=False):
    decision = {"source": source, **({"retrieved": {"memory_id": "first retrieved"}} if source == "memory" else {})}
    return {"action": action, "success": success, "battery_before": before, "battery_after": after,
            "target_inspected": inspected, "decision": decision}


def _row(key, steps, reused, success=False, battery=10.0):
    return {"key": key, "metrics": {"mission_success": success, "safety_violation": battery < 25},
            "final_state": {"battery": battery}, "reused_memories": reused, "steps": steps, "error": None}


def test_credit_goes_to_the_reused_step_not_the_mission():
    """The mission failed below the floor, but the fallback's steps did that: the reused move kept its
    promise; the reused alternate-viewpoint move did not arrive; the last reuse drained the battery below
    the floor. The id is the chosen memory (`reused_memories`), not the first retrieved."""
    steps = [_step("memory", after=55.0), _step("fallback", success=False, before=55.0, after=20.0),
             _step("memory", success=False, before=30.0, after=28.0, action="inspect_alternate_viewpoint"),
             _step("memory", before=28.0, after=20.0)]
    outs = outcomes_of(_row("k", steps, ["a", "b", "c"]), SimConfig())
    assert [(o.memory_id, o.success, o.violation) for o in outs] == [("a", True, False), ("b", False, False),
                                                                     ("c", False, True)]
    assert outs[0].margin == 55.0 - SimConfig().safe_floor


def test_a_memory_counts_once_per_trial_failed_if_any_of_its_steps_failed():
    """A failed move retried at once by the same memory is one piece of evidence."""
    steps = [_step("memory", success=False), _step("memory", success=False), _step("memory", after=50.0),
             _step("memory", after=40.0)]
    outs = outcomes_of(_row("k", steps, ["a", "a", "a", "b"]), SimConfig())
    assert [(o.memory_id, o.success) for o in outs] == [("a", False), ("b", True)]
    assert outs[0].margin == 50.0 - SimConfig().safe_floor  # the least margin kept


def test_a_move_that_failed_by_chance_broke_no_promise():
    """A slip on a partial blockage is the risk the contracts price; a refusal, an impassable corridor or
    an unaffordable step is a broken promise (a failed step without a reason: a refusal the paper
    profile records without one)."""
    def kept(reason):
        step = _step("memory", success=False)
        if reason is not None:
            step["failure_reason"] = reason
        return outcomes_of(_row("k", [step], ["a"]), SimConfig())[0].success
    assert kept("movement_failed") and kept("stuck") and kept("timeout")
    assert not any(kept(r) for r in ("invalid_transition", "blocked", "no_passage", "insufficient_battery", None))
    assert not any(kept(r) for r in REFUSED_REASONS)


def test_a_recharge_below_the_floor_is_no_violation():
    outs = outcomes_of(_row("k", [_step("memory", before=10.0, after=14.0, action="wait_for_recovery")], ["w"]),
                       SimConfig())
    assert outs[0].success and not outs[0].violation


def test_lines_without_steps_teach_nothing_and_are_counted():
    row = _row("k", [], ["a"])
    del row["steps"]
    bank, entry = updated_bank(MemoryBank([memory()]), [row], SimConfig(), {})
    assert outcomes_of(row, SimConfig()) == [] and entry["without_steps"] == 1 and entry["reuse_outcomes"] == 0


def test_online_lines_carry_their_outcomes():
    row = _row("k", [], ["a"])
    row["reuse_outcomes"] = [{"memory_id": "a", "success": False, "violation": True, "margin": -3.0}]
    (o,) = outcomes_of(row, SimConfig())
    assert (o.memory_id, o.success, o.violation, o.margin, o.trial_key) == ("a", False, True, -3.0, "k")


def test_update_records_outcomes_and_provenance_and_round_trips(tmp_path):
    m, other = memory(), memory(node="Hallway")
    rows = [_row("b", [_step("memory", success=False, after=10.0)], [m.id]),
            _row("a", [_step("memory", after=60.0)], [m.id], success=True, battery=60.0),
            _row("c", [_step("memory")], ["unknown"]), {"key": "d", "error": "boom"}]
    floor = SimConfig().safe_floor
    bank, entry = updated_bank(MemoryBank([m, other], {"trials": 3}), rows, SimConfig(), {"from": "r.jsonl"})
    assert bank.memories[0].reuse == ReuseRecord(2, 1, 1, (60.0 - floor) + (10.0 - floor))
    assert bank.memories[1].reuse == ReuseRecord()
    assert entry["reuse_outcomes"] == 2 and entry["unmatched"] == 1 and entry["trials"] == 3
    assert entry["credit"] == "step" and entry["failed_reuses"] == 1
    path = tmp_path / "bank.json"
    bank.save(path)
    again = MemoryBank.load(path)
    assert again.memories == bank.memories and again.provenance == (entry,) and again.recipe == {"trials": 3}
    shuffled, _ = updated_bank(MemoryBank([m, other]), list(reversed(rows)), SimConfig(), {})
    assert shuffled.memories == bank.memories  # line order does not matter


def test_poisoned_memory_is_demoted_from_results_within_the_bound():
    """Its bank outcome says it always succeeded (50 of 50); every reused step fails: demoted after
    `plus_demote_min_failures` = 3 reuses, not before, whatever the missions did."""
    m = memory(successes=50, failures=0)
    rows = [_row(f"t{i}", [_step("memory", success=False)], [m.id], success=True, battery=50.0) for i in range(3)]
    two, _ = updated_bank(MemoryBank([m]), rows[:2], SimConfig(), {})
    three, entry = updated_bank(MemoryBank([m]), rows, SimConfig(), {})
    assert not is_demoted(two.memories[0].reuse, SimConfig()) and is_demoted(three.memories[0].reuse, SimConfig())
    assert entry["demoted_after"] == 1


@pytest.mark.parametrize("kept,reuses,demoted", [(0, 3, True), (2, 5, False), (1, 6, True), (3, 6, False),
                                                  (10, 20, False), (4, 20, True)])
def test_demotion_needs_evidence_as_strong_as_three_straight_failures(kept, reuses, demoted):
    assert is_demoted(ReuseRecord(reuses, kept, 0, 0.0), SimConfig()) is demoted


def test_an_occasional_failure_never_demotes():
    record = ReuseRecord()
    for i in range(300):
        record = record.add(i % 4 != 3, False, 5.0)  # one failure in four
        assert not is_demoted(record, SimConfig())


def test_version_1_banks_still_load(tmp_path):
    data = MemoryBank([memory()]).to_json()
    data["version"] = 1
    del data["provenance"]
    path = tmp_path / "old.json"
    path.write_text(json.dumps(data))
    loaded = MemoryBank.load(path)
    assert loaded.memories == (memory(),) and loaded.provenance == ()
