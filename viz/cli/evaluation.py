"""How the command line runs an evaluation and reports it: one world's sweep (resumable, or learning
online) with its table and claims, and a paired sweep over several worlds with their comparisons."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from memoguard.atomic import check_output_dir
from memoguard.errors import MemoGuardError
from memoguard.viz.cli.options import needs_bank, policies, run_spec, warn_local_workers

if TYPE_CHECKING:
    from memoguard.sim.eval.paired import WorldRun


def eval_one(args: argparse.Namespace, run: WorldRun) -> None:
    """`eval` in one world: checks first, then the sweep into run.out, its table, claims and counts."""
    from memoguard.sim.eval.backends import make_backend
    from memoguard.sim.eval.run_options import check_bank_covers
    from memoguard.sim.scenarios.scenario import load_scenarios
    backend = make_backend(args.backend, args.workers, args.ray_address)
    names = policies("--policies", args.policies)
    needs_bank(names, args.memory)
    check_output_dir(run.out, "--out")
    if run.rrd_dir:
        check_output_dir(run.rrd_dir, "--rrd-dir")
    warn_local_workers(args)
    spec = run_spec(args, args.memory, run)
    scenarios = load_scenarios(args.paths, spec.config)
    check_bank_covers(spec, names, scenarios)
    if args.learn_online:
        _eval_online(args, run, names, spec, scenarios)
    else:
        _eval_sweep(args, run, names, spec, scenarios, backend)


def _eval_online(args: argparse.Namespace, run: WorldRun, names: Sequence[str], spec, scenarios) -> None:
    """MemoGuard+: one memory policy in one process, learning between trials."""
    from memoguard.policies import uses_memory
    from memoguard.sim.eval.online import evaluate_online
    from memoguard.viz.tables import metrics_table, render_summary
    if len(names) != 1 or not uses_memory(names[0]):
        raise MemoGuardError("--learn-online: give exactly one memory policy (the one that learns)")
    outcome = evaluate_online(scenarios, names[0], args.trials, args.seed, spec, run.out, args.learn_online,
                              with_steps=not args.no_steps, render_table=render_summary)
    print(metrics_table(outcome.summary["overall"]))
    print(f"{outcome.ran} trials run, {outcome.skipped} already done → {run.out}; "
          f"learned bank → {args.learn_online}")


def _eval_sweep(args: argparse.Namespace, run: WorldRun, names: Sequence[str], spec, scenarios, backend) -> None:
    from memoguard.config import AuditConfig
    from memoguard.sim.eval.evaluate import evaluate
    from memoguard.sim.eval.manifest import RunMismatch
    from memoguard.viz.tables import claims, metrics_table, render_summary
    observe = None
    if run.rrd_dir:
        from memoguard.viz.recording import RecordingPlan
        Path(run.rrd_dir).mkdir(parents=True, exist_ok=True)
        observe = RecordingPlan(str(Path(run.rrd_dir).resolve()), args.rrd_every)
    started = time.monotonic()
    try:
        outcome = evaluate(scenarios, names, args.trials, args.seed, spec, run.out, with_steps=not args.no_steps,
                           render_table=render_summary, backend=backend, observe=observe, force_new=args.force_new,
                           audit_config=AuditConfig(false_reject_samples=args.audit_replays))
    except RunMismatch as err:
        raise MemoGuardError(f"{err}: resume with the same parameters, choose another --out, or pass --force-new "
                             "(the old results are moved aside, not deleted)") from None
    if outcome.moved_aside is not None:
        print(f"the previous run's results were moved to {outcome.moved_aside}", file=sys.stderr)
    print(metrics_table(outcome.summary["overall"]))
    for line in claims(outcome.summary["overall"]):
        print(f"* {line}")
    print(f"{outcome.ran} trials run, {outcome.skipped} already done, {outcome.failed} failed, "
          f"{time.monotonic() - started:.1f} s → {run.out}")


def eval_paired(args: argparse.Namespace, runs: Sequence[WorldRun]) -> None:
    """The same trials in each world (every world's options checked before any trial), then each later
    world compared with the first into --out/<stem>.md and .json."""
    from memoguard.sim.eval.paired import comparisons
    from memoguard.viz.compare import compare_folders, write_comparison
    for run in runs:
        run_spec(args, args.memory, run)
    for run in runs:
        print(f"== {run.world} ==")
        eval_one(args, run)
    out = Path(args.out)
    for c in comparisons(runs):
        doc = compare_folders(Path(c.a.out), Path(c.b.out), labels=(c.a.world, c.b.world), bootstrap=args.bootstrap,
                              seed=args.seed)
        write_comparison(doc, out / f"{c.stem}.md", out / f"{c.stem}.json")
        print(f"{c.a.world} vs {c.b.world}: {doc['pairs']} paired trials → {out / (c.stem + '.md')}, "
              f"{out / (c.stem + '.json')}")
