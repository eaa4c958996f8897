"""Edge traversal: clear corridors are crossed, debris costs and sometimes fails, barriers always fail."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from memoguard.config import SimConfig
from memoguard.errors import MemoGuardError
from memoguard.sim.physics.calibrate import uniform_scenario
from memoguard.sim.physics.drive import drive_edge, start_sim, wait_at_node
from memoguard.sim.physics.drive_outcome import DriveOutcome
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.geometry.layout import LAYOUTS
from memoguard.sim.physics.settings import PhysicsConfig
from memoguard.sim.physics.robot import planar_pose
from memoguard.sim.physics.scene import build_scene
from memoguard.vocabulary import FailureReason

CFG = PhysicsConfig()


# Linear_Corridor runs in well under a second; the larger families' sweeps of every corridor take 1-3 s.
FAMILY_PARAMS = [pytest.param(f, marks=() if f == "Linear_Corridor" else pytest.mark.slow) for f in sorted(FAMILIES)]


def _facing(scene, u, v):
    (ux, uy), (vx, vy) = scene.node_position(u), scene.node_position(v)
    return math.atan2(vy - uy, vx - ux)


def _at(scene, data, node, tol):
    x, y, _ = planar_pose(data, scene.handles)
    return math.dist((x, y), scene.node_position(node)) <= tol


@pytest.mark.parametrize("family", FAMILY_PARAMS)
def test_every_edge_is_crossed_both_ways_when_clear(family):
    scene = build_scene(uniform_scenario(LAYOUTS[family], 2.0, "none"))
    for c in scene.layout.corridors:
        data = start_sim(scene, c.a)  # facing +x: most first legs start with a turn in the room
        for u, v in ((c.a, c.b), (c.b, c.a)):
            t = drive_edge(scene, data, u, v)  # raises on any MuJoCo warning or NaN
            assert t.success and t.end_node == v, (u, v, t.outcome)
            assert _at(scene, data, v, 2 * CFG.arrive_tolerance_m)
            assert t.min_clearance_m > 0.05
            assert 0 < t.energy_units < 10 and t.sim_time_s < 30


def test_same_seed_is_bitwise_identical():
    def run(seed):
        scene = build_scene(uniform_scenario(LAYOUTS["Alternate_Path"], 5.0, "partial_blockage"),
                            np.random.default_rng(seed))
        data = start_sim(scene, "Corridor_F", _facing(scene, "Corridor_F", "Corridor_G"))
        t = drive_edge(scene, data, "Corridor_F", "Corridor_G")
        return t, data.qpos.copy(), data.qvel.copy(), data.time

    (t1, q1, v1, time1), (t2, q2, v2, time2) = run(11), run(11)
    assert t1 == t2
    assert q1.tobytes() == q2.tobytes() and v1.tobytes() == v2.tobytes() and time1 == time2
    assert run(12)[1].tobytes() != q1.tobytes()


@pytest.mark.slow  # repeated approaches to a barrier (~5 s); the bounded-approaches barrier test stays fast
@pytest.mark.parametrize("family", FAMILY_PARAMS)
def test_a_barrier_always_fails_and_the_robot_backs_out_to_its_source(family):
    scene = build_scene(uniform_scenario(LAYOUTS[family], 3.0, "blocked"))
    for c in scene.layout.corridors:
        for u, v in ((c.a, c.b), (c.b, c.a)):
            data = start_sim(scene, u, _facing(scene, u, v))
            t = drive_edge(scene, data, u, v)
            assert t.outcome is DriveOutcome.BLOCKED and t.end_node == u, (u, v, t.outcome, t.end_node)
            assert _at(scene, data, u, 2 * CFG.arrive_tolerance_m)


@pytest.mark.slow  # three debris fields x every Alternate_Path corridor (~9 s)
def test_debris_costs_more_than_a_clear_corridor_and_is_passable_by_construction():
    """With ground-truth pose every partially blocked corridor is crossed (its gaps are wide enough by
    construction); what remains is the energy of weaving and rubble."""
    layout = LAYOUTS["Alternate_Path"]
    clear = build_scene(uniform_scenario(layout, 4.0, "none"))
    outcomes, ratios = [], []
    for seed in range(3):
        partial = build_scene(uniform_scenario(layout, 4.0, "partial_blockage"), np.random.default_rng(seed))
        for c in layout.corridors:
            ends = {}
            for scene in (clear, partial):
                data = start_sim(scene, c.a, _facing(scene, c.a, c.b))
                ends[scene is partial] = drive_edge(scene, data, c.a, c.b)
            t = ends[True]
            assert isinstance(t.outcome, DriveOutcome)
            outcomes.append(t.outcome)
            assert t.end_node == (c.b if t.success else c.a)
            if t.success:
                ratios.append(t.energy_j / ends[False].energy_j)
    assert DriveOutcome.BLOCKED not in outcomes, "debris never spans the corridor"
    assert outcomes.count(DriveOutcome.SUCCESS) >= 0.95 * len(outcomes)
    assert np.mean(ratios) >= 1.10


class _BiasedTruth:
    """A stand-in estimator (the EKF's interface): ground truth shifted by `offset`; logs its calls."""

    def __init__(self, scene, data, offset):
        self.scene, self.data, self.offset = scene, data, offset
        self.ticks, self.wheel_rad, self.updates = 0, 0.0, 0

    def predict(self, d_left_rad, d_right_rad):
        self.ticks += 1
        self.wheel_rad += (d_left_rad + d_right_rad) / 2

    def update_scan(self, beacons, walls):
        self.updates += len(beacons)
        self.wall_beams = getattr(self, "wall_beams", 0) + len(walls)

    def pose(self):
        x, y, th = planar_pose(self.data, self.scene.handles)
        return x + self.offset[0], y + self.offset[1], th


def test_the_controller_steers_by_the_estimator_when_given():
    scene = build_scene(uniform_scenario(LAYOUTS["Linear_Corridor"], 2.0, "none"))
    finals = {}
    for bias in (0.0, 0.08):
        data = start_sim(scene, "Base")
        est = _BiasedTruth(scene, data, (0.0, bias))
        t = drive_edge(scene, data, "Base", "Hallway", pose_estimator=est,
                       landmark_sensor=lambda pose, now: [("beacon", pose)])
        assert t.success and est.ticks == t.physics_steps // CFG.control_substeps
        scans = est.ticks // CFG.scan_every_ticks  # odometry every tick, the range fan and beacons at scan_hz
        assert est.updates == scans and scans > 0
        assert est.wall_beams > scans  # the ±90° beams see both side walls on most scans
        assert est.wheel_rad * CFG.wheel_radius_m == pytest.approx(t.distance_m, rel=0.02)  # encoder deltas
        finals[bias] = planar_pose(data, scene.handles)[1]
    # the real robot ends off the centre line by the estimate's bias (a larger bias would also make
    # it map the walls as debris: poor localization has physical consequences)
    assert finals[0.08] - finals[0.0] == pytest.approx(-0.08, abs=0.02)


def test_the_ekf_fits_the_estimator_interface():
    from memoguard.sim.physics.ekf import LocalizationEKF
    scene = build_scene(uniform_scenario(LAYOUTS["Linear_Corridor"], 2.0, "none"))
    data = start_sim(scene, "Corridor_A", _facing(scene, "Corridor_A", "Safe_WP"))
    ekf = LocalizationEKF(planar_pose(data, scene.handles), 0.9)
    t = drive_edge(scene, data, "Corridor_A", "Safe_WP", pose_estimator=ekf)
    assert t.success and math.dist(ekf.pose()[:2], planar_pose(data, scene.handles)[:2]) < 0.1


def test_every_failed_drive_is_the_step_failure_of_the_same_name_and_only_timeout_is_unrecoverable():
    assert DriveOutcome.SUCCESS.failure is None and not DriveOutcome.SUCCESS.recoverable
    for outcome in set(DriveOutcome) - {DriveOutcome.SUCCESS}:
        assert outcome.failure is FailureReason(outcome.value)
        assert outcome.recoverable is (outcome is not DriveOutcome.TIMEOUT)
    assert json.dumps({"outcome": DriveOutcome.NO_PASSAGE}) == '{"outcome": "no_passage"}'  # tables keep their strings


def test_the_robot_must_start_in_the_source_room():
    scene = build_scene(uniform_scenario(LAYOUTS["Linear_Corridor"], 2.0, "none"))
    data = start_sim(scene, "Hallway")
    with pytest.raises(MemoGuardError, match="not in Base's room"):
        drive_edge(scene, data, "Base", "Hallway")
    with pytest.raises(MemoGuardError, match="no corridor"):
        drive_edge(scene, data, "Hallway", "Corridor_C")


def test_waiting_charges_on_the_safe_waypoint_pad_only():
    scene = build_scene(uniform_scenario(LAYOUTS["Linear_Corridor"], 2.0, "none"))
    data = start_sim(scene, "Corridor_A", _facing(scene, "Corridor_A", "Safe_WP"))
    assert drive_edge(scene, data, "Corridor_A", "Safe_WP").success
    charged = wait_at_node(scene, data, "Safe_WP")
    assert charged.on_pad and charged.sim_time_s == pytest.approx(CFG.wait_duration_s)
    assert -charged.energy_units == pytest.approx(SimConfig().recovery_amount, rel=0.1)
    idle = wait_at_node(scene, start_sim(scene, "Base"), "Base")
    assert not idle.on_pad and idle.energy_j == pytest.approx(CFG.hotel_power_w * CFG.wait_duration_s, rel=0.05)


def test_a_traversal_continues_from_where_the_last_one_left_the_robot():
    scene = build_scene(uniform_scenario(LAYOUTS["Long_Return_Cost"], 3.0, "none"))
    data = start_sim(scene, "Base")
    route = ["Base", "Hallway", "Corridor_A", "Corridor_B", "Corridor_C", "Safe_WP"]
    times = [drive_edge(scene, data, u, v).sim_time_s for u, v in zip(route, route[1:])]
    assert _at(scene, data, "Safe_WP", 2 * CFG.arrive_tolerance_m)
    assert data.time == pytest.approx(sum(times), abs=1e-6)


def test_no_progress_is_detected_as_stuck_and_arrival_is_judged_on_the_pose_source():
    """An estimate frozen at the start: the robot drives, sees no progress, backs off and retries,
    then gives up; coming back it believes itself home at once (so end_node is where it *thinks*
    it is, which is why the world's EKF matters)."""
    scene = build_scene(uniform_scenario(LAYOUTS["Linear_Corridor"], 2.0, "none"))
    data = start_sim(scene, "Base")
    frozen = _BiasedTruth(scene, start_sim(scene, "Base"), (0.0, 0.0))  # reads a copy that never moves
    t = drive_edge(scene, data, "Base", "Hallway", pose_estimator=frozen)
    assert t.outcome is DriveOutcome.STUCK and t.end_node == "Base"
    assert t.sim_time_s > (CFG.unstick_attempts + 1) * CFG.stuck_window_s
    assert not _at(scene, data, "Base", 0.3)


class _DraggedHeading(_BiasedTruth):
    """Ground truth with the heading off by `yaw_error` until the robot backs off: what the EKF does when
    beams on debris lying against a wall pass its gate and drag the heading, and how standing back
    from the debris re-localizes it. Steering by it, the robot maps the walls as debris."""

    def __init__(self, scene, data, yaw_error):
        super().__init__(scene, data, (0.0, 0.0))
        self.yaw_error = yaw_error

    def predict(self, d_left_rad, d_right_rad):
        super().predict(d_left_rad, d_right_rad)
        if d_left_rad < 0 and d_right_rad < 0:
            self.yaw_error = 0.0

    def pose(self):
        x, y, th = super().pose()
        return x, y, th + self.yaw_error


def _debris_drive(cfg, yaw_error):
    scene = build_scene(uniform_scenario(LAYOUTS["Linear_Corridor"], 3.0, "partial_blockage"),
                        np.random.default_rng(0), cfg)
    data = start_sim(scene, "Corridor_A", _facing(scene, "Corridor_A", "Corridor_B"))
    return drive_edge(scene, data, "Corridor_A", "Corridor_B", pose_estimator=_DraggedHeading(scene, data, yaw_error))


def test_a_map_polluted_from_a_drifted_heading_is_recovered_and_the_debris_passed():
    """The first approach, steered by a heading 11 degrees off, maps a wall as debris and finds no way
    through; the recovery backs off (re-localizing), clears the map ahead and the re-approach passes."""
    given_up = _debris_drive(replace(CFG, recovery_attempts=0), 0.2)
    assert given_up.outcome in (DriveOutcome.BLOCKED, DriveOutcome.NO_PASSAGE) and given_up.end_node == "Corridor_A"
    assert given_up.recoveries == 0
    t = _debris_drive(CFG, 0.2)
    assert t.success and t.end_node == "Corridor_B"
    assert 1 <= t.recoveries <= CFG.recovery_attempts


def test_a_barrier_is_approached_a_bounded_number_of_times_never_crossed_and_reported_blocked():
    nose = CFG.chassis_offset_x_m + CFG.chassis_half_m[0]
    times = {}
    for attempts in (0, CFG.recovery_attempts):
        scene = build_scene(uniform_scenario(LAYOUTS["Linear_Corridor"], 3.0, "blocked"), None,
                            replace(CFG, recovery_attempts=attempts))
        (barrier,) = [b for b in scene.obstacles if b.edge == frozenset(("Corridor_A", "Corridor_B"))]
        (ax, ay), (bx, by) = scene.node_position("Corridor_A"), scene.node_position("Corridor_B")
        ex, ey = (bx - ax) / math.hypot(bx - ax, by - ay), (by - ay) / math.hypot(bx - ax, by - ay)
        barrier_s = (barrier.center[0] - ax) * ex + (barrier.center[1] - ay) * ey
        data = start_sim(scene, "Corridor_A", _facing(scene, "Corridor_A", "Corridor_B"))
        reach = []  # how far along the corridor the true chassis nose got, every tick

        def sensor(pose, now):
            reach.append((pose[0] - ax) * ex + (pose[1] - ay) * ey + nose)
            return []
        t = drive_edge(scene, data, "Corridor_A", "Corridor_B", pose_estimator=_BiasedTruth(scene, data, (0.0, 0.0)),
                       landmark_sensor=sensor)
        assert barrier.kind == "barrier"
        assert t.outcome is DriveOutcome.BLOCKED and t.end_node == "Corridor_A" and t.recoveries == attempts
        assert max(reach) < barrier_s - CFG.barrier_thickness_m / 2
        assert _at(scene, data, "Corridor_A", 2 * CFG.arrive_tolerance_m)
        times[attempts] = t.sim_time_s
    assert times[CFG.recovery_attempts] > times[0]  # every approach is driven, and only that many
