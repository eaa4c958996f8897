"""Physics on ≥ 200 generated layouts: the full run of tests/sim/geometry/test_generated_scenes.py.

    python benchmarks/bench_generated_scenes.py [--seeds 240] [--workers 2]

For every seeded random planar topology (trees, cycles, ladders, grids, combs, wheels; 5–40 nodes;
seeded edge costs 1–7): lay it out, compile the scene, drive a clear crossing of every corridor in both
directions from an arrival heading, and compare the energy with the geometric model's prediction.
Prints per topology kind: topologies, refused by the layout, scenes with a failed crossing, MuJoCo
warnings, crossings driven, median and p90 |predicted − realized| / realized, and the worst scene's
median; then the totals. Acceptance: no failed crossing, no warning, median error ≤ 10 %.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "sim" / "geometry"))

from test_autolayout import KINDS  # noqa: E402
from test_generated_scenes import SceneCheck, check_scene, energy_model  # noqa: E402

from memoguard.errors import MemoGuardError  # noqa: E402


def _one(seed: int) -> SceneCheck | str:
    try:
        return check_scene(seed, energy_model())  # the calibration table is cached: cheap after the first
    except MemoGuardError as err:
        return str(err)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=240)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    energy_model()  # calibrate once, before the workers look it up
    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(_one, range(args.seeds)))
    print(f"{args.seeds} topologies in {time.perf_counter() - start:.0f} s on {args.workers} workers")
    print("kind     topologies refused failed warnings crossings  median%  p90%  worst scene median%")
    groups = {kind: [r for s, r in enumerate(results) if KINDS[s % len(KINDS)] == kind] for kind in KINDS}
    groups["all"] = results
    for kind, rows in groups.items():
        checks = [r for r in rows if isinstance(r, SceneCheck)]
        errors = sorted(e for c in checks for e in c.errors_pct)
        if not errors:
            print(f"{kind:<8} {len(rows):>10} {len(rows) - len(checks):>7}")
            continue
        print(f"{kind:<8} {len(rows):>10} {len(rows) - len(checks):>7} {sum(bool(c.failed) for c in checks):>6}"
              f" {sum(c.warnings for c in checks):>8} {len(errors):>9} {statistics.median(errors):>8.1f}"
              f" {errors[int(0.9 * (len(errors) - 1))]:>5.1f} {max(c.median_error_pct for c in checks):>8.1f}")
    for seed, r in enumerate(results):
        if isinstance(r, SceneCheck) and r.failed:
            print(f"seed {seed}: failed {', '.join(r.failed[:4])}")
        elif isinstance(r, str):
            print(f"seed {seed}: refused: {r}")


if __name__ == "__main__":
    main()
