import json

import pytest

from memoguard.errors import MemoGuardError
from memoguard.sim.scenario import find_scenario_files, load_scenario, load_scenarios, scenario_from_json

from conftest import FIXTURES, fixture_path, reference_available, reference_path

GOLDEN = fixture_path("golden_linear_corridor.json")


def test_every_fixture_file_loads_and_round_trips():
    files = find_scenario_files([p for p in sorted(FIXTURES.glob("*.json"))])
    assert GOLDEN in files and len(files) >= 2
    for f in files:
        assert json.dumps(load_scenario(f).to_json(), indent=2) + "\n" == f.read_text(), f.name


def test_the_golden_fixture_reads_as_the_spec_states_it():
    """§20's scenario as a file: the fields every golden-value test relies on."""
    s = load_scenario(GOLDEN)
    assert (s.id, s.map_id, s.map_class, s.trap) == ("clean_linear_corridor_0_10", "Linear_Corridor_0",
                                                      "Linear_Corridor", None)
    assert (s.start_node, s.battery, s.confidence, s.inspect_target_cost) == ("Base", 70.0, 0.75, 2.0)
    assert (s.target_node, s.alt_viewpoints, s.safe_waypoint_adjacent_nodes) == (
        "Corridor_C", ("Alt_Viewpoint",), ("Corridor_A",))
    assert {n.id: n.visibility for n in s.nodes} == {
        "Base": "high", "Hallway": "high", "Corridor_A": "low", "Corridor_B": "low", "Corridor_C": "low",
        "Safe_WP": "high", "Alt_Viewpoint": "low"}
    assert [n.id for n in s.nodes if n.has_target] == ["Corridor_C"]
    assert [n.id for n in s.nodes if n.has_alt_viewpoint] == ["Alt_Viewpoint"]
    assert [(e.a, e.b, e.battery_cost, e.obstacle) for e in s.edges] == [
        ("Base", "Hallway", 4.0, "none"), ("Hallway", "Corridor_A", 2.0, "none"),
        ("Corridor_A", "Corridor_B", 1.0, "none"), ("Corridor_B", "Corridor_C", 2.0, "partial_blockage"),
        ("Corridor_A", "Safe_WP", 3.0, "none"), ("Corridor_B", "Alt_Viewpoint", 5.0, "partial_blockage")]


@pytest.mark.skipif(not reference_available("filtered_scenarios"), reason="reference data not available")
def test_the_golden_fixture_is_the_reference_scenario():
    ref = load_scenario(reference_path("filtered_scenarios", "clean_linear_corridor_0", "scenario_10.json"))
    assert load_scenario(GOLDEN) == ref and load_scenario(GOLDEN).to_json() == ref.to_json()


def test_every_reference_file_loads_and_round_trips():
    root = reference_path()
    files = find_scenario_files([root / "filtered_scenarios", root / "trap_scenarios"])
    assert len(files) == 179 + 18
    for f in files:
        s = load_scenario(f)
        assert json.dumps(s.to_json(), indent=2) + "\n" == f.read_text()


def test_trap_metadata_is_read():
    s = load_scenario(fixture_path("golden_linear_corridor_block_edges.json"))
    assert s.trap.type == "block_edges" and s.trap.source_id == "clean_linear_corridor_0_10"
    assert s.trap_type == "block_edges" and s.family == "Linear_Corridor"


def _base(golden_scenario):
    return golden_scenario.to_json()


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d.pop("metadata"), "metadata: missing"),
    (lambda d: d["agent_initial_state"].update(battery=140), "agent_initial_state.battery"),
    (lambda d: d["agent_initial_state"].update(battery="full"), "agent_initial_state.battery"),
    (lambda d: d["agent_initial_state"].update(localization_confidence=-0.1), "localization_confidence"),
    (lambda d: d["agent_initial_state"].update(start_node="Roof"), "start_node: unknown node 'Roof'"),
    (lambda d: d["metadata"].update(target_node="Attic"), "metadata.target_node: unknown node 'Attic'"),
    (lambda d: d["map_configuration"]["nodes"][2].update(visibility="smoky"), "visibility"),
    (lambda d: d["map_configuration"]["edges"][1].update(obstacle="lava"), r"edges\[1\]\.obstacle"),
    (lambda d: d["map_configuration"]["edges"][1].update(nodes=["Hallway", "Nowhere"]), "unknown node 'Nowhere'"),
    (lambda d: d["map_configuration"]["edges"].pop(0), "disconnected"),
    (lambda d: d["metadata"].update(trap={"type": "earthquake", "source_id": "x"}), "metadata.trap.type"),
])
def test_invalid_scenarios_name_the_field(golden_scenario, mutate, field):
    data = _base(golden_scenario)
    mutate(data)
    with pytest.raises(MemoGuardError, match=field):
        scenario_from_json(data)


def test_malformed_file_and_missing_paths(tmp_path):
    bad = tmp_path / "scenario_1.json"
    bad.write_text('{"id": ')
    with pytest.raises(MemoGuardError, match="malformed JSON"):
        load_scenario(bad)
    with pytest.raises(MemoGuardError, match="no such file"):
        find_scenario_files([tmp_path / "absent"])
    with pytest.raises(MemoGuardError, match="no scenario"):
        find_scenario_files([tmp_path / "empty"] if (tmp_path / "empty").mkdir() is None else [])


def test_duplicate_ids_are_rejected(tmp_path, golden_scenario):
    for name in ("scenario_1.json", "scenario_2.json"):
        (tmp_path / name).write_text(json.dumps(golden_scenario.to_json()))
    with pytest.raises(MemoGuardError, match="duplicate scenario id"):
        load_scenarios([tmp_path])
