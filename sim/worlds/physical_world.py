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

from memoguard.actions import Command
from memoguard.config import Profile, SimConfig
from memoguard.graph import Edge, TopoGraph
from memoguard.records import PhysicsSamples, PhysicsTrace
from memoguard.state import RobotState
from memoguard.step import Effect, FallbackCharge, StepKind, StepOutcome, classify, conclude
from memoguard.vocabulary import FailureReason, Obstacle
from memoguard.sim.physics.battery import compute_call_energy_j, hotel_energy_j, pad_energy_j, to_units
from memoguard.sim.physics.drive import drive_edge, start_sim
from memoguard.sim.physics.ekf import LocalizationEKF
from memoguard.sim.physics.robot import place_robot, planar_pose
from memoguard.sim.scenarios.scenario import Scenario
from memoguard.sim.physics.shipped_calibration import energy_model
from memoguard.sim.physics.scene import Scene, build_scene, trial_debris_rng
from memoguard.sim.physics.sensing import (BeaconReceiver, RandomDraws, VisibilityField, detect_target,
                                           wheel_odometry)
from memoguard.sim.physics.sensing_config import LocalizationConfig
from memoguard.sim.physics.static_scene import OrientedBox, StaticScene
from memoguard.sim.worlds.settings import PhysicalWorldConfig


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

    def __init__(self, ekf: LocalizationEKF, draws: RandomDraws, config: LocalizationConfig):
        self.ekf, self.draws, self.config = ekf, draws, config

    def predict(self, d_left_rad: float, d_right_rad: float) -> None:
        self.ekf.predict(*wheel_odometry(d_left_rad, d_right_rad, self.draws, self.config))

    def update_scan(self, beacons, walls):
        return self.ekf.update_scan(beacons, walls)

    def pose(self) -> tuple[float, float, float]:
        return self.ekf.pose()


class PhysicalWorld:
    name = "physical"

    def __init__(self, config: SimConfig, profile: Profile, world_config: PhysicalWorldConfig | None = None,
                 max_steps: int | None = None):
        world_config = world_config if world_config is not None else PhysicalWorldConfig()
        self.config, self.profile, self.world_config = config, profile, world_config
        self.physics, self.loc, self.step_cfg = world_config.physics, world_config.localization, world_config.step
        self.max_steps = config.max_steps if max_steps is None else max_steps
        self.energy = energy_model(self.step_cfg.calibration_trials, self.step_cfg.calibration_seed, cfg=self.physics)
        self._cache_id: str | None = None

    # --- World interface -------------------------------------------------------------------
    def reset(self, scenario: Scenario, seed: int) -> RobotState:
        # Debris is placed and shaped per trial (the file fixes only that a corridor is partially
        # blocked), so trials of one scenario are independent samples of the world it describes.
        self.scene = build_scene(scenario, trial_debris_rng(scenario, seed), self.physics, energy=self.energy)
        if self._cache_id != scenario.id:  # what the file fixes: the induced graph, beacons, smoke
            self._prior_graph = self._induced_graph(scenario, self.scene)
            self._receiver = BeaconReceiver(np.array(self.scene.layout.beacons, float).reshape(-1, 2), self.loc)
            self._field = VisibilityField(self.scene.layout.positions, {n.id: n.visibility for n in scenario.nodes},
                                          [(e.a, e.b) for e in scenario.edges], self.loc)
            self._cache_id = scenario.id
        self.scenario, self.mission = scenario, scenario.mission
        self._graph = self._prior_graph  # what the robot knows before it sees anything this trial
        self._crossed: set[frozenset[str]] = set()  # corridors proven passable this trial (debris is static)
        self._failures: dict[frozenset[str], int] = {}  # failed crossings per corridor this trial
        self.rng = np.random.default_rng(seed)
        self.draws = RandomDraws(self.rng)  # the sensors' per-tick noise, drawn from `rng` in blocks
        self.data = start_sim(self.scene, scenario.start_node)
        self.ekf = LocalizationEKF(planar_pose(self.data, self.scene.handles), scenario.confidence, self.loc)
        self.state = RobotState(scenario.start_node, scenario.battery, self.ekf.confidence)
        return self.state

    def graph(self) -> TopoGraph:
        return self._graph

    def step(self, command: Command, charge: FallbackCharge | None) -> StepOutcome:
        decided_on = self._graph  # a move may reveal a blocked corridor; the prediction is the one decided on
        fallback_s, fallback_j, fallback_battery_j = self._fallback(charge)
        rc = to_units(fallback_battery_j, self.physics)
        ticks = _Tick()
        kind = classify(command, self.state.node, self._graph)
        if kind is StepKind.WAIT:
            effect = self._wait(rc)
        elif kind is StepKind.INSPECT:
            effect = self._inspect(rc)
        elif kind is StepKind.MOVE:
            effect = self._move(command.to_node, rc, ticks)
        else:
            effect = self._stay(rc, kind, command)
        trace = effect.physics
        mean_power = trace.energy_j / trace.sim_time_s if trace.sim_time_s > 0 else 0.0
        effect = replace(effect, physics=replace(trace, fallback_time_s=fallback_s, fallback_energy_j=fallback_j,
                                                 samples=self._samples(ticks, mean_power)))
        outcome = conclude(self.state, command, kind, effect, decided_on, self.mission, self.config, self.profile,
                           self.max_steps)
        self.state = outcome.state
        return outcome

    # --- the induced graph ------------------------------------------------------------------
    def _induced_graph(self, scenario: Scenario, scene: Scene) -> TopoGraph:
        """What the supervisor knows: the map's states, with edge costs predicted from each corridor's
        geometry and resistance (a clear crossing's units, `CrossingEnergyModel`; the planner's own
        obstacle and visibility factors apply on top)."""
        nodes = [replace(n, position=scene.node_position(n.id)) for n in scenario.nodes]
        edges = [replace(e, battery_cost=self._predicted_units(scene, e)) for e in scenario.edges]
        return TopoGraph(nodes, edges, self.config)

    def _predicted_units(self, scene: Scene, edge: Edge) -> float:
        """A site lane's terrain is sized so the model predicts its `battery_cost` (`scene.site_lane_force_n`),
        unless the cost is below the clear floor's own; other corridors' terrain comes from the graph cost."""
        layout, corridor = scene.layout, scene.corridor(edge.a, edge.b)
        if layout.grid is not None:
            return max(edge.battery_cost, self.energy.clear_units(layout, corridor, self.physics))
        return self.energy.edge_units(layout, corridor, edge.battery_cost, self.physics)

    # --- shared pieces ----------------------------------------------------------------------
    def _fallback(self, charge: FallbackCharge | None) -> tuple[float, float, float]:
        """A fallback call: the robot idles through its latency; the computer spends its energy.

        (seconds, joules the call spent — computer plus idle hotel load, the figure a trial reports —,
        joules the battery lost — the same less what the charging pad put back meanwhile, if on it).
        """
        if charge is None:
            return 0.0, 0.0, 0.0
        compute_j = compute_call_energy_j(charge.energy_j, 0.0, self.physics)
        idle_s, idle_battery_j = self._hold(charge.latency_s)
        return idle_s, compute_j + hotel_energy_j(idle_s, self.physics), compute_j + idle_battery_j

    def _sensor(self, ticks: _Tick):
        """Landmark observations for the EKF at the true pose, in the local smoke; also samples the tick."""
        every = self.step_cfg.sample_every_ticks

        def sense(true_pose, t):
            obs = self._receiver.sense(true_pose, self._field.at(true_pose[0], true_pose[1]), self.draws)
            if len(ticks.times) % every == 0:
                ticks.times.append(t)
                ticks.true.append(tuple(true_pose))
                ticks.est.append(tuple(self.ekf.pose()))
                ticks.cov.append(self.ekf.position_covariance())  # a copy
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

    def _in_room(self, node: str) -> bool:
        x, y, _ = planar_pose(self.data, self.scene.handles)
        return self.scene.layout.in_room(node, x, y)

    def _observe_blocked(self, key: frozenset[str]) -> None:
        """The supervisor's map now shows the corridor blocked (obstacle states are *as observed*), on
        evidence only: a full-width obstacle seen across it, or `blocked_after_failures` failed
        crossings of a corridor not crossed yet this trial (debris is static within a trial, so a
        corridor once crossed is known passable and a failure there is taken as bad luck)."""
        edges = [replace(e, obstacle=Obstacle.BLOCKED) if e.key == key else e for e in self._graph.edges]
        self._graph = TopoGraph(self._graph.nodes.values(), edges, self.config)

    def target_marker(self, node: str) -> tuple[float, float]:
        x, y = self.scene.node_position(node)
        return x, y + self.step_cfg.target_marker_inset * self.scene.layout.room_radius(node)

    def static_scene(self) -> StaticScene:
        """What a recorder draws beyond the graph: walls (a site's grid and wall boxes), debris, barriers and
        beacons of this scene."""
        boxes = {kind: tuple(OrientedBox(b.center, b.half_size, b.yaw) for b in self.scene.obstacles if b.kind == kind)
                 for kind in ("debris", "barrier")}
        return StaticScene.of_physics(self.physics, walls=self.scene.walls,
                                      wall_boxes=tuple(OrientedBox(b.center, b.half_size, b.yaw)
                                                       for b in self.scene.wall_boxes),
                                      grid=self.scene.layout.grid, debris=boxes["debris"],
                                      barriers=boxes["barrier"], landmarks=tuple(self.scene.layout.beacons))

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

    def _effect(self, result_node: str, success: bool, rc: float, *, sim_time: float = 0.0, energy_j: float = 0.0,
                distance: float = 0.0, **what) -> Effect:
        trace = PhysicsTrace(sim_time_s=sim_time, energy_j=energy_j, distance_m=distance,
                             pose_error_m=self._pose_error())
        return Effect(result_node=result_node, success=success, confidence_after=self.ekf.confidence,
                      reasoning_cost=rc, physics=trace, **what)

    # --- step types -------------------------------------------------------------------------
    def _move(self, there: str, rc: float, ticks: _Tick) -> Effect:
        here = self.state.node
        edge = self._graph.edge(here, there)
        trip = drive_edge(self.scene, self.data, here, there, _SlippingOdometry(self.ekf, self.draws, self.loc),
                          self._sensor(ticks))
        end, success = trip.end_node, trip.success
        reason = trip.outcome.failure
        if success:
            self._crossed.add(edge.key)
        else:
            self._failures[edge.key] = self._failures.get(edge.key, 0) + 1
            if reason is FailureReason.BLOCKED or (
                    edge.key not in self._crossed and self._failures[edge.key] >= self.step_cfg.blocked_after_failures):
                self._observe_blocked(edge.key)
        if end is None or not self._in_room(end):
            # stranded mid-corridor, or arrived only in belief: an operator brings it back to the
            # source room and re-localises it (a failed step)
            success, reason = False, FailureReason.LOST if end is not None else FailureReason.STRANDED
            end = here
            x, y = self.scene.node_position(here)
            place_robot(self.scene.model, self.data, self.scene.handles, x, y, 0.0, self.physics)
            self.ekf.x = np.array(planar_pose(self.data, self.scene.handles), float)
        return self._effect(end, success, rc, sim_time=trip.sim_time_s, energy_j=trip.energy_j,
                            distance=trip.distance_m, action_cost=trip.energy_units, to_node=there,
                            failure_reason=reason, obstacle=edge.obstacle)

    def _inspect(self, rc: float) -> Effect:
        here = self.state.node
        node = self._graph.nodes[here]
        step = self.step_cfg
        scan_s = step.scan_s * self.config.visibility_cost[node.visibility]  # smoke lengthens the scan
        held_s = energy_j = 0.0
        seen = False
        for _ in range(step.scan_attempts):  # a missed scan is re-aimed and repeated before giving up
            s, j = self._hold(scan_s)
            held_s, energy_j = held_s + s, energy_j + j + step.camera_power_w * s
            seen = detect_target(planar_pose(self.data, self.scene.handles), self.ekf.pose(),
                                 self.target_marker(here), node.visibility, self.rng, self.loc)
            if seen:
                break
        return self._effect(here, seen, rc, sim_time=held_s, energy_j=energy_j,
                            action_cost=to_units(energy_j, self.physics), to_node=here, inspected=seen,
                            failure_reason=None if seen else FailureReason.INSPECTION_FAILED)

    def _wait(self, rc: float) -> Effect:
        here = self.state.node
        held_s, held_j = self._hold(self.physics.wait_duration_s)
        units = to_units(held_j, self.physics)  # negative on the charging pad
        return self._effect(here, True, rc, sim_time=held_s, energy_j=held_j, action_cost=max(0.0, units),
                            recharge=max(0.0, -units), to_node=here)

    def _stay(self, rc: float, kind: StepKind, command: Command) -> Effect:
        """Nothing to drive: already there, or a command no world can carry out (its reason)."""
        refused = kind.refused
        return self._effect(self.state.node, refused is None, rc,
                            to_node=self.state.node if refused is None else None, failure_reason=refused,
                            attempted_to_node=command.to_node if kind is StepKind.INVALID_TRANSITION else None)
