"""What a Rerun recording adds to a trial's wall time, with and without recording, in one run.

    python benchmarks/bench_recording.py [--per-family N] [--repeats R]

* graph world: the same trials (always_reasoning, generated scenarios) bare and recorded (one .rrd
  each); the ratio is dominated by the per-file cost, because a graph trial takes about a millisecond.
* physical estimate (until sim/worlds/physical_world.py exists): the recorder's cost for steps carrying
  500 Hz `PhysicsSamples` (thinned to 50 Hz), measured on a stand-in world whose steps last as long
  as real MuJoCo traversals, against the wall time those traversals take (`sim.physics.drive.drive_edge`,
  ground-truth steering: no EKF or sensing cost, so the denominator is a lower bound and the
  percentage an upper bound). Target: ≤ 25 %.
"""

from __future__ import annotations

import argparse
import random
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np


from memoguard.config import SimConfig, profile_named
from memoguard.policies import make_policy
from memoguard.records import PhysicsTrace
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.scenarios.generate import generate_family
from memoguard.sim.worlds.graph_world import GraphWorld
from memoguard.sim.geometry.layout import layout_for
from memoguard.sim.worlds.runner import run_episode
from memoguard.sim.eval.runspec import RunSpec, build_runtime
from memoguard.viz.recording import TrialRecorder
from memoguard.records import PhysicsSamples
from memoguard.sim.physics.static_scene import StaticScene

POLICY = "always_reasoning"
RAW_RATE_HZ = 500
DRIVE_CHAIN = ("Base", "Hallway", "Corridor_A", "Corridor_B", "Corridor_C")


@dataclass(frozen=True)
class _TraceWithSamples(PhysicsTrace):
    samples: PhysicsSamples | None = None


class StandInPhysicalWorld(GraphWorld):
    """Graph-world decisions, physical-world payload: each step a straight drive of `step_s` seconds."""

    name = "physical"

    def __init__(self, step_s: float):
        super().__init__(SimConfig(), profile_named("default"))
        self.step_s = step_s
        self.positions = layout_for("Linear_Corridor").positions
        t = np.arange(0, round(step_s * RAW_RATE_HZ) + 1) / RAW_RATE_HZ
        self.t, self.frac = t, (t / step_s)[:, None]
        self.cov = np.tile(np.diag([0.01, 0.04]), (len(t), 1, 1))
        self.power = 20.0 + np.sin(t)

    def static_scene(self) -> StaticScene:
        return StaticScene(landmarks=tuple(layout_for("Linear_Corridor").beacons))

    def step(self, command, charge):
        outcome = super().step(command, charge)
        ex = outcome.execution
        a, b = np.array(self.positions[ex.from_node]), np.array(self.positions[ex.result_node])
        pose = np.column_stack([a + (b - a) * self.frac, np.zeros(len(self.t))])
        samples = PhysicsSamples(self.t, pose, pose + 0.05, self.cov, self.power)
        return replace(outcome, execution=replace(ex, physics=_TraceWithSamples(self.step_s, 50.0, 5.0, 0.05,
                                                                               samples=samples)))


def trials(world_factory, scenarios, runtime, out: Path | None) -> tuple[float, int]:
    """Seconds for one trial per scenario (recorded into `out` when given), and steps run."""
    steps = 0
    started = time.perf_counter()
    for i, s in enumerate(scenarios):
        world, policy = world_factory(), make_policy(POLICY, runtime)
        if out is None:
            steps += len(run_episode(world, policy, s, i).steps)
        else:
            with TrialRecorder(out / f"{i}.rrd", policy=POLICY) as rec:
                steps += len(run_episode(world, policy, s, i, observer=rec).steps)
    return time.perf_counter() - started, steps


def best_of(repeats: int, fn) -> tuple[float, int]:
    runs = [fn() for _ in range(repeats)]
    return min(r[0] for r in runs), runs[0][1]


def drive_rate() -> tuple[float, float]:
    """(wall seconds per simulated second, mean simulated seconds per traversal) of real MuJoCo drives."""
    from memoguard.sim.physics.drive import drive_edge, start_sim
    from memoguard.sim.physics.scene import build_scene
    scenario = generate_family(FAMILIES["Linear_Corridor"], 1, random.Random(0))[0]
    scene = build_scene(scenario)
    data = start_sim(scene, DRIVE_CHAIN[0])
    runs = [drive_edge(scene, data, a, b) for a, b in zip(DRIVE_CHAIN, DRIVE_CHAIN[1:])]
    sim_s = sum(r.sim_time_s for r in runs)
    return sum(r.wall_time_s for r in runs) / sim_s, sim_s / len(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-family", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rng = random.Random(0)
    scenarios = [s for f in FAMILIES.values() for s in generate_family(f, args.per_family, rng)]
    runtime = build_runtime(RunSpec())
    graph_world = lambda: GraphWorld(SimConfig(), profile_named("default"))  # noqa: E731
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        bare, steps = best_of(args.repeats, lambda: trials(graph_world, scenarios, runtime, None))
        recorded, _ = best_of(args.repeats, lambda: trials(graph_world, scenarios, runtime, out))
        n = len(scenarios)
        print(f"graph world, {n} trials, {steps} steps ({POLICY}, best of {args.repeats}):")
        print(f"  bare {1e3 * bare / n:.2f} ms/trial, recorded {1e3 * recorded / n:.2f} ms/trial "
              f"→ ratio {recorded / bare:.1f}× (+{1e3 * (recorded - bare) / n:.1f} ms per recording)")

        wall_per_sim_s, step_s = drive_rate()
        linear = [s for s in scenarios if s.map_class == "Linear_Corridor"]
        stand_in = lambda: StandInPhysicalWorld(step_s)  # noqa: E731
        bare, steps = best_of(args.repeats, lambda: trials(stand_in, linear, runtime, None))
        recorded, _ = best_of(args.repeats, lambda: trials(stand_in, linear, runtime, out))
        physics = steps * step_s * wall_per_sim_s
        added = recorded - bare
        print(f"physical estimate, {len(linear)} trials, {steps} steps of {step_s:.1f} s simulated "
              f"({RAW_RATE_HZ} Hz samples → 50 Hz):")
        print(f"  MuJoCo drive {1e3 * wall_per_sim_s:.2f} ms wall per simulated s → {physics:.2f} s of physics; "
              f"recording adds {added:.3f} s ({1e3 * added / steps:.2f} ms/step) → +{100 * added / physics:.1f} % "
              f"(target ≤ 25 %)")


if __name__ == "__main__":
    main()
