"""Physics on generated layouts: random planar topologies become scenes the robot can drive.

For each seeded topology (`test_autolayout.topology`: trees, cycles, ladders, grids, combs, wheels of
5–40 nodes) with seeded random edge costs 1–7: the scene compiles with no MuJoCo warning, a clear
crossing of every corridor succeeds in both directions (starting from the heading of an arrival, so
the robot turns in place first) with no warning raised while driving, and the geometric energy model
predicts those crossings within 10 % (median). CI runs a seeded sample; the ≥ 200-topology run is
`benchmarks/bench_generated_scenes.py`.
"""

from __future__ import annotations

import math
import random
import statistics
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from memoguard.graph import Edge, Node
from memoguard.sim.physics import shipped_calibration
from memoguard.sim.physics.drive import drive_edge, start_sim
from memoguard.sim.physics.energy_model import CrossingEnergyModel, CrossingFeatures, arrival_heading, heading
from memoguard.sim.scenarios.scenario import Scenario
from memoguard.sim.physics.scene import build_scene
from memoguard.sim.physics.sensing import wrap_angle
from memoguard.sim.worlds.settings import PhysicalWorldConfig

from test_autolayout import topology  # same directory: pytest puts it on sys.path

SAMPLE_SEEDS = (2, 7, 13)
"""A cycle, a tree and a comb (≈ 40 s of driving); the benchmark runs 200+."""


@dataclass(frozen=True)
class SceneCheck:
    seed: int
    nodes: int
    corridors: int
    failed: tuple[str, ...]
    """Directed crossings that did not succeed."""
    warnings: int
    """MuJoCo warnings raised while compiling or driving."""
    errors_pct: tuple[float, ...]
    """|predicted − realized| / realized of every crossing, in %."""

    @property
    def median_error_pct(self) -> float:
        return statistics.median(self.errors_pct)


def random_scenario(seed: int) -> Scenario:
    g = topology(seed)
    rng = random.Random(seed)
    nodes = tuple(Node(n, "high") for n in sorted(g.nodes))
    edges = tuple(Edge(a, b, float(rng.randint(1, 7)), "none") for a, b in sorted(g.edges))
    return Scenario(id=f"topology_{seed}", instruction="", start_node=nodes[0].id, battery=100.0, confidence=1.0,
                    target_node=nodes[0].id, safe_waypoint_adjacent_nodes=(), alt_viewpoints=(),
                    inspect_target_cost=0.0, map_id=f"Topology_{seed}_0", map_class=f"Topology_{seed}",
                    nodes=nodes, edges=edges)


def check_scene(seed: int, model: CrossingEnergyModel) -> SceneCheck:
    scenario = random_scenario(seed)
    cfg = PhysicalWorldConfig().physics
    scene = build_scene(scenario, np.random.default_rng(seed), cfg)
    layout, costs = scene.layout, {e.key: e.battery_cost for e in scenario.edges}
    rng = np.random.default_rng(seed)
    failed, errors, warnings = [], [], 0
    for c in layout.corridors:
        for u, v in ((c.a, c.b), (c.b, c.a)):
            incident = [k for k in layout.corridors if u in k.key]
            yaw = arrival_heading(incident[int(rng.integers(len(incident)))], u)
            data = start_sim(scene, u, yaw)
            mujoco.mj_forward(scene.model, data)
            t = drive_edge(scene, data, u, v)
            warnings += sum(int(w.number) for w in data.warning)
            if not t.success:
                failed.append(f"{u}->{v}: {t.outcome}")
                continue
            predicted = model.predict_units(CrossingFeatures.of(layout, c, costs[c.key], wrap_angle(heading(c, u) - yaw), cfg))
            errors.append(abs(predicted - t.energy_units) / t.energy_units * 100.0)
    return SceneCheck(seed, len(layout.positions), len(layout.corridors), tuple(failed), warnings, tuple(errors))


def energy_model() -> CrossingEnergyModel:
    """The model the physical world prices with: the shipped fit (a fresh calibration only when the fit is
    stale; tests/sim/physics/test_shipped_calibration.py holds it equal to a fresh one)."""
    step = PhysicalWorldConfig().step
    return shipped_calibration.energy_model(step.calibration_trials, step.calibration_seed)


pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def model() -> CrossingEnergyModel:
    return energy_model()


@pytest.mark.parametrize("seed", SAMPLE_SEEDS)
def test_generated_scene_is_drivable_and_predicted(seed, model):
    check = check_scene(seed, model)
    assert check.warnings == 0
    assert not check.failed, check.failed
    assert check.median_error_pct <= 10.0, check
