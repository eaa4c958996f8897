"""The `scenarios` commands: `generate` (clean → filtered → traps) and `traps` (the trap variants of given
scenarios). `--family FILE` builds this command's own family set; the shipped registry is left alone."""

from __future__ import annotations

import argparse
from pathlib import Path

from memoguard.atomic import check_output_dir
from memoguard.viz.cli.options import add_common, add_family, add_seed, add_workers, needs_bank, policies, \
    positive_int, run_spec, warn_workers


def cmd_scenarios_generate(args: argparse.Namespace) -> None:
    from memoguard.sim.eval.pipeline import folder_sink, generate
    from memoguard.sim.scenarios.families import family_set
    from memoguard.sim.scenarios.generate import Request, check_request
    check_output_dir(args.out, "--out")
    needs_bank(policies("--filter-policy", args.filter_policy), None)
    warn_workers(args.workers)
    spec = run_spec(args)
    families = family_set(args.family or ())
    check_request(Request(families.generated, args.per_family, args.filter_trials), args.out)
    gen = generate(args.per_family, args.seed, spec, folder_sink(Path(args.out), families.known), args.filter_policy,
                   args.filter_trials, args.workers, families=families)
    print(f"{gen.clean} clean, {gen.filter.kept} filtered, {gen.traps} trap scenarios → {args.out}; "
          f"{gen.filter.line()}")


def cmd_scenarios_traps(args: argparse.Namespace) -> None:
    from memoguard.sim.eval.pipeline import make_traps, write_trap_tree
    from memoguard.sim.scenarios.families import family_set
    from memoguard.sim.scenarios.scenario import load_scenarios
    check_output_dir(args.out, "--out")
    known = family_set(args.family or ()).known
    traps = make_traps(load_scenarios(args.paths), args.seed, known)
    write_trap_tree(traps, Path(args.out), known)
    print(f"{len(traps)} trap scenarios → {args.out}")


def add_commands(sub) -> None:
    """`scenarios generate` and `scenarios traps` under the top-level sub-commands `sub`."""
    scen = sub.add_parser("scenarios", help="generate clean scenarios, filter them, make traps").add_subparsers(
        dest="scenarios_command", required=True)
    p = scen.add_parser("generate", help="clean → filtered → traps under --out")
    p.add_argument("--out", required=True, help="output folder: DIR/clean, DIR/filtered, DIR/traps (required)")
    p.add_argument("--per-family", type=positive_int("--per-family"), default=100,
                   help="clean scenarios per map family (default %(default)s)")
    p.add_argument("--filter-policy", default="always_reasoning",
                   help="policy whose success rate filters the clean scenarios (default %(default)s)")
    p.add_argument("--filter-trials", type=positive_int("--filter-trials"), default=20,
                   help="trials per clean scenario for the filter (default %(default)s)")
    add_workers(p)
    add_family(p, "a family file (TOML or JSON; repeatable) to generate instead of the default, the three "
                  "paper families")
    add_common(p, world=False)
    p.set_defaults(func=cmd_scenarios_generate)
    p = scen.add_parser("traps", help="the three trap variants of given clean scenarios")
    p.add_argument("paths", nargs="+", help="clean scenario files or folders (searched for scenario_*.json)")
    p.add_argument("--out", required=True, help="output folder: DIR/<family>/<trap>/scenario_*.json (required)")
    add_family(p, "a family file (repeatable) for scenarios of other families than the default, the three "
                  "paper ones")
    add_seed(p, "seed of the trap variants (default %(default)s)")
    p.set_defaults(func=cmd_scenarios_traps)
