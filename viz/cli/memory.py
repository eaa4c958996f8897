"""The `memory` commands: `build` a bank from rollouts, `update` it from eval results, `export` it in
either format, and `calibrate-guard` MemoGuard+'s acceptance threshold."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from memoguard.atomic import check_output_file, write_json_atomic
from memoguard.errors import MemoGuardError
from memoguard.viz.cli.options import add_common, add_fallback, add_workers, needs_bank, policies, positive_int, \
    rate, run_spec, warn_workers


def cmd_memory_build(args: argparse.Namespace) -> None:
    from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank
    from memoguard.sim.scenarios.scenario import load_scenarios
    names = policies("--policy", args.policy) if args.policy else NOMINAL_BANK_POLICIES
    needs_bank(names, None)
    check_output_file(args.out, "--out")
    warn_workers(args.workers)
    spec = run_spec(args)
    scenarios = load_scenarios(args.scenarios, spec.config)
    bank = build_bank(scenarios, names, args.trials, args.seed, spec, args.workers)
    bank.save(args.out)
    print(f"{len(bank)} memories from {len(scenarios)} scenarios × {args.trials} trials of "
          f"{', '.join(names)} → {args.out}")


def cmd_memory_update(args: argparse.Namespace) -> None:
    from memoguard.config import SimConfig
    from memoguard.learning import updated_bank
    from memoguard.memory import MemoryBank
    from memoguard.sim.eval.evaluate import read_results
    bank = MemoryBank.load(args.bank)
    rows = []
    for path in args.results:
        p = Path(path)
        if not p.is_file():
            raise MemoGuardError(f"--from: no such results file {path!r}")
        rows += read_results(p)
    learned, entry = updated_bank(bank, rows, SimConfig(), {"update": "results", "from": [str(p) for p in args.results]})
    if entry["without_steps"] and not entry["reuse_outcomes"]:
        raise MemoGuardError(f"--from: {entry['without_steps']} trials reused memories but carry no step records "
                             "(written with --no-steps): credit goes to the reused step, so run eval with steps")
    learned.save(args.out or args.bank)
    print(f"{entry['reuse_outcomes']} reuse outcomes (a memory's reused steps in a trial; {entry['failed_reuses']} "
          f"broke their promise) from "
          f"{entry['trials']} trials → {entry['memories_updated']} memories updated, {entry['demoted_after']} demoted, "
          f"{entry['unmatched']} not in this bank, {entry['without_steps']} trials without steps → {args.out or args.bank}")


def cmd_memory_export(args: argparse.Namespace) -> None:
    from memoguard.memory import COLUMNAR_SUFFIX, MemoryBank
    check_output_file(args.out, "--out")
    bank = MemoryBank.load(args.bank)
    bank.save(args.out)
    layout = "columnar binary" if Path(args.out).suffix.lower() == COLUMNAR_SUFFIX else "JSON"
    print(f"{len(bank)} memories → {args.out} ({layout})")


def cmd_memory_calibrate_guard(args: argparse.Namespace) -> None:
    from memoguard.sim.eval.guard_calibration import calibrate_guard
    from memoguard.sim.scenarios.scenario import load_scenarios
    spec = run_spec(args, args.memory)
    if spec.world != "graph":
        raise MemoGuardError("--world: guard calibration runs counterfactual rollouts in the graph world only")
    scenarios = load_scenarios(args.scenarios, spec.config)
    report = calibrate_guard(scenarios, spec, args.alpha, args.delta, args.trials, args.seed, args.split)
    data = report.to_json()
    write_json_atomic(args.out, data)
    _print_guard(args, data, report.calibration.threshold)


def _print_guard(args: argparse.Namespace, data: dict, threshold: float) -> None:
    held = data["held_out"]
    cal = f"{data['calibration_points']} points of {data['calibration_clusters']} clean sources"
    rounds = "; ".join(f"λ {r['threshold']:.4f}: {r['bad']}/{r['points']} false, bound {r['far_upper_bound']:.4f} "
                       f"{'pass' if r['passed'] else 'fail'}" for r in data["rounds"])
    print(f"ungated pick: {data['ungated']['threshold']} on {data['ungated']['calibration_points']} points of "
          f"{data['ungated']['calibration_clusters']} clean sources; fixed-point rounds: {rounds or 'none'}")
    if math.isfinite(threshold):
        held_rate = held["false_accept_rate"]
        lo, hi = held["interval_95"]
        clo, chi = held["cluster_interval_95"]
        print(f"threshold {threshold:.4f}: {data['bad']} of {cal} false; held-out measurement "
              f"≤ {data['far_upper_bound']:.4f} with probability ≥ {1 - args.delta:.2f}; held out: "
              f"{held['false_accepts']}/{held['accepted']} = {'n/a' if held_rate is None else f'{held_rate:.4f}'} "
              f"(95 % {lo:.4f}–{hi:.4f} over points, {clo:.4f}–{chi:.4f} over {held['clusters']} clusters); "
              f"{held['breaches']} reuses breached the promise, {held['breaches'] - held['false_accepts']} of them "
              f"also when deferred → {args.out}")
    else:
        print(f"no threshold achieves α = {args.alpha} at δ = {args.delta} on {data['ungated']['calibration_points']} "
              f"calibration points of {data['ungated']['calibration_clusters']} clean sources: the guard always "
              f"reasons → {args.out}")


def add_commands(sub) -> None:
    """`memory build`, `update`, `export` and `calibrate-guard` under the top-level sub-commands `sub`."""
    mem = sub.add_parser("memory", help="memory banks").add_subparsers(dest="memory_command", required=True)
    p = mem.add_parser("build", help="extract a memory bank from rollouts")
    p.add_argument("--scenarios", nargs="+", required=True,
                   help="clean scenario files or folders to roll out (required)")
    p.add_argument("--out", required=True, help="the bank file to write: JSON, or columnar binary when it ends in .npz (required)")
    p.add_argument("--policy", default=None,
                   help="rollout policies, comma-separated (default: inspect_alternate_viewpoint,follow_planner)")
    p.add_argument("--trials", type=positive_int("--trials"), default=50,
                   help="rollouts per scenario and policy (default %(default)s)")
    add_workers(p)
    add_common(p)
    add_fallback(p)
    p.set_defaults(func=cmd_memory_build)

    p = mem.add_parser("update", help="learn reuse outcomes of a bank's memories from evaluation results")
    p.add_argument("bank", help="the memory bank to update")
    p.add_argument("--from", dest="results", nargs="+", required=True, metavar="RESULTS.jsonl",
                   help="results.jsonl files of `memoguard eval` (required)")
    p.add_argument("--out", default=None, help="write the updated bank here (default: update BANK in place)")
    p.set_defaults(func=cmd_memory_update)

    p = mem.add_parser("export", help="write a bank (JSON or columnar) as readable JSON or as "
                                      "fast-loading columnar binary (.npz)")
    p.add_argument("bank", help="the memory bank to read (either format, told apart by content)")
    p.add_argument("--out", required=True, help="the file to write: columnar binary for a .npz path, JSON "
                                                "otherwise (required)")
    p.set_defaults(func=cmd_memory_export)

    p = mem.add_parser("calibrate-guard", help="MemoGuard+'s acceptance threshold with a false-accept guarantee")
    p.add_argument("--scenarios", nargs="+", required=True, help="scenario files or folders (required)")
    p.add_argument("--memory", required=True, help="the memory bank (required)")
    p.add_argument("--alpha", type=rate("--alpha"), default=0.05, help="false-accept rate bound (default %(default)s)")
    p.add_argument("--delta", type=rate("--delta"), default=0.1,
                   help="the bound holds with probability >= 1 - delta (default %(default)s)")
    p.add_argument("--split", type=rate("--split"), default=0.5,
                   help="share of clean sources in the calibration part; the rest is held out (default %(default)s)")
    p.add_argument("--trials", type=int, default=2, help="trials per scenario (default %(default)s)")
    p.add_argument("--out", required=True, help="the guard file to write (required)")
    add_common(p)
    add_fallback(p)
    p.set_defaults(func=cmd_memory_calibrate_guard)
