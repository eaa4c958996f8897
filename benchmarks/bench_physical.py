"""Wall time of physical-world trials on one core, and the cost of recording them.

    python benchmarks/bench_physical.py [--per-group 2] [--bank BANK]

Runs the four paper policies, one trial each, on the first trap scenarios of every family × trap
type (generated and trapped here, or --traps DIR), in this process. Prints the median and p90 wall
time per trial per policy, physics seconds simulated per wall second, and the wall-time ratio of
recording a trial to Rerun against not recording it (same trials, same seeds).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path


from memoguard.policies import PAPER_POLICIES, make_policy
from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps
from memoguard.sim.worlds.runner import run_episode, trial_seed
from memoguard.sim.eval.runspec import RunSpec, build_runtime, make_world


def trap_set(per_group: int, traps_dir: str | None):
    from memoguard.sim.scenarios.scenario import load_scenarios
    if traps_dir:
        traps = load_scenarios([traps_dir])
    else:
        import random
        from memoguard.sim.scenarios.families import FAMILIES
        from memoguard.sim.scenarios.generate import generate_family
        rng = random.Random(0)
        traps = make_traps([s for f in FAMILIES.values() for s in generate_family(f, 6, rng)], 0)
    groups: dict[tuple[str, str], list] = {}
    for t in traps:
        groups.setdefault((t.family, t.trap_type), []).append(t)
    return [t for g in groups.values() for t in g[:per_group]], traps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--per-group", type=int, default=2)
    ap.add_argument("--traps", default=None)
    ap.add_argument("--bank", default=None)
    args = ap.parse_args()
    subset, _ = trap_set(args.per_group, args.traps)
    spec = RunSpec(world="physical", bank_path=args.bank)
    bank = None
    if args.bank is None:
        sources = {t.trap.source_id: t for t in subset}
        clean = [t.with_changes(id=sid, trap=None) for sid, t in sources.items()]
        bank = build_bank(clean, NOMINAL_BANK_POLICIES, 10, 0, RunSpec(), progress=False)
    runtime = build_runtime(spec, bank)
    world = make_world(spec)
    walls: dict[str, list[float]] = {p: [] for p in PAPER_POLICIES}
    sim_s = wall_total = 0.0
    for policy in PAPER_POLICIES:
        for s in subset:
            t = time.perf_counter()
            r = run_episode(world, make_policy(policy, runtime), s, trial_seed(0, s.id, 0))
            dt = time.perf_counter() - t
            walls[policy].append(dt)
            wall_total += dt
            sim_s += sum(st.execution.physics.sim_time_s + st.execution.physics.fallback_time_s for st in r.steps)
    every = [w for ws in walls.values() for w in ws]
    print(f"{len(every)} physical trials, {len(subset)} trap scenarios × {len(PAPER_POLICIES)} policies, one core")
    for policy, ws in walls.items():
        print(f"  {policy:18s} median {statistics.median(ws):5.2f} s  p90 {sorted(ws)[int(0.9 * len(ws))]:5.2f} s")
    print(f"  all policies       median {statistics.median(every):5.2f} s; {sim_s / wall_total:.0f}× real time")

    from memoguard.viz.recording import TrialRecorder
    plain = recorded = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for i, s in enumerate(subset):
            policy = make_policy("memo_guard", runtime)
            t = time.perf_counter()
            run_episode(world, policy, s, trial_seed(1, s.id, 0))
            plain += time.perf_counter() - t
            t = time.perf_counter()
            with TrialRecorder(Path(tmp) / f"{i}.rrd", policy="memo_guard") as rec:
                run_episode(world, policy, s, trial_seed(1, s.id, 0), observer=rec)
            recorded += time.perf_counter() - t
    print(f"recording overhead (memo_guard, same trials): {recorded / plain - 1:+.1%} wall time")


if __name__ == "__main__":
    main()
