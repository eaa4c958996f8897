import json

import pytest

from memoguard.errors import MemoGuardError
from memoguard.memory import BANK_VERSION, MemoryBank, memory_to_json

from builders import memory


def test_bank_round_trips_through_its_file(tmp_path):
    bank = MemoryBank([memory(), memory(node="Corridor_B", edge_cost=None, obstacle="none")], {"policies": ["x"]})
    path = tmp_path / "bank.json"
    bank.save(path)
    loaded = MemoryBank.load(path)
    assert loaded.memories == bank.memories and loaded.recipe == {"policies": ["x"]}
    assert not list(tmp_path.glob(".*tmp"))  # the atomic write leaves no temporary behind


def test_reference_list_format_loads(tmp_path):
    record = memory_to_json(memory())
    record["map_role_profile"] = record.pop("path_risk_profile")  # the alias the reference accepts
    path = tmp_path / "memories.json"
    path.write_text(json.dumps([record]))
    assert MemoryBank.load(path).memories == (memory(),)


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(version=BANK_VERSION + 1), "version"),
    (lambda d: d.update(format="other"), "format"),
    (lambda d: d["memories"][0].update(action="fly"), r"memories\[0\]\.action"),
    (lambda d: d["memories"][0]["retrieval_features"].update(visibility="dim"), "visibility"),
    (lambda d: d["memories"][0]["outcome_statistics"].update(success_count=-1), "success_count"),
    (lambda d: d["memories"][0]["path_risk_profile"].update(outbound_risk=[1, 2]), "outbound_risk"),
])
def test_invalid_banks_are_rejected_naming_the_field(tmp_path, mutate, message):
    data = MemoryBank([memory()]).to_json()
    mutate(data)
    path = tmp_path / "bank.json"
    path.write_text(json.dumps(data))
    with pytest.raises(MemoGuardError, match=message):
        MemoryBank.load(path)


def test_malformed_json_is_a_clear_error(tmp_path):
    path = tmp_path / "bank.json"
    path.write_text("{not json")
    with pytest.raises(MemoGuardError, match="malformed JSON at line 1"):
        MemoryBank.load(path)
