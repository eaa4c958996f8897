"""The `demo` command: the main job, small and complete, on embedded defaults; its steps live in
sim/eval/pipeline.py, its closing claims check in viz/check.py."""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from memoguard.atomic import check_output_dir
from memoguard.viz.cli.options import add_common, add_workers, non_negative, positive_int, warn_workers

def cmd_demo(args: argparse.Namespace) -> None:
    """Generate scenarios, build a bank, evaluate the four paper policies, print the table; then check the
    paper's claims on a few traps in the graph world and under physics."""
    from memoguard.sim.eval.pipeline import DemoSettings, run_demo
    from memoguard.sim.eval.runspec import RunSpec
    from memoguard.viz.tables import claims, metrics_table, render_summary
    out = check_output_dir(args.out, "--out")
    warn_workers(args.workers)
    started = time.monotonic()
    RunSpec(profile=args.profile).validate()
    non_negative("--check-traps", args.check_traps)
    demo = run_demo(DemoSettings(out, args.per_family, args.bank_trials, args.trials, args.seed, args.profile,
                                 args.workers, steps=4 if args.check_traps else 3), render_table=render_summary)
    print()
    print(metrics_table(demo.outcome.summary["overall"]))
    print()
    for line in claims(demo.outcome.summary["overall"]):
        print(f"* {line}")
    if args.check_traps:
        demo_check(out, demo.generated.traps, args.check_traps, args.workers)
    print(f"\ndone in {time.monotonic() - started:.1f} s; tables in {demo.results / 'table.md'}")


def demo_check(out: Path, traps, n: int, workers: int) -> None:
    """The demo's last step: the embedded claims file (models/claims/demo.toml) checked on `n` traps in
    the graph world and in MuJoCo, with the report and the recordings of what bears on the claims."""
    from memoguard.sim.eval.backends import make_backend
    from memoguard.sim.eval.pipeline import DEMO_SETTINGS, prepare_demo_check
    from memoguard.viz.check import check
    from memoguard.viz.check_report import REPORT
    from memoguard.viz.cli.check import print_claims
    from memoguard.viz.tables import metrics_table
    prepared = prepare_demo_check(out, traps, n)
    results, picked = prepared.results, prepared.traps
    print(f"\n4/4 checking the paper's claims in the graph world and under MuJoCo physics on {len(picked)} traps "
          f"({prepared.claims}) …")
    result = check(prepared.claims, results, make_backend("local", workers, None), settings=DEMO_SETTINGS,
                   progress=False)
    summary = json.loads((results / "physical" / "summary.json").read_text(encoding="utf-8"))
    print(f"\nphysical world (MuJoCo), {len(picked)} traps × 1 trial:\n")
    print(metrics_table(summary["overall"]))
    print()
    print_claims(result)
    physical = [r for r in result.recordings if r.world == "physical"] or list(result.recordings)
    print(f"report → {results / REPORT}" + (f"; {len(result.recordings)} recordings, e.g. "
                                           f"`rerun {physical[0].path}`" if physical else ""))
    print(f"resume it (no trial or replay is run again; the claims are judged anew): {prepared.resume_command}")


def add_commands(sub) -> None:
    """`demo` under the top-level sub-commands `sub`."""
    p = sub.add_parser("demo", help="the main job, small and complete, on embedded defaults")
    p.add_argument("--out", default="memoguard_demo", help="output folder (default %(default)s)")
    p.add_argument("--per-family", type=positive_int("--per-family"), default=20,
                   help="clean scenarios generated per map family (default %(default)s)")
    p.add_argument("--bank-trials", type=positive_int("--bank-trials"), default=20,
                   help="nominal missions per filtered scenario for the bank (default %(default)s)")
    p.add_argument("--trials", type=positive_int("--trials"), default=5,
                   help="evaluation trials per trap scenario and policy (default %(default)s)")
    p.add_argument("--check-traps", type=int, default=3, metavar="N",
                   help="traps of the closing physical check (graph and MuJoCo worlds); 0 skips it "
                        "(default %(default)s)")
    add_workers(p, default=min(2, os.cpu_count() or 1))
    add_common(p, world=False)
    p.set_defaults(func=cmd_demo)
