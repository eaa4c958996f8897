"""Scenes: every family's layout matches its topology and compiles; edge states become physics."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from memoguard.errors import MemoGuardError
from memoguard.sim.physics.calibrate import uniform_scenario
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.geometry.layout import LAYOUTS, RoomShape, layout_from_json, layout_for
from memoguard.sim.physics.settings import PhysicsConfig

CFG = PhysicsConfig()
from memoguard.sim.physics.robot import ROBOT_XML, build_robot_spec, place_robot, planar_pose
from memoguard.sim.scenarios.scenario import load_scenario
from memoguard.sim.physics.scene import build_scene, export_scene_xml, trial_debris_rng

from conftest import REFERENCE, fixture_path



def test_layout_registry_covers_every_family_with_its_topology():
    assert set(LAYOUTS) == set(FAMILIES)
    for name, spec in FAMILIES.items():
        layout = LAYOUTS[name]
        assert set(layout.positions) == set(spec.nodes)
        assert {c.key for c in layout.corridors} == {frozenset(e) for e in spec.edges}


@pytest.mark.skipif(not (REFERENCE / "maps").is_dir(), reason="reference samples not present")
def test_layouts_use_the_reference_topologies():
    for path in sorted((REFERENCE / "maps").glob("*.json")):
        ref = json.loads(path.read_text())
        layout = layout_for(ref["class"])
        assert list(layout.positions) == [n["id"] for n in ref["nodes"]]
        assert [(c.a, c.b) for c in layout.corridors] == [tuple(e["nodes"]) for e in ref["edges"]]


@pytest.mark.parametrize("family", sorted(FAMILIES))
@pytest.mark.parametrize("obstacle", ["none", "partial_blockage", "blocked"])
def test_every_family_compiles(family, obstacle):
    scene = build_scene(uniform_scenario(LAYOUTS[family], 3.0, obstacle))
    m = scene.model
    assert m.opt.timestep == CFG.timestep_s
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    names = [m.geom(i).name for i in range(m.ngeom)]
    assert sum(n.startswith("node/") for n in names) == len(LAYOUTS[family].positions)
    assert sum(n.startswith("beacon/") for n in names) == len(LAYOUTS[family].beacons)
    debris = [n for n in names if n.startswith("debris/")]
    barriers = [n for n in names if n.startswith("barrier/")]
    assert bool(debris) == (obstacle == "partial_blockage")
    assert len(barriers) == (len(LAYOUTS[family].corridors) if obstacle == "blocked" else 0)
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, 50)
    assert not any(w.number for w in d.warning)


def test_robot_asset_matches_the_code():
    assert ROBOT_XML.read_text() == build_robot_spec().to_xml(), "run sim.physics.robot.write_robot_xml()"
    m = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    types = {mujoco.mjtSensor(t).name for t in m.sensor_type}
    assert {"mjSENS_JOINTPOS", "mjSENS_JOINTVEL", "mjSENS_GYRO", "mjSENS_RANGEFINDER"} <= types
    assert all(g == mujoco.mjtGain.mjGAIN_DCMOTOR for g in m.actuator_gaintype)
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE


def test_exported_xml_reopens_with_the_same_world(tmp_path):
    scenario = uniform_scenario(LAYOUTS["Alternate_Path"], 4.0, "partial_blockage")
    path = export_scene_xml(scenario, tmp_path / "out" / "scene.xml", trial_seed=3)
    reopened = mujoco.MjModel.from_xml_path(str(path))
    built = build_scene(scenario, trial_debris_rng(scenario, 3)).model
    assert (reopened.ngeom, reopened.nbody, reopened.nu, reopened.nsensor) == (
        built.ngeom, built.nbody, built.nu, built.nsensor)
    np.testing.assert_allclose(reopened.geom_pos, built.geom_pos, atol=1e-4)  # MJCF keeps 6 digits


def test_debris_is_seeded():
    scenario = uniform_scenario(LAYOUTS["Long_Return_Cost"], 2.0, "partial_blockage")
    a = build_scene(scenario, np.random.default_rng(7))
    b = build_scene(scenario, np.random.default_rng(7))
    c = build_scene(scenario, np.random.default_rng(8))
    assert a.obstacles == b.obstacles and a.to_xml() == b.to_xml()
    assert a.obstacles != c.obstacles


def test_terrain_resistance_grows_with_cost_and_rubble_is_rougher():
    layout = LAYOUTS["Linear_Corridor"]
    forces = [build_scene(uniform_scenario(layout, c, "none")).terrain for c in (1.0, 4.0, 7.0)]
    for patches in zip(*forces):
        assert patches[0].force_n < patches[1].force_n < patches[2].force_n
    partial = build_scene(uniform_scenario(layout, 4.0, "partial_blockage"))
    corridor = {p.edge: p.force_n for p in forces[1]}
    rubble = [p for p in partial.terrain if p.force_n > corridor[p.edge]]
    assert rubble, "debris pieces lie in rubble aprons"
    x, y = partial.obstacles[0].center
    assert partial.terrain_patch_at(x, y) in rubble
    assert partial.terrain_patch_at(*layout.positions["Base"]) is None  # rooms are smooth


def _geom_names(scene) -> list[str]:
    return [scene.model.geom(i).name for i in range(scene.model.ngeom)]


def test_an_unknown_family_or_edited_topology_is_laid_out_from_the_file_alone():
    layout = LAYOUTS["Linear_Corridor"]
    scenario = uniform_scenario(layout, 2.0, "none")
    spiral = build_scene(replace(scenario, map_class="Spiral"))
    assert spiral.layout.room_shape == RoomShape.CIRCLE and spiral.layout.family == "Spiral"
    assert {c.key for c in spiral.layout.corridors} == {e.key for e in scenario.edges}
    assert build_scene(replace(scenario, map_class="Spiral")).layout is spiral.layout  # generated once
    assert len(spiral.walls) == sum(n.startswith("wall/") for n in _geom_names(spiral))  # drawn as they are built
    with pytest.raises(MemoGuardError, match="must be connected.*cut off: Alt_Viewpoint") as err:
        build_scene(replace(scenario, edges=scenario.edges[:-1]))
    assert "\n" not in str(err.value) and str(err.value).startswith(scenario.id)


def test_malformed_layouts_are_rejected():
    good = {"family": "X", "room_size_m": 2.0,
            "nodes": [{"id": "A", "position": [0, 0]}, {"id": "B", "position": [5, 0]}, {"id": "C", "position": [5, 5]}],
            "edges": [{"nodes": ["A", "B"], "width_m": 1.4}], "beacons": [[1, 1]]}
    layout_from_json(good, "x.json")
    diagonal = dict(good, edges=[{"nodes": ["A", "C"], "width_m": 1.4}])
    with pytest.raises(MemoGuardError, match="axis-aligned"):
        layout_from_json(diagonal, "x.json")
    too_wide = dict(good, edges=[{"nodes": ["A", "B"], "width_m": 2.5}])
    with pytest.raises(MemoGuardError, match="width_m"):
        layout_from_json(too_wide, "x.json")
    with pytest.raises(MemoGuardError, match="unknown node"):
        layout_from_json(dict(good, edges=[{"nodes": ["A", "Z"], "width_m": 1.0}]), "x.json")


def test_edge_states_of_a_scenario_file_become_barriers_and_debris():
    """The committed trap fixture (a block_edges variant of the golden scenario): its one blocked corridor
    gets the barrier, its partially blocked corridors get debris, and nothing else does."""
    scenario = load_scenario(fixture_path("golden_linear_corridor_block_edges.json"))
    scene = build_scene(scenario)
    by_state = {state: {e.key for e in scenario.edges if e.obstacle == state} for state in ("blocked", "partial_blockage")}
    assert by_state["blocked"] == {frozenset(("Corridor_B", "Alt_Viewpoint"))}
    assert {b.edge for b in scene.obstacles if b.kind == "barrier"} == by_state["blocked"]
    assert {b.edge for b in scene.obstacles if b.kind == "debris"} == by_state["partial_blockage"]


@pytest.mark.skipif(not (REFERENCE / "trap_scenarios").is_dir(), reason="reference samples not present")
def test_reference_trap_scenarios_become_scenes():
    for path in sorted((REFERENCE / "trap_scenarios").rglob("block_edges/scenario_*.json")):
        scenario = load_scenario(path)
        scene = build_scene(scenario)
        blocked = {e.key for e in scenario.edges if e.obstacle == "blocked"}
        assert {b.edge for b in scene.obstacles if b.kind == "barrier"} == blocked


def _free_gaps(scene) -> list[float]:
    """Per debris piece: the free width it leaves across its corridor, measured at its corners."""
    gaps = []
    for box in scene.obstacles:
        if box.kind != "debris":
            continue
        corridor = next(c for c in scene.layout.corridors if c.key == box.edge)
        p0 = np.array(corridor.start)
        e = (np.array(corridor.end) - p0) / corridor.length_m
        n = np.array([-e[1], e[0]])
        rot = np.array([[math.cos(box.yaw), -math.sin(box.yaw)], [math.sin(box.yaw), math.cos(box.yaw)]])
        across = [float((np.array(box.center) + rot @ np.array([sx * box.half_size[0], sy * box.half_size[1]]) - p0) @ n)
                  for sx in (1, -1) for sy in (1, -1)]
        half = corridor.width_m / 2
        gaps.append(max(half - max(across), min(across) + half))  # the side it leaves open
    return gaps


@pytest.mark.parametrize("family", sorted(LAYOUTS))
def test_partial_blockages_leave_a_passable_gap_and_differ_per_trial(family):
    scenario = uniform_scenario(LAYOUTS[family], 3.0, "partial_blockage")
    cfg = build_scene(scenario).cfg
    scenes = [build_scene(scenario, trial_debris_rng(scenario, seed)) for seed in range(12)]
    gaps = [g for scene in scenes for g in _free_gaps(scene)]
    assert min(gaps) >= cfg.debris_gap_m[0] - 1e-9 and max(gaps) <= cfg.debris_gap_m[1] + 1e-9
    assert len({scene.obstacles for scene in scenes}) == len(scenes), "every trial meets its own debris"
    assert build_scene(scenario, trial_debris_rng(scenario, 5)).obstacles == scenes[5].obstacles


def test_the_wall_match_reads_what_the_rangefinders_read_where_only_walls_are_in_view():
    """In a clear scene, the walls cast from the true pose gives each beam the range its rangefinder reads
    (the model's own sensors), and a unit normal facing the beam."""
    scene = build_scene(uniform_scenario(LAYOUTS["Alternate_Path"], 2.0, "none"), np.random.default_rng(0))
    m, h, fan = scene.model, scene.handles, scene.range_fan
    rng = np.random.default_rng(1)
    checked = 0
    for node in scene.layout.positions:
        x, y = scene.node_position(node)
        data = mujoco.MjData(m)
        place_robot(m, data, h, x, y, rng.uniform(-math.pi, math.pi), scene.cfg)
        read = fan.scan(data)
        _, directions, dist, normal = fan.walls_from(planar_pose(data, h))
        for k, r in enumerate(read):
            if 0.0 <= r < scene.cfg.rangefinder_cutoff_m:
                assert dist[k] == pytest.approx(r, abs=1e-6)
                n = np.array(normal[3 * k:3 * k + 3])
                assert np.linalg.norm(n) == pytest.approx(1.0) and n @ directions[3 * k:3 * k + 3] < 0
                checked += 1
    assert checked > 3 * len(scene.layout.positions)
