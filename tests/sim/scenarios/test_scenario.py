import json

import pytest

from memoguard.errors import MemoGuardError
from memoguard.config import SimConfig
from memoguard.sim.scenarios.scenario import (ScenarioLayout, find_scenario_files, load_scenario, load_scenarios,
                                   save_scenario, scenario_from_json)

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


# --- the optional layout block -------------------------------------------------------------------
GOLDEN_POSITIONS = {"Base": [0.0, 0.0], "Hallway": [6.0, 0.0], "Corridor_A": [12.0, 0.0], "Corridor_B": [18.0, 0.0],
                    "Corridor_C": [24.0, 0.0], "Safe_WP": [12.0, 6.0], "Alt_Viewpoint": [18.0, -6.0]}


def _with_layout(golden_scenario, layout):
    data = golden_scenario.to_json()
    data["layout"] = layout
    return data


def _full_layout():
    return {"positions": dict(GOLDEN_POSITIONS),
            "widths": [{"nodes": ["Base", "Hallway"], "width_m": 1.6},
                       {"nodes": ["Corridor_B", "Corridor_C"], "width_m": 0.9}]}


def test_a_reference_file_without_layout_round_trips_byte_identically_and_has_none():
    s = load_scenario(GOLDEN)
    assert s.layout is None and "layout" not in s.to_json()
    assert json.dumps(s.to_json(), indent=2) + "\n" == GOLDEN.read_text()


def test_a_layout_block_round_trips_and_is_written_last(golden_scenario, tmp_path):
    data = _with_layout(golden_scenario, _full_layout())
    s = scenario_from_json(data)
    assert dict(s.layout.positions) == {n: tuple(xy) for n, xy in GOLDEN_POSITIONS.items()}
    assert dict(s.layout.widths) == {frozenset(("Base", "Hallway")): 1.6, frozenset(("Corridor_B", "Corridor_C")): 0.9}
    out = s.to_json()
    assert list(out)[-1] == "layout" and out["layout"] == _full_layout()
    assert scenario_from_json(out) == s and s != golden_scenario
    path = tmp_path / "scenario_1.json"
    save_scenario(s, path)
    again = load_scenario(path)
    assert again == s and json.dumps(again.to_json(), indent=2) + "\n" == path.read_text()


def test_layout_output_follows_the_scenario_order_and_accepts_either_edge_direction(golden_scenario):
    shuffled = dict(reversed(list(GOLDEN_POSITIONS.items())))
    s = scenario_from_json(_with_layout(golden_scenario, {
        "positions": shuffled, "widths": [{"nodes": ["Corridor_C", "Corridor_B"], "width_m": 2},
                                          {"nodes": ["Hallway", "Base"], "width_m": 1.5}]}))
    block = s.to_json()["layout"]
    assert list(block["positions"]) == [n.id for n in golden_scenario.nodes]
    assert all(isinstance(v, float) for xy in block["positions"].values() for v in xy)
    assert block["widths"] == [{"nodes": ["Base", "Hallway"], "width_m": 1.5},
                               {"nodes": ["Corridor_B", "Corridor_C"], "width_m": 2.0}]


def test_partial_widths_and_either_sub_key_alone_are_accepted(golden_scenario):
    only_widths = scenario_from_json(_with_layout(golden_scenario, {"widths": [
        {"nodes": ["Corridor_A", "Safe_WP"], "width_m": 1.2}]}))
    assert dict(only_widths.layout.positions) == {} and len(only_widths.layout.widths) == 1
    assert only_widths.to_json()["layout"] == {"widths": [{"nodes": ["Corridor_A", "Safe_WP"], "width_m": 1.2}]}
    only_positions = scenario_from_json(_with_layout(golden_scenario, {"positions": GOLDEN_POSITIONS}))
    assert dict(only_positions.layout.widths) == {} and list(only_positions.to_json()["layout"]) == ["positions"]
    empty = scenario_from_json(_with_layout(golden_scenario, {}))
    assert empty.layout is not None and scenario_from_json(empty.to_json()) == empty


@pytest.mark.parametrize("layout, message", [
    ([1, 2], r"layout: expected an object"),
    ({"positions": {}, "colour": "red"}, r"layout: unknown key\(s\) 'colour'"),
    ({"positions": [[0, 0]]}, r"layout\.positions: expected an object"),
    ({"positions": {k: v for k, v in GOLDEN_POSITIONS.items() if k not in ("Safe_WP", "Corridor_C")}},
     r"layout\.positions: missing node\(s\) Corridor_C, Safe_WP"),
    ({"positions": {**GOLDEN_POSITIONS, "Attic": [1.0, 1.0]}}, r"layout\.positions: unknown node 'Attic'"),
    ({"positions": {**GOLDEN_POSITIONS, "Base": [0.0, float("nan")]}}, r"layout\.positions\.Base\[1\]: expected a number"),
    ({"positions": {**GOLDEN_POSITIONS, "Base": [float("inf"), 0.0]}}, r"layout\.positions\.Base\[0\]: expected a number"),
    ({"positions": {**GOLDEN_POSITIONS, "Hallway": [True, 0.0]}}, r"layout\.positions\.Hallway\[0\]: expected a number"),
    ({"positions": {**GOLDEN_POSITIONS, "Hallway": [1.0, 2.0, 3.0]}}, r"layout\.positions\.Hallway: expected \[x, y\]"),
    ({"positions": {**GOLDEN_POSITIONS, "Hallway": [1.0]}}, r"layout\.positions\.Hallway: expected \[x, y\]"),
    ({"positions": {**GOLDEN_POSITIONS, "Hallway": "1,2"}}, r"layout\.positions\.Hallway: expected \[x, y\]"),
    ({"widths": {"Base": 1.0}}, r"layout\.widths: expected a list"),
    ({"widths": [{"nodes": ["Base", "Corridor_C"], "width_m": 1.0}]},
     r"layout\.widths\[0\]\.nodes: 'Base' and 'Corridor_C' are not joined by an edge"),
    ({"widths": [{"nodes": ["Base", "Roof"], "width_m": 1.0}]}, r"layout\.widths\[0\]\.nodes\[1\]: unknown node 'Roof'"),
    ({"widths": [{"nodes": ["Base"], "width_m": 1.0}]}, r"layout\.widths\[0\]\.nodes: expected two node ids"),
    ({"widths": [{"nodes": ["Base", "Hallway"]}]}, r"layout\.widths\[0\]\.width_m: missing"),
    ({"widths": [{"nodes": ["Base", "Hallway"], "width_m": 0}]}, r"layout\.widths\[0\]\.width_m: expected a width > 0"),
    ({"widths": [{"nodes": ["Base", "Hallway"], "width_m": -1.5}]}, r"layout\.widths\[0\]\.width_m: expected a width > 0"),
    ({"widths": [{"nodes": ["Base", "Hallway"], "width_m": float("inf")}]}, r"layout\.widths\[0\]\.width_m: expected a number"),
    ({"widths": [{"nodes": ["Base", "Hallway"], "width_m": True}]}, r"layout\.widths\[0\]\.width_m: expected a number"),
    ({"widths": [{"nodes": ["Base", "Hallway"], "width_m": 1.0, "height_m": 2}]},
     r"layout\.widths\[0\]: unknown key\(s\) 'height_m'"),
    ({"widths": [{"nodes": ["Base", "Hallway"], "width_m": 1.0}, {"nodes": ["Hallway", "Base"], "width_m": 2.0}]},
     r"layout\.widths\[1\]\.nodes: a second width for the edge Hallway-Base \(first given at layout\.widths\[0\]\)"),
])
def test_invalid_layouts_name_the_field(golden_scenario, layout, message):
    with pytest.raises(MemoGuardError, match=message) as err:
        scenario_from_json(_with_layout(golden_scenario, layout), source="scenario_9.json")
    assert "\n" not in str(err.value) and str(err.value).startswith("scenario_9.json: layout")


def test_missing_positions_are_listed_briefly_on_a_large_map(golden_scenario):
    data = golden_scenario.to_json()
    extra = [f"Room_{i}" for i in range(40)]
    data["map_configuration"]["nodes"] += [{"id": n, "visibility": "high", "has_alt_viewpoint": False,
                                            "has_target": False} for n in extra]
    data["map_configuration"]["edges"] += [{"nodes": ["Base", n], "battery_cost": 1.0, "obstacle": "none"}
                                           for n in extra]
    data["layout"] = {"positions": GOLDEN_POSITIONS}
    with pytest.raises(MemoGuardError, match=r"missing node\(s\) Room_0, Room_1, .* … and 32 more") as err:
        scenario_from_json(data)
    assert len(str(err.value)) < 300


def test_the_graph_world_ignores_the_layout(golden_scenario):
    s = scenario_from_json(_with_layout(golden_scenario, _full_layout()))
    config = SimConfig()
    plain, placed = golden_scenario.graph(config), s.graph(config)
    assert plain.nodes == placed.nodes and plain.edges == placed.edges
    assert (s.nodes, s.edges, s.mission, s.initial_state()) == (golden_scenario.nodes, golden_scenario.edges,
                                                                 golden_scenario.mission,
                                                                 golden_scenario.initial_state())


def test_the_layout_is_immutable_hashable_and_carried_through_changes(golden_scenario):
    s = scenario_from_json(_with_layout(golden_scenario, _full_layout()))
    with pytest.raises(TypeError):
        s.layout.positions["Base"] = (1.0, 1.0)
    with pytest.raises(TypeError):
        s.layout.widths[frozenset(("Base", "Hallway"))] = 3.0
    same = ScenarioLayout(positions={n: tuple(xy) for n, xy in reversed(list(GOLDEN_POSITIONS.items()))},
                          widths={frozenset(("Corridor_C", "Corridor_B")): 0.9, frozenset(("Hallway", "Base")): 1.6})
    assert same == s.layout and same.key() == s.layout.key() and hash(same) == hash(s.layout)
    assert {s.layout.key(): "cached"}[same.key()] == "cached" and isinstance(hash(s), int)
    changed = s.with_changes(battery=50.0)
    assert changed.layout is s.layout and changed.to_json()["layout"] == _full_layout()
    assert golden_scenario.with_changes(layout=same).to_json()["layout"] == _full_layout()


def test_trap_variants_keep_the_layout_and_still_load(golden_scenario):
    import random

    from memoguard.sim.scenarios.traps import trap_variants
    s = scenario_from_json(_with_layout(golden_scenario, _full_layout()))
    for variant in trap_variants(s, 0):
        assert variant.layout == s.layout and variant.trap is not None
        assert scenario_from_json(variant.to_json()) == variant
