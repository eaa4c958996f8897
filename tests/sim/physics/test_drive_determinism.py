"""The drive loop's floats do not change under refactoring: a golden of one EKF-steered route.

The physical world's controller and odometry (50 Hz), wall matcher, EKF updates and sensing (scan_hz) run in Python and are tuned
for speed; every such change must leave a trial's step records bit-identical. This drives
the golden Linear_Corridor scenario Base → Hallway → Corridor_A → Corridor_B → Corridor_C (smoke from
Corridor_A on, debris on the last corridor) the way `PhysicalWorld` does — EKF with slipping odometry,
beacon sensing in the local visibility, wall fixes — and compares every traversal's outcome and floats,
and a SHA-256 of every tick's true pose, estimate, covariance and confidence, with the golden.

BLAS, numpy's SIMD kernels and MuJoCo round differently on different processors (the last bits of a
float), so the golden holds one entry per platform (processor vendor and model, numpy and MuJoCo
versions). On a recorded platform the route must match its entry bit for bit; elsewhere it must match
every recorded entry's outcomes and step counts exactly and its floats to 1e-9, and drive bit-identically
twice. Add this machine's entry, or regenerate every entry for an intended change of behaviour, with
`python tests/sim/physics/test_drive_determinism.py --write` (it replaces this platform's entry only;
`--write --only-here` drops the others, for a change whose old entries no machine at hand can renew).
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from memoguard.sim.physics import shipped_calibration as sc  # noqa: E402

GOLDEN = Path(__file__).resolve().parents[2] / "fixtures" / "determinism" / "drive_route.json"
SCENARIO = Path(__file__).resolve().parents[2] / "fixtures" / "golden_linear_corridor.json"
ROUTE = ("Base", "Hallway", "Corridor_A", "Corridor_B", "Corridor_C")
SEED = 7
FLOAT_FIELDS = ("sim_time_s", "distance_m", "energy_j", "min_clearance_m")
"""A traversal's floats, stored as repr strings (with `final_pose`)."""


def drive_route() -> dict:
    """Every traversal of `ROUTE` (floats as repr strings) and a digest of every control tick."""
    from memoguard.config import SimConfig
    from memoguard.sim.physics.drive import drive_edge, start_sim
    from memoguard.sim.physics.ekf import LocalizationEKF
    from memoguard.sim.worlds.physical_world import _SlippingOdometry
    from memoguard.sim.physics.robot import planar_pose
    from memoguard.sim.scenarios.scenario import load_scenario
    from memoguard.sim.physics.scene import build_scene, trial_debris_rng
    from memoguard.sim.physics.sensing import BeaconReceiver, RandomDraws, VisibilityField
    from memoguard.sim.worlds.settings import PhysicalWorldConfig

    config = PhysicalWorldConfig()
    loc = config.localization
    scenario = load_scenario(SCENARIO, SimConfig())
    scene = build_scene(scenario, trial_debris_rng(scenario, SEED), config.physics)
    receiver = BeaconReceiver(np.array(scene.layout.beacons, float).reshape(-1, 2), loc)
    field = VisibilityField(scene.layout.positions, {n.id: n.visibility for n in scenario.nodes},
                            [(e.a, e.b) for e in scenario.edges], loc)
    draws = RandomDraws(np.random.default_rng(SEED))
    data = start_sim(scene, ROUTE[0])
    ekf = LocalizationEKF(planar_pose(data, scene.handles), scenario.confidence, loc)
    digest = hashlib.sha256()
    ticks = 0

    def sense(true_pose, t):
        nonlocal ticks
        ticks += 1
        digest.update(np.array((t, *true_pose, *ekf.x, *ekf.P.ravel(), ekf.confidence)).tobytes())
        return receiver.sense(true_pose, field.at(true_pose[0], true_pose[1]), draws)

    traversals = []
    for source, target in zip(ROUTE, ROUTE[1:]):
        t = drive_edge(scene, data, source, target, _SlippingOdometry(ekf, draws, loc), sense)
        traversals.append({"edge": f"{source}->{target}", "outcome": t.outcome, "end_node": t.end_node,
                           "recoveries": t.recoveries, "physics_steps": t.physics_steps,
                           **{k: repr(float(getattr(t, k))) for k in FLOAT_FIELDS},
                           "final_pose": [repr(float(v)) for v in t.final_pose]})
    return {"traversals": traversals, "ticks": ticks, "ticks_sha256": digest.hexdigest()}


FLOAT_TOLERANCE = 1e-9
"""Across platforms: the last-bit rounding differences measured between two x86-64 vendors are ~1e-15."""


def _close(got: dict, want: dict) -> bool:
    """Same outcomes, nodes and step counts; every float within FLOAT_TOLERANCE (relative or absolute)."""
    for key, value in want.items():
        mine = got[key]
        if isinstance(value, list):
            if any(abs(float(a) - float(b)) > FLOAT_TOLERANCE * max(1.0, abs(float(b))) for a, b in zip(mine, value)):
                return False
        elif key in FLOAT_FIELDS:
            if abs(float(mine) - float(value)) > FLOAT_TOLERANCE * max(1.0, abs(float(value))):
                return False
        elif mine != value:
            return False
    return True


def _golden() -> dict[str, dict]:
    return json.loads(GOLDEN.read_text())["platforms"]


def test_route_matches_the_golden_bit_for_bit_here_and_closely_everywhere():
    got = drive_route()
    goldens = _golden()
    mine = goldens.get(sc.platform_key())
    if mine is not None:
        assert got["traversals"] == mine["traversals"]
        assert (got["ticks"], got["ticks_sha256"]) == (mine["ticks"], mine["ticks_sha256"])
    for key, entry in goldens.items():
        assert got["ticks"] == entry["ticks"], key
        assert [_close(a, b) for a, b in zip(got["traversals"], entry["traversals"])] == [True] * len(ROUTE[1:]), key


@pytest.mark.slow  # the route twice (~2 s); the bit-for-bit golden of this machine stays in the fast set
def test_route_is_bit_identical_twice_on_this_machine():
    assert drive_route() == drive_route()


if __name__ == "__main__":
    if sys.argv[1:] not in (["--write"], ["--write", "--only-here"]):
        sys.exit("usage: python tests/sim/physics/test_drive_determinism.py --write [--only-here]")
    entries = _golden() if GOLDEN.exists() and "--only-here" not in sys.argv else {}
    entries[sc.platform_key()] = drive_route()
    GOLDEN.write_text(json.dumps({"platforms": entries}, indent=1) + "\n")
    print(f"wrote {GOLDEN} ({sc.platform_key()})")
