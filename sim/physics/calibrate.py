"""Calibration: physical energy, time and outcome of every edge state on drawn and generated layouts.

`calibrate(trials, seed)` drives every corridor of every calibration layout in both directions, clear,
partially blocked and blocked, at several graph costs, in high visibility with ground-truth pose. The
layouts are the three paper families' drawn ones and two generated ones (`CALIBRATION_TOPOLOGIES`:
circular rooms, corridors of 5–18 m at many headings), and every drive starts from the heading of a
random arrival, so lengths, terrain and turns all vary. Each row records the crossing's geometry
(`sim.physics.energy_model.CrossingFeatures`); `CrossingEnergyModel.fit` turns the clear rows into the
geometric prediction, and the summary reports how well it predicts. It also measures, in the same run,
the physics rate the traversals achieve against raw `mj_step(m, d, nstep)` on the same scenes. The
table is cached on disk under a hash of the scenes (their MJCF), the constants and the driving code.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import statistics
import time
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import mujoco
import numpy as np

from memoguard.codehash import code_fingerprint
from memoguard.config import OBSTACLES
from memoguard.errors import MemoGuardError
from memoguard.graph import Edge, Node
from memoguard.jsonfile import read_json
from memoguard.sim.geometry.autolayout import generate_layout
from memoguard.sim.physics.drive import drive_edge, start_sim
from memoguard.sim.physics.drive_outcome import DriveOutcome
from memoguard.sim.physics.energy_model import CrossingEnergyModel, CrossingFeatures, arrival_heading, heading
from memoguard.sim.geometry.layout import LAYOUTS, Layout
from memoguard.sim.geometry.placement import LAYOUT_CONFIG
from memoguard.sim.physics.settings import PhysicsConfig, physics_or_default
from memoguard.sim.progress import Progress, announce
from memoguard.sim.physics.robot import place_robot
from memoguard.sim.scenarios.scenario import Scenario, write_json_atomic
from memoguard.sim.physics.scene import Scene, build_scene
from memoguard.sim.physics.sensing import wrap_angle
from memoguard.vocabulary import Obstacle, Visibility

CAL_COSTS = (1.0, 3.0, 5.0, 7.0)
"""Spans the graph costs the scenario families use (1-7)."""
START_JITTER = (0.03, math.radians(5.0))
"""Docking variation at the start node (m, rad) around the arrival heading, drawn per drive."""
CALIBRATION_TOPOLOGIES: Mapping[str, tuple[tuple[str, str | None, float, float], ...]] = {
    "Calibration_Spokes": (("S0", None, 0.0, 0.0), ("S1", "S0", 5.0, 0.0), ("S2", "S1", 9.0, 60.0),
                           ("S3", "S2", 14.0, -20.0), ("S4", "S1", 6.0, -100.0), ("S5", "S3", 18.0, 45.0),
                           ("S6", "S3", 7.5, -75.0)),
}
"""Generated calibration layouts with given geometry: (node, parent, corridor length m, heading deg) —
a tree of corridors from 5 to 18 m at seven headings, so length and turn are not confounded with the
drawn maps' 5 m grid."""
CALIBRATION_WHEEL = "Calibration_Wheel"
"""A generated layout from topology alone: a hub of degree 5 in a ring of 5 (junctions at many angles)."""
RAW_STEPS = 10000
"""Physics steps of the raw mj_step reference timed on every calibration scene."""
_SOURCES = ("memoguard.sim.physics.drive", "memoguard.sim.physics.drive_control", "memoguard.sim.physics.drive_localize",
            "memoguard.sim.physics.drive_map", "memoguard.sim.physics.drive_outcome", "memoguard.sim.physics.drive_plan",
            "memoguard.sim.physics.drive_recovery", "memoguard.sim.physics.battery", "memoguard.sim.physics.scene",
            "memoguard.sim.physics.robot", "memoguard.sim.physics.perception", "memoguard.sim.physics.settings",
            "memoguard.sim.geometry.layout", "memoguard.sim.geometry.autolayout", "memoguard.sim.physics.energy_model",
            "memoguard.sim.physics.calibrate")
"""The modules a calibration table depends on, fingerprinted by code (`memoguard.codehash`), not by path."""


@lru_cache(maxsize=1)
def calibration_layouts() -> Mapping[str, Layout]:
    """Every layout calibration drives, by name: the drawn families and the generated ones."""
    out = dict(LAYOUTS)
    for name, tree in CALIBRATION_TOPOLOGIES.items():
        positions: dict[str, tuple[float, float]] = {}
        for node, parent, length, deg in tree:
            x, y = positions[parent] if parent else (0.0, 0.0)
            positions[node] = (round(x + length * math.cos(math.radians(deg)), 3),
                               round(y + length * math.sin(math.radians(deg)), 3))
        out[name] = generate_layout(positions, [(n, p) for n, p, _, _ in tree if p], positions=positions,
                                    config=LAYOUT_CONFIG, name=name)
    wheel = [(f"W{i}", "W0") for i in range(1, 6)] + [(f"W{i}", f"W{i % 5 + 1}") for i in range(1, 6)]
    out[CALIBRATION_WHEEL] = generate_layout([f"W{i}" for i in range(6)], wheel, config=LAYOUT_CONFIG,
                                             name=CALIBRATION_WHEEL)
    return MappingProxyType(out)


def uniform_scenario(layout: Layout, battery_cost: float, obstacle: str,
                     visibility: str = Visibility.HIGH) -> Scenario:
    """A scenario on `layout`'s topology in which every edge has the same cost and obstacle state."""
    nodes = tuple(Node(n, visibility) for n in layout.positions)
    edges = tuple(Edge(c.a, c.b, battery_cost, obstacle) for c in layout.corridors)
    first = next(iter(layout.positions))
    return Scenario(id=f"calibration_{layout.family}_{battery_cost:g}_{obstacle}", instruction="",
                    start_node=first, battery=100.0, confidence=1.0, target_node=first,
                    safe_waypoint_adjacent_nodes=(), alt_viewpoints=(), inspect_target_cost=0.0,
                    map_id=f"{layout.family}_0", map_class=layout.family, nodes=nodes, edges=edges)


def _layouts(families: tuple[str, ...]) -> list[Layout]:
    known = calibration_layouts()
    unknown = [f for f in families if f not in known]
    if unknown:
        raise MemoGuardError(f"calibrate: unknown family {unknown[0]!r}; known: {', '.join(sorted(known))}")
    return [known[f] for f in families]


def model_hash(trials: int, seed: int, families: tuple[str, ...], costs: tuple[float, ...],
               cfg: PhysicsConfig | None = None) -> str:
    """Hash of everything a table depends on: scenes, constants, the driving code, the plan."""
    cfg = physics_or_default(cfg)
    h = hashlib.sha256()
    h.update(json.dumps({"trials": trials, "seed": seed, "families": families, "costs": costs,
                         "jitter": START_JITTER, "mujoco": mujoco.__version__, "cfg": repr(cfg)}).encode())
    for layout in _layouts(families):
        for obstacle in OBSTACLES:
            scenario = uniform_scenario(layout, costs[0], obstacle)
            h.update(build_scene(scenario, np.random.default_rng(seed), cfg, layout=layout).to_xml().encode())
    h.update(code_fingerprint(_SOURCES))
    return h.hexdigest()[:20]


def default_cache_dir() -> Path:
    base = os.environ.get("MEMOGUARD_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "memoguard")
    return Path(base) / "calibration"


def raw_rate(scene: Scene, node: str, toward: tuple[float, float], steps: int = RAW_STEPS) -> tuple[int, float]:
    """Steps and seconds of raw mj_step(m, d, nstep) with the robot driving, sensors off as in traversals."""
    m, cfg = scene.model, scene.cfg
    data = mujoco.MjData(m)
    x, y = scene.node_position(node)
    place_robot(m, data, scene.handles, x, y, math.atan2(toward[1] - y, toward[0] - x), cfg)
    data.ctrl[list(scene.handles.motors)] = 0.5 * cfg.supply_voltage_v
    nstep = cfg.control_substeps
    flags = m.opt.disableflags
    m.opt.disableflags = flags | int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    t0 = time.perf_counter()
    for _ in range(steps // nstep):
        mujoco.mj_step(m, data, nstep)
    wall = time.perf_counter() - t0
    m.opt.disableflags = flags
    return (steps // nstep) * nstep, wall


def _arrival_heading(layout: Layout, node: str, rng: np.random.Generator) -> float:
    """The heading the robot has in `node`'s room having just arrived by one of its corridors (drawn at random)."""
    incident = [c for c in layout.corridors if node in c.key]
    return arrival_heading(incident[int(rng.integers(len(incident)))], node)


def _run(trials: int, seed: int, cfg: PhysicsConfig, layouts: list[Layout],
         costs: tuple[float, ...], progress: bool = True) -> dict[str, Any]:
    rows: list[dict[str, Any]] = []
    bar = Progress(len(layouts) * len(costs) * len(OBSTACLES) * trials, "calibration scenes", enabled=progress)
    steps = wall = raw_steps = raw_wall = 0.0
    for fi, layout in enumerate(layouts):
        for ci, cost in enumerate(costs):
            for oi, obstacle in enumerate(OBSTACLES):
                for trial in range(trials):
                    rng = np.random.default_rng([seed, fi, ci, oi, trial])
                    scene = build_scene(uniform_scenario(layout, cost, obstacle), rng, cfg, layout=layout)
                    for c in layout.corridors:
                        for u, v in ((c.a, c.b), (c.b, c.a)):
                            yaw = _arrival_heading(layout, u, rng) + rng.uniform(-1, 1) * START_JITTER[1]
                            data = start_sim(scene, u, yaw)
                            data.qpos[scene.handles.qpos_adr:scene.handles.qpos_adr + 2] += rng.uniform(-1, 1, 2) * START_JITTER[0]
                            mujoco.mj_forward(scene.model, data)
                            t = drive_edge(scene, data, u, v)
                            steps += t.physics_steps
                            wall += t.wall_time_s
                            features = CrossingFeatures.of(layout, c, cost, wrap_angle(heading(c, u) - yaw), cfg)
                            rows.append({"family": layout.family, "edge": f"{c.a}--{c.b}", "direction": f"{u}->{v}",
                                         "obstacle": obstacle, "battery_cost": cost, "outcome": t.outcome,
                                         "energy_units": round(float(t.energy_units), 4),
                                         "time_s": round(float(t.sim_time_s), 3), "distance_m": round(float(t.distance_m), 3),
                                         **features.to_json()})
                    c0 = layout.corridors[0]
                    n, w = raw_rate(scene, c0.a, c0.end)
                    raw_steps += n
                    raw_wall += w
                    bar.advance()
    return {"edges": rows, "summary": _summary(rows, (steps / wall) / (raw_steps / raw_wall))}


def _summary(rows: list[dict[str, Any]], physics_rate_ratio: float) -> dict[str, float]:
    clear = [r for r in rows if r["obstacle"] == Obstacle.NONE]
    model = CrossingEnergyModel.fit(rows)
    errors = [abs(r["energy_units"] - model.predict_units(CrossingFeatures.from_json(r))) / r["energy_units"] * 100.0
              for r in clear]
    # like for like: partially blocked corridors crossed successfully vs the same crossing when clear
    clear_by_key = {}
    for r in clear:
        clear_by_key.setdefault((r["family"], r["direction"], r["battery_cost"]), []).append(r["energy_units"])
    partial, matched = 0.0, 0.0
    for r in rows:
        if r["obstacle"] == Obstacle.PARTIAL and DriveOutcome(r["outcome"]) is DriveOutcome.SUCCESS:
            partial += r["energy_units"]
            matched += statistics.fmean(clear_by_key[(r["family"], r["direction"], r["battery_cost"])])
    blocked = [r for r in rows if r["obstacle"] == Obstacle.BLOCKED]
    return {
        "median_abs_error_pct_clear": round(statistics.median(errors), 3),
        "partial_over_clear_energy_ratio": round(partial / matched, 4) if matched else math.nan,
        "blocked_failure_rate": round(sum(DriveOutcome(r["outcome"]) is not DriveOutcome.SUCCESS for r in blocked)
                                      / len(blocked), 4),
        "physics_rate_ratio": round(physics_rate_ratio, 4),
    }


def calibrate(trials: int, seed: int, *, cfg: PhysicsConfig | None = None, cache_dir: Path | None = None,
              families: tuple[str, ...] | None = None, costs: tuple[float, ...] = CAL_COSTS,
              progress: bool = True) -> dict[str, Any]:
    """The calibration table {"edges": [...], "summary": {...}} (see the module docstring).

    Every calibration layout at every cost of `costs` unless `families` narrows it. Cached as
    `<cache_dir>/<model_hash>.json` (default `default_cache_dir()`): a repeated call with the same
    scenes, code and plan returns the stored table, physics_rate_ratio included. A table that has to be
    measured is announced, with its progress, on stderr (unless not `progress`): it takes about 3 min.
    """
    cfg = physics_or_default(cfg)
    if trials < 1:
        raise MemoGuardError(f"--trials: {trials} must be >= 1")
    families = tuple(sorted(calibration_layouts())) if families is None else tuple(families)
    layouts = _layouts(families)
    if not costs or min(costs) <= 0:
        raise MemoGuardError(f"calibrate: costs {costs!r} must be positive")
    path = (cache_dir or default_cache_dir()) / f"{model_hash(trials, seed, families, tuple(costs), cfg)}.json"
    if path.is_file():
        return read_json(path, "calibration table")
    if progress:
        announce(f"calibrating the physical world ({len(layouts)} layouts, {len(costs)} costs; about 3 min on "
                 f"first use, then cached in {path.parent}) …")
    table = _run(trials, seed, cfg, layouts, tuple(costs), progress)
    write_json_atomic(path, table)
    return table
