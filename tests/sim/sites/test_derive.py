"""A route graph derived from the map alone: connected, every node where the robot stands and turns, every
lane straight, free at the robot's width and no longer than the maximum, every place the robot fits near a
node, readable names, the same graph for the same map; written as Route Server GeoJSON that imports to the
same family, byte for byte; and bad settings or an unusable map refused in one line."""

from __future__ import annotations

import json
import math
import re
import time
import tomllib

import networkx as nx
import numpy as np
import pytest
from scipy import ndimage

from memoguard.errors import MemoGuardError
from memoguard.sim.geometry.derive_config import DeriveConfig
from memoguard.sim.geometry.site_config import SiteConfig
from memoguard.sim.scenarios.map_server import read_map
from memoguard.sim.sites.derive import derive_route_graph
from memoguard.sim.sites.importer import import_site
from memoguard.sim.sites.route_graph import route_graph_from_doc
from site_files import (DEPOT, HALL, HALL_BLOCKS, HALL_RESOLUTION, HALL_SIZE_M, site_pixels, use_shipped_fit,
                        write_hall, write_map, write_office)

SITE, CFG = SiteConfig(), DeriveConfig()
NAME = re.compile(r"(room|junction|dead_end|waypoint)_(\d+)")


@pytest.fixture(autouse=True)
def shipped_fit(monkeypatch):
    use_shipped_fit(monkeypatch)


def _maps(tmp_path):
    return {"rooms": write_map(tmp_path / "rooms"), "office": write_office(tmp_path / "office"),
            "hall": write_hall(tmp_path / "hall")}


@pytest.fixture(params=["rooms", "office", "hall", "depot"])
def map_yaml(request, tmp_path):
    if request.param == "depot":
        if not (DEPOT / "depot.yaml").is_file():
            pytest.skip("the depot site is not available")
        return DEPOT / "depot.yaml"
    return _maps(tmp_path)[request.param]


def derived(map_yaml, cfg: DeriveConfig = CFG) -> dict:
    return derive_route_graph(read_map(map_yaml).grid, "g", SITE, cfg)


def check_graph(grid, doc: dict, cfg: DeriveConfig = CFG) -> None:
    """Every property a derived graph promises, checked against the grid itself."""
    graph = route_graph_from_doc(lambda: doc, "derived", SITE)  # the reader's own checks: connected, ≤ 150 nodes
    assert not [w for w in graph.warnings if "merged" in w or "one-way" in w or "repeat" in w]
    need = SITE.lane_clearance_m
    positions = {n: node.position for n, node in graph.nodes.items()}
    assert all(grid.clearance_at(*p) >= need for p in positions.values())
    for a, b in graph.corridors:
        assert grid.segment_clearance(positions[a], positions[b]) >= need
        assert math.dist(positions[a], positions[b]) <= cfg.max_corridor_m
    assert nx.is_connected(nx.Graph(graph.corridors))
    for n, node in graph.nodes.items():
        kind, number = NAME.fullmatch(node.name).groups()
        assert int(number) == n
    # every cell where the robot stands with its margin, reachable from the graph, is within reach of a node
    reachable, _ = ndimage.label(grid.clearance >= need, structure=np.ones((3, 3), bool))
    cells = [grid.cell_of(*p) for p in positions.values()]
    region = np.isin(reachable, [reachable[c] for c in cells])
    seeds = np.ones(grid.cells.shape, bool)
    seeds[tuple(np.array(cells).T)] = False
    far = ndimage.distance_transform_edt(seeds) * grid.resolution
    assert far[region].max() <= cfg.coverage_m


def test_a_derived_graph_keeps_its_promises(map_yaml):
    doc = derived(map_yaml)
    check_graph(read_map(map_yaml).grid, doc)
    assert doc["memoguard_derived"]["warnings"] == [] or map_yaml.stem == "depot"


def test_the_same_map_gives_the_same_graph(map_yaml):
    assert json.dumps(derived(map_yaml)) == json.dumps(derived(map_yaml))


def test_rooms_are_one_node_each(tmp_path):
    doc = derived(write_office(tmp_path))
    names = [f["properties"]["metadata"]["name"] for f in doc["features"] if f["geometry"]["type"] == "Point"]
    assert sum(n.startswith("room_") for n in names) == 8  # the eight offices
    assert sum(n.startswith("junction_") for n in names) == 4  # one at each pair of doors
    assert sum(n.startswith("dead_end_") for n in names) == 0


def test_a_loop_round_a_rack_is_a_loop_of_lanes(tmp_path):
    doc = derived(write_hall(tmp_path))
    graph = route_graph_from_doc(lambda: doc, "derived", SITE)
    cycles = nx.cycle_basis(nx.Graph(graph.corridors))
    assert len(cycles) == 2  # round the rack and round the pillar


def test_the_settings_shape_the_graph(tmp_path):
    yaml = write_hall(tmp_path)
    short = DeriveConfig(max_corridor_m=3.0)
    doc = derived(yaml, short)
    check_graph(read_map(yaml).grid, doc, short)
    assert len(doc["features"]) > len(derived(yaml)["features"])


def test_unreachable_free_space_is_left_out_and_named(tmp_path):
    image = site_pixels((*HALL, (15.0, 9.0, 19.0, 13.0)), HALL_SIZE_M, HALL_RESOLUTION, HALL_BLOCKS)
    doc = derived(write_map(tmp_path, "closet", image, HALL_RESOLUTION))
    [line] = doc["memoguard_derived"]["warnings"]
    assert line.startswith("1 free regions cannot be reached") and "(17.0, 11.0)" in line
    xs = [f["geometry"]["coordinates"][0] for f in doc["features"] if f["geometry"]["type"] == "Point"]
    assert max(xs) < 19.5


def test_the_written_graph_imports_to_the_same_bytes(tmp_path):
    yaml = write_office(tmp_path / "maps")
    graph = tmp_path / "graphs" / "office.geojson"
    first = import_site(yaml, None, tmp_path / "a" / "office.toml", write_graph=graph)
    again = import_site(yaml, graph, tmp_path / "a" / "office.toml")
    assert again.text == first.text
    assert first.text.startswith(f"# memoguard site import {yaml} --graph {graph} --out ")
    assert first.choices[0].startswith("route graph derived from the map alone (8 rooms, 4 junctions")
    doc = json.loads(graph.read_text())
    edges = [f["properties"] for f in doc["features"] if f["geometry"]["type"] == "MultiLineString"]
    assert {(e["startid"], e["endid"]) for e in edges} == {(e["endid"], e["startid"]) for e in edges}  # both ways
    assert len({e["id"] for e in edges}) == len(edges)


def test_without_a_written_graph_the_command_records_the_settings(tmp_path):
    yaml = write_hall(tmp_path)
    result = import_site(yaml, None, tmp_path / "hall.toml", derive=DeriveConfig(max_corridor_m=4.0, spur_m=1.0))
    assert result.text.startswith(f"# memoguard site import {yaml} --max-corridor 4 --spur 1 --out ")
    assert tomllib.loads(result.text)["site"]["positions"]


@pytest.mark.parametrize("cfg, cause", [
    (DeriveConfig(clearance_m=0.2), "--clearance: 0.2 m is less than the 0.3 m the importer requires"),
    (DeriveConfig(max_corridor_m=0.0), "--max-corridor: expected a positive number, got 0"),
    (DeriveConfig(spur_m=float("nan")), "--spur: expected a positive number, got nan"),
])
def test_bad_settings_are_refused_and_nothing_written(tmp_path, cfg, cause):
    out = tmp_path / "out" / "site.toml"
    with pytest.raises(MemoGuardError, match=re.escape(cause)):
        import_site(write_hall(tmp_path), None, out, derive=cfg, write_graph=tmp_path / "out" / "g.geojson")
    assert not out.parent.exists() or list(out.parent.iterdir()) == []


def test_a_map_with_no_room_for_the_robot_is_refused(tmp_path):
    yaml = write_map(tmp_path, "cupboard", site_pixels([(1.0, 1.0, 1.5, 1.5)]))
    with pytest.raises(MemoGuardError, match="no free space where the robot fits"):
        import_site(yaml, None, tmp_path / "s.toml")


def test_derivation_flags_do_not_go_with_a_graph(tmp_path):
    yaml = write_hall(tmp_path)
    with pytest.raises(MemoGuardError, match="go with a route graph derived from the map: leave out --graph"):
        import_site(yaml, tmp_path / "route.geojson", tmp_path / "s.toml", write_graph=tmp_path / "g.geojson")


@pytest.mark.slow
def test_a_30_by_50_m_warehouse_at_3_cm_derives_within_10_s(tmp_path):
    from benchmarks.bench_site_scene import warehouse
    grid = read_map(warehouse(tmp_path, noise=0.15)[0]).grid
    grid.clearance  # the importer has it already
    start = time.perf_counter()
    doc = derive_route_graph(grid, "warehouse")
    assert time.perf_counter() - start <= 10.0
    check_graph(grid, doc)
    assert doc["memoguard_derived"]["warnings"] == []
