"""The `check` command: a claims file's sweep in the graph and physical worlds, each claim judged, a report
written and an exit code a CI gate can use."""

from __future__ import annotations

import argparse
from pathlib import Path

from memoguard.atomic import check_output_dir, check_output_file
from memoguard.viz.cli.options import add_bootstrap, add_guard_option, add_workers, non_negative, positive_int, \
    warn_local_workers

DESCRIPTION = ("Runs the claims file's sweep (resumable; a different sweep in the same --out is refused), judges "
               "each claim with a scenario-bootstrap interval and writes DIR/report.md, DIR/safety_efficiency.png, "
               "DIR/recordings/ and, with --junit, a JUnit XML file. Exit 0: every claim holds; 1: a claim fails; 3: "
               "none fails but one is inconclusive (see --inconclusive); 2: bad input.")


def print_claims(outcome) -> None:
    """One line per claim: verdict, name, the two sides, the margin and its interval (or why there is none)."""
    width = max(len(c.claim.name) for c in outcome.claims)
    for c in outcome.claims:
        r = c.result
        values = c.note if r is None else (f"{r.value_lhs:.4g} vs {r.value_rhs:.4g}, margin {r.margin:+.4g} "
                                           f"[{r.interval[0]:+.4g}, {r.interval[1]:+.4g}]")
        print(f"{c.verdict.value:>12}  {c.claim.name:<{width}}  {values}")


def cmd_check(args: argparse.Namespace) -> int:
    """Run the claims file's sweep, judge each claim, write report.md / JUnit / plot / recordings."""
    from memoguard.config import AuditConfig
    from memoguard.sim.eval.backends import make_backend
    from memoguard.sim.eval.run_options import guard_threshold
    from memoguard.viz.check import check
    from memoguard.viz.check_report import PLOT, REPORT
    non_negative("--record-failed", args.record_failed)
    non_negative("--audit-replays", args.audit_replays)
    out = check_output_dir(args.out, "--out")
    if args.junit:
        check_output_file(args.junit, "--junit")
    warn_local_workers(args)
    guard = guard_threshold(args.guard)
    outcome = check(args.claims, out, make_backend(args.backend, args.workers, args.ray_address), junit=args.junit,
                    rrd_every=args.rrd_every, failed_sample=args.record_failed, bootstrap=args.bootstrap,
                    inconclusive=args.inconclusive, audit_config=AuditConfig(false_reject_samples=args.audit_replays),
                    guard=guard)
    print_claims(outcome)
    print(f"report → {out / REPORT}; plot → {out / PLOT}; {len(outcome.recordings)} recordings → "
          f"{out / 'recordings'}" + (f"; JUnit → {args.junit}" if args.junit else ""))
    return outcome.exit_code(args.inconclusive)


def check_results(args: argparse.Namespace) -> Path:
    """Where an interrupted check's finished trials are, per world."""
    return Path(args.out) / "<world>" / "results.jsonl"


def add_commands(sub) -> None:
    """`check` under the top-level sub-commands `sub`."""
    from memoguard.config import AuditConfig
    p = sub.add_parser("check", help="verify a claims file's claims in the graph and physical worlds (a CI gate)",
                       description=DESCRIPTION)
    p.add_argument("claims", help="the claims file (TOML; paths in it are relative to its folder)")
    p.add_argument("--out", required=True, help="the check folder: DIR/<world>/ eval runs, report, recordings (required)")
    p.add_argument("--junit", default=None, metavar="FILE", help="write a JUnit XML file, one test case per claim (default: none)")
    p.add_argument("--inconclusive", choices=("report", "fail", "pass"), default="report",
                   help="an inconclusive claim: its own exit code 3 (report), a failure (fail) or a pass (pass) "
                        "(default %(default)s)")
    p.add_argument("--record-failed", type=int, default=2, metavar="N",
                   help="failed trials recorded per policy and world, besides every accepted-memory violation "
                        "(default %(default)s)")
    p.add_argument("--rrd-every", type=positive_int("--rrd-every"), default=None, metavar="N",
                   help="also record every N-th trial of the sweep into DIR/recordings/<world>/every/ (default: no)")
    add_bootstrap(p, "bootstrap replicates of each claim's interval (default %(default)s)")
    p.add_argument("--audit-replays", type=int, default=AuditConfig.false_reject_samples, metavar="N",
                   help="rejected memories replayed counterfactually by the physical audit to estimate false "
                        "rejects, one trial each (default %(default)s)")
    add_workers(p)
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="where trials run (default %(default)s)")
    p.add_argument("--ray-address", default=None, help="Ray cluster address, with --backend ray (default: a local "
                                                         "Ray instance)")
    add_guard_option(p)
    p.set_defaults(func=cmd_check, kept_results=check_results)
