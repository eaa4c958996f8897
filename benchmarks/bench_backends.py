"""Sweep throughput on the local and Ray backends at 1 and 2 workers, per world, and the 2-worker speed-up.

    python benchmarks/bench_backends.py [--per-family N] [--trials N] [--physical-trials N]
                                        [--backends local,ray] [--worlds graph,physical] [--no-steps] [--repeat N]

Each figure is a whole `evaluate` call into a fresh folder (pool start-up, shipping the job, writing
results.jsonl and the summary included) on the paper's four policies over the trap scenarios. Ray runs
on one local instance with 2 CPUs, started once; its start-up is reported on its own. The physical
world is measured when sim/worlds/physical_world.py exists. Other load on the machine lowers the speed-up:
the load average is printed before and after.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import random
import tempfile
import time
from pathlib import Path


from memoguard.policies import PAPER_POLICIES
from memoguard.sim.eval.backends import Backend, LocalBackend, RayBackend
from memoguard.sim.eval.evaluate import evaluate
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.scenarios.generate import generate_family
from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps
from memoguard.sim.eval.runspec import RunSpec


def loadavg() -> str:
    return Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"


def rate(backend: Backend, traps, spec: RunSpec, trials: int, steps: bool, repeat: int) -> tuple[float, int]:
    """Best trials/s over `repeat` whole sweeps, and how many trials failed (they count: they ran)."""
    best, failed = 0.0, 0
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as out:
            t = time.perf_counter()
            outcome = evaluate(traps, PAPER_POLICIES, trials, 0, spec, out, with_steps=steps, progress=False,
                               backend=backend)
            best, failed = max(best, outcome.ran / (time.perf_counter() - t)), outcome.failed
    return best, failed


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--per-family", type=int, default=5, help="clean scenarios per family (3 traps each)")
    ap.add_argument("--trials", type=int, default=100, help="graph-world trials per trap scenario and policy")
    ap.add_argument("--physical-traps", type=int, default=9, help="trap scenarios for the physical world")
    ap.add_argument("--physical-trials", type=int, default=1, help="physical-world trials per trap and policy")
    ap.add_argument("--backends", default="local,ray")
    ap.add_argument("--worlds", default="graph,physical")
    ap.add_argument("--no-steps", action="store_true", help="results.jsonl without step records")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    print(f"{os.cpu_count()} CPUs, load average {loadavg()} before")

    rng = random.Random(0)
    clean = [s for fam in FAMILIES.values() for s in generate_family(fam, args.per_family, rng)]
    traps = make_traps(clean, 0)
    work = Path(tempfile.mkdtemp())
    build_bank(clean, NOMINAL_BANK_POLICIES, 20, 0, RunSpec(), progress=False).save(work / "bank.json")

    wanted = args.worlds.split(",")
    worlds = [("graph", traps, args.trials)] if "graph" in wanted else []
    if "physical" in wanted and importlib.util.find_spec("memoguard.sim.worlds.physical_world") is None:
        print("physical world: skipped, sim/worlds/physical_world.py does not exist yet")
    elif "physical" in wanted:
        spread = traps[:: max(1, len(traps) // args.physical_traps)][: args.physical_traps]
        worlds.append(("physical", spread, args.physical_trials))

    backends = args.backends.split(",")
    if "ray" in backends:
        import ray
        t = time.perf_counter()
        ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="warning")
        print(f"ray {ray.__version__}: local instance (2 CPUs) started in {time.perf_counter() - t:.1f} s, "
              "not counted below")

    for world, scenarios, trials in worlds:
        spec = RunSpec(world=world, bank_path=str(work / "bank.json"))
        n = len(scenarios) * len(PAPER_POLICIES) * trials
        print(f"\n{world} world: {len(scenarios)} traps × {len(PAPER_POLICIES)} policies × {trials} trials = {n} "
              f"trials{'' if args.no_steps else ', with step records'}", flush=True)
        for kind in backends:
            make = LocalBackend if kind == "local" else RayBackend
            (one, failed), (two, _) = (rate(make(w), scenarios, spec, trials, not args.no_steps, args.repeat)
                                       for w in (1, 2))
            print(f"  {kind:5s}  1 worker {one:8.2f} trials/s   2 workers {two:8.2f} trials/s   → {two / one:.2f}×"
                  f"{f'   ({failed} failed trials, retried then recorded)' if failed else ''}", flush=True)
    print(f"\nload average {loadavg()} after")


if __name__ == "__main__":
    main()
