"""Physical edge traversal: drive the robot from one node's room to a neighbour's, or fail and back out.

This module steps the physics (one control period per `mj_step(m, d, nstep)` chunk) and runs the
control loop; its parts live beside it: the leg planner (`drive_plan`), the debris map (`drive_map`),
wheel commands (`drive_control`), wall fixes (`drive_localize`), failure and recovery (`drive_recovery`).
A failed edge ends backing out to the source node (turning round is only safe in a room), so a
traversal always ends in a room. The controller steers by a `PoseEstimator` when given, else by ground
truth; terrain and energy always use the true state. The encoders are read every tick from the wheel
joints; every `scan_every_ticks` ticks the range fan is read and matched (`perception.RangeFan`, MuJoCo's
ray casts in C) and the estimator gets the scan's beacon detections and wall fixes in one call. The
physics steps with the model's sensors off; a scan evaluates them.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import mujoco

from memoguard.errors import MemoGuardError
from memoguard.sim.physics.battery import hotel_energy_j, motor_energy_j, pad_energy_j, to_units
from memoguard.sim.physics.drive_control import WheelController, approach_speed, heading_error, turn_rate
from memoguard.sim.physics.drive_localize import PoseEstimator, WallFixes
from memoguard.sim.physics.drive_map import DebrisMap
from memoguard.sim.physics.drive_outcome import DriveOutcome
from memoguard.sim.physics.drive_plan import Leg
from memoguard.sim.physics.drive_recovery import StallMonitor, approach
from memoguard.sim.physics.perception import SENSOR_OFF
from memoguard.sim.physics.robot import check_healthy, place_robot, planar_pose
from memoguard.sim.physics.scene import Scene, TerrainPatch
from memoguard.sim.physics.sensing import ROUNDING_M

_DIVERGED = tuple(int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
                                   mujoco.mjtWarning.mjWARN_BADQPOS))
"""MuJoCo resets a diverged simulation (NaN/Inf) to time 0 and goes on: a drive that kept stepping would
never reach its timeout, so one of these warnings ends it at once."""

LandmarkSensor = Callable[[tuple[float, float, float], float], Sequence[Any]]
"""(true pose, sim time) -> this scan's beacon observations (e.g. `sim.physics.sensing.BeaconReceiver.sense`
over the scene's beacons in the local visibility, with the trial's draws); may be empty."""


@dataclass(frozen=True)
class Traversal:
    source: str
    target: str
    outcome: DriveOutcome
    """Success, or why the edge failed (the robot then backed out)."""
    end_node: str | None
    """target on success, source after a failure; None only if the drive back failed too (stranded)."""
    sim_time_s: float
    distance_m: float
    """Path length of the chassis, both ways when the edge failed."""
    energy_j: float
    """Battery energy drawn: motors (through the driver, regeneration policy applied) plus hotel load."""
    energy_units: float
    min_clearance_m: float
    """Smallest sensed distance from the chassis footprint to a wall or obstacle (range fan)."""
    final_pose: tuple[float, float, float]
    physics_steps: int
    recoveries: int
    """Failed approaches recovered (back off, re-localize, clear, re-approach), at most `recovery_attempts`."""
    wall_time_s: float = field(compare=False)
    """Host time spent, for real-time-factor and physics-rate measurements (not deterministic)."""

    @property
    def success(self) -> bool:
        return self.outcome is DriveOutcome.SUCCESS


@dataclass(frozen=True)
class Wait:
    """A stationary wait (wait_for_recovery): hotel drain, minus pad charge when on the Safe_WP pad."""

    node: str
    on_pad: bool
    sim_time_s: float
    energy_j: float
    """Net battery energy drawn (negative when the pad charged the battery)."""
    energy_units: float


def start_sim(scene: Scene, node: str, yaw: float = 0.0) -> mujoco.MjData:
    """Fresh simulation state with the robot at rest in `node`'s room."""
    data = mujoco.MjData(scene.model)
    x, y = scene.node_position(node)
    place_robot(scene.model, data, scene.handles, x, y, yaw, scene.cfg)
    return data


class _Driver:
    """One traversal: the physics stepped one control period at a time (energy, distance, sensing and
    odometry booked), and `run_leg`, the control loop of one approach."""

    def __init__(self, scene: Scene, data: mujoco.MjData, estimator: PoseEstimator | None,
                 sensor: LandmarkSensor | None):
        self.scene, self.m, self.d, self.cfg, self.h = scene, scene.model, data, scene.cfg, scene.handles
        self.estimator, self.sensor = estimator, sensor
        cfg = self.cfg
        self.control = WheelController(cfg)
        self.debris = DebrisMap(cfg, self.h)
        self.walls = None if estimator is None else WallFixes(scene, estimator)
        self.nstep = cfg.control_substeps
        self.opt = self.m.opt
        self.warnings = data.warning.number
        """A live view of MuJoCo's warning counters."""
        self.dt = cfg.control_dt_s
        self.energy_j = 0.0
        self.distance = 0.0
        self.steps = 0
        self.terrain_force = -1.0
        self.patch: TerrainPatch | None = None
        self.bare = (0.0, 0.0, -1.0)
        """(x, y, r): off every terrain patch within r of (x, y) (the smooth floor of a room)."""
        self.scan_every, self.ticks = cfg.scan_every_ticks, 0
        self.scanning = True
        """Whether the range fan reported this tick (`ranges` holds this tick's readings)."""
        self.fan = scene.range_fan
        self.opt.disableflags |= SENSOR_OFF
        self.ranges = self.fan.scan(data)
        self.true_pose = planar_pose(data, self.h)
        self.wheel_q = (float(data.qpos[self.h.wheel_qpos[0]]), float(data.qpos[self.h.wheel_qpos[1]]))
        self.wheel_speed = (float(data.qvel[self.h.wheel_dof[0]]), float(data.qvel[self.h.wheel_dof[1]]))

    # --- physics and sensing -----------------------------------------------------------------
    def _set_terrain(self, x: float, y: float) -> None:
        patch, bare = self.patch, self.bare
        if patch is not None and patch.contains(x, y):
            return
        if patch is None and abs(x - bare[0]) + abs(y - bare[1]) < bare[2]:  # still clear of every patch
            return
        self.patch = self.scene.terrain_patch_at(x, y)
        if self.patch is None:
            self.bare = (x, y, min((p.clearance(x, y) for p in self.scene.terrain), default=math.inf) - ROUNDING_M)
        force = 0.0 if self.patch is None else self.patch.force_n
        if force != self.terrain_force:
            self.terrain_force = force
            torque = self.cfg.rolling_torque_nm(force)
            for dof in self.h.wheel_dof:
                self.m.dof_frictionloss[dof] = torque

    def _step(self, volts: tuple[float, float]) -> None:
        """Hold `volts` for one control period and book its energy, distance and sensing."""
        m, d, h, cfg, dt = self.m, self.d, self.h, self.cfg, self.dt
        q0 = self.wheel_q
        x0, y0 = self.true_pose[0], self.true_pose[1]
        self._set_terrain(x0, y0)
        d.ctrl[h.motors[0]] = volts[0]
        d.ctrl[h.motors[1]] = volts[1]
        warnings = self.warnings
        mujoco.mj_step(m, d, self.nstep)
        if warnings[_DIVERGED[0]] or warnings[_DIVERGED[1]] or warnings[_DIVERGED[2]]:
            raise RuntimeError(f"drive in {self.scene.scenario.id}: {check_healthy(d)} (the simulation diverged)")
        self.steps += self.nstep
        self.ticks += 1
        self.scanning = self.ticks % self.scan_every == 0
        self.wheel_q = (float(d.qpos[h.wheel_qpos[0]]), float(d.qpos[h.wheel_qpos[1]]))
        self.wheel_speed = (float(d.qvel[h.wheel_dof[0]]), float(d.qvel[h.wheel_dof[1]]))
        self.energy_j += (motor_energy_j(volts[0], self.wheel_q[0] - q0[0], dt, cfg)
                          + motor_energy_j(volts[1], self.wheel_q[1] - q0[1], dt, cfg)
                          + hotel_energy_j(dt, cfg))
        self.true_pose = planar_pose(d, h)
        self.distance += math.hypot(self.true_pose[0] - x0, self.true_pose[1] - y0)
        if self.scanning:
            self.ranges = self.fan.scan(d)
        if self.estimator is not None:  # the encoders read the wheel joints' angles
            self.estimator.predict(self.wheel_q[0] - q0[0], self.wheel_q[1] - q0[1])
            if self.scanning:
                beacons = () if self.sensor is None else self.sensor(self.true_pose, d.time)
                self.estimator.update_scan(beacons, self.walls.match(self.ranges))

    @property
    def sim_time(self) -> float:
        return self.d.time

    def pose(self) -> tuple[float, float, float]:
        return self.true_pose if self.estimator is None else self.estimator.pose()

    def tick(self, v: float, w: float) -> None:
        self._step(self.control.volts(v, w, self.wheel_speed))

    # --- control loop ---------------------------------------------------------------------------
    def run_leg(self, leg: Leg, timeout_s: float, attempts: int, from_room: bool = True) -> DriveOutcome:
        """Drive to the end of `leg` (backing up when `leg.reverse`) by pure pursuit of the planner's line,
        weaving through the gaps in the mapped debris.

        `from_room`: the robot starts in the source room, where it first turns in place to face the leg.
        """
        cfg = self.cfg
        self.debris.remap(leg)  # debris mapped on an earlier leg (the way out, when coming back)
        sign = -1.0 if leg.reverse else 1.0
        t_end = self.d.time + timeout_s
        aligning = from_room and not leg.reverse  # turning in place is only safe in a room
        stall = StallMonitor(cfg, attempts, self.d.time)
        self.control.reset()
        while True:
            now = self.d.time
            pose = self.pose()
            if self.scanning:
                self.debris.add_scan(leg, pose, self.ranges)
            s, d = leg.to_local(pose[0], pose[1])
            remaining = leg.length - s
            if remaining < cfg.arrive_tolerance_m:
                return DriveOutcome.SUCCESS
            if now > t_end:
                return DriveOutcome.TIMEOUT
            target_d, gap, near = leg.plan(s, d)
            err = heading_error(leg, pose, remaining, d, target_d, cfg)
            if aligning and abs(err) < cfg.align_tolerance_rad:
                aligning = False
            w = turn_rate(err, cfg)
            if stall.reversing(now):
                v_goal, w = -cfg.slow_speed_mps, 0.0
            elif aligning or abs(err) > cfg.turn_in_place_rad:
                v_goal = 0.0
            else:
                v_goal = approach_speed(err, remaining, near, gap, cfg)
            failed = stall.check(now, s, gap, v_goal, leg)
            if failed is not None:
                return failed
            self.tick(sign * self.control.ramp(v_goal), w)

    def hold(self, duration_s: float) -> None:
        """Brake to rest and stay there: wheel speed references at zero for `duration_s`; the range fan
        keeps feeding wall fixes to the estimator."""
        self.control.reset()
        for _ in range(max(1, round(duration_s / self.dt))):
            self.tick(0.0, 0.0)


def _require_in_room(scene: Scene, data: mujoco.MjData, node: str, what: str) -> None:
    x, y, _ = planar_pose(data, scene.handles)
    nx, ny = scene.node_position(node)
    if math.hypot(x - nx, y - ny) > scene.layout.room_radius(node):
        raise MemoGuardError(f"{what}: the robot is not in {node}'s room (it is at {x:.2f}, {y:.2f})")


def drive_edge(scene: Scene, data: mujoco.MjData, source: str, target: str,
               pose_estimator: PoseEstimator | None = None,
               landmark_sensor: LandmarkSensor | None = None) -> Traversal:
    """Drive from `source`'s room to `target`'s along their corridor, or fail and back out to `source`.

    `data` is the live simulation (the robot should be in `source`'s room); it is advanced in place.
    With `pose_estimator` the controller steers by its estimate (fed wheel odometry every control
    step and `landmark_sensor`'s observations), else by ground truth.
    """
    corridor = scene.corridor(source, target)
    cfg = scene.cfg
    _require_in_room(scene, data, source, f"drive {source}->{target}")
    wall0 = time.perf_counter()
    t0 = data.time
    drv = _Driver(scene, data, pose_estimator, landmark_sensor)
    timeout = cfg.timeout_factor * (corridor.length_m / cfg.cruise_speed_mps + cfg.manoeuvre_time_s) + cfg.timeout_margin_s
    outcome, recoveries = approach(drv, Leg.along(scene, corridor, source), timeout)
    end_node: str | None = target
    if outcome is not DriveOutcome.SUCCESS:
        back = drv.run_leg(Leg.along(scene, corridor, target, reverse=True), timeout, cfg.return_unstick_attempts)
        end_node = source if back is DriveOutcome.SUCCESS else None
    drv.hold(cfg.settle_s)
    problem = check_healthy(data)
    if problem:
        raise RuntimeError(f"drive {source}->{target} in {scene.scenario.id}: {problem}")
    return Traversal(source=source, target=target, outcome=outcome, end_node=end_node,
                     sim_time_s=data.time - t0, distance_m=drv.distance, energy_j=drv.energy_j,
                     energy_units=to_units(drv.energy_j, cfg), min_clearance_m=drv.debris.min_clearance,
                     final_pose=drv.true_pose, physics_steps=drv.steps, recoveries=recoveries,
                     wall_time_s=time.perf_counter() - wall0)


def wait_at_node(scene: Scene, data: mujoco.MjData, node: str, duration_s: float | None = None) -> Wait:
    """Stand still for one wait_for_recovery step; on the Safe_WP pad the battery charges."""
    cfg = scene.cfg
    _require_in_room(scene, data, node, f"wait at {node}")
    duration_s = cfg.wait_duration_s if duration_s is None else duration_s
    drv = _Driver(scene, data, None, None)
    x, y, _ = drv.true_pose
    on_pad = scene.on_charging_pad(x, y)
    t0 = data.time
    drv.hold(duration_s)
    if on_pad:
        drv.energy_j -= pad_energy_j(data.time - t0, cfg)
    problem = check_healthy(data)
    if problem:
        raise RuntimeError(f"wait at {node} in {scene.scenario.id}: {problem}")
    return Wait(node=node, on_pad=on_pad, sim_time_s=data.time - t0, energy_j=drv.energy_j,
                energy_units=to_units(drv.energy_j, cfg))
