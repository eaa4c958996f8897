"""`memoguard check`: the claims sweep and its judging (`sim.eval.check`), with Rerun recordings of the
trials that bear on the claims and the files people and CI read (`viz.check_report`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from memoguard.config import AuditConfig
from memoguard.sim.eval.check import FAILED_SAMPLE, CheckOutcome, Inconclusive, Recorders, run_check
from memoguard.stats import BOOTSTRAP


def check(claims_path: str | Path, out: str | Path, backend: Any, *, junit: str | Path | None = None,
          rrd_every: int | None = None, failed_sample: int = FAILED_SAMPLE, bootstrap: int = BOOTSTRAP,
          inconclusive: str = Inconclusive.REPORT, audit_config: AuditConfig | None = None,
          guard: float | None = None, progress: bool = True) -> CheckOutcome:
    """Run (or resume) the sweep, record what bears on the claims, judge them, write the report files.
    `guard`: MemoGuard+'s calibrated acceptance threshold, as `--guard` gives it."""
    from memoguard.viz.check_report import write_reports
    from memoguard.viz.recording import RecordingPlan, TrialRecorder
    from memoguard.viz.tables import render_summary
    outcome = run_check(claims_path, out, backend, Recorders(trial=TrialRecorder, every=RecordingPlan),
                        render_table=render_summary, rrd_every=rrd_every, failed_sample=failed_sample,
                        bootstrap=bootstrap, audit_config=audit_config, guard=guard, progress=progress)
    write_reports(outcome, None if junit is None else Path(junit), inconclusive)
    return outcome
