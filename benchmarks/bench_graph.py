"""Graph-world throughput per policy and retrieval latency vs bank size, each against a naive baseline
measured in the same run.

    python benchmarks/bench_graph.py [--trials N] [--sizes 12000,100000,1000000] [--bank BANK] [--retrieval-only]

Reads the reference's 179 filtered scenarios (../shared/reference) when present, else generates 180;
`--bank` reads a saved bank (JSON or columnar) instead of building the nominal one. Retrieval is timed
three ways per bank size: *first* — the first queries of a freshly built index (nothing cached);
*cold* — the first query on a graph the retriever has never seen (what a new trial pays; caches that
do not depend on the graph, e.g. the agent part per battery range, may be warm); *warm* — the same
query again (a cache hit). The naive per-memory loop is timed on the cold queries.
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
from memoguard.sim.worlds.graph_world import GraphWorld
from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps
from memoguard.sim.worlds.runner import run_episode, trial_seed
from memoguard.sim.eval.runspec import RunSpec, build_runtime

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "filtered_scenarios"


def clean_scenarios():
    from memoguard.sim.scenarios.scenario import load_scenarios
    if REFERENCE.exists():
        return load_scenarios([REFERENCE])
    from memoguard.sim.scenarios.families import FAMILIES
    from memoguard.sim.scenarios.generate import generate_family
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
        g = s.graph(SimConfig())
        state = RobotState(rng.choice(list(g.nodes)), rng.uniform(20, 100), rng.uniform(0.5, 1.0))
        out.append((state, g, s.mission))
    return out


def time_per_call(fn, items, repeat=3, clock=time.perf_counter):
    best = float("inf")
    for _ in range(repeat):
        t = clock()
        for item in items:
            fn(*item)
        best = min(best, (clock() - t) / len(items))
    return best


def cpu_per_call(fn, items, repeat=3):
    """Seconds of this process's CPU per call: other load on shared cores does not inflate it."""
    return time_per_call(fn, items, repeat, time.process_time)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=5, help="trials per trap scenario for the throughput test")
    ap.add_argument("--sizes", default="12000,100000,1000000")
    ap.add_argument("--bank", default=None, help="a saved bank to use (default: build the nominal one)")
    ap.add_argument("--retrieval-only", action="store_true", help="skip the throughput sweeps")
    args = ap.parse_args()
    config = SimConfig()
    clean = clean_scenarios()
    traps = make_traps(clean, 0)
    spec = RunSpec()
    if args.bank:
        bank = MemoryBank.load(args.bank)
        print(f"bank: {len(bank)} memories ({args.bank})\n")
    else:
        bank = build_bank(clean, NOMINAL_BANK_POLICIES, 50, 0, spec, progress=False)
        print(f"bank: {len(bank)} memories (nominal recipe, 50 trials × {len(clean)} scenarios)\n")
    if not args.retrieval_only:
        throughput(bank, traps, spec, config, args.trials)
    retrieval_latency(bank, traps, config, [int(n) for n in args.sizes.split(",")])


def throughput(bank: MemoryBank, traps, spec: RunSpec, config: SimConfig, trials: int) -> None:
    runtime = build_runtime(spec, bank)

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
            for k in range(trials):
                steps += len(run_episode(world, policy, s, trial_seed(0, s.id, k)).steps)
        dt = time.perf_counter() - t
        n = len(traps) * trials
        print(f"  {name:18s} {n / dt:8.0f} trials/s  {1e6 * dt / steps:6.1f} µs/step")
    retriever.retrieve = plain_retrieve
    print(f"  retrieval inside these sweeps: {1e6 * spent[0] / max(spent[1], 1):.1f} µs per decision "
          f"over {spent[1]} decisions ({len(bank)} memories)")



def retrieval_latency(bank: MemoryBank, traps, config: SimConfig, sizes: list[int]) -> None:
    print("\nretrieval CPU time per decision (top-1, phase mask), columnar vs naive loop on the cold queries:")
    rng = random.Random(1)
    allowed = allowed_actions(False)
    for size in sizes:
        big = scaled_bank(bank, size)
        big.columns  # the bank's arrays: read from a columnar file, else built once per bank, not per index
        t = time.perf_counter()
        retriever = Retriever(big, config)
        build = time.perf_counter() - t
        call = lambda st, g, m: retriever.retrieve(st, g, m, allowed)  # noqa: E731
        qs = queries(traps, 1000, rng)
        first = cpu_per_call(call, [(st, replace_graph(g), m) for st, g, m in qs], repeat=1)
        cold = min(cpu_per_call(call, [(st, replace_graph(g), m) for st, g, m in qs], repeat=1) for _ in range(3))
        warm = cpu_per_call(call, qs)
        naive_qs = qs[: max(3, 3000000 // size)]
        naive = cpu_per_call(lambda st, g, m: naive_retrieve(big.memories, st, g, m, allowed, config), naive_qs, 1)
        print(f"  {size:>9,d} memories: first {1e6 * first:6.1f} µs, cold {1e6 * cold:6.1f} µs, "
              f"warm {1e6 * warm:5.1f} µs; naive {1e6 * naive:10.1f} µs = {naive / cold:6.0f}× cold "
              f"(index build {build:.2f} s)")


def replace_graph(g):
    """A fresh copy of the graph, so the retriever's per-graph caches start cold."""
    from memoguard.graph import TopoGraph
    return TopoGraph(g.nodes.values(), g.edges, g.config)


if __name__ == "__main__":
    main()
