"""Start-up time: `memoguard --help`, and a physical `memoguard run` up to its first drive (docs/performance.md).

    python benchmarks/bench_start.py SCENARIO --bank BANK [--runs 5]

Each run is a fresh interpreter, as a user's command is. `--help`: the process's wall time. The
physical run (`memoguard run SCENARIO --world physical --policy memo_guard --memory BANK`, warm
calibration cache) is the real CLI with one hook: a meta-path finder that, once
`memoguard.sim.worlds.physical_world` is loaded, replaces its `drive_edge` by a stopwatch, so the process
prints the wall time from interpreter start to the first physical drive and exits. Printed: the
range over `--runs` of each.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

FIRST_DRIVE = """
import os, sys, time, importlib.abc, importlib.machinery
start = time.perf_counter()

class StopAtFirstDrive(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != "memoguard.sim.worlds.physical_world":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        load = spec.loader.exec_module

        def exec_module(module):
            load(module)

            def first_drive(*args, **kwargs):
                print(f"{time.perf_counter() - start:.4f}")
                sys.stdout.flush()
                os._exit(0)
            module.drive_edge = first_drive
        spec.loader.exec_module = exec_module
        return spec

sys.meta_path.insert(0, StopAtFirstDrive())
from memoguard.viz.cli import main
sys.exit(main(sys.argv[1:]))
"""


def help_wall() -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "memoguard", "--help"], check=True, capture_output=True)
    return time.perf_counter() - t0


def first_drive_wall(scenario: str, bank: str) -> float:
    out = subprocess.run([sys.executable, "-c", FIRST_DRIVE, "run", scenario, "--world", "physical",
                          "--policy", "memo_guard", "--memory", bank], check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario")
    ap.add_argument("--bank", required=True)
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    first_drive_wall(args.scenario, args.bank)  # warms the calibration cache and the OS file cache
    helps = [help_wall() for _ in range(args.runs)]
    drives = [first_drive_wall(args.scenario, args.bank) for _ in range(args.runs)]
    print(f"memoguard --help: {min(helps):.3f}-{max(helps):.3f} s wall ({args.runs} runs)")
    print(f"physical memoguard run, start to first drive: {min(drives):.3f}-{max(drives):.3f} s wall ({args.runs} runs)")


if __name__ == "__main__":
    main()
