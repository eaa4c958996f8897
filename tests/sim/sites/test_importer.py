"""Importing a site: the family file (roles, costs, battery, traps, partial blockages, [site]) as the design
gives it, loadable by the family reader, the same bytes for the same inputs, and on any bad input one line
and nothing written."""

from __future__ import annotations

import json
import random
import tomllib
from dataclasses import replace
from pathlib import Path

import networkx as nx
import pytest

from memoguard.errors import MemoGuardError
from memoguard.sim.geometry.site_config import SiteConfig
from memoguard.sim.physics import shipped_calibration
from memoguard.sim.physics.settings import CALIBRATION_SEED, CALIBRATION_TRIALS, PhysicsConfig
from memoguard.sim.scenarios.families import load_family
from memoguard.sim.scenarios.map_server import read_map
from memoguard.sim.sites.importer import Roles, SiteFamilyConfig, import_site
from site_files import DEPOT, EDGES, NODES, graph_doc, site_pixels, use_shipped_fit, write_graph, write_map



@pytest.fixture(autouse=True)
def shipped_fit(monkeypatch):
    use_shipped_fit(monkeypatch)


@pytest.fixture
def site(tmp_path):
    """(map YAML, graph GeoJSON) of the fixture site."""
    return write_map(tmp_path / "maps"), write_graph(tmp_path / "graphs" / "route.geojson")


def imported(tmp_path, site, **kw):
    out = tmp_path / "families" / "site.toml"
    result = import_site(site[0], site[1], out, **kw)
    return result, tomllib.loads(out.read_text(encoding="utf-8"))


def refused(tmp_path, map_yaml, graph, **kw) -> str:
    out = tmp_path / "families" / "site.toml"
    with pytest.raises(MemoGuardError) as err:
        import_site(map_yaml, graph, out, **kw)
    assert not out.parent.exists() or list(out.parent.iterdir()) == []  # no file, no temporary left behind
    message = str(err.value)
    assert "\n" not in message
    return message


def test_the_family_file_holds_the_site(tmp_path, site):
    result, doc = imported(tmp_path, site)
    assert (doc["id"], doc["class"], doc["scenario_type"]) == ("Site_0", "Site", "clean_site_0")
    names = [n["id"] for n in doc["nodes"]]
    assert names == ["Base", "N1", "N2", "Safe_WP", "N4", "N5", "N6"]  # node 0 the base, node 3 the charger
    assert {n["id"]: n["class"] for n in doc["nodes"]}["Safe_WP"] == "Safe_Waypoint"
    rename = dict(zip(sorted(NODES), names))
    assert doc["edges"] == [{"nodes": [rename[a], rename[b]]} for a, b in sorted((min(e), max(e)) for e in EDGES)]
    site_table = doc["site"]
    assert site_table["map"] == "../maps/site.yaml"
    assert site_table["map_sha256"] == read_map(site[0]).grid.sha256
    assert site_table["positions"] == {rename[n]: list(p) for n, p in NODES.items()}
    widths = {tuple(w["nodes"]): w["width_m"] for w in site_table["widths"]}
    assert widths[("Base", "N5")] == 0.95 and widths[("Base", "N2")] == 1.95
    s = doc["sampling_config"]
    assert s["obstacle_config"]["partial_blockage_edges"] == [list(k) for k, w in widths.items()
                                                               if w >= 1.2 and lane_length(site_table, k) >= 3.2]
    costs = s["edge_battery_cost_config"]["base_costs"]
    assert [c["nodes"] for c in costs] == [e["nodes"] for e in doc["edges"]]
    assert all(0 < c["cost"] < 2 and c["cost"] == round(c["cost"], 2) for c in costs)
    assert s["visibility_config"]["fixed"] == {"Base": "high", "Safe_WP": "high"}
    assert result.nodes == 7 and result.corridors == 7 and result.warnings == ()
    family = load_family(result.out)
    assert family.site is not None and family.site.map_path == site[0].resolve()
    assert family.base_costs[frozenset(("Base", "N2"))] == costs[0]["cost"]


def test_the_default_roles_follow_the_route_costs(tmp_path, site):
    result, doc = imported(tmp_path, site)
    s = doc["sampling_config"]
    assert result.choices[0].startswith("Base = node 0 (N0): the lowest node id")
    assert result.choices[1].startswith("Safe_WP = node 3 (N3): the least mean route cost")
    assert s["target_node_candidates"] == ["N6", "N4", "N1"]  # the dead end in D, then the two equally far
    assert s["alt_viewpoint_candidates"] == ["N2", "N5"]  # neighbours of targets, never Base/Safe_WP/targets
    traps = {frozenset(p) for p in doc["trap_config"]["block_edges"]["candidate_edges"]}
    assert frozenset(("Safe_WP", "N6")) not in traps  # the spur to N6 is a bridge: blocking it leaves no detour
    graph = nx.Graph([e["nodes"] for e in doc["edges"]])
    bridges = {frozenset(b) for b in nx.bridges(graph)}
    assert traps and not traps & bridges
    assert doc["trap_config"]["block_edges"]["count"] == 1
    assert all(line.count("\n") == 0 for line in result.choices)


def test_battery_choices_make_the_longest_mission_feasible_but_tight(tmp_path, site):
    result, doc = imported(tmp_path, site)
    battery = doc["sampling_config"]["battery_choices"]
    assert battery == sorted(set(battery)) and all(b % 5 == 0 and b <= 100 for b in battery)
    line = next(c for c in result.choices if c.startswith("battery_choices"))
    mission = float(line.split("(N6: ")[1].split(" units")[0])
    assert battery[0] == 5 * -(-(25 + 1.1 * mission) // 5) and battery[-1] == 5 * -(-(25 + 1.45 * mission) // 5)


def test_the_importer_prices_with_the_physical_worlds_energy_model(tmp_path, site, monkeypatch):
    calls, model = [], shipped_calibration.energy_model(CALIBRATION_TRIALS, CALIBRATION_SEED)
    monkeypatch.setattr(shipped_calibration, "energy_model", lambda *a: calls.append(a) or model)
    imported(tmp_path, site)
    assert calls == [(CALIBRATION_TRIALS, CALIBRATION_SEED, PhysicsConfig())]


def test_base_costs_are_what_the_site_layout_predicts(tmp_path, site):
    site_layout = pytest.importorskip("memoguard.sim.geometry.site_layout").site_layout
    _, doc = imported(tmp_path, site)
    family = load_family(tmp_path / "families" / "site.toml")
    geometry = family.site
    layout = site_layout("Site", geometry.grid, geometry.positions, geometry.widths)
    model = shipped_calibration.energy_model(CALIBRATION_TRIALS, CALIBRATION_SEED)
    for key, cost in family.base_costs.items():
        a, b = sorted(key)
        assert round(model.edge_units(layout, layout.corridor(a, b), 0.0, PhysicsConfig()), 2) == cost


def test_the_same_inputs_give_the_same_bytes_whatever_the_feature_order(tmp_path, site):
    first = imported(tmp_path, site)[0].text
    assert imported(tmp_path, site)[0].text == first
    doc = graph_doc()
    random.Random(3).shuffle(doc["features"])
    write_graph(site[1], doc)
    assert imported(tmp_path, site)[0].text == first
    assert (tmp_path / "families" / "site.toml").read_text(encoding="utf-8") == first


# --- roles given ---------------------------------------------------------------------------------
def test_roles_from_flags_by_id_or_name(tmp_path, site):
    roles = Roles(base="1", charger="2", targets=("6", "N4"), alternates=("0",))
    result, doc = imported(tmp_path, site, roles=roles, name="Lab_2")
    names = [n["id"] for n in doc["nodes"]]
    assert names == ["N0", "Base", "Safe_WP", "N3", "N4", "N5", "N6"]
    assert doc["sampling_config"]["target_node_candidates"] == ["N6", "N4"]
    assert doc["sampling_config"]["alt_viewpoint_candidates"] == ["N0"]
    assert doc["class"] == "Lab_2" and doc["scenario_type"] == "clean_lab_2_0"
    assert result.choices[0] == "Base = node 1 (N1): --base"
    assert result.text.splitlines()[0].endswith("--base 1 --charger 2 --targets 6,N4 --alternates 0 --name Lab_2")


def test_roles_from_the_graphs_metadata_and_names(tmp_path, site):
    props = {4: {"metadata": {"memoguard_role": "base", "name": "dock"}}, 1: {"name": "Safe_WP"},
             6: {"metadata": {"memoguard_role": "target"}}, 5: {"metadata": {"memoguard_role": "alternate"}}}
    write_graph(site[1], graph_doc(node_props=props))
    result, doc = imported(tmp_path, site)
    assert [n["id"] for n in doc["nodes"]] == ["N0", "Safe_WP", "N2", "N3", "Base", "N5", "N6"]
    assert doc["sampling_config"]["target_node_candidates"] == ["N6"]
    assert doc["sampling_config"]["alt_viewpoint_candidates"] == ["N5"]
    assert "Base = node 4 (dock): metadata.memoguard_role base" in result.choices
    assert "Safe_WP = node 1 (Safe_WP): named Safe_WP in the graph" in result.choices


def test_names_of_any_printable_text_round_trip(tmp_path, site):
    odd = {2: 'dock "A"', 4: "Säge\\halle", 5: "a b = c", 6: "N#6 [x]"}
    write_graph(site[1], graph_doc(node_props={n: {"name": t} for n, t in odd.items()}))
    _, doc = imported(tmp_path, site)
    names = [n["id"] for n in doc["nodes"]]
    assert set(odd.values()) <= set(names) and set(doc["site"]["positions"]) == set(names)


def test_alternates_are_never_reached_only_through_a_target(tmp_path, site):
    _, doc = imported(tmp_path, site, roles=Roles(charger="5", targets=("1", "3")))
    assert doc["sampling_config"]["alt_viewpoint_candidates"] == ["N4"]  # not N6, behind target N3


# --- quirks: warned, not refused -----------------------------------------------------------------
def test_quirks_of_the_graph_are_warned_and_written_as_comments(tmp_path, site):
    write_graph(site[1], graph_doc(both_ways=False))
    result, _ = imported(tmp_path, site)
    [warning] = result.warnings
    assert "one-way" in warning and f"# warning: {warning}" in result.text


def lane_length(site_table, nodes) -> float:
    import math
    return math.dist(*(site_table["positions"][n] for n in nodes))


def test_a_target_too_far_for_a_battery_is_dropped_with_a_warning(tmp_path, site):
    family = SiteFamilyConfig(full_battery=40.0)
    result, doc = imported(tmp_path, site, roles=Roles(targets=("6", "5")), family=family)
    assert doc["sampling_config"]["target_node_candidates"] == ["N5"]
    assert any(w.startswith("target N6 dropped: its mission takes") for w in result.warnings)
    result, doc = imported(tmp_path, site, family=family)  # defaults: the farthest that fit
    assert "N6" not in doc["sampling_config"]["target_node_candidates"]
    assert any("N6 passed over as targets" in w for w in result.warnings)


def test_no_trap_on_the_routes_to_the_targets_falls_back_to_corridors_with_a_detour(tmp_path, site):
    result, doc = imported(tmp_path, site, roles=Roles(base="6", charger="4", targets=("3",), alternates=("1",)))
    assert any("bridge" in w for w in result.warnings)
    assert ["Base", "N3"] not in doc["trap_config"]["block_edges"]["candidate_edges"]


def test_no_lane_wide_enough_for_debris_leaves_the_partial_list_empty(tmp_path, site):
    from memoguard.sim.geometry.site_config import SiteConfig
    result, doc = imported(tmp_path, site, cfg=SiteConfig(partial_min_width_m=2.5))
    assert doc["sampling_config"]["obstacle_config"]["partial_blockage_edges"] == []
    assert any("no lane is 2.5 m wide and 3.2 m long" in w for w in result.warnings)
    assert load_family(result.out).partial_blockage_edges == frozenset()


# --- refused: one line, nothing written -----------------------------------------------------------
@pytest.mark.parametrize("roles, cause", [
    (Roles(base="99"), "--base: no node '99'"),
    (Roles(charger="0"), "--charger: node 0 is the base"),
    (Roles(targets=("3",)), "--targets: node 3 is Safe_WP"),
    (Roles(targets=("6",), alternates=("6",)), "--alternates: node 6 is N6, a base, charger or target"),
    (Roles(base="2", charger="3", targets=("4",)), "no alternate viewpoint"),
])
def test_bad_roles_are_refused(tmp_path, site, roles, cause):
    assert cause in refused(tmp_path, *site, roles=roles)


@pytest.mark.parametrize("props, cause", [
    ({2: {"metadata": {"memoguard_role": "boss"}}}, "node 2: metadata.memoguard_role 'boss' is not one of"),
    ({2: {"metadata": {"memoguard_role": "base"}}, 4: {"metadata": {"memoguard_role": "base"}}},
     "nodes 2, 4 all have metadata.memoguard_role 'base'"),
    ({2: {"name": "Base"}, 4: {"metadata": {"memoguard_role": "base"}}}, "nodes 2, 4 all have"),
])
def test_bad_metadata_roles_are_refused(tmp_path, site, props, cause):
    write_graph(site[1], graph_doc(node_props=props))
    assert cause in refused(tmp_path, *site)


def test_a_node_named_like_a_role_it_does_not_have_is_refused(tmp_path, site):
    write_graph(site[1], graph_doc(node_props={2: {"name": "Base"}}))
    assert "node 2 is named 'Base' but another node was chosen (--base)" in refused(tmp_path, *site, roles=Roles(
        base="0"))


def test_no_target_that_fits_a_battery_is_refused(tmp_path, site):
    assert "no target's mission" in refused(tmp_path, *site, family=SiteFamilyConfig(full_battery=30.0))


def test_a_tree_shaped_graph_has_no_trap_and_is_refused(tmp_path, site):
    write_graph(site[1], graph_doc(edges=[e for e in EDGES if e != (0, 2)]))
    assert "the route graph is a tree" in refused(tmp_path, *site, roles=Roles(targets=("6",), alternates=("2",)))


def test_a_bad_name_is_refused(tmp_path, site):
    assert "--name: '2 lab' must be a letter" in refused(tmp_path, *site, name="2 lab")


def test_a_blocked_lane_or_a_bad_map_writes_nothing(tmp_path, site):
    image = site_pixels()
    image[-50:-30, 138:142] = 0  # a wall across corridor A-B
    write_map(tmp_path / "maps", image=image)
    assert "edge 1-5" in refused(tmp_path, *site)
    (tmp_path / "maps" / "site.yaml").write_text("image: site.pgm\n")
    assert "site.yaml" in refused(tmp_path, *site)


def test_a_site_whose_lanes_cannot_all_see_enough_beacons_is_refused_at_import(tmp_path, site):
    """Every trial would fail building its scene: the import places the beacons and says where."""
    message = refused(tmp_path, *site, cfg=replace(SiteConfig(), min_beacons=40))
    assert message.startswith("beacons: the point (") and "of the 40 beacons it needs" in message


def test_a_bad_graph_writes_nothing(tmp_path, site):
    site[1].write_text(json.dumps({"type": "FeatureCollection", "features": []}))
    assert "no nodes" in refused(tmp_path, *site)


def test_an_existing_family_file_is_kept_when_the_import_fails(tmp_path, site):
    out = tmp_path / "families" / "site.toml"
    out.parent.mkdir()
    out.write_text("kept")
    with pytest.raises(MemoGuardError):
        import_site(site[0], site[1], out, roles=Roles(base="99"))
    assert out.read_text() == "kept"


@pytest.mark.skipif(not (DEPOT / "depot.yaml").is_file(), reason="the depot site is not available")
def test_the_depot_imports(tmp_path):
    out = tmp_path / "depot.toml"
    result = import_site(DEPOT / "depot.yaml", DEPOT / "depot_graph.geojson", out)
    assert result.nodes == 33 and result.corridors == 36  # 34 nodes, 33 merged into 6
    assert any("nodes 33 merged into node 6" in w for w in result.warnings)
    family = load_family(out)
    assert len(family.nodes) == 33 and family.site.map_sha256 == read_map(DEPOT / "depot.yaml").grid.sha256
    assert all(b <= 100 for b in family.battery_choices) and family.target_candidates


def test_battery_choices_that_collapse_to_one_value_are_warned(tmp_path, site):
    result, doc = imported(tmp_path, site)
    assert len(doc["sampling_config"]["battery_choices"]) > 1
    assert not any("battery_choices collapse" in w for w in result.warnings)
    result, doc = imported(tmp_path, site, roles=Roles(targets=("5",)), family=SiteFamilyConfig(full_battery=40.0))
    (only,) = doc["sampling_config"]["battery_choices"]
    assert any(w.startswith(f"battery_choices collapse to {only:g}") for w in result.warnings)
