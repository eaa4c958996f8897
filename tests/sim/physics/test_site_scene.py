"""A site's scene: the grid's walls as boxes, lanes with terrain, debris and barriers by the
drawn layouts' rules, and a drive along a lane that arrives, weaves, stops at a barrier and drains its cost.

The site (22 x 10 m at 5 cm): room A (left) joined to room B by a 1.6 m corridor, B open to a hall through a
3 m opening, a shelf in the hall; seven waypoints, lanes 0.9-2.6 m wide.
"""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from memoguard.errors import MemoGuardError
from memoguard.sim.geometry.grid_walls import wall_boxes
from memoguard.sim.geometry.layout import LAYOUTS
from memoguard.sim.geometry.site_config import SiteConfig
from memoguard.sim.geometry.site_layout import site_layout
from memoguard.sim.physics import shipped_calibration
from memoguard.sim.physics.calibrate import uniform_scenario
from memoguard.sim.physics.drive import drive_edge, start_sim
from memoguard.sim.physics.drive_outcome import DriveOutcome
from memoguard.sim.physics.ekf import LocalizationEKF
from memoguard.sim.physics.energy_model import CrossingEnergyModel, expected_turn_rad, heading
from memoguard.sim.physics.robot import planar_pose
from memoguard.sim.physics.scene import build_scene, export_scene_xml, trial_debris_rng
from memoguard.sim.physics.sensing import VisibilityField, sense_landmarks
from memoguard.sim.physics.settings import PhysicsConfig
from memoguard.sim.scenarios.occupancy import Cell, OccupancyGrid
from memoguard.sim.scenarios.scenario import ScenarioLayout
from memoguard.sim.worlds.settings import PhysicalWorldConfig
from memoguard.vocabulary import Obstacle

CFG = PhysicsConfig()
SITE = SiteConfig()
RES = 0.05
FREE = ((0.4, 2.0, 5.0, 8.0),    # room A
        (5.0, 4.2, 9.0, 5.8),    # the 1.6 m corridor
        (9.0, 2.5, 13.0, 7.5),   # room B
        (13.0, 3.5, 13.3, 6.5),  # a 3 m opening into the hall
        (13.3, 0.4, 21.6, 9.6))  # the hall
SHELF = (17.4, 5.0, 18.4, 5.8)
POSITIONS = {"Base": (1.5, 3.5), "N1": (3.5, 5.0), "N2": (10.5, 5.0), "Safe_WP": (11.5, 3.5),
             "N3": (15.0, 5.0), "N4": (19.5, 3.0), "N5": (19.5, 8.5)}
WIDTHS = {frozenset(("Base", "N1")): 2.0, frozenset(("N1", "N2")): 1.5, frozenset(("N2", "Safe_WP")): 0.9,
          frozenset(("N2", "N3")): 2.6, frozenset(("N3", "N4")): 1.8, frozenset(("N3", "N5")): 1.6,
          frozenset(("N4", "N5")): 2.0}
CORRIDOR = ("N1", "N2")
NARROW = ("N2", "Safe_WP")


def site_grid() -> OccupancyGrid:
    cells = np.full((200, 440), Cell.OCCUPIED, np.uint8)

    def fill(rect, value):
        x0, y0, x1, y1 = (round(v / RES) for v in rect)
        cells[y0:y1, x0:x1] = value
    for rect in FREE:
        fill(rect, Cell.FREE)
    fill(SHELF, Cell.OCCUPIED)
    cells[:, 430:] = Cell.UNKNOWN
    return OccupancyGrid(cells, RES, (0.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def layout():
    return site_layout("Synthetic", site_grid(), POSITIONS, WIDTHS)


@pytest.fixture(scope="module")
def energy():
    """The shipped coefficients as they are (a stale fit would recalibrate for minutes)."""
    return CrossingEnergyModel(tuple(float(c) for c in shipped_calibration.shipped()["coefficients"]))


def scenario(layout, cost=2.0, states=None):
    """Every lane at `cost`, clear unless `states` (node pair -> obstacle) says otherwise."""
    base = uniform_scenario(layout, cost, Obstacle.NONE)
    states = {frozenset(k): v for k, v in (states or {}).items()}
    edges = tuple(e.__class__(e.a, e.b, e.battery_cost, states.get(e.key, e.obstacle)) for e in base.edges)
    suffix = "".join(f"_{'-'.join(sorted(k))}_{v}" for k, v in sorted(states.items(), key=lambda kv: sorted(kv[0])))
    return base.with_changes(edges=edges, id=base.id + suffix)


def test_the_walls_are_the_grids_boxes_and_nothing_else(layout, energy):
    scene = build_scene(scenario(layout), layout=layout, energy=energy)
    m = scene.model
    names = [m.geom(i).name for i in range(m.ngeom)]
    boxes = wall_boxes(site_grid(), SITE)
    assert scene.walls == () and scene.wall_boxes == boxes and len(boxes) < 60
    walls = [i for i, n in enumerate(names) if n.startswith("wall/")]
    assert [names[i] for i in walls] == [f"wall/{k}" for k in range(len(boxes))]
    for i, box in zip(walls, boxes):
        assert m.geom_size[i][:2] == pytest.approx(box.half_size) and m.geom_pos[i][:2] == pytest.approx(box.center)
        assert m.geom_size[i][2] == pytest.approx(CFG.wall_height_m / 2)
        assert (m.geom_contype[i], m.geom_conaffinity[i], m.geom_group[i]) == (1, 1, 0)
    grid = site_grid()
    for box in boxes:  # only where obstacles are: no free cell centre inside any box
        (cx, cy), (hx, hy) = box.center, box.half_size
        xs = np.arange(cx - hx + RES / 2, cx + hx, RES)
        ys = np.arange(cy - hy + RES / 2, cy + hy, RES)
        assert not any(grid.is_free(x, y) for x in xs for y in ys), box
    assert sum(n.startswith("node/") for n in names) == len(POSITIONS)
    assert sum(n.startswith("beacon/") for n in names) == len(layout.beacons) >= 2
    assert m.geom_rgba[names.index("node/Safe_WP")].tolist() == pytest.approx([0.2, 0.4, 0.95, 1.0])  # the pad
    floor = names.index("floor")
    assert (m.geom_size[floor][:2] >= np.array(grid.size_m) / 2).all()
    assert m.geom_pos[floor][:2] == pytest.approx(np.array(grid.size_m) / 2)  # under the whole grid
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, 50)
    assert not any(w.number for w in d.warning)


def test_the_wall_match_meets_the_grids_walls(layout, energy):
    """From the middle of the 1.6 m corridor, facing along it, the side beams meet its long walls (the grid's
    free/obstacle boundary at y 4.2 and 5.8) square on; the match casts against the walls alone."""
    scene = build_scene(scenario(layout), layout=layout, energy=energy)
    fan = scene.range_fan
    assert fan.walls.ngeom == len(scene.wall_boxes)
    (px, py), directions, dist, normal = fan.walls_from((7.0, 5.0, 0.0))
    for k, angle in enumerate(fan.angles):
        if abs(abs(angle) - math.pi / 2) < 1e-9:
            wall_y = py + dist[k] * directions[3 * k + 1]
            assert wall_y == pytest.approx(5.8 if angle > 0 else 4.2, abs=RES / 2)
            assert abs(normal[3 * k + 1]) == pytest.approx(1.0)


def test_lane_terrain_is_sized_from_the_energy_model(layout, energy):
    scene = build_scene(scenario(layout, cost=2.5), layout=layout, energy=energy)
    c_work = energy.coefficients[2]
    for c in layout.corridors:
        (patch,) = [p for p in scene.terrain if p.edge == c.key]
        lo, hi = layout.corridor_span(c, c.a)
        assert (patch.s_lo, patch.s_hi, patch.half_width) == (lo, hi, c.width_m / 2)
        base = energy.edge_units(layout, c, 0.0, CFG)
        assert base + c_work * patch.force_n * layout.terrain_length_m(c) == pytest.approx(2.5)
    cheap = build_scene(scenario(layout, cost=0.1), layout=layout, energy=energy)
    assert all(p.force_n == 0.0 for p in cheap.terrain)  # below a lane's clear crossing: smooth floor
    assert cheap.terrain_patch_at(*POSITIONS["N2"]) is None  # waypoints are smooth


def test_debris_is_placed_in_the_lane_by_the_drawn_rules_and_never_in_a_narrow_one(layout, energy):
    corridor = layout.corridor(*CORRIDOR)
    lo, hi = layout.corridor_span(corridor, corridor.a)
    e = (np.array(corridor.end) - corridor.start) / corridor.length_m
    n = np.array([-e[1], e[0]])
    for seed in range(6):
        s = scenario(layout, states={CORRIDOR: Obstacle.PARTIAL})
        scene = build_scene(s, trial_debris_rng(s, seed), layout=layout, energy=energy)
        debris = [b for b in scene.obstacles if b.kind == "debris"]
        assert debris and {b.edge for b in debris} == {corridor.key}
        for box in debris:  # a piece's length keeps clear of the waypoint discs; its narrowest gap is passable
            s_k = float((np.array(box.center) - corridor.start) @ e)
            assert lo + CFG.debris_end_clearance_m - 1e-9 <= s_k - box.half_size[0]
            assert s_k + box.half_size[0] <= hi - CFG.debris_end_clearance_m + 1e-9
            rot = np.array([[math.cos(box.yaw), -math.sin(box.yaw)], [math.sin(box.yaw), math.cos(box.yaw)]])
            across = [float((np.array(box.center) + rot @ (sx * box.half_size[0], sy * box.half_size[1])
                             - corridor.start) @ n) for sx in (1, -1) for sy in (1, -1)]
            half = corridor.width_m / 2
            assert max(half - max(across), min(across) + half) >= CFG.debris_gap_m[0] - 1e-9  # the passable gap
    assert layout.corridor(*NARROW).width_m < SITE.partial_min_width_m
    with pytest.raises(MemoGuardError, match=r"edge N2-Safe_WP: partial_blockage on a 0\.9 m lane \(debris needs at "
                                             r"least 1\.2 m"):
        build_scene(scenario(layout, states={NARROW: Obstacle.PARTIAL}), layout=layout, energy=energy)
    s = scenario(layout, states={CORRIDOR: Obstacle.BLOCKED, NARROW: Obstacle.BLOCKED})
    barriers = [b for b in build_scene(s, layout=layout, energy=energy).obstacles if b.kind == "barrier"]
    for box in barriers:  # mid-lane, across its whole width into the walls
        c = layout.corridor(*sorted(box.edge))
        assert math.dist(box.center, c.start) == pytest.approx(sum(layout.corridor_span(c, c.a)) / 2)
        assert box.half_size == (CFG.barrier_thickness_m / 2, c.width_m / 2 + CFG.wall_thickness_m)


def test_a_site_scene_needs_the_energy_model_and_exports(layout, energy, tmp_path):
    s = scenario(layout, states={CORRIDOR: Obstacle.PARTIAL})
    with pytest.raises(MemoGuardError, match="needs its occupancy grid and the fitted energy model"):
        build_scene(s, layout=layout)
    filed = replace(s, layout=ScenarioLayout(POSITIONS, WIDTHS, grid=site_grid()))
    path = export_scene_xml(filed, tmp_path / "site.xml", trial_seed=2, energy=energy)
    assert mujoco.MjModel.from_xml_path(str(path)).ngeom == build_scene(
        filed, trial_debris_rng(filed, 2), energy=energy).model.ngeom


def test_drawn_and_generated_scenes_ignore_the_energy_model(energy):
    for layout in (LAYOUTS["Alternate_Path"],):
        s = uniform_scenario(layout, 3.0, Obstacle.PARTIAL)
        assert build_scene(s, energy=energy).to_xml() == build_scene(s).to_xml()


def _facing_expected_turn(layout, u, v):
    """The heading at `u` that leaves a turn of the lane's expected turn (what its cost assumes)."""
    c = layout.corridor(u, v)
    return heading(c, u) - expected_turn_rad(layout, c, u)


def _ekf_drive(scene, u, v, seed=0):
    """As the physical world drives: EKF with slipping odometry, beacons in the local visibility, wall fixes."""
    from memoguard.sim.worlds.physical_world import _SlippingOdometry
    loc = PhysicalWorldConfig().localization
    s = scene.scenario
    beacons = np.array(scene.layout.beacons, float).reshape(-1, 2)
    field = VisibilityField(scene.layout.positions, {n.id: n.visibility for n in s.nodes},
                            [(e.a, e.b) for e in s.edges], loc)
    rng = np.random.default_rng(seed)
    data = start_sim(scene, u, heading(scene.corridor(u, v), u))
    ekf = LocalizationEKF(planar_pose(data, scene.handles), 1.0, loc)
    t = drive_edge(scene, data, u, v, _SlippingOdometry(ekf, rng, loc),
                   lambda pose, _: sense_landmarks(pose, beacons, field.at(pose[0], pose[1]), rng, loc))
    return t, data, ekf


def test_a_clear_lane_is_driven_and_drains_its_battery_cost(layout, energy):
    for (u, v), cost in ((CORRIDOR, 1.5), (("N3", "N4"), 2.5)):
        scene = build_scene(scenario(layout, cost=cost), layout=layout, energy=energy)
        drains = []
        for a, b in ((u, v), (v, u)):
            data = start_sim(scene, a, _facing_expected_turn(layout, a, b))
            t = drive_edge(scene, data, a, b)
            assert t.success and t.end_node == b
            assert math.dist(planar_pose(data, scene.handles)[:2], POSITIONS[b]) <= 2 * CFG.arrive_tolerance_m
            drains.append(t.energy_units)
        assert np.mean(drains) == pytest.approx(cost, rel=0.10), (u, v, drains)


def test_the_ekf_keeps_the_robot_in_the_corridor_by_the_grids_walls(layout, energy):
    scene = build_scene(scenario(layout), layout=layout, energy=energy)
    t, data, ekf = _ekf_drive(scene, *CORRIDOR)
    assert t.success and t.end_node == CORRIDOR[1] and t.min_clearance_m > 0.2
    assert math.dist(planar_pose(data, scene.handles)[:2], ekf.pose()[:2]) < 0.1


@pytest.mark.slow  # three debris drives through the corridor (~5 s)
def test_a_partial_blockage_in_the_corridor_is_passed(layout, energy):
    s = scenario(layout, states={CORRIDOR: Obstacle.PARTIAL})
    for seed in range(3):
        scene = build_scene(s, trial_debris_rng(s, seed), layout=layout, energy=energy)
        t, _, _ = _ekf_drive(scene, *CORRIDOR, seed=seed)
        assert t.success and t.end_node == CORRIDOR[1], (seed, t.outcome)


@pytest.mark.slow  # the approaches to a barrier and the drive back (~1-2 s)
def test_a_barrier_stops_the_drive_and_the_robot_backs_out(layout, energy):
    scene = build_scene(scenario(layout, states={CORRIDOR: Obstacle.BLOCKED}), layout=layout, energy=energy)
    t, data, _ = _ekf_drive(scene, *CORRIDOR)
    assert t.outcome is DriveOutcome.BLOCKED and t.end_node == CORRIDOR[0]
    assert math.dist(planar_pose(data, scene.handles)[:2], POSITIONS[CORRIDOR[0]]) <= layout.room_radius(CORRIDOR[0])
