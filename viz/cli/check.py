"""The `check` command: a claims file's sweep in the graph and physical worlds, each claim judged, a report
written and an exit code a CI gate can use."""

from __future__ import annotations

import argparse
from pathlib import Path

from memoguard.atomic import check_output_dir, check_output_file
from memoguard.viz.cli.options import add_audit_replays, add_bootstrap, add_guard_option, add_workers, count, \
    positive_int, warn_local_workers

DESCRIPTION = ("Runs the claims file's sweep (resumable; a different sweep in the same --out is refused; "
               "--audit-replays, --record-failed, --rrd-every and --guard are the sweep's, recorded in DIR/sweep.json: "
               "a rerun without them resumes with the sweep's own, with others it is refused), judges "
               "each claim with a scenario-bootstrap interval and writes DIR/report.md, DIR/safety_efficiency.png, "
               "DIR/recordings/ and, with --junit, a JUnit XML file. Exit 0: every claim holds; 1: a claim fails; 3: "
               "none fails but one is inconclusive (see --inconclusive); 2: bad input.")


def print_claims(outcome) -> None:
    """One line per claim: verdict, name, the two sides, the margin and its interval (or why there is none)."""
    width = max(len(c.claim.name) for c in outcome.claims)
    for c in outcome.claims:
        r = c.result
        values = c.reason or (f"{r.value_lhs:.4g} vs {r.value_rhs:.4g}, margin {r.margin:+.4g} "
                              f"[{r.interval[0]:+.4g}, {r.interval[1]:+.4g}]")
        print(f"{c.verdict.value:>12}  {c.claim.name:<{width}}  {values}")


def cmd_check(args: argparse.Namespace) -> int:
    """Run the claims file's sweep, judge each claim, write report.md / JUnit / plot / recordings."""
    from memoguard.sim.eval.backends import make_backend
    from memoguard.sim.eval.check import SweepSettings
    from memoguard.sim.eval.run_options import guard_threshold
    from memoguard.viz.check import check
    from memoguard.viz.check_report import PLOT, REPORT
    out = check_output_dir(args.out, "--out")
    if args.junit:
        check_output_file(args.junit, "--junit")
    warn_local_workers(args)
    guard = guard_threshold(args.guard)
    outcome = check(args.claims, out, make_backend(args.backend, args.workers, args.ray_address), junit=args.junit,
                    settings=SweepSettings(args.audit_replays, args.record_failed, args.rrd_every),
                    bootstrap=args.bootstrap, inconclusive=args.inconclusive, guard=guard)
    print_claims(outcome)
    print("trials run by this call: " + ", ".join(f"{w} {n}" for w, n in outcome.ran.items()))
    if outcome.removed:
        print(f"removed {len(outcome.removed)} recordings of earlier runs that no longer bear on the claims")
    print(f"report → {out / REPORT}; plot → {out / PLOT}; {len(outcome.recordings)} recordings → "
          f"{out / 'recordings'}" + (f"; JUnit → {args.junit}" if args.junit else ""))
    return outcome.exit_code(args.inconclusive)


def check_results(args: argparse.Namespace) -> Path:
    """Where an interrupted check's finished trials are, per world."""
    return Path(args.out) / "<world>" / "results.jsonl"


def add_commands(sub) -> None:
    """`check` under the top-level sub-commands `sub`."""
    p = sub.add_parser("check", help="verify a claims file's claims in the graph and physical worlds (a CI gate)",
                       description=DESCRIPTION)
    p.add_argument("claims", help="the claims file (TOML; paths in it are relative to its folder)")
    p.add_argument("--out", required=True, help="the check folder: DIR/<world>/ eval runs, report, recordings (required)")
    p.add_argument("--junit", default=None, metavar="FILE", help="write a JUnit XML file, one test case per claim (default: none)")
    p.add_argument("--inconclusive", choices=("report", "fail", "pass"), default="report",
                   help="an inconclusive claim: its own exit code 3 (report), a failure (fail) or a pass (pass) "
                        "(default %(default)s)")
    p.add_argument("--record-failed", type=count("--record-failed"), default=None, metavar="N",
                   help="failed trials recorded per policy and world, besides every accepted-memory violation "
                        "(default: the sweep's; a new sweep records 2, see docs/ci.md)")
    p.add_argument("--rrd-every", type=positive_int("--rrd-every"), default=None, metavar="N",
                   help="also record every N-th trial of the sweep into DIR/recordings/<world>/every/ (default: the "
                        "sweep's, none for a new one)")
    add_bootstrap(p, "bootstrap replicates of each claim's interval (default %(default)s)")
    add_audit_replays(p, sweep_setting=True)
    add_workers(p)
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="where trials run (default %(default)s)")
    p.add_argument("--ray-address", default=None, help="Ray cluster address, with --backend ray (default: a local "
                                                         "Ray instance)")
    add_guard_option(p)
    p.set_defaults(func=cmd_check, kept_results=check_results)
