"""A fast physical-world smoke: PhysicalWorld behind the World interface, on a tiny calibration table.

The physical world normally drives with the shipped energy fit (`sim.physics.shipped_calibration`); this one
is made to calibrate instead (no shipped fit), and its calibration finds a tiny table: six real MuJoCo
drives of one corridor (Linear_Corridor's Base→Hallway at costs 2 and 4, clear, partially blocked and
blocked), placed in a temporary $MEMOGUARD_CACHE under the model hash the world looks up. So the
calibration path is exercised in about a second, and the world then drives the golden scenario for real."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from memoguard.actions import Action, Command
from memoguard.config import DEFAULT, SimConfig
from memoguard.sim.physics.drive_outcome import DriveOutcome
from memoguard.sim.scenarios.scenario import load_scenario

from conftest import fixture_path

pytest.importorskip("mujoco")

COSTS = (2.0, 4.0)
OBSTACLE_STATES = ("none", "partial_blockage", "blocked")


def _tiny_table() -> dict:
    """Calibration rows (the table's schema) from real drives of one corridor; no summary needed."""
    from memoguard.sim.physics.calibrate import uniform_scenario
    from memoguard.sim.physics.drive import drive_edge, start_sim
    from memoguard.sim.physics.energy_model import CrossingFeatures
    from memoguard.sim.geometry.layout import LAYOUTS
    from memoguard.sim.physics.scene import build_scene
    layout, rows = LAYOUTS["Linear_Corridor"], []
    for cost in COSTS:
        for obstacle in OBSTACLE_STATES:
            scene = build_scene(uniform_scenario(layout, cost, obstacle), np.random.default_rng(0))
            (ux, uy), (vx, vy) = scene.node_position("Base"), scene.node_position("Hallway")
            t = drive_edge(scene, start_sim(scene, "Base", math.atan2(vy - uy, vx - ux)), "Base", "Hallway")
            features = CrossingFeatures.of(layout, layout.corridor("Base", "Hallway"), cost, 0.0, scene.cfg)
            rows.append({"family": "Linear_Corridor", "edge": "Base--Hallway", "direction": "Base->Hallway",
                         "obstacle": obstacle, "battery_cost": cost, "outcome": t.outcome,
                         "energy_units": float(t.energy_units), "time_s": float(t.sim_time_s),
                         "distance_m": float(t.distance_m), **features.to_json()})
    return {"edges": rows, "summary": {}}


def write_tiny_table(cache) -> dict:
    """The tiny table, stored in `cache` (a $MEMOGUARD_CACHE) under the key the default physical world looks up."""
    from memoguard.sim.physics.calibrate import CAL_COSTS, calibration_layouts, model_hash
    from memoguard.sim.worlds.settings import PhysicalWorldConfig
    config = PhysicalWorldConfig()
    table = _tiny_table()
    key = model_hash(config.step.calibration_trials, config.step.calibration_seed, tuple(sorted(calibration_layouts())), CAL_COSTS,
                     config.physics)
    (cache / "calibration").mkdir(parents=True)
    (cache / "calibration" / f"{key}.json").write_text(json.dumps(table))
    return table


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """(world, table, cache dir): a PhysicalWorld whose calibration lookup finds the tiny table."""
    from memoguard.sim.worlds.physical_world import PhysicalWorld
    from memoguard.sim.worlds.settings import PhysicalWorldConfig
    cache = tmp_path_factory.mktemp("memoguard_cache")
    config = PhysicalWorldConfig()
    table = write_tiny_table(cache)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MEMOGUARD_CACHE", str(cache))
        mp.setattr("memoguard.sim.physics.shipped_calibration.shipped", lambda: None)  # calibrate: find the tiny table
        world = PhysicalWorld(SimConfig(), DEFAULT, config)
    return world, table, cache


@pytest.fixture
def golden():
    return load_scenario(fixture_path("golden_linear_corridor.json"))


def _do(world, action, to_node):
    return world.step(Command(action, to_node, False), None).execution  # no fallback call to charge


def test_the_tiny_table_was_measured_and_used(tiny, golden):
    world, table, cache = tiny
    by = {(r["battery_cost"], r["obstacle"]): r for r in table["edges"]}
    for cost in COSTS:
        assert DriveOutcome(by[cost, "none"]["outcome"]) is DriveOutcome.SUCCESS
        assert DriveOutcome(by[cost, "blocked"]["outcome"]) is not DriveOutcome.SUCCESS
        assert by[cost, "none"]["energy_units"] == pytest.approx(cost, rel=0.15)
        assert by[cost, "partial_blockage"]["energy_units"] > by[cost, "none"]["energy_units"]
    assert len(list((cache / "calibration").glob("*.json"))) == 1, "the world computed no table of its own"
    world.reset(golden, 0)
    g = world.graph()
    (lo, e_lo), (hi, e_hi) = ((c, by[c, "none"]["energy_units"]) for c in COSTS)
    # every corridor here is 5 m and the tiny table never turns, so the geometric fit is the line in cost
    line = lambda c: e_lo + (e_hi - e_lo) * (c - lo) / (hi - lo)  # noqa: E731
    for e in golden.edges:  # the supervisor sees predicted units; obstacle states stay the map's
        assert g.edge(e.a, e.b).battery_cost == pytest.approx(line(e.battery_cost), abs=1e-4)
        assert g.edge(e.a, e.b).obstacle == e.obstacle
    assert {n: g.nodes[n].visibility for n in g.nodes} == {n.id: n.visibility for n in golden.nodes}


def test_one_clear_physical_move(tiny, golden):
    world, _, _ = tiny
    world.reset(golden, 1)
    ex = _do(world, Action.FOLLOW_PLANNER, "Hallway")  # Base–Hallway: cost 4, clear, high visibility
    assert ex.success and ex.result_node == "Hallway" and world.state.node == "Hallway"
    assert ex.realized_cost == pytest.approx(ex.predicted_cost, rel=0.15)
    assert ex.realized_cost > 4.0  # the drive plus a unit of station keeping away from Base/Safe_WP
    assert ex.battery_after == pytest.approx(golden.battery - ex.realized_cost)
    assert ex.physics.sim_time_s > 0 and ex.physics.distance_m > 3 and ex.physics.pose_error_m < 0.2


def test_a_barrier_sends_the_robot_back_and_is_then_known(tiny):
    world, _, _ = tiny
    trap = load_scenario(fixture_path("golden_linear_corridor_block_edges.json")).with_changes(start_node="Corridor_B")
    world.reset(trap, 2)
    ex = _do(world, Action.INSPECT_ALTERNATE_VIEWPOINT, "Alt_Viewpoint")
    assert not ex.success and ex.result_node == "Corridor_B" and ex.failure_reason == "blocked"
    assert 0 < ex.realized_cost and ex.battery_after == pytest.approx(trap.battery - ex.realized_cost)
    assert world.graph().edge("Corridor_B", "Alt_Viewpoint").obstacle == "blocked"


@pytest.mark.parametrize("sees", [False, True])
def test_a_missed_scan_is_repeated_once_before_the_inspection_fails(tiny, golden, monkeypatch, sees):
    world, _, _ = tiny
    target = golden.target_node
    world.reset(golden.with_changes(start_node=target), 0)
    looks = []
    monkeypatch.setattr("memoguard.sim.worlds.physical_world.detect_target", lambda *a: looks.append(a) or sees)
    ex = _do(world, Action.INSPECT_TARGET, target)
    scans = 1 if sees else world.step_cfg.scan_attempts
    assert len(looks) == scans and ex.success == sees and ex.target_inspected == sees
    visibility = {n.id: n.visibility for n in golden.nodes}[target]
    assert ex.physics.sim_time_s == pytest.approx(scans * world.step_cfg.scan_s * SimConfig().visibility_cost[visibility])
