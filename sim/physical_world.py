"""The MuJoCo executor: the same World interface as the graph world, grounded in physics.

One supervisory action is one graph step. A move drives the differential-drive robot along the
corridor, steering by its EKF estimate; it ends in the destination's room, or back in the source's
after a physical failure (barrier, debris it could not pass, timeout). Battery drain is the energy
the motors and the hotel load drew; a wait on the Safe_WP pad charges; an inspection is a camera
scan whose success is decided by what the sensor actually sees from the true pose. Localization
confidence is the EKF's. The supervisor only ever sees the *induced* graph: node ids, visibilities,
obstacle states, and edge costs predicted in battery units from the calibration table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from memoguard.actions import Action, Command
from memoguard.config import RECOVERY_NODES, Profile, SimConfig
from memoguard.graph import Node, TopoGraph
from memoguard.policies import Decision
from memoguard.records import Execution, PhysicsSamples, PhysicsTrace
from memoguard.state import RobotState
from memoguard.sim.battery import compute_call_energy_j, hotel_energy_j, pad_energy_j, to_units
from memoguard.sim.calibrate import EdgeCostModel, calibrate
from memoguard.sim.drive import drive_edge, start_sim
from memoguard.sim.ekf import LocalizationEKF
from memoguard.sim.physics_config import DEFAULT_PHYSICS, PhysicsConfig
from memoguard.sim.robot import place_robot, planar_pose
from memoguard.sim.scenario import Scenario
from memoguard.sim.scene import Scene, build_scene, scene_seed
from memoguard.sim.sensing import VisibilityField, detect_target, sense_landmarks, wheel_odometry
from memoguard.sim.sensing_config import DEFAULT_LOCALIZATION, LocalizationConfig
from memoguard.sim.static_scene import OrientedBox, StaticScene


@dataclass(frozen=True)
class PhysicalStepConfig:
    """How graph-level step semantics become physical (the constants of this module)."""

    camera_power_w: float = 14.0
    """Inspection camera + lights. With the 2 W hotel load over `scan_s` it spends ~2 units (the
    paper's inspect cost of 2) in clear air."""
    scan_s: float = 10.0
    """Base duration of an inspection scan; smoke lengthens it by the graph's visibility cost factor."""
    station_keeping_units: float = 1.0
    """Per step ending away from a recovery node: the payload keeping station and re-localising
    between actions (the graph world's per-step drain, 80 J at 80 J/unit)."""
    calibration_trials: int = 1
    calibration_seed: int = 0
    target_marker_inset: float = 0.8
    """The inspection marker hangs on the room's +y wall, at this fraction of the half room size
    from the node centre (within every visibility's camera range)."""
    sample_every_ticks: int = 1
    """Keep every k-th 50 Hz control tick for recordings (1: all; the recorder thins to <= 50 Hz)."""


@dataclass
class _Tick:
    """Per-tick samples collected through the landmark-sensor callback (true pose is known there)."""

    times: list[float] = field(default_factory=list)
    true: list[tuple[float, float, float]] = field(default_factory=list)
    est: list[tuple[float, float, float]] = field(default_factory=list)
    cov: list[np.ndarray] = field(default_factory=list)


class _SlippingOdometry:
    """Feeds the EKF encoder deltas with the wheel slip its process noise assumes.

    MuJoCo's wheels barely slip on the smooth floor, so the raw encoders would make dead reckoning
    unrealistically exact (smoke would then cost confidence but never position). Real wheels on
    rubble-strewn floors slip; this adds that slip to the *measurement*, not to the motion."""

    def __init__(self, ekf: LocalizationEKF, rng: np.random.Generator, config: LocalizationConfig):
        self.ekf, self.rng, self.config = ekf, rng, config

    def predict(self, d_left_rad: float, d_right_rad: float) -> None:
        self.ekf.predict(*wheel_odometry(d_left_rad, d_right_rad, self.rng, self.config))

    def update(self, observations):
        return self.ekf.update(observations)

    def pose(self) -> tuple[float, float, float]:
        return self.ekf.pose()


class PhysicalWorld:
    name = "physical"

    def __init__(self, config: SimConfig, profile: Profile, physics: PhysicsConfig = DEFAULT_PHYSICS,
                 localization: LocalizationConfig = DEFAULT_LOCALIZATION,
                 step: PhysicalStepConfig = PhysicalStepConfig()):
        self.config, self.profile, self.physics, self.loc, self.step_cfg = config, profile, physics, localization, step
        self.costs = EdgeCostModel.from_table(calibrate(step.calibration_trials, step.calibration_seed, cfg=physics),
                                              config)
        self._cache_id: str | None = None

    # --- World interface -------------------------------------------------------------------
    def reset(self, scenario: Scenario, seed: int) -> RobotState:
        if self._cache_id != scenario.id:  # the scene is a property of the scenario, not of the trial
            self.scene = build_scene(scenario, np.random.default_rng(scene_seed(scenario)), self.physics)
            self._prior_graph = self._induced_graph(scenario, self.scene)
            self._beacons = np.array(self.scene.layout.beacons, float).reshape(-1, 2)
            self._field = VisibilityField(self.scene.layout.positions, {n.id: n.visibility for n in scenario.nodes},
                                          [(e.a, e.b) for e in scenario.edges], self.loc)
            self._cache_id = scenario.id
        self.scenario, self.mission = scenario, scenario.mission
        self._graph = self._prior_graph  # what the robot knows before it sees anything this trial
        self._crossed: set[frozenset[str]] = set()  # corridors proven passable this trial (debris is static)
        self.rng = np.random.default_rng(seed)
        self.data = start_sim(self.scene, scenario.start_node)
        self.ekf = LocalizationEKF(planar_pose(self.data, self.scene.handles), scenario.confidence, self.loc)
        self.state = RobotState(scenario.start_node, scenario.battery, self.ekf.confidence)
        return self.state

    def graph(self) -> TopoGraph:
        return self._graph

    def execute(self, decision: Decision) -> Execution:
        command = decision.command
        fallback_s, fallback_j = self._fallback(decision)
        rc = to_units(fallback_j, self.physics)
        ticks = _Tick()
        if command.action is Action.WAIT_FOR_RECOVERY:
            ex = self._wait(command, rc, ticks)
        elif command.to_node is None:
            ex = self._stay(command, rc, ticks, success=False, reason="no_destination")
        elif command.to_node == self.state.node:
            if command.action is Action.INSPECT_TARGET:
                ex = self._inspect(command, rc, ticks)
            else:
                ex = self._stay(command, rc, ticks, success=True, reason=None)
        elif self._graph.edge(self.state.node, command.to_node) is None:
            ex = self._stay(command, rc, ticks, success=False, reason="invalid_transition", attempted=command.to_node)
        else:
            ex = self._move(command, rc, ticks)
        mean_power = ex.physics.energy_j / ex.physics.sim_time_s if ex.physics.sim_time_s > 0 else 0.0
        physics = replace(ex.physics, fallback_time_s=fallback_s, fallback_energy_j=fallback_j,
                          samples=self._samples(ticks, mean_power))
        ex = replace(ex, physics=physics)
        self.state = RobotState(ex.result_node, ex.battery_after, ex.confidence_after, ex.target_inspected)
        return ex

    # --- the induced graph ------------------------------------------------------------------
    def _induced_graph(self, scenario: Scenario, scene: Scene) -> TopoGraph:
        """What the supervisor knows: the map's states, with edge costs predicted from calibration
        (a clear corridor's units; the planner's own obstacle and visibility factors apply on top)."""
        nodes = [replace(n, position=scene.node_position(n.id)) for n in scenario.nodes]
        edges = [replace(e, battery_cost=self.costs.predict_units(e.battery_cost, "none")) for e in scenario.edges]
        return TopoGraph(nodes, edges, self.config)

    # --- shared pieces ----------------------------------------------------------------------
    def _fallback(self, decision: Decision) -> tuple[float, float]:
        """A fallback call: the robot idles through its latency; the computer spends its energy."""
        if not decision.command.charged:
            return 0.0, 0.0
        f = decision.fallback
        latency = f.latency_s if f is not None else self.config.llm_call_latency_s
        compute = f.energy_j if f is not None else self.config.llm_call_energy_j
        idle_s, idle_j = self._hold(latency)
        return idle_s, compute_call_energy_j(compute, 0.0, self.physics) + idle_j

    def _sensor(self, ticks: _Tick):
        """Landmark observations for the EKF at the true pose, in the local smoke; also samples the tick."""
        every = self.step_cfg.sample_every_ticks

        def sense(true_pose, t):
            obs = sense_landmarks(true_pose, self._beacons, self._field.at(true_pose[0], true_pose[1]), self.rng,
                                  self.loc)
            if len(ticks.times) % every == 0:
                ticks.times.append(t)
                ticks.true.append(tuple(true_pose))
                ticks.est.append(tuple(self.ekf.pose()))
                ticks.cov.append(self.ekf.position_covariance().copy())
            return obs
        return sense

    def _samples(self, ticks: _Tick, mean_power_w: float) -> PhysicsSamples | None:
        """The step as sampled; power is the step's mean battery power (the drive loop books energy
        per step, not per tick)."""
        if not ticks.times:
            return None
        t0 = ticks.times[0]
        return PhysicsSamples(times_s=np.array(ticks.times) - t0, true_pose=np.array(ticks.true),
                              est_pose=np.array(ticks.est), est_cov_xy=np.array(ticks.cov),
                              power_w=np.full(len(ticks.times), mean_power_w))

    def _settle(self, battery: float, spent_units: float, end_node: str) -> tuple[float, float]:
        """Battery after a step and the drain it counts (station keeping off recovery nodes)."""
        drain = spent_units + (0.0 if end_node in RECOVERY_NODES else self.step_cfg.station_keeping_units)
        after = max(0.0, battery - drain)
        cap = self.profile.battery_capacity
        return (after if cap is None else min(cap, after)), drain

    def _predicted(self, action_cost: float, end_node: str) -> float:
        return action_cost + (0.0 if end_node in RECOVERY_NODES else self.config.step_reduction)

    def _in_room(self, node: str) -> bool:
        x, y, _ = planar_pose(self.data, self.scene.handles)
        nx, ny = self.scene.node_position(node)
        half = self.scene.layout.room_size_m / 2
        return abs(x - nx) <= half and abs(y - ny) <= half

    def _observe_blocked(self, key: frozenset[str]) -> None:
        """The rangefinders found no passable gap in a corridor not crossed yet this trial: the
        supervisor's map now shows it blocked (obstacle states are *as observed*; retrying an
        impassable debris field never helps). A corridor already crossed is known passable, so a
        failure there is taken as bad luck and may be retried — it is often the only way home."""
        edges = [replace(e, obstacle="blocked") if e.key == key else e for e in self._graph.edges]
        self._graph = TopoGraph(self._graph.nodes.values(), edges, self.config)

    def target_marker(self, node: str) -> tuple[float, float]:
        x, y = self.scene.node_position(node)
        return x, y + self.step_cfg.target_marker_inset * self.scene.layout.room_size_m / 2

    def static_scene(self) -> StaticScene:
        """What a recorder draws beyond the graph: debris, barriers and beacons of this scene."""
        boxes = {kind: tuple(OrientedBox(b.center, b.half_size, b.yaw) for b in self.scene.obstacles if b.kind == kind)
                 for kind in ("debris", "barrier")}
        return StaticScene(debris=boxes["debris"], barriers=boxes["barrier"], landmarks=tuple(self.scene.layout.beacons))

    def _hold(self, duration_s: float) -> tuple[float, float]:
        """The robot at rest for `duration_s`: (sim time, battery energy), negative while the pad charges.

        Nothing moves, so the interval is integrated in closed form instead of stepped (waits and
        fallback idles would otherwise be ~40 % of a trial's physics).
        """
        x, y, _ = planar_pose(self.data, self.scene.handles)
        energy = hotel_energy_j(duration_s, self.physics)
        if self.scene.on_charging_pad(x, y):
            energy -= pad_energy_j(duration_s, self.physics)
        self.data.time += duration_s
        return duration_s, energy

    def _pose_error(self) -> float:
        x, y, _ = planar_pose(self.data, self.scene.handles)
        ex, ey, _ = self.ekf.pose()
        return math.hypot(x - ex, y - ey)

    def _execution(self, command: Command, *, to_node, result_node, success, action_cost, rc, spent_units,
                   sim_time, energy_j, distance=0.0, inspected=None, reason=None, attempted=None) -> Execution:
        s = self.state
        after, drain = self._settle(s.battery - rc, spent_units, result_node)
        if s.battery - rc - drain <= 0:
            reason, success, after = "insufficient_battery", False, 0.0
        return Execution(
            from_node=s.node, to_node=to_node, result_node=result_node, success=success, battery_before=s.battery,
            action_cost=action_cost, reasoning_cost=rc, battery_after=after, confidence_before=s.confidence,
            confidence_after=self.ekf.confidence,
            target_inspected=s.target_inspected if inspected is None else inspected,
            predicted_cost=self._predicted(action_cost, result_node), realized_cost=drain,
            failure_reason=reason, attempted_to_node=attempted,
            physics=PhysicsTrace(sim_time_s=sim_time, energy_j=energy_j, distance_m=distance,
                                 pose_error_m=self._pose_error()))

    # --- step types -------------------------------------------------------------------------
    def _move(self, command: Command, rc: float, ticks: _Tick) -> Execution:
        here, there = self.state.node, command.to_node
        edge = self._graph.edge(here, there)
        c = self.config
        vis = self._graph.nodes[here].visibility
        predicted_attempt = edge.battery_cost * c.visibility_cost[vis] * c.obstacle_cost[edge.obstacle]
        trip = drive_edge(self.scene, self.data, here, there, _SlippingOdometry(self.ekf, self.rng, self.loc),
                          self._sensor(ticks))
        end = trip.end_node
        reason = None if trip.success else trip.outcome
        if trip.success:
            self._crossed.add(edge.key)
        elif trip.outcome == "blocked" and edge.key not in self._crossed:
            self._observe_blocked(edge.key)
        if end is None or not self._in_room(end):
            # stranded mid-corridor, or arrived only in belief: an operator brings it back to the
            # source room and re-localises it (counted as a failed step)
            end, reason = here, "lost" if end is not None else "stranded"
            x, y = self.scene.node_position(here)
            place_robot(self.scene.model, self.data, self.scene.handles, x, y, 0.0, self.physics)
            self.ekf.x = np.array(planar_pose(self.data, self.scene.handles), float)
        ex = self._execution(command, to_node=there, result_node=end, success=trip.success,
                             action_cost=trip.energy_units, rc=rc, spent_units=trip.energy_units,
                             sim_time=trip.sim_time_s, energy_j=trip.energy_j, distance=trip.distance_m,
                             reason=reason)
        return replace(ex, predicted_cost=self._predicted(predicted_attempt, end), obstacle=edge.obstacle)

    def _inspect(self, command: Command, rc: float, ticks: _Tick) -> Execution:
        here = self.state.node
        node = self._graph.nodes[here]
        if not node.inspectable:
            return self._stay(command, rc, ticks, success=False, reason="nothing_to_inspect")
        c, step = self.config, self.step_cfg
        scan_s = step.scan_s * c.visibility_cost[node.visibility]
        held_s, held_j = self._hold(scan_s)
        energy_j = held_j + step.camera_power_w * held_s
        seen = detect_target(planar_pose(self.data, self.scene.handles), self.ekf.pose(), self.target_marker(here),
                             node.visibility, self.rng, self.loc)
        units = to_units(energy_j, self.physics)
        ex = self._execution(command, to_node=here, result_node=here, success=seen, action_cost=units, rc=rc,
                             spent_units=units, sim_time=held_s, energy_j=energy_j,
                             inspected=self.state.target_inspected or seen,
                             reason=None if seen else "inspection_failed")
        return replace(ex, predicted_cost=self._predicted(self.mission.inspect_cost * c.visibility_cost[node.visibility],
                                                          here))

    def _wait(self, command: Command, rc: float, ticks: _Tick) -> Execution:
        here = self.state.node
        held_s, held_j = self._hold(self.physics.wait_duration_s)
        units = to_units(held_j, self.physics)  # negative on the charging pad
        drain = max(0.0, units) + (0.0 if here in RECOVERY_NODES else self.step_cfg.station_keeping_units)
        ex = self._execution(Command(Action.WAIT_FOR_RECOVERY, here), to_node=here, result_node=here, success=True,
                             action_cost=0.0, rc=rc, spent_units=units, sim_time=held_s, energy_j=held_j)
        return replace(ex, realized_cost=drain)

    def _stay(self, command: Command, rc: float, ticks: _Tick, *, success: bool, reason: str | None,
              attempted: str | None = None) -> Execution:
        here = self.state.node
        return self._execution(command, to_node=here if success else None, result_node=here, success=success,
                               action_cost=0.0, rc=rc, spent_units=0.0, sim_time=0.0, energy_j=0.0,
                               reason=reason, attempted=attempted)
