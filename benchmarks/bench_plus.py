"""MemoGuard+ throughput as a ratio of MemoGuard's, graph world, one core, measured in the same run.

    python benchmarks/bench_plus.py [--trials N] [--rounds R] [--bank BANK]

The two policies run in alternating rounds over the same trap trials (best round of each), so a
shared or throttled CPU slows both alike. Without --bank the nominal bank is built first (as in
bench_graph.py). The target is a ratio ≥ 0.5 (docs/memoguard-plus.md).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from memoguard.config import DEFAULT, SimConfig  # noqa: E402
from memoguard.memory import MemoryBank  # noqa: E402
from memoguard.policies import make_policy  # noqa: E402
from memoguard.sim.worlds.graph_world import GraphWorld  # noqa: E402
from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps  # noqa: E402
from memoguard.sim.worlds.runner import run_episode, trial_seed  # noqa: E402
from memoguard.sim.eval.runspec import RunSpec, build_runtime  # noqa: E402

from bench_graph import clean_scenarios  # noqa: E402

POLICIES = ("memo_guard", "memo_guard_plus")


def sweep(name, runtime, traps, trials, config) -> tuple[float, int]:
    world, steps, t = GraphWorld(config, DEFAULT), 0, time.perf_counter()
    for s in traps:
        for k in range(trials):
            steps += len(run_episode(world, make_policy(name, runtime), s, trial_seed(0, s.id, k)).steps)
    return time.perf_counter() - t, steps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=3, help="trials per trap scenario per round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--bank", default=None, help="a bank file (default: build the nominal bank)")
    args = ap.parse_args()
    config, spec = SimConfig(), RunSpec()
    clean = clean_scenarios()
    traps = make_traps(clean, 0)
    bank = MemoryBank.load(args.bank) if args.bank else build_bank(clean, NOMINAL_BANK_POLICIES, 50, 0, spec,
                                                                   progress=False)
    runtime = build_runtime(spec, bank)
    for name in POLICIES:  # warm the retriever's per-graph caches equally for both
        sweep(name, runtime, traps[:30], 1, config)
    best = {name: (float("inf"), 0) for name in POLICIES}
    for _ in range(args.rounds):
        for name in POLICIES:
            dt, steps = sweep(name, runtime, traps, args.trials, config)
            best[name] = min(best[name], (dt, steps))
    n = len(traps) * args.trials
    rate = {name: n / best[name][0] for name in POLICIES}
    print(f"graph world, {len(traps)} traps × {args.trials} trials, best of {args.rounds} rounds, {len(bank)} memories:")
    for name in POLICIES:
        dt, steps = best[name]
        print(f"  {name:16s} {rate[name]:8.0f} trials/s  {1e6 * dt / steps:6.1f} µs/step")
    print(f"  ratio memo_guard_plus / memo_guard: {rate['memo_guard_plus'] / rate['memo_guard']:.2f} (target ≥ 0.50)")


if __name__ == "__main__":
    main()
