"""Physical edge traversal: drive the robot from one node's room to a neighbour's, or fail and come back.

A 50 Hz controller runs over physics stepped in chunks (`mj_step(m, d, nstep)`): it follows the
corridor centre line by pure pursuit, maps debris from the rangefinder fan onto a 5 cm grid, weaves
through the gaps it finds, and fails an approach when no passable gap exists (blocked / no_passage) or
when progress stalls despite backing up (stuck). A failed approach is recovered as Nav2 does, a bounded
number of times (back off, re-localize standing still, clear the map ahead, re-approach); the edge
fails when the last approach does, or on timeout, and the robot then backs out along the mapped
corridor to the source node (turning round is only safe in a room), so a traversal always ends in
a room. The pose it steers by comes from a `PoseEstimator` (the EKF) when one is given, else from
ground truth; terrain resistance and energy always use the true state. The wheel encoders and
speeds are read every control tick (they are the joints' state); the range fan and the beacon
detector report every `scan_every_ticks` ticks (`PhysicsConfig.scan_hz`), and only then are MuJoCo's
sensors (the fan's ray casts) evaluated and the wall fixes, debris mapping and beacon fixes done.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, Sequence

import mujoco
import numpy as np

from memoguard.errors import MemoGuardError
from memoguard.sim.physics.battery import hotel_energy_j, motor_energy_j, pad_energy_j, to_units
from memoguard.sim.geometry.layout import Corridor
from memoguard.sim.physics.settings import PhysicsConfig
from memoguard.sim.physics.robot import check_healthy, place_robot, planar_pose
from memoguard.sim.physics.scene import Scene, TerrainPatch
from memoguard.sim.physics.sensing import ROUNDING_M, WallObservation, wrap_angle

OUTCOMES = ("success", "blocked", "no_passage", "stuck", "timeout")
"""`blocked`: a full-width obstacle was seen across the corridor (a barrier: evidence it is closed);
`no_passage`: the mapped debris left no gap the planner could fit, though nothing spans the width."""
RECOVERABLE = ("blocked", "no_passage", "stuck")
"""Failed approaches that a recovery (back off, re-localize, clear the map ahead, re-approach) may undo:
what the robot mapped or pressed against, seen from a pose that may have drifted. A timeout is not."""
_SENSOR_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
_DIVERGED = tuple(int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
                                   mujoco.mjtWarning.mjWARN_BADQPOS))
"""MuJoCo resets a diverged simulation (NaN/Inf) to time 0 and goes on: a drive that kept stepping would
never reach its timeout, so one of these warnings ends it at once."""
_START_CELLS = 2
"""The planner starts from the robot's lateral cell +- this many (it may be between cells)."""
_START_WINDOW = (1 << (2 * _START_CELLS + 1)) - 1


class PoseEstimator(Protocol):
    """What the controller steers by; `sim.physics.ekf.LocalizationEKF` fits. Angles in radians, metres."""

    def predict(self, d_left_rad: float, d_right_rad: float) -> None:
        """One control tick of wheel odometry: the encoders' angle change (an adapter may add slip)."""

    def update(self, observations: Sequence[Any]) -> Any:
        """This tick's landmark observations, as produced by the `LandmarkSensor` given to `drive_edge`."""

    def update_walls(self, observations: Sequence[WallObservation]) -> Any:
        """This tick's rangefinder beams that hit the corridor's side walls (ranges to known lines)."""

    def pose(self) -> tuple[float, float, float]:
        """Current (x, y, yaw) estimate."""


LandmarkSensor = Callable[[tuple[float, float, float], float], Sequence[Any]]
"""(true pose, sim time) -> this tick's beacon observations (e.g. `sim.physics.sensing.sense_landmarks`
bound to the scene's beacons, the local visibility and a seeded generator); may be empty."""


@dataclass(frozen=True)
class Traversal:
    source: str
    target: str
    outcome: str
    """success, or why the edge failed: blocked / no_passage / stuck / timeout (the robot then backed out)."""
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
        return self.outcome == "success"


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


class _Leg:
    """One straight drive between two node centres, in corridor coordinates (s along, d to the left),
    with the weaving planner's occupancy: for every 10 cm slice along the leg, a bitmask of the
    5 cm lateral cells where the robot centre would bring its footprint too close to sensed debris."""

    def __init__(self, origin: tuple[float, float], target: tuple[float, float], half_width: float,
                 span: tuple[float, float], cfg: PhysicsConfig, reverse: bool = False):
        self.origin, self.reverse = origin, reverse
        self.length = math.dist(origin, target)
        self.e = ((target[0] - origin[0]) / self.length, (target[1] - origin[1]) / self.length)
        self.half_width = half_width
        self.span = span
        """Where the corridor proper begins and ends along the leg (the rooms' walls)."""
        self.ds, self.dd = cfg.plan_slice_m, cfg.obstacle_cell_m
        self.c = round((half_width - cfg.wall_inflation_m) / self.dd)
        self.full = (1 << (2 * self.c + 1)) - 1
        self.occ = [0] * (int(self.length / self.ds) + 2)
        front = cfg.chassis_offset_x_m + cfg.chassis_half_m[0]
        back = cfg.chassis_half_m[0] - cfg.chassis_offset_x_m
        if reverse:  # backing up: the rear leads
            front, back = back, front
        self.ext = (front + cfg.obstacle_margin_m, back + cfg.obstacle_margin_m,
                    cfg.chassis_half_m[1] + cfg.obstacle_margin_m)
        self.first, self.last = len(self.occ), -1
        self.horizon = round(cfg.plan_horizon_m / self.ds)
        self.lookahead = round(cfg.lookahead_m / self.ds)
        self.slow = round(cfg.slow_distance_m / self.ds)
        self.escape = math.ceil(self.ext[1] / self.ds)
        self.run_up = 2 * self.c * self.ds
        """Length the planner needs to shift across the whole usable width, one cell per slice."""

    def clear(self) -> None:
        """Forget every mapped point."""
        self.occ = [0] * len(self.occ)
        self.first, self.last = len(self.occ), -1

    def to_local(self, x: float, y: float) -> tuple[float, float]:
        dx, dy = x - self.origin[0], y - self.origin[1]
        return dx * self.e[0] + dy * self.e[1], dy * self.e[0] - dx * self.e[1]

    def add_point(self, ls: float, ld: float) -> None:
        """Mark the centre positions from which the footprint (+ margin) would touch debris at (ls, ld)."""
        front, back, side = self.ext
        i_lo = max(0, math.ceil((ls - front) / self.ds))
        i_hi = min(len(self.occ) - 1, math.floor((ls + back) / self.ds))
        j_lo = max(0, math.ceil((ld - side) / self.dd + self.c))
        j_hi = min(2 * self.c, math.floor((ld + side) / self.dd + self.c))
        if i_lo > i_hi or j_lo > j_hi:
            return
        mask = ((1 << (j_hi - j_lo + 1)) - 1) << j_lo
        for i in range(i_lo, i_hi + 1):
            self.occ[i] |= mask
        self.first, self.last = min(self.first, i_lo), max(self.last, i_hi)

    def spans_width(self, s_from: float, s_to: float) -> bool:
        """Whether some slice between the two distances is occupied across the whole corridor (a barrier)."""
        lo = max(0, round(s_from / self.ds))
        hi = min(len(self.occ) - 1, round(s_to / self.ds))
        return any(self.occ[i] == self.full for i in range(lo, hi + 1))

    def plan(self, s: float, d: float) -> tuple[float, float | None, bool]:
        """(lateral target at the look-ahead, distance to the first impassable slice or None, debris near).

        Forward pass: lateral cells reachable from the robot moving at most one cell per slice, up
        to the horizon or the first slice with none; backward pass: of those, the cells at the
        look-ahead slice from which the last reachable slice is still reachable. The target is the
        one nearest the centre line, so the robot closes in on a blockage along a feasible path.
        """
        occ, full = self.occ, self.full
        i0 = min(len(occ) - 1, max(0, round(s / self.ds)))
        i_end = min(len(occ) - 1, i0 + self.horizon)
        if self.last < i0 or self.first > i_end:
            return 0.0, None, False
        near = self.first <= i0 + self.slow
        j0 = min(2 * self.c, max(0, round(d / self.dd + self.c)))
        cur = full & ~occ[i0] & (_START_WINDOW << j0 >> _START_CELLS)
        escape = 0
        if not cur:  # too close to something (squeezing past, or turned round beside it): drive out
            cur, escape = 1 << j0, self.escape
        reach = [cur]
        gap = None
        for i in range(i0 + 1, i_end + 1):
            free = ~occ[i] | (reach[0] if i - i0 <= escape else 0)
            cur = (cur | cur << 1 | cur >> 1) & full & free
            if not cur:
                gap = i * self.ds - s
                break
            reach.append(cur)
        k_la = min(self.lookahead, len(reach) - 1)
        ok = reach[-1]
        for k in range(len(reach) - 2, k_la - 1, -1):
            ok = reach[k] & (ok | ok << 1 | ok >> 1)
        c = self.c
        first, second = (1, -1) if j0 > c else (-1, 1)  # equal offsets: prefer the robot's side
        for off in range(c + 1):
            for j in (c + first * off, c + second * off):
                if ok >> j & 1:
                    return (j - c) * self.dd, gap, near
        raise AssertionError("the look-ahead slice always has a reachable cell")


class _Driver:
    """State of one traversal; `run_leg` is the control loop."""

    def __init__(self, scene: Scene, data: mujoco.MjData, estimator: PoseEstimator | None,
                 sensor: LandmarkSensor | None):
        self.scene, self.m, self.d, self.cfg, self.h = scene, scene.model, data, scene.cfg, scene.handles
        self.estimator, self.sensor = estimator, sensor
        cfg = self.cfg
        self.nstep = cfg.control_substeps
        self.opt = self.m.opt
        self.warnings = data.warning.number
        """A live view of MuJoCo's warning counters."""
        self.dt = cfg.control_dt_s
        self.cells: set[tuple[int, int]] = set()
        self.energy_j = 0.0
        self.distance = 0.0
        self.min_clearance = math.inf
        self.steps = 0
        self.integ = [0.0, 0.0]
        self.v_cmd = 0.0
        self.terrain_force = -1.0
        self.patch: TerrainPatch | None = None
        self.bare = (0.0, 0.0, -1.0)
        """(x, y, r): off every terrain patch within r of (x, y) (the smooth floor of a room)."""
        self.front_x = cfg.chassis_offset_x_m + cfg.chassis_half_m[0]
        self.back_x = cfg.chassis_half_m[0] - cfg.chassis_offset_x_m
        self.half_w = cfg.chassis_half_m[1]
        self.kg = cfg.wheel_torque_constant
        self._beam_dirs = np.array([[[cx] for cx, _ in self.h.range_dirs], [[cy] for _, cy in self.h.range_dirs]])
        self._beam_normals = np.array([[[-cy] for _, cy in self.h.range_dirs], [[cx] for cx, _ in self.h.range_dirs]])
        """(2, beams, 1): beam directions u and their left normals; u turned by θ is cos θ u + sin θ normal."""
        self._beam_angle = [math.atan2(cy, cx) for cx, cy in self.h.range_dirs]
        self.scan_every, self.ticks = cfg.scan_every_ticks, 0
        self.scanning = True
        """Whether the range fan reported this tick (`sd` holds this tick's readings)."""
        self._sense()
        self.true_pose = planar_pose(data, self.h)
        self.wheel_q = (float(data.qpos[self.h.wheel_qpos[0]]), float(data.qpos[self.h.wheel_qpos[1]]))
        self.wheel_speed = (float(data.qvel[self.h.wheel_dof[0]]), float(data.qvel[self.h.wheel_dof[1]]))

    # --- physics and sensing -----------------------------------------------------------------
    def _sense(self) -> None:
        mujoco.mj_sensorPos(self.m, self.d)
        mujoco.mj_sensorVel(self.m, self.d)
        self.sd = self.d.sensordata.tolist()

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
        opt, warnings = self.opt, self.warnings
        opt.disableflags |= _SENSOR_OFF  # sensors are read once per control step, below
        mujoco.mj_step(m, d, self.nstep)
        opt.disableflags &= ~_SENSOR_OFF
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
            self._sense()
        if self.estimator is not None:  # the encoders read the wheel joints' angles
            self.estimator.predict(self.wheel_q[0] - q0[0], self.wheel_q[1] - q0[1])
            if self.sensor is not None and self.scanning:
                self.estimator.update(self.sensor(self.true_pose, d.time))

    def pose(self) -> tuple[float, float, float]:
        return self.true_pose if self.estimator is None else self.estimator.pose()

    def _volts(self, v: float, w: float) -> tuple[float, float]:
        """Unicycle command -> wheel speed references -> voltages (back-EMF feed-forward + PI, current limit)."""
        cfg = self.cfg
        half_track, r = cfg.wheel_track_m / 2, cfg.wheel_radius_m
        kg, lim, ilim = self.kg, cfg.current_limit_a * cfg.motor_resistance_ohm, cfg.wheel_speed_integral_limit_rad
        out = []
        for i, ref in enumerate(((v - w * half_track) / r, (v + w * half_track) / r)):
            speed = self.wheel_speed[i]
            err = ref - speed
            self.integ[i] = max(-ilim, min(ilim, self.integ[i] + err * self.dt))
            volt = kg * ref + cfg.wheel_speed_kp * err + cfg.wheel_speed_ki * self.integ[i]
            emf = kg * speed
            volt = max(emf - lim, min(emf + lim, volt))
            out.append(max(-cfg.supply_voltage_v, min(cfg.supply_voltage_v, volt)))
        return out[0], out[1]

    def _wall_fix(self) -> None:
        """Match every beam against the map's walls from the estimated pose and feed the estimator the
        ones that hit a wall: ranges to known lines (corridor sides, room walls, any heading). In a
        corridor they pin the offset and heading; a room's walls also pin where along the corridor the
        robot has stopped. A beam that hits debris reads short and fails the estimator's gate.

        Every beam is matched against every wall face near the sensor at once (one numpy expression
        per quantity, beams x faces); beams without a reading are dropped afterwards. Only on scan ticks."""
        if self.estimator is None or not self.scanning:
            return
        sd, h, cutoff = self.sd, self.h, self.cfg.rangefinder_cutoff_m
        adr = h.range_adr
        beams = [k for k in range(h.n_ranges) if 0.0 <= sd[adr + k] < cutoff]
        if not beams:
            return
        faces = self.scene.face_map
        x, y, th = self.estimator.pose()
        c, s = math.cos(th), math.sin(th)
        ox, oy = h.range_origin
        px, py = x + c * ox - s * oy, y + s * ox + c * oy
        near, table = faces.near(px, py, 2 * cutoff)
        if not near:
            return
        ab0, ab1 = table[:, 2], table[:, 3]
        ap0, ap1 = table[:, 0] - px, table[:, 1] - py
        ux, uy = c * self._beam_dirs + s * self._beam_normals  # beams turned by the heading, (beams, 1) each
        # every beam against every nearby face at once: (beams, faces)
        denom = ux * ab1 - uy * ab0
        with np.errstate(divide="ignore", invalid="ignore"):
            dist = (ap0 * ab1 - ap1 * ab0) / denom
            t = (ap0 * uy - ap1 * ux) / denom
        hit = (np.abs(denom) > 1e-9) & (dist > 0) & (t >= 0) & (t <= 1)
        nearest = np.argmin(np.where(hit, dist, np.inf), axis=1).tolist()
        any_hit, lines, angles = hit.any(axis=1).tolist(), faces.lines, self._beam_angle
        walls = [WallObservation((ox, oy), angles[k], *lines[near[nearest[k]]], sd[adr + k])
                 for k in beams if any_hit[k]]
        if walls:
            self.estimator.update_walls(walls)

    # --- obstacle map --------------------------------------------------------------------------
    def _map_ranges(self, leg: _Leg, pose: tuple[float, float, float]) -> None:
        """Beam hits that are not mapped walls become debris cells; also track sensed clearance. Only on scan ticks."""
        if not self.scanning:
            return
        cfg, h, sd = self.cfg, self.h, self.sd
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        ox, oy = h.range_origin
        cutoff, cell = cfg.rangefinder_cutoff_m, cfg.obstacle_cell_m
        inner = leg.half_width - cfg.wall_tolerance_m
        lo, hi = leg.span
        (x0, y0), (ex, ey) = leg.origin, leg.e
        adr, front, half_w = h.range_adr, self.front_x, self.half_w
        for k, (cx, cy) in enumerate(h.range_dirs):
            r = sd[adr + k]
            if r < 0.0 or r >= cutoff:
                continue
            bx, by = ox + r * cx, oy + r * cy
            if r - half_w < self.min_clearance:  # the footprint is within half_w of the sensor origin
                clearance = math.hypot(max(0.0, bx - front), max(0.0, abs(by) - half_w))
                if clearance < self.min_clearance:
                    self.min_clearance = clearance
            dx, dy = x + bx * c - by * s - x0, y + bx * s + by * c - y0
            ls, ld = dx * ex + dy * ey, dy * ex - dx * ey
            if lo < ls < hi and -inner < ld < inner:
                key = (round((dx + x0) / cell), round((dy + y0) / cell))
                if key not in self.cells:
                    self.cells.add(key)
                    leg.add_point(*leg.to_local(key[0] * cell, key[1] * cell))

    # --- control loop ---------------------------------------------------------------------------
    def run_leg(self, leg: _Leg, timeout_s: float, attempts: int, from_room: bool = True) -> str:
        """Drive to the end of `leg` (backing up when `leg.reverse`); returns an outcome of OUTCOMES.

        `from_room`: the robot starts in the source room, where it first turns in place to face the leg.
        """
        cfg, dt = self.cfg, self.dt
        self._remap(leg)  # debris mapped on an earlier leg (the way out, when coming back)
        sign = -1.0 if leg.reverse else 1.0
        yaw_e = math.atan2(leg.e[1], leg.e[0]) + (math.pi if leg.reverse else 0.0)
        t_end = self.d.time + timeout_s
        aligning = from_room and not leg.reverse  # turning in place is only safe in a room
        reverse_until = blocked_since = -1.0
        ref_s, ref_t = -math.inf, self.d.time
        self.integ = [0.0, 0.0]
        self.v_cmd = 0.0
        while True:
            now = self.d.time
            self._wall_fix()
            pose = self.pose()
            self._map_ranges(leg, pose)
            s, d = leg.to_local(pose[0], pose[1])
            remaining = leg.length - s
            if remaining < cfg.arrive_tolerance_m:
                return "success"
            if now > t_end:
                return "timeout"
            target_d, gap, near = leg.plan(s, d)
            aim = (remaining, -d) if remaining < cfg.lookahead_m else (cfg.lookahead_m, target_d - d)
            err = wrap_angle(yaw_e + math.atan2(aim[1], aim[0]) - pose[2])  # of the leading end
            if aligning and abs(err) < cfg.align_tolerance_rad:
                aligning = False
            w = max(-cfg.max_turn_rate_rps, min(cfg.max_turn_rate_rps, cfg.heading_gain * err))
            if now < reverse_until:
                v_goal, w = -cfg.slow_speed_mps, 0.0  # unstick: back off (pull forward when reversing)
            elif aligning or abs(err) > cfg.turn_in_place_rad:
                v_goal = 0.0
            else:
                v_goal = min(cfg.cruise_speed_mps * math.cos(err),
                             math.sqrt(cfg.max_accel_mps2 * remaining) + cfg.creep_speed_mps)
                if near:
                    v_goal = min(v_goal, cfg.slow_speed_mps)
                if gap is not None:
                    v_goal = min(v_goal, max(0.0, gap - cfg.blocked_stop_distance_m))
            # blocked: no feasible path, stopped in front of it long enough to have mapped it well
            if gap is not None and gap < cfg.blocked_stop_distance_m + cfg.plan_slice_m:
                if blocked_since < 0:
                    blocked_since = now
                elif now - blocked_since >= cfg.blocked_confirm_s:
                    return "blocked" if leg.spans_width(s, s + gap + cfg.plan_slice_m) else "no_passage"
            else:
                blocked_since = -1.0
            # stuck: commanded forward, no progress along the corridor over the window
            if s > ref_s + cfg.stuck_min_progress_m or v_goal <= cfg.creep_speed_mps or now < reverse_until:
                ref_s, ref_t = s, now
            elif now - ref_t > cfg.stuck_window_s:
                if attempts <= 0:
                    return "stuck"
                attempts -= 1
                reverse_until = now + cfg.unstick_reverse_s
            step = cfg.max_accel_mps2 * dt
            self.v_cmd += max(-step, min(step, v_goal - self.v_cmd))
            self._step(self._volts(sign * self.v_cmd, w))

    def hold(self, duration_s: float) -> None:
        """Brake to rest and stay there: wheel speed references at zero for `duration_s`; the range fan
        keeps feeding wall fixes to the estimator."""
        self.integ = [0.0, 0.0]
        for _ in range(max(1, round(duration_s / self.dt))):
            self._wall_fix()
            self._step(self._volts(0.0, 0.0))

    def recover(self, leg: _Leg) -> None:
        """Nav2-style recovery after a failed approach along `leg`: back off along the corridor, stand
        still `recovery_relocalize_s` for wall and beacon fixes, then clear the debris mapped ahead of the
        robot's rear (Nav2's clear-costmap: cells mapped from a drifted pose are the usual cause of a gap
        that is not there). The re-approach maps it again from the re-localized pose; what lies behind
        the robot stays mapped for the way back.

        The back-off is the planner's run-up across the corridor's usable width (it shifts one cell per
        slice), at least `recovery_backoff_m`, and never behind the source node: from there the
        re-approach can reach a gap on any line, not only one near where the last approach stopped."""
        cfg = self.cfg
        yaw_e = math.atan2(leg.e[1], leg.e[0]) + (math.pi if leg.reverse else 0.0)
        s_back = max(0.0, leg.to_local(*self.pose()[:2])[0] - max(cfg.recovery_backoff_m, leg.run_up))
        t_end = self.d.time + 2 * max(cfg.recovery_backoff_m, leg.run_up) / cfg.slow_speed_mps  # pinned: give up
        self.integ = [0.0, 0.0]
        self.v_cmd = 0.0
        while self.d.time < t_end and leg.to_local(*self.pose()[:2])[0] > s_back:
            self._wall_fix()
            w = max(-cfg.max_turn_rate_rps, min(cfg.max_turn_rate_rps,
                                                cfg.heading_gain * wrap_angle(yaw_e - self.pose()[2])))
            step = cfg.max_accel_mps2 * self.dt
            self.v_cmd += max(-step, min(step, cfg.slow_speed_mps - self.v_cmd))
            self._step(self._volts((1.0 if leg.reverse else -1.0) * self.v_cmd, w))
        self.hold(cfg.recovery_relocalize_s)
        s_rear = leg.to_local(*self.pose()[:2])[0] - leg.ext[1]
        cell = cfg.obstacle_cell_m
        ahead = {k for k in self.cells if leg.to_local(k[0] * cell, k[1] * cell)[0] > s_rear}
        self.cells -= ahead
        leg.clear()
        self._remap(leg)

    def _remap(self, leg: _Leg) -> None:
        """Mark every debris cell mapped so far on `leg`'s occupancy."""
        cell = self.cfg.obstacle_cell_m
        for cx, cy in self.cells:
            leg.add_point(*leg.to_local(cx * cell, cy * cell))


def _leg(scene: Scene, corridor: Corridor, frm: str, reverse: bool = False) -> _Leg:
    a, b = corridor.ends_from(frm)
    return _Leg(a, b, corridor.width_m / 2, scene.layout.corridor_span(corridor, frm), scene.cfg, reverse)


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
    leg = _leg(scene, corridor, source)
    outcome = drv.run_leg(leg, timeout, cfg.unstick_attempts)
    recoveries = 0
    while outcome in RECOVERABLE and recoveries < cfg.recovery_attempts:
        recoveries += 1
        drv.recover(leg)
        outcome = drv.run_leg(leg, timeout, cfg.unstick_attempts, from_room=False)
    end_node: str | None = target
    if outcome != "success":
        back = drv.run_leg(_leg(scene, corridor, target, reverse=True), timeout, cfg.return_unstick_attempts)
        end_node = source if back == "success" else None
    drv.hold(cfg.settle_s)
    problem = check_healthy(data)
    if problem:
        raise RuntimeError(f"drive {source}->{target} in {scene.scenario.id}: {problem}")
    return Traversal(source=source, target=target, outcome=outcome, end_node=end_node,
                     sim_time_s=data.time - t0, distance_m=drv.distance, energy_j=drv.energy_j,
                     energy_units=to_units(drv.energy_j, cfg), min_clearance_m=drv.min_clearance,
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
