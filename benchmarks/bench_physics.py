"""Speed of physical edge traversals: real-time factor, and physics rate against raw mj_step.

    python benchmarks/bench_physics.py [--repeats R]

For a clear 5 m edge, a partially blocked one (weaving), a 10 m edge and a blocked one (drive in and
back out), prints the traversal's simulated time over wall time (the real-time factor, target
>= 100) and physics_rate_ratio: physics steps per second achieved inside the traversal divided by
raw `mj_step(m, d, nstep)` on the same scene, the robot driving, sensors off as inside the
traversal's chunks (target >= 0.5). Every figure is the best of R interleaved repeats, so other
load on the machine affects numerator and denominator alike. Single-threaded throughout.
"""

from __future__ import annotations

import argparse
import math

import mujoco
import numpy as np

from memoguard.sim.physics.calibrate import raw_rate, uniform_scenario
from memoguard.sim.physics.drive import drive_edge, start_sim
from memoguard.sim.geometry.layout import LAYOUTS
from memoguard.sim.physics.scene import build_scene

CASES = (  # family, u, v, obstacle, cost, debris seed
    ("Linear_Corridor", "Corridor_A", "Corridor_B", "none", 4.0, 0),
    ("Linear_Corridor", "Corridor_A", "Corridor_B", "partial_blockage", 4.0, 1),
    ("Alternate_Path", "Corridor_F", "Corridor_G", "none", 4.0, 0),
    ("Long_Return_Cost", "Corridor_C", "Corridor_D", "blocked", 4.0, 0),
)


def raw_steps_per_s(scene, u: str, v: str, steps: int) -> float:
    """Steps/s of bare mj_step(m, d, nstep) chunks on `scene`, the robot driving from u towards v."""
    n, wall = raw_rate(scene, u, scene.node_position(v), steps)
    return n / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    print(f"mujoco {mujoco.__version__}; best of {args.repeats} interleaved repeats\n")
    print(f"{'case':66s} {'sim s':>6s} {'wall ms':>8s} {'RTF':>6s} {'steps/s':>9s} {'raw/s':>9s} {'ratio':>6s}")
    for family, u, v, obstacle, cost, seed in CASES:
        scene = build_scene(uniform_scenario(LAYOUTS[family], cost, obstacle), np.random.default_rng(seed))
        (ux, uy), (vx, vy) = scene.node_position(u), scene.node_position(v)
        best_wall, best_raw = math.inf, 0.0
        for _ in range(args.repeats):
            data = start_sim(scene, u, math.atan2(vy - uy, vx - ux))
            t = drive_edge(scene, data, u, v)
            best_wall = min(best_wall, t.wall_time_s)
            best_raw = max(best_raw, raw_steps_per_s(scene, u, v, t.physics_steps))
        rate = t.physics_steps / best_wall
        label = f"{family} {u}->{v} {obstacle} ({t.outcome})"
        print(f"{label:66s} {t.sim_time_s:6.1f} {best_wall * 1e3:8.1f} {t.sim_time_s / best_wall:6.0f} "
              f"{rate:9.0f} {best_raw:9.0f} {rate / best_raw:6.2f}")


if __name__ == "__main__":
    main()
