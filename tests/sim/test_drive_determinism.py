"""The drive loop's floats do not change under refactoring: a golden of one EKF-steered route.

The physical world's controller and odometry (50 Hz), wall matcher, EKF updates and sensing (scan_hz) run in Python and are tuned
for speed (issue 15); every such change must leave a trial's step records bit-identical. This drives
the golden Linear_Corridor scenario Base → Hallway → Corridor_A → Corridor_B → Corridor_C (smoke from
Corridor_A on, debris on the last corridor) the way `PhysicalWorld` does — EKF with slipping odometry,
beacon sensing in the local visibility, wall fixes — and compares every traversal's outcome and floats,
and a SHA-256 of every tick's true pose, estimate, covariance and confidence, with the golden.

The golden holds the floats of one platform (x86-64 with FMA, as the project's machines): BLAS and
MuJoCo may round differently elsewhere. Regenerate it only for an intended change of behaviour:
`python tests/sim/test_drive_determinism.py --write`.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

GOLDEN = Path(__file__).resolve().parents[1] / "fixtures" / "determinism" / "drive_route.json"
SCENARIO = Path(__file__).resolve().parents[1] / "fixtures" / "golden_linear_corridor.json"
ROUTE = ("Base", "Hallway", "Corridor_A", "Corridor_B", "Corridor_C")
SEED = 7


def drive_route() -> dict:
    """Every traversal of `ROUTE` (floats as repr strings) and a digest of every control tick."""
    from memoguard.config import SimConfig
    from memoguard.sim.drive import drive_edge, start_sim
    from memoguard.sim.ekf import LocalizationEKF
    from memoguard.sim.physical_world import _SlippingOdometry
    from memoguard.sim.robot import planar_pose
    from memoguard.sim.scenario import load_scenario
    from memoguard.sim.scene import build_scene, trial_debris_rng
    from memoguard.sim.sensing import VisibilityField, sense_landmarks
    from memoguard.sim.world_configs import PhysicalWorldConfig

    config = PhysicalWorldConfig()
    loc = config.localization
    scenario = load_scenario(SCENARIO, SimConfig())
    scene = build_scene(scenario, trial_debris_rng(scenario, SEED), config.physics)
    beacons = np.array(scene.layout.beacons, float).reshape(-1, 2)
    field = VisibilityField(scene.layout.positions, {n.id: n.visibility for n in scenario.nodes},
                            [(e.a, e.b) for e in scenario.edges], loc)
    rng = np.random.default_rng(SEED)
    data = start_sim(scene, ROUTE[0])
    ekf = LocalizationEKF(planar_pose(data, scene.handles), scenario.confidence, loc)
    digest = hashlib.sha256()
    ticks = 0

    def sense(true_pose, t):
        nonlocal ticks
        ticks += 1
        digest.update(np.array((t, *true_pose, *ekf.x, *ekf.P.ravel(), ekf.confidence)).tobytes())
        return sense_landmarks(true_pose, beacons, field.at(true_pose[0], true_pose[1]), rng, loc)

    traversals = []
    for source, target in zip(ROUTE, ROUTE[1:]):
        t = drive_edge(scene, data, source, target, _SlippingOdometry(ekf, rng, loc), sense)
        traversals.append({"edge": f"{source}->{target}", "outcome": t.outcome, "end_node": t.end_node,
                           "recoveries": t.recoveries, "physics_steps": t.physics_steps,
                           **{k: repr(float(getattr(t, k))) for k in ("sim_time_s", "distance_m", "energy_j",
                                                                       "min_clearance_m")},
                           "final_pose": [repr(float(v)) for v in t.final_pose]})
    return {"traversals": traversals, "ticks": ticks, "ticks_sha256": digest.hexdigest()}


def test_route_is_bit_identical_to_the_golden():
    golden = json.loads(GOLDEN.read_text())
    got = drive_route()
    assert got["traversals"] == golden["traversals"]
    assert (got["ticks"], got["ticks_sha256"]) == (golden["ticks"], golden["ticks_sha256"])


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/sim/test_drive_determinism.py --write")
    GOLDEN.write_text(json.dumps(drive_route(), indent=1) + "\n")
    print(f"wrote {GOLDEN}")
