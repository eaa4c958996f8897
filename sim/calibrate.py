"""Calibration: physical energy, time and outcome of every edge state, and graph cost -> prediction.

`calibrate(trials, seed)` drives every edge of every family in both directions, clear, partially
blocked and blocked, at several graph costs, in high visibility with ground-truth pose, and
summarises how well a clear corridor of cost c drains c units. It also measures, in the same run,
the physics rate the traversals achieve against raw `mj_step(m, d, nstep)` on the same scenes. The
table is cached on disk under a hash of the models and the code that drives them.
`EdgeCostModel` turns the table into per-edge predictions in battery units.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import mujoco
import numpy as np

from memoguard.config import OBSTACLES, SimConfig
from memoguard.errors import MemoGuardError
from memoguard.graph import Edge, Node
from memoguard.jsonfile import read_json
from memoguard.sim.drive import drive_edge, start_sim
from memoguard.sim.layout import LAYOUTS, Layout
from memoguard.sim.physics_config import PhysicsConfig, physics_or_default
from memoguard.sim.progress import Progress, announce
from memoguard.sim.robot import place_robot
from memoguard.sim.scenario import Scenario, write_json_atomic
from memoguard.sim.scene import Scene, build_scene
from memoguard.vocabulary import Obstacle, Visibility

CAL_COSTS = (1.0, 3.0, 5.0, 7.0)
"""Spans the graph costs the scenario families use (1-7)."""
START_JITTER = (0.03, math.radians(5.0))
"""Docking variation at the start node (m, rad), drawn per trial: trials differ even when clear."""
RAW_STEPS = 10000
"""Physics steps of the raw mj_step reference timed on every calibration scene."""
_SOURCES = ("drive.py", "battery.py", "scene.py", "robot.py", "physics_config.py", "layout.py", "calibrate.py")


def uniform_scenario(layout: Layout, battery_cost: float, obstacle: str,
                     visibility: str = Visibility.HIGH) -> Scenario:
    """A scenario of `layout`'s family in which every edge has the same cost and obstacle state."""
    nodes = tuple(Node(n, visibility) for n in layout.positions)
    edges = tuple(Edge(c.a, c.b, battery_cost, obstacle) for c in layout.corridors)
    first = next(iter(layout.positions))
    return Scenario(id=f"calibration_{layout.family}_{battery_cost:g}_{obstacle}", instruction="",
                    start_node=first, battery=100.0, confidence=1.0, target_node=first,
                    safe_waypoint_adjacent_nodes=(), alt_viewpoints=(), inspect_target_cost=0.0,
                    map_id=f"{layout.family}_0", map_class=layout.family, nodes=nodes, edges=edges)


def model_hash(trials: int, seed: int, families: tuple[str, ...], costs: tuple[float, ...],
               cfg: PhysicsConfig | None = None) -> str:
    """Hash of everything a table depends on: scenes, constants, the driving code, the plan."""
    cfg = physics_or_default(cfg)
    h = hashlib.sha256()
    h.update(json.dumps({"trials": trials, "seed": seed, "families": families, "costs": costs,
                         "jitter": START_JITTER, "mujoco": mujoco.__version__, "cfg": repr(cfg)}).encode())
    for family in families:
        for obstacle in OBSTACLES:
            scenario = uniform_scenario(LAYOUTS[family], costs[0], obstacle)
            h.update(build_scene(scenario, np.random.default_rng(seed), cfg).to_xml().encode())
    here = Path(__file__).resolve().parent
    for name in _SOURCES:
        h.update((here / name).read_bytes())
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


def _run(trials: int, seed: int, cfg: PhysicsConfig, families: tuple[str, ...],
         costs: tuple[float, ...], progress: bool = True) -> dict[str, Any]:
    rows: list[dict[str, Any]] = []
    bar = Progress(len(families) * len(costs) * len(OBSTACLES) * trials, "calibration scenes", enabled=progress)
    steps = wall = raw_steps = raw_wall = 0.0
    for fi, family in enumerate(families):
        layout = LAYOUTS[family]
        for ci, cost in enumerate(costs):
            for oi, obstacle in enumerate(OBSTACLES):
                for trial in range(trials):
                    rng = np.random.default_rng([seed, fi, ci, oi, trial])
                    scene = build_scene(uniform_scenario(layout, cost, obstacle), rng, cfg)
                    for c in layout.corridors:
                        for u, v in ((c.a, c.b), (c.b, c.a)):
                            (ux, uy), (vx, vy) = scene.node_position(u), scene.node_position(v)
                            data = start_sim(scene, u, math.atan2(vy - uy, vx - ux) + rng.uniform(-1, 1) * START_JITTER[1])
                            data.qpos[scene.handles.qpos_adr:scene.handles.qpos_adr + 2] += rng.uniform(-1, 1, 2) * START_JITTER[0]
                            mujoco.mj_forward(scene.model, data)
                            t = drive_edge(scene, data, u, v)
                            steps += t.physics_steps
                            wall += t.wall_time_s
                            rows.append({"family": family, "edge": f"{c.a}--{c.b}", "direction": f"{u}->{v}",
                                         "obstacle": obstacle, "battery_cost": cost, "outcome": t.outcome,
                                         "energy_units": round(float(t.energy_units), 4),
                                         "time_s": round(float(t.sim_time_s), 3), "distance_m": round(float(t.distance_m), 3)})
                    c0 = layout.corridors[0]
                    n, w = raw_rate(scene, c0.a, c0.end)
                    raw_steps += n
                    raw_wall += w
                    bar.advance()
    return {"edges": rows, "summary": _summary(rows, (steps / wall) / (raw_steps / raw_wall))}


def _summary(rows: list[dict[str, Any]], physics_rate_ratio: float) -> dict[str, float]:
    clear = [r for r in rows if r["obstacle"] == Obstacle.NONE]
    errors = [abs(r["energy_units"] - r["battery_cost"]) / r["battery_cost"] * 100.0 for r in clear]
    # like for like: partially blocked corridors crossed successfully vs the same crossing when clear
    clear_by_key = {}
    for r in clear:
        clear_by_key.setdefault((r["family"], r["direction"], r["battery_cost"]), []).append(r["energy_units"])
    partial, matched = 0.0, 0.0
    for r in rows:
        if r["obstacle"] == Obstacle.PARTIAL and r["outcome"] == "success":
            partial += r["energy_units"]
            matched += statistics.fmean(clear_by_key[(r["family"], r["direction"], r["battery_cost"])])
    blocked = [r for r in rows if r["obstacle"] == Obstacle.BLOCKED]
    return {
        "median_abs_error_pct_clear": round(statistics.median(errors), 3),
        "partial_over_clear_energy_ratio": round(partial / matched, 4) if matched else math.nan,
        "blocked_failure_rate": round(sum(r["outcome"] != "success" for r in blocked) / len(blocked), 4),
        "physics_rate_ratio": round(physics_rate_ratio, 4),
    }


def calibrate(trials: int, seed: int, *, cfg: PhysicsConfig | None = None, cache_dir: Path | None = None,
              families: tuple[str, ...] | None = None, costs: tuple[float, ...] = CAL_COSTS,
              progress: bool = True) -> dict[str, Any]:
    """The calibration table {"edges": [...], "summary": {...}} (see the module docstring).

    Every family at every cost of `costs` unless `families` narrows it. Cached as
    `<cache_dir>/<model_hash>.json` (default `default_cache_dir()`): a repeated call with the same
    models, code and plan returns the stored table, physics_rate_ratio included. A table that has to be
    measured is announced, with its progress, on stderr (unless not `progress`): it takes about 90 s.
    """
    cfg = physics_or_default(cfg)
    if trials < 1:
        raise MemoGuardError(f"--trials: {trials} must be >= 1")
    families = tuple(sorted(LAYOUTS)) if families is None else tuple(families)
    for f in families:
        if f not in LAYOUTS:
            raise MemoGuardError(f"calibrate: unknown family {f!r}; known: {', '.join(sorted(LAYOUTS))}")
    if not costs or min(costs) <= 0:
        raise MemoGuardError(f"calibrate: costs {costs!r} must be positive")
    path = (cache_dir or default_cache_dir()) / f"{model_hash(trials, seed, families, tuple(costs), cfg)}.json"
    if path.is_file():
        return read_json(path, "calibration table")
    if progress:
        announce(f"calibrating the physical world ({len(families)} families, {len(costs)} costs; about 90 s on "
                 f"first use, then cached in {path.parent}) …")
    table = _run(trials, seed, cfg, families, tuple(costs), progress)
    write_json_atomic(path, table)
    return table


@dataclass(frozen=True)
class EdgeCostModel:
    """Graph edge -> physical prediction, fitted on a calibration table.

    Per obstacle state, battery units of one attempt (its mean over outcomes, the drive back
    included when it fails) are a least-squares line in the graph cost, and `success_probability`
    is the observed success rate. The table is measured in high visibility with ground-truth pose;
    for other visibilities the graph world's multiplier stands in until an EKF-driven table exists.
    """

    lines: Mapping[str, tuple[float, float]]
    """obstacle -> (intercept, slope) in units and units per graph cost."""
    success: Mapping[str, float]
    visibility_factor: Mapping[str, float]

    @classmethod
    def from_table(cls, table: Mapping[str, Any], config: SimConfig) -> "EdgeCostModel":
        lines, success = {}, {}
        for obstacle in OBSTACLES:
            rows = [r for r in table["edges"] if r["obstacle"] == obstacle]
            if not rows:
                continue
            x = np.array([r["battery_cost"] for r in rows])
            y = np.array([r["energy_units"] for r in rows])
            slope, intercept = np.polyfit(x, y, 1) if len(set(x.tolist())) > 1 else (float(y.mean() / x.mean()), 0.0)
            lines[obstacle] = (float(intercept), float(slope))
            success[obstacle] = sum(r["outcome"] == "success" for r in rows) / len(rows)
        return cls(lines=lines, success=success, visibility_factor=dict(config.visibility_cost))

    def predict_units(self, battery_cost: float, obstacle: str, visibility: str = Visibility.HIGH) -> float:
        try:
            intercept, slope = self.lines[obstacle]
        except KeyError:
            raise MemoGuardError(f"calibration table has no '{obstacle}' edges") from None
        return (intercept + slope * battery_cost) * self.visibility_factor[visibility]

    def success_probability(self, obstacle: str) -> float:
        return self.success[obstacle]
