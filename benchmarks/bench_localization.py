"""Localization in the physical world: does visibility matter, and what does the EKF cost?

    python benchmarks/bench_localization.py [--trials N]

Monte Carlo over seeded EKF-driven traversals and inspections on a linear-corridor scene whose
every node has one visibility (high, low, near_zero): traversal success rate, confidence change per
edge, end-of-edge position error, inspection success; and the share of a traversal's wall time the
EKF (predict + update) takes, measured by timing the estimator's calls inside real traversals.
"""

from __future__ import annotations

import argparse
import random
import statistics
import time
from dataclasses import replace


from memoguard.actions import Action, Command
from memoguard.config import DEFAULT, SimConfig
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.scenarios.generate import generate_family
from memoguard.sim.worlds.physical_world import PhysicalWorld


class _TimedEKF:
    """Wraps the world's EKF to time predict/update_scan as the drive loop calls them."""

    def __init__(self, ekf):
        self.ekf, self.seconds = ekf, 0.0

    def predict(self, dl, dr):
        t = time.perf_counter()
        self.ekf.predict(dl, dr)
        self.seconds += time.perf_counter() - t

    def update_scan(self, beacons, walls):
        t = time.perf_counter()
        out = self.ekf.update_scan(beacons, walls)
        self.seconds += time.perf_counter() - t
        return out

    def __getattr__(self, name):
        return getattr(self.ekf, name)


def scenario(visibility: str):
    s = generate_family(FAMILIES["Linear_Corridor"], 1, random.Random(0))[0]
    nodes = tuple(replace(n, visibility=visibility) for n in s.nodes)
    edges = tuple(replace(e, obstacle="none", battery_cost=3.0) for e in s.edges)
    return s.with_changes(id=f"bench_{visibility}", nodes=nodes, edges=edges, battery=100.0, confidence=0.9)


def run(world: PhysicalWorld, visibility: str, trials: int) -> dict:
    s = scenario(visibility)
    route = ["Base", "Hallway", "Corridor_A", "Corridor_B", "Corridor_C"]
    moves = ok = 0
    deltas, errors, inspections, seen, ekf_s, wall_s = [], [], 0, 0, 0.0, 0.0
    for seed in range(trials):
        world.reset(s, seed)
        timed = _TimedEKF(world.ekf)
        world.ekf = timed  # the world's odometry adapter and sensor callback now go through the timer
        for there in route[1:]:
            if world.state.node != route[route.index(there) - 1]:
                break
            t = time.perf_counter()
            ex = world.step(Command(Action.FOLLOW_PLANNER, there), None).execution
            wall_s += time.perf_counter() - t
            moves += 1
            ok += ex.success
            deltas.append(ex.confidence_after - ex.confidence_before)
            errors.append(ex.physics.pose_error_m)
        ekf_s += timed.seconds
        if world.state.node == "Corridor_C":
            inspections += 1
            seen += world.step(Command(Action.INSPECT_TARGET, "Corridor_C"), None).execution.success
    return {"traversal_success": ok / moves, "confidence_change_per_edge": statistics.mean(deltas),
            "pose_error_rmse_m": statistics.mean(e * e for e in errors) ** 0.5,
            "inspection_success": seen / inspections if inspections else float("nan"),
            "ekf_share_of_wall_time": ekf_s / wall_s, "moves": moves}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=20)
    args = ap.parse_args()
    world = PhysicalWorld(SimConfig(), DEFAULT)
    print(f"{'visibility':10s} {'trav.ok':>8s} {'Δconf/edge':>11s} {'RMSE m':>8s} {'inspect':>8s} {'EKF share':>10s}")
    for vis in ("high", "low", "near_zero"):
        r = run(world, vis, args.trials)
        print(f"{vis:10s} {r['traversal_success']:8.2f} {r['confidence_change_per_edge']:+11.3f} "
              f"{r['pose_error_rmse_m']:8.3f} {r['inspection_success']:8.2f} {r['ekf_share_of_wall_time']:10.1%}"
              f"   ({r['moves']} moves)")


if __name__ == "__main__":
    main()
