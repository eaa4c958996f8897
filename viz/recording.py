"""One Rerun recording (.rrd) per trial, written headlessly, so a failure can be replayed (design §5).

The entity paths and timelines below are an interface: users build views and queries on them.

Timelines: `sim_time` (duration, simulated seconds since reset) and `decision` (sequence). Decision
index k is the k-th decision point: the state the policy saw there (battery, confidence, robot
pose — the outcome of step k-1) and the `decisions` entry for the choice it made. The graph world
has no clock, so each of its steps lasts `NOMINAL_STEP_S`; a physical step lasts its
`PhysicsTrace.sim_time_s`, and its `PhysicsSamples` (true and EKF pose, covariance, power) are
logged on `sim_time` only, thinned to ≤ `MAX_RATE_HZ` and sent as columns once per step. Step rows
are queued and sent as columns too (a `log` call per row would cost more than a graph-world step).

Every trial records `world/map` (node markers with labels, corridors coloured by obstacle state,
and — from the physical scene — walls, debris, barriers, landmarks; static), `world/robot`,
`world/trajectory/true` (one strip per step: the node hop in the graph world, the driven path in
the physical world), `graph`, `metrics/battery`, `metrics/localization_confidence`, `decisions` and
`trial` (start, end, crash). `world/robot_estimate`, `world/trajectory/estimate` and
`metrics/power` exist only where the world supplies `PhysicsSamples` (`PHYSICAL_ONLY`). The graph
world has no metric geometry: nodes are drawn at the family's layout (`models/maps/`) or, for a
map without one, on a deterministic breadth-first grid.
"""

from __future__ import annotations

import os
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol, runtime_checkable

import networkx as nx
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from memoguard.config import BASE_NODE
from memoguard.errors import MemoGuardError
from memoguard.graph import TopoGraph
from memoguard.records import PhysicsSamples, StepRecord, TrialResult, decision_json
from memoguard.state import RobotState
from memoguard.sim.layout import Layout
from memoguard.sim.placement import layout_of
from memoguard.sim.scenario import Scenario
from memoguard.sim.static_scene import Point, StaticScene
from memoguard.vocabulary import Obstacle, Visibility

# --- the interface: timelines and entity paths ----------------------------------------------------
SIM_TIME = "sim_time"
DECISION = "decision"

MAP = "world/map"
MAP_NODES = f"{MAP}/nodes"
MAP_CORRIDORS = f"{MAP}/corridors"
MAP_WALLS = f"{MAP}/walls"
MAP_DEBRIS = f"{MAP}/debris"
MAP_BARRIERS = f"{MAP}/barriers"
MAP_LANDMARKS = f"{MAP}/landmarks"
ROBOT = "world/robot"
ROBOT_ESTIMATE = "world/robot_estimate"
TRAJECTORY_TRUE = "world/trajectory/true"
TRAJECTORY_ESTIMATE = "world/trajectory/estimate"
GRAPH = "graph"
GRAPH_OBSTACLES = "graph/obstacles"
"""Edge-midpoint markers coloured by obstacle state (`GraphEdges` carry no colour)."""
BATTERY = "metrics/battery"
CONFIDENCE = "metrics/localization_confidence"
POWER = "metrics/power"
COST = "metrics/cost"
COST_PREDICTED = f"{COST}/predicted"
COST_REALIZED = f"{COST}/realized"
DECISIONS = "decisions"
TRIAL = "trial"

ENTITY_PATHS = (MAP, ROBOT, ROBOT_ESTIMATE, TRAJECTORY_TRUE, TRAJECTORY_ESTIMATE, GRAPH, BATTERY, CONFIDENCE,
                POWER, DECISIONS)
"""The stable paths of issue 6 (`world/map` is a subtree)."""
PHYSICAL_ONLY = (ROBOT_ESTIMATE, TRAJECTORY_ESTIMATE, POWER)

# --- constants -----------------------------------------------------------------------------------
APPLICATION_ID = "memoguard"
NOMINAL_STEP_S = 1.0
"""Simulated duration of one graph-world step (the paper's world has no clock)."""
MAX_RATE_HZ = 50.0
DRAIN_INTERVAL_S = 0.2
"""Queued step rows go out at least this often (wall time), so a hard kill loses little."""
GRID_SPACING_M = 5.0
"""Fallback layout pitch; the family layouts use the same spacing."""
ELLIPSE_SIGMA = 2.0
"""The covariance ellipse is drawn at 2σ (≈ 86 % of a 2-D Gaussian)."""
ELLIPSE_POINTS = 33
HEADING_ARROW_M = 0.4
NODE_RADIUS_M = 0.35
CORRIDOR_RADIUS_M = 0.08
ROBOT_RADIUS_M = 0.25
TRAIL_RADIUS_M = 0.05

Rgb = tuple[int, int, int]
VISIBILITY_COLORS: dict[str, Rgb] = {Visibility.HIGH: (51, 191, 77), Visibility.LOW: (230, 191, 51),
                                    Visibility.NEAR_ZERO: (217, 64, 51)}
OBSTACLE_COLORS: dict[str, Rgb] = {Obstacle.NONE: (150, 150, 165), Obstacle.PARTIAL: (235, 140, 40),
                                   Obstacle.BLOCKED: (210, 30, 30)}
TRUE_COLOR: Rgb = (40, 120, 255)
ESTIMATE_COLOR: Rgb = (255, 120, 30)
WALL_COLOR: Rgb = (160, 160, 170)
DEBRIS_COLOR: Rgb = (140, 90, 50)
BARRIER_COLOR: Rgb = (205, 25, 25)
LANDMARK_COLOR: Rgb = (250, 250, 250)
PREDICTED_COLOR: Rgb = (150, 150, 165)
POWER_COLOR: Rgb = (180, 60, 200)


@runtime_checkable
class SceneSource(Protocol):
    """A world that knows its physical scene (the physical world); the graph world does not."""

    def static_scene(self) -> StaticScene: ...


# --- geometry ------------------------------------------------------------------------------------
def scenario_layout(scenario: Scenario, graph: TopoGraph) -> Layout | None:
    """The scenario's metric layout (its family's drawn one, or generated from the file), if there is one
    and it places every node of this graph: a graph-world trial is drawn where the physical one would be."""
    try:
        layout = layout_of(scenario)
    except MemoGuardError:
        return None
    return layout if set(graph.nodes) <= set(layout.positions) else None


def node_positions(graph: TopoGraph, layout: Layout | None) -> dict[str, Point]:
    """Where nodes are drawn: the world's own positions, else the layout, else a breadth-first grid."""
    if all(n.position is not None for n in graph.nodes.values()):
        return {n.id: n.position for n in graph.nodes.values()}
    if layout is not None:
        return {n: layout.positions[n] for n in graph.nodes}
    root = BASE_NODE if BASE_NODE in graph.nodes else min(graph.nodes)
    depth = nx.single_source_shortest_path_length(graph.nx, root)
    unreachable = max(depth.values()) + 1
    layers: dict[int, list[str]] = {}
    for n in sorted(graph.nodes):
        layers.setdefault(depth.get(n, unreachable), []).append(n)
    return {n: (d * GRID_SPACING_M, (i - (len(ns) - 1) / 2) * GRID_SPACING_M)
            for d, ns in layers.items() for i, n in enumerate(ns)}


def thin(times_s: np.ndarray) -> np.ndarray:
    """Indices of the first sample in each 1/`MAX_RATE_HZ` bin (the world may sample faster)."""
    _, first = np.unique(np.floor(times_s * MAX_RATE_HZ + 1e-6), return_index=True)
    return first


def covariance_ellipses(pose: np.ndarray, cov_xy: np.ndarray) -> np.ndarray:
    """(N, ELLIPSE_POINTS, 2) closed outlines of the `ELLIPSE_SIGMA` position ellipses."""
    eigval, eigvec = np.linalg.eigh(cov_xy)
    radii = ELLIPSE_SIGMA * np.sqrt(np.clip(eigval, 0.0, None))
    theta = np.linspace(0.0, 2.0 * np.pi, ELLIPSE_POINTS)
    circle = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    return pose[:, None, :2] + circle @ (eigvec * radii[:, None, :]).transpose(0, 2, 1)


def headings(pose: np.ndarray) -> np.ndarray:
    return HEADING_ARROW_M * np.stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])], axis=-1)


# --- text ----------------------------------------------------------------------------------------
CHECK_FIELDS = ("name", "score", "threshold", "passed", "reason")
"""A verdict check's own fields in `decision_json`; any other key is a check-specific detail."""


def _fmt(x: Any) -> str:
    return f"{x:.3f}" if isinstance(x, float) else str(x)


def _details(d: dict[str, Any], skip: tuple[str, ...]) -> str:
    extra = [f"{k} {_fmt(v)}" for k, v in d.items() if k not in skip]
    return f" [{', '.join(extra)}]" if extra else ""


def decision_text(record: StepRecord) -> str:
    """Why step `record.step` did what it did: memory, contracts, fallback, cost, outcome."""
    d, e = record.decision, record.execution
    why = decision_json(d)
    lines = [f"step {record.step} · {d.policy} · {d.command.action.value} → {d.command.to_node or '—'} "
             f"[{d.source}{', fallback call' if d.fallback_call else ''}]"]
    r = why.get("retrieved")
    lines.append("retrieved memory: none" if r is None else
                 f"retrieved memory: {r['scenario_id']} @ {r['node']}: {r['action']} → {r['to_node'] or '—'}, "
                 f"score {_fmt(r['score'])} (one-step {_fmt(r['one_step'])}, agent {_fmt(r['agent_status'])}; "
                 f"{r['success_count']} successes, {r['failure_count']} failures)")
    v = why.get("verdict")
    if v is None:
        lines.append("contracts: not checked")
    else:
        lines.append("contracts: accepted" if v["accepted"] else f"contracts: rejected ({', '.join(v['failed'])})")
        lines += [f"  {c['name']}: {'pass' if c['passed'] else 'FAIL'} (score {_fmt(c['score'])}, threshold "
                  f"{_fmt(c['threshold'])}) {c['reason']}{_details(c, CHECK_FIELDS)}" for c in v["checks"]]
    f = why.get("fallback")
    lines.append("fallback: none" if f is None else
                 f"fallback: {f['reasoner']} → {f['decision']}, {_fmt(f['latency_s'])} s, {_fmt(f['energy_j'])} J"
                 + (f"; {f['note']}" if f["note"] else "") + _details(f.get("details", {}), ()))
    outcome = "ok" if e.success else f"FAILED ({e.failure_reason or 'refused, no reason in the paper profile'})"
    lines.append(f"cost: predicted {_fmt(e.predicted_cost)}, realized {_fmt(e.realized_cost)}; battery "
                 f"{e.battery_before:.2f} → {e.battery_after:.2f}; {outcome}, at {e.result_node}")
    if e.physics is not None:
        p = e.physics
        lines.append(f"physics: {p.sim_time_s:.2f} s, {p.energy_j:.1f} J, {p.distance_m:.2f} m, "
                     f"pose error {p.pose_error_m:.2f} m")
    return "\n".join(lines)


def _level(record: StepRecord) -> str:
    rejected = record.decision.verdict is not None and not record.decision.verdict.accepted
    return rr.TextLogLevel.WARN if rejected or not record.execution.success else rr.TextLogLevel.INFO


# --- blueprint -----------------------------------------------------------------------------------
def default_blueprint() -> rrb.Blueprint:
    """Map and graph on the left; metrics and the decision log on the right; trails accumulate."""
    trail = rrb.VisibleTimeRanges([rrb.VisibleTimeRange(timeline, start=rrb.TimeRangeBoundary.infinite(),
                                                        end=rrb.TimeRangeBoundary.cursor_relative())
                                   for timeline in (SIM_TIME, DECISION)])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name="map", origin="world",
                                  overrides={TRAJECTORY_TRUE: trail, TRAJECTORY_ESTIMATE: trail}),
                rrb.GraphView(name="induced graph", origin=GRAPH),
                row_shares=[3, 2]),
            rrb.Vertical(
                rrb.Grid(rrb.TimeSeriesView(name="battery", origin=BATTERY),
                         rrb.TimeSeriesView(name="localization confidence", origin=CONFIDENCE),
                         rrb.TimeSeriesView(name="step cost: predicted vs realized", origin=COST),
                         rrb.TimeSeriesView(name="power (W)", origin=POWER)),
                rrb.TextLogView(name="decisions", origin="/", contents=[DECISIONS, TRIAL]),
                row_shares=[1, 1]),
            column_shares=[3, 2]),
        rrb.TimePanel(timeline=DECISION))


# --- the recorder --------------------------------------------------------------------------------
@dataclass
class _Pending:
    """Step rows of one archetype on one entity, queued to go out as columns (one call, not one per row)."""

    decision: list[int] = field(default_factory=list)
    sim_time: list[float] = field(default_factory=list)
    fields: dict[str, list[Any]] = field(default_factory=dict)


class TrialRecorder:
    """Episode observer writing one .rrd; a context manager, so a crashed trial still leaves a readable file.

    The file is opened (`save`) before anything is logged, with the default blueprint, on a stream
    of its own so trials in one process never mix. Step rows are queued and sent as columns at
    least every `DRAIN_INTERVAL_S` of wall time; `close` (the `with` exit) sends the rest, notes a
    crash, flushes and disconnects.
    """

    def __init__(self, path: str | os.PathLike, policy: str):
        self.path = Path(path)
        self.policy = policy
        try:  # fail before a stream exists: a failed `save` leaves rerun warning about dropped data at exit
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.open("wb").close()
        except OSError as err:
            raise MemoGuardError(f"{self.path}: cannot write the recording ({err.strerror})") from None
        self._rec = rr.RecordingStream(APPLICATION_ID)
        self._rec.save(self.path, default_blueprint=default_blueprint())
        self._rec.set_log_time_enabled(False)  # sim_time and decision are the clocks that mean something
        self._closed = False
        self._world: Any = None
        self._layout: Layout | None = None
        self._graph: TopoGraph | None = None
        self._positions: dict[str, Point] = {}
        self._k, self._t = 0, 0.0
        """The current decision point and its sim time, where queued rows and direct logs land."""
        self._pending: dict[tuple[str, type], _Pending] = {}
        self._next_drain = time.monotonic() + DRAIN_INTERVAL_S
        self._physical_styled = False

    # --- context manager -----------------------------------------------------------------
    def __enter__(self) -> "TrialRecorder":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(exc)

    def close(self, error: BaseException | None = None) -> None:
        """Send queued rows, note a crash (if any) in `trial`, flush and disconnect; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._drain()
            if error is not None:
                self._log_now(TRIAL, rr.TextLog(f"trial aborted: {type(error).__name__}: {error}",
                                                level=rr.TextLogLevel.CRITICAL))
        finally:
            self._rec.flush()
            self._rec.disconnect()

    # --- EpisodeObserver -----------------------------------------------------------------
    def on_reset(self, scenario: Scenario, world: Any, state: RobotState) -> None:
        self._world, self._k, self._t = world, 0, 0.0
        graph = world.graph()
        self._layout = scenario_layout(scenario, graph)
        scene = world.static_scene() if isinstance(world, SceneSource) else StaticScene(
            landmarks=self._layout.beacons if self._layout is not None else ())
        world_name = getattr(world, "name", "?")
        self._rec.send_recording_name(f"{scenario.id} · {self.policy} · {world_name} world")
        self._log_styles()
        self._positions = node_positions(graph, self._layout)
        self._log_map(graph, scene)
        self._log_graph(graph)
        self._log_now(TRIAL, rr.TextLog(
            f"{scenario.id} ({scenario.family}, {scenario.trap_type}) · policy {self.policy} · {world_name} world · "
            f"start {state.node}, battery {state.battery:.2f}, confidence {state.confidence:.3f}",
            level=rr.TextLogLevel.INFO))
        self._row(ROBOT, rr.Points2D, positions=self._positions[state.node])
        self._row(BATTERY, rr.Scalars, scalars=state.battery)
        self._row(CONFIDENCE, rr.Scalars, scalars=state.confidence)

    def on_step(self, record: StepRecord, state: RobotState) -> None:
        e = record.execution
        samples: PhysicsSamples | None = getattr(e.physics, "samples", None)  # physical world only
        t0 = self._t
        t1 = t0 + (e.physics.sim_time_s if e.physics is not None else NOMINAL_STEP_S)
        self._k = record.step
        self._row(DECISIONS, rr.TextLog, text=decision_text(record), level=_level(record))
        self._k, self._t = record.step + 1, t1
        self._row(BATTERY, rr.Scalars, scalars=e.battery_after)
        self._row(CONFIDENCE, rr.Scalars, scalars=e.confidence_after)
        self._row(COST_PREDICTED, rr.Scalars, scalars=e.predicted_cost)
        self._row(COST_REALIZED, rr.Scalars, scalars=e.realized_cost)
        if samples is not None and len(samples):
            keep = thin(samples.times_s)
            true, est, cov = samples.true_pose[keep], samples.est_pose[keep], samples.est_cov_xy[keep]
            ellipses = self._log_samples(t0 + samples.times_s[keep], true, est, cov, samples.power_w[keep])
            self._row(ROBOT, rr.Points2D, positions=true[-1, :2])
            self._row(ROBOT, rr.Arrows2D, origins=true[-1, :2], vectors=headings(true[-1:])[0])
            self._row(ROBOT_ESTIMATE, rr.Points2D, positions=est[-1, :2])
            self._row(ROBOT_ESTIMATE, rr.LineStrips2D, strips=ellipses[-1])
            self._row(TRAJECTORY_TRUE, rr.LineStrips2D, strips=true[:, :2])
            self._row(TRAJECTORY_ESTIMATE, rr.LineStrips2D, strips=est[:, :2])
        else:
            here = self._positions[e.result_node]
            self._row(ROBOT, rr.Points2D, positions=here)
            self._row(TRAJECTORY_TRUE, rr.LineStrips2D, strips=[self._positions[e.from_node], here])
        graph = self._world.graph()
        if graph is not self._graph:
            self._log_graph(graph)
        if time.monotonic() >= self._next_drain:
            self._drain()

    def on_end(self, result: TrialResult) -> None:
        m = result.metrics
        self._log_now(TRIAL, rr.TextLog(
            f"{result.termination} after {len(result.steps)} steps (seed {result.seed}, trial {result.trial}): "
            f"mission_success={m.mission_success} target_inspected={m.target_inspected} "
            f"safety_violation={m.safety_violation} fallback_calls={m.fallback_calls} "
            f"execution_cost={m.execution_cost:.2f}",
            level=rr.TextLogLevel.INFO if m.mission_success else rr.TextLogLevel.WARN))

    # --- queue and clock -----------------------------------------------------------------
    def _row(self, path: str, archetype: type, **values: Any) -> None:
        """Queue one row of `archetype` at the current decision point."""
        pending = self._pending.setdefault((path, archetype), _Pending())
        pending.decision.append(self._k)
        pending.sim_time.append(self._t)
        for name, value in values.items():
            pending.fields.setdefault(name, []).append(value)

    def _drain(self) -> None:
        for (path, archetype), p in self._pending.items():
            self._rec.send_columns(path, [rr.TimeColumn(DECISION, sequence=p.decision),
                                          rr.TimeColumn(SIM_TIME, duration=p.sim_time)],
                                   archetype.columns(**p.fields))
        self._pending.clear()
        self._next_drain = time.monotonic() + DRAIN_INTERVAL_S

    def _log_now(self, path: str, *archetypes: Any) -> None:
        """Log directly (rare rows) at the current decision point."""
        self._rec.set_time(DECISION, sequence=self._k)
        self._rec.set_time(SIM_TIME, duration=self._t)
        self._rec.log(path, *archetypes)

    # --- pieces --------------------------------------------------------------------------
    def _log_styles(self) -> None:
        """Colours and sizes once, static; the timed rows then carry only geometry and values."""
        rec = self._rec
        rec.log(ROBOT, rr.Points2D.from_fields(colors=[TRUE_COLOR], radii=[ROBOT_RADIUS_M]),
                rr.Arrows2D.from_fields(colors=[TRUE_COLOR]), static=True)
        rec.log(TRAJECTORY_TRUE, rr.LineStrips2D.from_fields(colors=[TRUE_COLOR], radii=[TRAIL_RADIUS_M]),
                static=True)
        for path, name, color in ((BATTERY, "battery", TRUE_COLOR), (CONFIDENCE, "confidence", TRUE_COLOR),
                                  (COST_PREDICTED, "predicted", PREDICTED_COLOR),
                                  (COST_REALIZED, "realized", TRUE_COLOR)):
            rec.log(path, rr.SeriesLines(names=name, colors=color), static=True)

    def _log_physical_styles(self) -> None:
        """Styles of the PHYSICAL_ONLY entities, on the first samples (so graph-world files lack them)."""
        rec = self._rec
        rec.log(ROBOT_ESTIMATE, rr.Points2D.from_fields(colors=[ESTIMATE_COLOR], radii=[ROBOT_RADIUS_M / 2]),
                rr.LineStrips2D.from_fields(colors=[ESTIMATE_COLOR]), static=True)
        rec.log(TRAJECTORY_ESTIMATE, rr.LineStrips2D.from_fields(colors=[ESTIMATE_COLOR], radii=[TRAIL_RADIUS_M]),
                static=True)
        rec.log(POWER, rr.SeriesLines(names="power", colors=POWER_COLOR), static=True)
        self._physical_styled = True

    def _log_map(self, graph: TopoGraph, scene: StaticScene) -> None:
        rec, pos = self._rec, self._positions
        nodes = list(graph.nodes.values())
        rec.log(MAP_NODES, rr.Points2D([pos[n.id] for n in nodes], radii=NODE_RADIUS_M,
                                       colors=[VISIBILITY_COLORS[n.visibility] for n in nodes],
                                       labels=[n.id + (" (target)" if n.has_target else "")
                                               + (" (alt viewpoint)" if n.has_alt_viewpoint else "") for n in nodes]),
                static=True)
        rec.log(MAP_CORRIDORS, rr.LineStrips2D([[pos[e.a], pos[e.b]] for e in graph.edges], radii=CORRIDOR_RADIUS_M,
                                               colors=[OBSTACLE_COLORS[e.obstacle] for e in graph.edges],
                                               labels=[f"{e.battery_cost:g} · {e.obstacle}" for e in graph.edges]),
                static=True)
        if scene.walls:
            rec.log(MAP_WALLS, rr.LineStrips2D(scene.walls, colors=WALL_COLOR), static=True)
        for path, boxes, color in ((MAP_DEBRIS, scene.debris, DEBRIS_COLOR),
                                   (MAP_BARRIERS, scene.barriers, BARRIER_COLOR)):
            if boxes:
                rec.log(path, rr.LineStrips2D([np.vstack([c, c[:1]]) for c in (b.corners() for b in boxes)],
                                              colors=color), static=True)
        if scene.landmarks:
            rec.log(MAP_LANDMARKS, rr.Points2D(scene.landmarks, colors=LANDMARK_COLOR, radii=0.1), static=True)

    def _log_graph(self, graph: TopoGraph) -> None:
        """The induced graph at the current time (re-logged whenever the world hands out a new one)."""
        self._graph = graph
        if set(graph.nodes) - set(self._positions):
            self._positions = node_positions(graph, self._layout)
        pos, nodes = self._positions, list(graph.nodes.values())
        self._log_now(GRAPH, rr.GraphNodes([n.id for n in nodes], positions=[pos[n.id] for n in nodes],
                                           labels=[n.id for n in nodes],
                                           colors=[VISIBILITY_COLORS[n.visibility] for n in nodes]),
                      rr.GraphEdges([(e.a, e.b) for e in graph.edges], graph_type="undirected"))
        mid = [((pos[e.a][0] + pos[e.b][0]) / 2, (pos[e.a][1] + pos[e.b][1]) / 2) for e in graph.edges]
        self._log_now(GRAPH_OBSTACLES, rr.GraphNodes(
            [f"{e.a}--{e.b}" for e in graph.edges], positions=mid, radii=NODE_RADIUS_M / 2,
            labels=[f"{e.battery_cost:g}" + ("" if e.obstacle == Obstacle.NONE else f" {e.obstacle}") for e in graph.edges],
            colors=[OBSTACLE_COLORS[e.obstacle] for e in graph.edges]))

    def _log_samples(self, t: np.ndarray, true: np.ndarray, est: np.ndarray, cov: np.ndarray,
                     power: np.ndarray) -> np.ndarray:
        """A step's (thinned) physics as columns on sim_time, one call per entity; returns the ellipses."""
        if not self._physical_styled:
            self._log_physical_styles()
        ellipses = covariance_ellipses(est, cov)
        times = [rr.TimeColumn(SIM_TIME, duration=t)]
        self._rec.send_columns(ROBOT, times, [*rr.Points2D.columns(positions=true[:, :2]),
                                              *rr.Arrows2D.columns(origins=true[:, :2], vectors=headings(true))])
        self._rec.send_columns(ROBOT_ESTIMATE, times, [*rr.Points2D.columns(positions=est[:, :2]),
                                                       *rr.LineStrips2D.columns(strips=ellipses)])
        self._rec.send_columns(POWER, times, rr.Scalars.columns(scalars=power))
        return ellipses


@dataclass(frozen=True)
class RecordingPlan:
    """Which trials of a sweep get a recording, and where: `<folder>/<scenario>__<policy>__t<trial>.rrd`.

    Every `every`-th trial (counting scenario × trial, so each policy records the same ones). Picklable,
    so a sweep ships it to its workers; called per trial, it gives a recorder or nothing."""

    folder: str
    every: int = 1

    def __call__(self, scenario, task):
        if (task.scenario_index + task.trial) % self.every:
            return nullcontext(None)
        name = f"{scenario.id}__{task.policy}__t{task.trial}.rrd"
        return TrialRecorder(Path(self.folder) / name, policy=task.policy)
