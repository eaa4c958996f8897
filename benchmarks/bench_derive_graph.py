"""Deriving a route graph from the map alone (`site import` without `--graph`): how long it takes and what
it gives on bench_site_scene.py's 30 x 50 m warehouse at 3 cm (1000 x 1667 px), clean and jagged, and on
the depot (../shared/sites/depot, or $MEMOGUARD_SITES/depot) when it is there.

    python benchmarks/bench_derive_graph.py [--noise 0.15] [--repeat 3]

Times the clearance field (the importer computes it anyway) apart from the derivation proper, the best of
`--repeat` runs each, and prints the node kinds and lanes. Asserts nothing.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from benchmarks.bench_site_scene import DEPOT, warehouse
from memoguard.sim.scenarios.map_server import read_map
from memoguard.sim.sites.derive import derive_route_graph


def measure(label: str, yaml: Path, repeat: int) -> None:
    best_clear = best_derive = float("inf")
    for _ in range(repeat):
        grid = read_map(yaml).grid  # a fresh grid: no cached clearance
        start = time.perf_counter()
        grid.clearance
        cleared = time.perf_counter()
        doc = derive_route_graph(grid, "bench")
        best_clear, best_derive = min(best_clear, cleared - start), min(best_derive, time.perf_counter() - cleared)
    print(f"{label:<28} {grid.rows} x {grid.cols} px: clearance {best_clear:.2f} s, derivation {best_derive:.2f} s "
          f"(best of {repeat})")
    print(f"  {doc['memoguard_derived']['settings'].split(':')[0]}")
    for warning in doc["memoguard_derived"]["warnings"]:
        print(f"  warning: {warning}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noise", type=float, default=0.15)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    from scipy import ndimage  # noqa: F401  (imported before the clock starts)

    with tempfile.TemporaryDirectory() as tmp:
        for label, noise in (("warehouse, clean", 0.0), (f"warehouse, noise {args.noise}", args.noise)):
            folder = Path(tmp) / str(noise)
            folder.mkdir()
            measure(label, warehouse(folder, noise)[0], args.repeat)
    if DEPOT.is_file():
        measure("depot", DEPOT, args.repeat)


if __name__ == "__main__":
    main()
