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
    (lambda d: d["memories"][0].update(to_node=5), r"memories\[0\]\.to_node: expected a node name or null"),
    (lambda d: d["memories"][0]["scenario_metadata"].update(alt_viewpoints="Alt"), "alt_viewpoints: expected a list"),
    (lambda d: d["memories"][0]["outcome_statistics"].update(success_count=10 ** 30), "below 2\\*\\*63"),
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


def _mixed_bank() -> MemoryBank:
    from dataclasses import replace
    from memoguard.memory import ReuseRecord
    a = memory()
    return MemoryBank([a, memory(node="Corridor_B", edge_cost=None, obstacle="none", to_node=None),
                       replace(memory(scenario="other", target="Corridor_G"), reuse=ReuseRecord(3, 2, 1, 4.5)),
                       replace(a, intent=replace(a.intent, alt_viewpoints=()))],
                      {"policies": ["x"]}, [{"update": "results", "from": ["r.jsonl"]}])


def test_columnar_bank_round_trips_and_is_told_apart_by_content(tmp_path):
    bank = _mixed_bank()
    bank.save(tmp_path / "bank.npz")
    assert (tmp_path / "bank.npz").read_bytes()[:2] == b"PK"
    loaded = MemoryBank.load(tmp_path / "bank.npz")
    assert loaded.memories == bank.memories and loaded.recipe == bank.recipe
    assert loaded.provenance == bank.provenance
    (tmp_path / "misnamed.json").write_bytes((tmp_path / "bank.npz").read_bytes())  # content decides, not the name
    assert MemoryBank.load(tmp_path / "misnamed.json").memories == bank.memories
    loaded.save(tmp_path / "export.json")  # and back to readable JSON, byte for byte what a JSON save writes
    bank.save(tmp_path / "direct.json")
    assert (tmp_path / "export.json").read_text() == (tmp_path / "direct.json").read_text()
    assert not list(tmp_path.glob(".*tmp"))


def test_an_empty_bank_round_trips_through_the_columnar_file(tmp_path):
    MemoryBank([]).save(tmp_path / "empty.npz")
    assert MemoryBank.load(tmp_path / "empty.npz").memories == ()


def _columnar_with(tmp_path, change):
    import io
    import numpy as np
    bank = _mixed_bank()
    bank.save(tmp_path / "good.npz")
    arrays = dict(np.load(tmp_path / "good.npz"))
    header = json.loads(arrays["header"].tobytes())
    change(arrays, header)
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    path = tmp_path / "bad.npz"
    path.write_bytes(buf.getvalue())
    return path


def _set(name, row, value):
    def change(arrays, header):
        a = arrays[name].copy()
        a[row] = value
        arrays[name] = a
    return change


def _code_of(text):
    def change(arrays, header):
        a = arrays["action"].copy()
        a[1] = header["strings"].index(text)
        arrays["action"] = a
    return change


@pytest.mark.parametrize("change, message", [
    (lambda a, h: h.update(version=BANK_VERSION + 1), r"bad\.npz: version: unsupported"),
    (lambda a, h: h.update(format="other"), r"bad\.npz: format"),
    (lambda a, h: h.update(strings=[1, 2]), r"header\.strings: expected a list of strings"),
    (lambda a, h: a.pop("outcome"), r"memories\.outcome_statistics: member 'outcome' missing"),
    (lambda a, h: a.update(outcome=a["outcome"][:2]), r"member 'outcome' has 2 rows, expected 4"),
    (lambda a, h: a.update(outcome=a["outcome"].astype(float)), r"member 'outcome' has dtype float64"),
    (_set("outcome", (2, 0), -1), r"memories\[2\]\.outcome_statistics: expected non-negative integers"),
    (_code_of("Corridor_A"), r"memories\[1\]\.action: not one of follow_planner"),
    (_set("action", 3, 999), r"memories\[3\]\.action: string code outside the table"),
    (_set("key_visibility", 1, 0), r"memories\[1\]\.retrieval_features\.visibility: not one of"),
    (_set("key_edge_cost", 0, -2.0), r"memories\[0\]\.retrieval_features\.edge_cost: expected a non-negative"),
    (_set("contract_outbound_risk", (0, 1), -3), r"memories\[0\]\.path_risk_profile\.outbound_risk"),
    (_set("intent", 2, 7), r"memories\[2\]\.scenario_id: row outside the intent table"),
    (_set("reuse", (2, 1), 9), r"memories\[2\]\.reuse_statistics: more successes or violations than reuses"),
    (_set("intent_alt_start", 1, 5), r"alt_viewpoints: members 'intent_alt_start' and 'intent_alt' disagree"),
])
def test_invalid_columnar_banks_are_rejected_naming_the_field(tmp_path, change, message):
    path = _columnar_with(tmp_path, change)
    with pytest.raises(MemoGuardError, match=message):
        MemoryBank.load(path)


def test_a_damaged_columnar_file_is_one_clear_error(tmp_path):
    good = tmp_path / "good.npz"
    _mixed_bank().save(good)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[:200])
    with pytest.raises(MemoGuardError, match=r"cut\.npz: not a readable columnar memory bank"):
        MemoryBank.load(cut)
