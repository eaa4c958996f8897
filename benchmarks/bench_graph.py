"""Graph-world throughput per policy and retrieval latency vs bank size, each against a naive baseline
measured in the same run.

    python benchmarks/bench_graph.py [--trials N] [--sizes 12000,100000,1000000]

Reads the reference's 179 filtered scenarios (../shared/reference) when present, else generates 180.
One core: everything runs in this process.
"""

from __future__ import annotations

import argparse
import random
import time
from dataclasses import replace
from pathlib import Path


from memoguard.actions import allowed_actions
from memoguard.config import DEFAULT, SimConfig
from memoguard.memory import MemoryBank
from memoguard.policies import PAPER_POLICIES, make_policy
from memoguard.retrieval import Retriever
from memoguard.state import RobotState
from memoguard.sim.graph_world import GraphWorld
from memoguard.sim.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps
from memoguard.sim.runner import run_episode, trial_seed
from memoguard.sim.runspec import RunSpec, build_runtime

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "filtered_scenarios"


def clean_scenarios():
    from memoguard.sim.scenario import load_scenarios
    if REFERENCE.exists():
        return load_scenarios([REFERENCE])
    from memoguard.sim.families import FAMILIES
    from memoguard.sim.generate import generate_family
    rng = random.Random(0)
    return [s for f in FAMILIES.values() for s in generate_family(f, 60, rng)]


def naive_retrieve(memories, state, graph, mission, allowed, config):
    """Per-memory Python loop over the spec's formula: the baseline the columnar retriever replaces."""
    vis_rank = {"near_zero": 0, "low": 1, "high": 2}
    obs_rank = {"none": 0, "partial_blockage": 1, "blocked": 2}
    conf_rank = {"low": 0, "medium": 1, "high": 2}
    level = config.confidence_level(state.confidence)
    lo = 5 * int(state.battery // 5)
    best, best_key = None, None
    for m in memories:
        if m.key.node != state.node or m.intent.target != mission.target or m.action not in allowed:
            continue
        edge = graph.edge(state.node, m.to_node) if m.to_node not in (None, state.node) else None
        vis = 1 - abs(vis_rank[m.key.visibility] - vis_rank[graph.nodes[state.node].visibility]) / 2
        obs = 1 - abs(obs_rank[m.key.obstacle] - obs_rank[edge.obstacle if edge else "none"]) / 2
        a, b = m.key.edge_cost, (edge.battery_cost if edge else None)
        cost = 1.0 if a is None and b is None else 0.0 if a is None or b is None else max(0, 1 - abs(a - b) / max(a, b, 1))
        bat = max(0, 1 - abs((m.key.battery_low + m.key.battery_high) / 2 - (lo + 2.5)) / max(m.key.battery_high, lo + 5, 1))
        loc = 1 - abs(conf_rank[m.key.confidence_level] - conf_rank[level]) / 2
        score = (8 * (vis + obs + cost) / 3 + 2 * (bat + loc) / 2) / 10
        key = (score, m.outcome.success_rate, m.outcome.successes)
        if best_key is None or key > best_key:
            best, best_key = m, key
    return best


def scaled_bank(bank: MemoryBank, size: int) -> MemoryBank:
    """`size` memories: copies of the real ones spread over other (synthetic) source scenarios."""
    base = bank.memories
    out = [m if i < len(base) else replace(m, intent=replace(m.intent, scenario_id=f"{m.intent.scenario_id}#{i}"))
           for i, m in zip(range(size), (base[j % len(base)] for j in range(size)))]
    return MemoryBank(out)


def queries(traps, n, rng):
    out = []
    for _ in range(n):
        s = rng.choice(traps)
        g = s.graph()
        state = RobotState(rng.choice(list(g.nodes)), rng.uniform(20, 100), rng.uniform(0.5, 1.0))
        out.append((state, g, s.mission))
    return out


def time_per_call(fn, items, repeat=3):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        for item in items:
            fn(*item)
        best = min(best, (time.perf_counter() - t) / len(items))
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=5, help="trials per trap scenario for the throughput test")
    ap.add_argument("--sizes", default="12000,100000,1000000")
    args = ap.parse_args()
    config = SimConfig()
    clean = clean_scenarios()
    traps = make_traps(clean, 0)
    spec = RunSpec()
    bank = build_bank(clean, NOMINAL_BANK_POLICIES, 50, 0, spec, progress=False)
    runtime = build_runtime(spec, bank)
    print(f"bank: {len(bank)} memories (nominal recipe, 50 trials × {len(clean)} scenarios)\n")

    print("graph-world throughput, one core, full bank:")
    retriever, spent = runtime.retriever, [0.0, 0]
    plain_retrieve = retriever.retrieve

    def timed_retrieve(*a, **kw):  # measures retrieval as a sweep really calls it
        t0 = time.perf_counter()
        out = plain_retrieve(*a, **kw)
        spent[0] += time.perf_counter() - t0
        spent[1] += 1
        return out

    retriever.retrieve = timed_retrieve
    for name in PAPER_POLICIES + ("oracle",):
        policy, world = make_policy(name, runtime), GraphWorld(config, DEFAULT)
        steps, t = 0, time.perf_counter()
        for s in traps:
            for k in range(args.trials):
                steps += len(run_episode(world, policy, s, trial_seed(0, s.id, k)).steps)
        dt = time.perf_counter() - t
        n = len(traps) * args.trials
        print(f"  {name:18s} {n / dt:8.0f} trials/s  {1e6 * dt / steps:6.1f} µs/step")
    retriever.retrieve = plain_retrieve
    print(f"  retrieval inside these sweeps: {1e6 * spent[0] / max(spent[1], 1):.1f} µs per decision "
          f"over {spent[1]} decisions ({len(bank)} memories)")

    print("\nretrieval latency per decision (top-1, phase mask), columnar vs naive loop:")
    rng = random.Random(1)
    for size in map(int, args.sizes.split(",")):
        big = scaled_bank(bank, size)
        t = time.perf_counter()
        retriever = Retriever(big, config)
        build = time.perf_counter() - t
        qs = queries(traps, 300, rng)
        allowed = allowed_actions(False)
        cold_qs = [(st, replace_graph(g), m) for st, g, m in qs]  # graphs the retriever has not cached yet
        ours_cold = time_per_call(lambda st, g, m: retriever.retrieve(st, g, m, allowed), cold_qs, repeat=1)
        ours = time_per_call(lambda st, g, m: retriever.retrieve(st, g, m, allowed), qs)
        naive_qs = qs[: max(3, 3000000 // size)]
        naive = time_per_call(lambda st, g, m: naive_retrieve(big.memories, st, g, m, allowed, config), naive_qs, 1)
        print(f"  {size:>9,d} memories: {1e6 * ours:8.1f} µs warm, {1e6 * ours_cold:8.1f} µs cold graph, "
              f"naive {1e6 * naive:10.1f} µs  → {naive / ours:7.0f}× (index build {build:.1f} s)")


def replace_graph(g):
    """A fresh copy of the graph, so the retriever's per-graph caches start cold."""
    from memoguard.graph import TopoGraph
    return TopoGraph(g.nodes.values(), g.edges, g.config)


if __name__ == "__main__":
    main()
