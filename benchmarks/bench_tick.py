"""Where a physical trial's 50 Hz control tick spends its Python time (target: ≤ 60 µs a tick).

    python benchmarks/bench_tick.py TRAPS_DIR --bank BANK [--trials 12]

Runs the trials `bench_serial_overhead.py` runs (trap files of TRAPS_DIR in sorted order, every
eighth from the fifth, the four paper policies in turn, seed 0) twice in this process:

1. **Plain**, with only `mj_step` timed: the drives' wall time less their physics, per control tick,
   is the Python a tick costs (the controller, sensing, estimator and bookkeeping, nothing else).
2. **Per function**, every function below wrapped in a timer (≈ 0.3 µs a call, reported): µs per tick
   of each, inclusive of what it calls, so the rows overlap where one calls another.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import time
from collections import defaultdict
from pathlib import Path

import mujoco

import memoguard.sim.physics.drive as drive_module
import memoguard.sim.worlds.physical_world as physical_world
from memoguard.policies import PAPER_POLICIES
from memoguard.sim.eval.runspec import RunSpec, build_runtime, make_world
from benchmarks.bench_serial_overhead import _run

TIMED = (
    ("memoguard.sim.physics.drive", "_Driver._step"),
    ("memoguard.sim.physics.drive", "_Driver._set_terrain"),
    ("memoguard.sim.physics.perception", "RangeFan.scan"),
    ("memoguard.sim.physics.perception", "RangeFan.walls_from"),
    ("memoguard.sim.physics.drive_localize", "WallFixes.match"),
    ("memoguard.sim.physics.drive_map", "DebrisMap.add_scan"),
    ("memoguard.sim.physics.drive_plan", "Leg.plan"),
    ("memoguard.sim.physics.drive_plan", "Leg.to_local"),
    ("memoguard.sim.physics.drive_control", "WheelController.volts"),
    ("memoguard.sim.physics.drive_recovery", "StallMonitor.check"),
    ("memoguard.sim.physics.ekf", "LocalizationEKF.predict"),
    ("memoguard.sim.physics.ekf", "LocalizationEKF.update_scan"),
    ("memoguard.sim.physics.ekf", "LocalizationEKF._update_beacons"),
    ("memoguard.sim.physics.ekf", "LocalizationEKF._update_walls"),
    ("memoguard.sim.physics.ekf", "_gated_walls"),
    ("memoguard.sim.physics.sensing", "BeaconReceiver.sense"),
    ("memoguard.sim.worlds.physical_world", "wheel_odometry"),
    ("memoguard.sim.worlds.physical_world", "_SlippingOdometry.predict"),
    ("memoguard.sim.physics.drive", "motor_energy_j"),
    ("memoguard.sim.physics.drive", "planar_pose"),
)
"""(module, attribute path) of every function timed; missing ones are skipped, so the list outlives refactors."""


class _TimedMujoco:
    """Stands in for `mujoco` inside `sim.physics.drive`: times every `mj_step` chunk."""

    def __init__(self):
        self.seconds, self.chunks = 0.0, 0

    def __getattr__(self, name):
        return getattr(mujoco, name)

    def mj_step(self, m, d, nstep=1):
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep)
        self.seconds += time.perf_counter() - t0
        self.chunks += 1


def _drives(world, runtime, trials) -> tuple[float, float, int]:
    """(drive wall s, physics s, ticks) of the trials, mj_step timed."""
    timer, drive_edge, walls = _TimedMujoco(), physical_world.drive_edge, []

    def timed(*a, **kw):
        traversal = drive_edge(*a, **kw)
        walls.append(traversal.wall_time_s)
        return traversal
    physical_world.drive_edge, drive_module.mujoco = timed, timer
    try:
        for path, policy in trials:
            _run(world, runtime, path, policy)
    finally:
        physical_world.drive_edge, drive_module.mujoco = drive_edge, mujoco
    return sum(walls), timer.seconds, timer.chunks


def _resolve(module: str, path: str):
    try:
        owner = importlib.import_module(module)
    except ModuleNotFoundError:
        return None, path, None
    *parents, name = path.split(".")
    for p in parents:
        owner = getattr(owner, p, None)
        if owner is None:
            return None, name, None
    return owner, name, owner.__dict__.get(name) if isinstance(owner, type) else getattr(owner, name, None)


def _wrap(totals, calls, key, fn):
    @functools.wraps(fn)
    def timed(*a, **kw):
        t0 = time.perf_counter()
        try:
            return fn(*a, **kw)
        finally:
            totals[key] += time.perf_counter() - t0
            calls[key] += 1
    return timed


def _per_function(world, runtime, trials) -> tuple[dict, dict, int]:
    totals, calls, saved = defaultdict(float), defaultdict(int), []
    for module, path in TIMED:
        owner, name, fn = _resolve(module, path)
        if fn is None:
            continue
        saved.append((owner, name, fn))
        setattr(owner, name, _wrap(totals, calls, f"{module.rsplit('.', 1)[1]}.{path}", fn))
    try:
        _, _, ticks = _drives(world, runtime, trials)
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)
    return totals, calls, ticks


def _timer_cost() -> float:
    """Seconds one wrapped call adds."""
    totals, calls = defaultdict(float), defaultdict(int)
    noop = _wrap(totals, calls, "noop", lambda: None)
    n = 200_000
    t0 = time.perf_counter()
    for _ in range(n):
        noop()
    wrapped = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(n):
        (lambda: None)()
    return (wrapped - (time.perf_counter() - t0)) / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("traps")
    ap.add_argument("--bank", required=True)
    ap.add_argument("--trials", type=int, default=12)
    args = ap.parse_args()
    files = sorted(Path(args.traps).rglob("*.json"))[4::8][:args.trials]
    trials = [(f, PAPER_POLICIES[i % len(PAPER_POLICIES)]) for i, f in enumerate(files)]
    spec = RunSpec(world="physical", bank_path=args.bank)
    runtime, world = build_runtime(spec), make_world(spec)
    _drives(world, runtime, trials[:1])  # warm caches (calibration, scene builds)
    wall, physics, ticks = _drives(world, runtime, trials)
    print(f"plain: {len(trials)} trials, {ticks:,} ticks; drives {wall:.2f} s, physics {physics:.2f} s "
          f"({physics / ticks * 1e6:.1f} µs a tick); Python {(wall - physics) / ticks * 1e6:.1f} µs a tick; "
          f"drives/physics {wall / physics:.2f}")
    totals, calls, ticks = _per_function(world, runtime, trials)
    print(f"per function (inclusive, µs per tick; a timer adds {_timer_cost() * 1e6:.2f} µs a call):")
    for key in sorted(totals, key=totals.get, reverse=True):
        print(f"  {key:<40} {totals[key] / ticks * 1e6:7.1f}  ({calls[key] / ticks:.2f} calls a tick)")


if __name__ == "__main__":
    main()
