"""`memoguard check`: the claims sweep and its judging (`sim.eval.check`), with Rerun recordings of the
trials that bear on the claims and the files people and CI read (`viz.check_report`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from memoguard.sim.eval.check import CheckOutcome, Inconclusive, Recorders, SweepSettings, run_check
from memoguard.stats import BOOTSTRAP


def check(claims_path: str | Path, out: str | Path, backend: Any, *, junit: str | Path | None = None,
          settings: SweepSettings = SweepSettings(), bootstrap: int = BOOTSTRAP,
          inconclusive: str = Inconclusive.REPORT, guard: float | None = None, progress: bool = True) -> CheckOutcome:
    """Run (or resume) the sweep, record what bears on the claims, judge them, write the report files.
    `settings`: those asked for (a resumed sweep keeps its own); `guard`: MemoGuard+'s calibrated
    acceptance threshold, as `--guard` gives it."""
    from memoguard.viz.check_report import write_reports
    from memoguard.viz.recording import RecordingPlan, TrialRecorder
    from memoguard.viz.tables import render_summary
    outcome = run_check(claims_path, out, backend, Recorders(trial=TrialRecorder, every=RecordingPlan),
                        render_table=render_summary, settings=settings, bootstrap=bootstrap, guard=guard,
                        progress=progress)
    write_reports(outcome, None if junit is None else Path(junit), inconclusive)
    return outcome
