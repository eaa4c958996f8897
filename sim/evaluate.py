"""Batch evaluation: trials as tasks on a backend (local processes or Ray), results appended as they finish.

`results.jsonl` holds one finished trial a line and is the source of truth: a rerun skips every key
already there (scenario × policy × trial × world × profile), so an interrupted sweep resumes without
losing or duplicating a trial. Summaries are computed from the trials in that file (those found at the
start and those appended), sorted by key, so they do not depend on the backend or on the order in which
workers finished.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from memoguard.atomic import write_json_atomic, write_text_atomic
from memoguard.memory import MemoryBank
from memoguard.metrics import aggregate
from memoguard.records import TrialResult, TrialSummary, trial_json, trial_key
from memoguard.sim.audit import audit
from memoguard.sim.backends import DEFAULT_RETRIES, Backend, Done, Failed, Job, LocalBackend, TrialTask, run_tasks
from memoguard.sim.runner import trial_seed
from memoguard.sim.scenario import Scenario
from memoguard.sim.runspec import RunSpec, build_runtime, make_world


# --- what workers send back ------------------------------------------------------------------------
def _line(result: TrialResult, with_steps: bool) -> tuple[str, dict]:
    """The results.jsonl line and its step-free head, which is all the summary needs: the driver never
    parses a line it wrote (re-reading a 200 MB results file was the serial tail of every sweep)."""
    row = trial_json(result, with_steps)
    return json.dumps(row, separators=(",", ":")), {k: v for k, v in row.items() if k != "steps"}


def _whole(result: TrialResult) -> TrialResult:
    return result


def _failed_line(scenario: Scenario, spec: RunSpec, task: TrialTask, failure: Failed) -> str:
    line: dict[str, Any] = {
        "key": trial_key(scenario.id, task.policy, task.trial, spec.world, spec.profile),
        "scenario_id": scenario.id, "family": scenario.family, "trap": scenario.trap_type, "policy": task.policy,
        "world": spec.world, "profile": spec.profile, "trial": task.trial, "seed": task.seed,
        "error": failure.error, "attempts": failure.attempts, "traceback": failure.traceback}
    return json.dumps(line, separators=(",", ":"))


def _job(scenarios: Sequence[Scenario], spec: RunSpec, emit: Callable[[TrialResult], Any],
         observe: Callable[[Scenario, TrialTask], Any] | None = None) -> Job:
    """The bank is loaded once here and shipped; the runtime (and, for the physical world, its
    calibration) is built here first so that a bad bank or an unreachable reasoner fails before any
    worker starts, and workers never calibrate concurrently."""
    bank = MemoryBank.load(spec.bank_path) if spec.bank_path is not None else None
    build_runtime(spec, bank)
    if spec.world_spec.costly_setup:
        make_world(spec)
    return Job(tuple(scenarios), spec, bank, emit, observe)


# --- tasks, progress, files ------------------------------------------------------------------------
def make_tasks(scenarios: Sequence[Scenario], policies: Sequence[str], trials: int, base_seed: int) -> list[TrialTask]:
    return [TrialTask(i, p, t, trial_seed(base_seed, s.id, t))
            for p in policies for i, s in enumerate(scenarios) for t in range(trials)]


class Progress:
    """Trials done, trials/s and ETA on stderr; a carriage-return bar on a TTY, sparse lines otherwise."""

    def __init__(self, total: int, label: str = "trials", enabled: bool = True):
        self.total, self.label, self.done = total, label, 0
        self.start = self.last = time.monotonic()
        self.tty = sys.stderr.isatty()
        self.enabled = enabled and total > 0

    def advance(self, n: int = 1) -> None:
        self.done += n
        now = time.monotonic()
        if not self.enabled or (now - self.last < (0.2 if self.tty else 10.0) and self.done < self.total):
            return
        self.last = now
        rate = self.done / max(now - self.start, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        width = 30
        filled = int(width * self.done / self.total)
        line = (f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} {self.label} "
                f"{rate:.1f}/s ETA {eta:.0f}s")
        sys.stderr.write(("\r" + line + ("\n" if self.done >= self.total else "")) if self.tty else line + "\n")
        sys.stderr.flush()


def read_results(path: Path) -> list[dict]:
    """Lines of results.jsonl; a torn last line (a crash mid-write) is cut off so appends stay valid."""
    if not path.exists():
        return []
    raw = path.read_bytes()
    if raw and not raw.endswith(b"\n"):
        raw = raw[: raw.rfind(b"\n") + 1]
        with open(path, "r+b") as fh:
            fh.truncate(len(raw))
    rows = []
    for line in raw.decode().splitlines():
        if line.strip():
            rows.append(json.loads(line))
    return rows


@dataclass(frozen=True)
class EvalOutcome:
    out_dir: Path
    ran: int
    skipped: int
    failed: int
    summary: dict


def summarise(rows: Iterable[dict], policies: Sequence[str]) -> dict:
    """{"overall": {policy: M}, "by_trap": {trap: {policy: M}}, "by_family": {family: {policy: M}}}."""
    return _summarise([TrialSummary.from_json(r) for r in rows if not r.get("error")], policies)


def _summarise(trials: Iterable[TrialSummary], policies: Sequence[str]) -> dict:
    good = sorted(trials, key=lambda t: t.key)
    order = [p for p in policies if any(t.policy == p for t in good)] + sorted(
        {t.policy for t in good} - set(policies))

    def table(group: Callable[[TrialSummary], bool]) -> dict:
        out = {}
        for p in order:
            ms = [t.metrics for t in good if t.policy == p and group(t)]
            if ms:
                out[p] = aggregate(ms).as_table_json()
        return out

    return {"overall": table(lambda t: True),
            "by_trap": {trap: table(lambda t, trap=trap: t.trap == trap) for trap in sorted({t.trap for t in good})},
            "by_family": {fam: table(lambda t, fam=fam: t.family == fam)
                          for fam in sorted({t.family for t in good})}}


def evaluate(scenarios: Sequence[Scenario], policies: Sequence[str], trials: int, base_seed: int,
             spec: RunSpec, out_dir: str | os.PathLike, workers: int = 1, with_steps: bool = True,
             progress: bool = True, render_table: Callable[[dict], str] | None = None, *,
             backend: Backend | None = None, retries: int = DEFAULT_RETRIES,
             observe: Callable[[Scenario, TrialTask], Any] | None = None) -> EvalOutcome:
    """Run the missing trials on `backend` (default: a local pool of `workers` processes) and summarise.

    A trial that raises or loses its worker is retried `retries` times, then written as a failed-trial
    line (`error`, `attempts`) that the summary leaves out and a rerun tries again. `observe` gives
    each trial an observer (e.g. a recorder). A physical-world sweep also writes the contract audit."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = out / "results.jsonl"
    finished = [TrialSummary.from_json(r) for r in read_results(results) if not r.get("error")]
    done = {t.key for t in finished}
    tasks = [t for t in make_tasks(scenarios, policies, trials, base_seed)
             if trial_key(scenarios[t.scenario_index].id, t.policy, t.trial, spec.world, spec.profile) not in done]
    failed = 0
    if tasks:
        job = _job(scenarios, spec, partial(_line, with_steps=with_steps), observe)
        with (backend or LocalBackend(workers)).open(job) as session, open(results, "a") as fh:
            bar = Progress(len(tasks), enabled=progress)
            for outcome in run_tasks(session, tasks, retries):
                if isinstance(outcome, Done):
                    line, head = outcome.value
                    finished.append(TrialSummary.from_json(head))
                else:
                    failed += 1
                    task = tasks[outcome.index]
                    line = _failed_line(scenarios[task.scenario_index], spec, task, outcome)
                fh.write(line + "\n")
                fh.flush()
                bar.advance()
    summary = _summarise(finished, policies)  # = summarise(read_results(results)): the same trials
    write_json_atomic(out / "summary.json", summary)
    if spec.world_spec.measured:
        write_json_atomic(out / "audit.json", audit(read_results(results), spec.config))
    if render_table is not None:
        write_text_atomic(out / "table.md", render_table(summary))
    return EvalOutcome(out, len(tasks), len(done), failed, summary)


def rollouts(scenarios: Sequence[Scenario], policy: str, trials: int, base_seed: int, spec: RunSpec,
             workers: int = 1, progress: bool = True) -> list[tuple[Scenario, TrialResult]]:
    """Full trial records in (scenario, trial) order — the input of memory extraction."""
    tasks = make_tasks(scenarios, [policy], trials, base_seed)
    if not tasks:
        return []
    bar = Progress(len(tasks), "rollouts", enabled=progress)
    results: list[TrialResult | None] = [None] * len(tasks)
    with LocalBackend(workers).open(_job(scenarios, spec, _whole)) as session:
        for outcome in run_tasks(session, tasks):
            if isinstance(outcome, Failed):
                task = tasks[outcome.index]
                raise RuntimeError(f"rollout {scenarios[task.scenario_index].id} trial {task.trial} ({policy}) "
                                   f"failed {outcome.attempts} times: {outcome.error}\n{outcome.traceback}")
            results[outcome.index] = outcome.value
            bar.advance()
    return [(scenarios[t.scenario_index], r) for t, r in zip(tasks, results)]
