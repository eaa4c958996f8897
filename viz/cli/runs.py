"""The commands that run trials and compare runs: `run` (one trial), `eval` (a sweep, in one world or
paired over several) and `compare` (two eval folders)."""

from __future__ import annotations

import argparse
from pathlib import Path

from memoguard.atomic import check_output_dir, check_output_file, write_json_atomic
from memoguard.errors import MemoGuardError
from memoguard.viz.cli.options import (add_audit_replays, add_bootstrap, add_common, add_fallback, add_guard_option,
                                       add_online_option, add_seed, add_workers, needs_bank, policies, positive_int,
                                       run_spec)

EVAL_WORLD_HELP = ("graph or physical, or a comma list (graph,physical): the same trials in each world into "
                   "--out/<world>/ and their paired comparison, --out/comparison.md and .json (default %(default)s)")
MEMORY_HELP = "memory bank file, for memory policies (default: none)"


def cmd_run(args: argparse.Namespace) -> None:
    from memoguard.policies import make_policy
    from memoguard.records import trial_json
    from memoguard.sim.eval.run_options import check_bank_covers
    from memoguard.sim.worlds.runner import run_episode
    from memoguard.sim.scenarios.scenario import load_scenario
    from memoguard.sim.eval.runspec import build_runtime, make_world
    (name,) = policies("--policy", args.policy)
    needs_bank([name], args.memory)
    for flag, path in (("--out", args.out), ("--rrd", args.rrd)):
        if path:
            check_output_file(path, flag)  # before the trial, not after it
    spec = run_spec(args, args.memory)
    scenario = load_scenario(args.scenario, spec.config)
    runtime = build_runtime(spec, check_bank_covers(spec, [name], [scenario]))  # the bank read once
    world = make_world(spec)
    if args.rrd:
        from memoguard.viz.recording import TrialRecorder
        with TrialRecorder(args.rrd, policy=name) as recorder:
            result = run_episode(world, make_policy(name, runtime), scenario, args.seed, profile=args.profile,
                                 observer=recorder)
    else:
        result = run_episode(world, make_policy(name, runtime), scenario, args.seed, profile=args.profile)
    for s in result.steps:
        e, d = s.execution, s.decision
        print(f"{s.step:3d} {d.command.action.value:28s} {e.from_node:>13s} → {e.result_node:<13s} "
              f"{'ok  ' if e.success else 'FAIL'} battery {e.battery_before:6.2f} → {e.battery_after:6.2f} "
              f"[{d.source}{'+call' if d.fallback_call else ''}]")
    m = result.metrics
    print(f"{result.termination}: mission_success={m.mission_success} target_inspected={m.target_inspected} "
          f"safety_violation={m.safety_violation} fallback_calls={m.fallback_calls} "
          f"execution_cost={m.execution_cost:.2f}")
    if args.out:
        write_json_atomic(args.out, trial_json(result))
        print(f"trial → {args.out}")
    if args.rrd:
        print(f"recording → {args.rrd} (open it with `memoguard view {args.rrd}`)")


def cmd_eval(args: argparse.Namespace) -> None:
    """One world: the ordinary eval. Several (`--world graph,physical`): the same trials in each world into
    --out/<world>/, then their paired comparison (--out/comparison.json, comparison.md)."""
    from memoguard.sim.eval.paired import WorldRun, configured_world, eval_worlds, world_runs
    from memoguard.viz.cli.evaluation import eval_one, eval_paired
    worlds = eval_worlds(args.world)
    if len(worlds) == 1:
        return eval_one(args, WorldRun(worlds[0], args.out, args.world_config, args.rrd_dir))
    if args.learn_online:
        raise MemoGuardError("--learn-online: not with several --world (a paired eval runs the ordinary evaluation)")
    configured = configured_world(worlds, args.world, args.world_config)
    out = check_output_dir(args.out, "--out")
    eval_paired(args, world_runs(worlds, configured, args.world_config, out, args.rrd_dir))


def eval_results(args: argparse.Namespace) -> Path:
    """Where an interrupted eval's finished trials are (per world in a paired eval)."""
    return Path(args.out) / ("<world>" if "," in args.world else "") / "results.jsonl"


def cmd_compare(args: argparse.Namespace) -> None:
    from memoguard.viz.compare import compare_folders, write_comparison
    check_output_file(args.out, "--out")
    if args.json:
        check_output_file(args.json, "--json")
    doc = compare_folders(args.dir_a, args.dir_b, bootstrap=args.bootstrap, seed=args.seed)
    write_comparison(doc, args.out, args.json)
    print(f"{doc['pairs']} paired trials ({doc['unpaired']['a']} unpaired in {doc['a']}, {doc['unpaired']['b']} in "
          f"{doc['b']}) → {args.out}" + (f", {args.json}" if args.json else ""))


def add_commands(sub) -> None:
    """`run`, `eval` and `compare` under the top-level sub-commands `sub`."""
    p = sub.add_parser("run", help="one trial of one scenario")
    p.add_argument("scenario", help="a scenario file")
    p.add_argument("--policy", required=True, help="the policy to run (required)")
    p.add_argument("--memory", default=None, metavar="BANK", help=MEMORY_HELP)
    p.add_argument("--out", default=None, help="write the trial with its step records as JSON (default: not written)")
    p.add_argument("--rrd", default=None, help="write a Rerun recording of the trial (default: not recorded)")
    add_common(p)
    add_fallback(p)
    add_guard_option(p)
    p.set_defaults(func=cmd_run)
    _add_eval(sub)
    p = sub.add_parser("compare", help="paired comparison of two eval folders (e.g. graph vs physical)")
    p.add_argument("dir_a", metavar="DIR_A", help="an eval folder (holding results.jsonl): the reference, A")
    p.add_argument("dir_b", metavar="DIR_B", help="an eval folder of the same scenarios and policies: B")
    p.add_argument("--out", required=True, metavar="FILE.md", help="the Markdown table to write (required)")
    p.add_argument("--json", default=None, metavar="FILE.json",
                   help="also write the comparison as JSON (default: not written)")
    add_bootstrap(p, "bootstrap replicates over scenarios (default %(default)s)")
    add_seed(p, "seed of the bootstrap (default %(default)s)")
    p.set_defaults(func=cmd_compare)


def _add_eval(sub) -> None:
    p = sub.add_parser("eval", help="evaluate policies on scenario sets (resumable)")
    p.add_argument("paths", nargs="+", help="scenario files or folders (searched for scenario_*.json)")
    p.add_argument("--policies", required=True,
                   help="comma-separated, or 'paper' for the four paper policies (required)")
    p.add_argument("--memory", default=None, metavar="BANK", help=MEMORY_HELP)
    p.add_argument("--trials", type=positive_int("--trials"), default=1,
                   help="trials per scenario and policy (default %(default)s)")
    add_workers(p, help="worker processes, or Ray tasks in flight, at most one per trial (default %(default)s)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local process pool (default) or Ray (pip install 'memoguard[ray]')")
    p.add_argument("--ray-address", default=None,
                   help="with --backend ray: auto, ray://HEAD:10001 or HOST:PORT of an existing cluster "
                        "(default: start a local Ray instance for the run)")
    p.add_argument("--out", required=True,
                   help="output folder: results.jsonl, summary.json, table.md, manifest.json (required); "
                        "rerun into it to resume the same run")
    p.add_argument("--force-new", action="store_true",
                   help="start over when --out holds another run: its files move to --out/replaced-<time>/ "
                        "(default: refuse, naming what differs)")
    p.add_argument("--no-steps", action="store_true",
                   help="keep only trial summaries in results.jsonl (default: with step records)")
    p.add_argument("--rrd-dir", default=None,
                   help="write a Rerun recording per recorded trial into this folder (default: none)")
    p.add_argument("--rrd-every", type=positive_int("--rrd-every"), default=1,
                   help="record every N-th trial (default: all)")
    add_common(p, world_help=EVAL_WORLD_HELP)
    add_fallback(p)
    add_guard_option(p)
    add_online_option(p)
    add_audit_replays(p)
    add_bootstrap(p, "with several --world: bootstrap replicates of the comparison's intervals (default %(default)s)")
    p.set_defaults(func=cmd_eval, kept_results=eval_results)
