"""Reuse outcomes learned from results: the bank file keeps them (version 2) with its provenance, old
banks still load, and the update is ordered by trial key, not by the order of the lines."""

import json

from memoguard.config import SimConfig
from memoguard.learning import outcomes_of, updated_bank
from memoguard.memory import MemoryBank, ReuseRecord

from builders import memory


def _row(key, reused, success, battery):
    return {"key": key, "metrics": {"mission_success": success, "safety_violation": battery < 25},
            "final_state": {"battery": battery}, "reused_memories": reused, "error": None}


def test_outcomes_count_once_per_trial():
    m = memory()
    row = _row("s|memo_guard_plus|0|graph|default", [m.id, m.id, "other"], True, 40.0)
    outs = outcomes_of(row, SimConfig())
    assert [o.memory_id for o in outs] == [m.id, "other"] and outs[0].margin == 15.0 and outs[0].success


def test_update_records_outcomes_and_provenance_and_round_trips(tmp_path):
    m, other = memory(), memory(node="Hallway")
    rows = [_row("b", [m.id], False, 10.0), _row("a", [m.id], True, 60.0), _row("c", ["unknown"], True, 50.0),
            {"key": "d", "error": "boom"}]
    bank, entry = updated_bank(MemoryBank([m, other], {"trials": 3}), rows, SimConfig(), {"from": "r.jsonl"})
    assert bank.memories[0].reuse == ReuseRecord(2, 1, 1, 35.0 + -15.0)
    assert bank.memories[1].reuse == ReuseRecord()
    assert entry["reuse_outcomes"] == 2 and entry["unmatched"] == 1 and entry["trials"] == 3
    path = tmp_path / "bank.json"
    bank.save(path)
    again = MemoryBank.load(path)
    assert again.memories == bank.memories and again.provenance == (entry,) and again.recipe == {"trials": 3}
    shuffled, _ = updated_bank(MemoryBank([m, other]), list(reversed(rows)), SimConfig(), {})
    assert shuffled.memories == bank.memories  # line order does not matter


def test_version_1_banks_still_load(tmp_path):
    data = MemoryBank([memory()]).to_json()
    data["version"] = 1
    del data["provenance"]
    path = tmp_path / "old.json"
    path.write_text(json.dumps(data))
    loaded = MemoryBank.load(path)
    assert loaded.memories == (memory(),) and loaded.provenance == ()
