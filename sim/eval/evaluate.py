"""Batch evaluation: trials as tasks on a backend (local processes or Ray), results appended as they finish.

`results.jsonl` holds one finished trial a line and is the source of truth: a rerun skips every key
already there (scenario × policy × trial × world × profile), so an interrupted sweep resumes without
losing or duplicating a trial. The folder's run manifest (`sim.eval.manifest`) makes sure a rerun is the same
run (seed, bank, world settings, ...). Summaries are computed from the trials the call asks for (found
at the start or appended), sorted by key, so they do not depend on the backend, on the order in which
workers finished, or on other trials in the file.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from memoguard.atomic import write_json_atomic, write_text_atomic
from memoguard.config import AuditConfig
from memoguard.errors import MemoGuardError, bounded
from memoguard.jsonfile import parse_json
from memoguard.memory import MemoryBank
from memoguard.metrics import aggregate
from memoguard.records import TrialResult, TrialSummary, sum_failures, trial_json, trial_key
from memoguard.sim.eval.audit import audit
from memoguard.sim.eval.counterfactual import estimate_false_rejects
from memoguard.policies import POLICIES, uses_memory
from memoguard.sim.eval.backends import (DEFAULT_RETRIES, Backend, Done, Failed, Job, LocalBackend, TrialTask, fit_workers,
                                    run_tasks)
from memoguard.sim.eval.manifest import open_run, run_identity
from memoguard.sim.progress import Progress, announce
from memoguard.sim.worlds.runner import trial_seed
from memoguard.sim.scenarios.scenario import Scenario
from memoguard.sim.eval.runspec import RunSpec, build_runtime, make_world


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
         observe: Callable[[Scenario, TrialTask], Any] | None = None, policies: Sequence[str] = ()) -> Job:
    """The bank is loaded once here and shipped; the runtime (and, for the physical world, its
    calibration) is built here first so that a bad or empty bank or an unreachable reasoner fails
    before any worker starts, and workers never calibrate concurrently."""
    bank = MemoryBank.load(spec.bank_path) if spec.bank_path is not None else None
    retrieving = [p for p in policies if p in POLICIES and uses_memory(p)]  # (workers may register more)
    if bank is not None and not len(bank) and retrieving:
        raise MemoGuardError(f"{spec.bank_path}: the memory bank holds no memories, and policies that retrieve "
                             f"from it cannot run ({bounded(retrieving)})")
    build_runtime(spec, bank)
    if spec.world_spec.costly_setup:
        make_world(spec)
    return Job(tuple(scenarios), spec, bank, emit, observe)


# --- tasks, progress, files ------------------------------------------------------------------------
def _append(fh, line: str, path: Path) -> None:
    """One results line, flushed. Only a failure of this write is blamed on the file (a worker's broken
    pipe is not): e.g. a full disk — the lines written before stay; a torn one is cut on resume."""
    try:
        fh.write(line + "\n")
        fh.flush()
    except OSError as err:
        raise MemoGuardError(f"{path}: cannot append a trial ({err.strerror or err}); the finished trials "
                             "written before it are kept and a rerun resumes from them") from None


MAX_SWEEP_TRIALS = 20_000_000
"""Trials one sweep plans at most: its task list is held in memory (~160 B a trial, ~3 GB at the ceiling)."""
MAX_ROLLOUTS = 500_000
"""Rollouts one bank build holds at most: every trial record stays in memory until the memories are
extracted (~9 KB for a 9-step graph mission, ~4.5 GB at the ceiling)."""


def make_tasks(scenarios: Sequence[Scenario], policies: Sequence[str], trials: int, base_seed: int,
               ceiling: int = MAX_SWEEP_TRIALS) -> list[TrialTask]:
    """Every (policy, scenario, trial) task; a plan above `ceiling` is refused before anything is built."""
    planned = len(scenarios) * len(policies) * trials
    if planned > ceiling:
        raise MemoGuardError(f"--trials: {len(scenarios):,} scenarios × {len(policies):,} policies × {trials:,} trials "
                             f"= {planned:,}, more than the {ceiling:,} one run holds in memory; split the run")
    return [TrialTask(i, p, t, trial_seed(base_seed, s.id, t))
            for p in policies for i, s in enumerate(scenarios) for t in range(trials)]


def read_results(path: Path) -> list[dict]:
    """Lines of results.jsonl; a torn last line (a crash mid-write) is cut off so appends stay valid."""
    if not path.exists():
        return []
    raw = path.read_bytes()
    if raw and not raw.endswith(b"\n"):
        raw = raw[: raw.rfind(b"\n") + 1]
        with open(path, "r+b") as fh:
            fh.truncate(len(raw))
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise MemoGuardError(f"{path}: not a results file (not UTF-8 text at offset {err.start})") from None
    return [parse_json(line, f"{path} line {n}") for n, line in enumerate(text.splitlines(), 1) if line.strip()]


@dataclass(frozen=True)
class EvalOutcome:
    out_dir: Path
    ran: int
    skipped: int
    failed: int
    summary: dict
    moved_aside: Path | None = None
    """Where `force_new` moved the previous run's files (None: nothing was moved)."""


def summarise(rows: Iterable[dict], policies: Sequence[str]) -> dict:
    """{"overall": {policy: M}, "by_trap": {trap: {policy: M}}, "by_family": {family: {policy: M}},
    "failures": {policy: {reason: count}}, "steps_failed": {policy: count}}.

    `failures` sums the failed steps of a policy's trials by `FailureReason` value (only reasons that
    occur, in the enum's order; `{}` for a policy none of whose steps failed); `steps_failed` counts all
    of them, with or without a reason (more than the sum of `failures` only where the paper profile
    dropped a refused command's reason). Both cover the policies of `overall`, in its order."""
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

    mine = {p: [t for t in good if t.policy == p] for p in order}
    return {"overall": table(lambda t: True),
            "by_trap": {trap: table(lambda t, trap=trap: t.trap == trap) for trap in sorted({t.trap for t in good})},
            "by_family": {fam: table(lambda t, fam=fam: t.family == fam)
                          for fam in sorted({t.family for t in good})},
            "failures": {p: sum_failures(t.failures for t in ts) for p, ts in mine.items()},
            "steps_failed": {p: sum(t.steps_failed for t in ts) for p, ts in mine.items()}}


def evaluate(scenarios: Sequence[Scenario], policies: Sequence[str], trials: int, base_seed: int,
             spec: RunSpec, out_dir: str | os.PathLike, workers: int = 1, with_steps: bool = True,
             progress: bool = True, render_table: Callable[[dict], str] | None = None, *,
             backend: Backend | None = None, retries: int = DEFAULT_RETRIES,
             observe: Callable[[Scenario, TrialTask], Any] | None = None, force_new: bool = False,
             audit_config: AuditConfig | None = None) -> EvalOutcome:
    """Run the missing trials on `backend` (default: a local pool of `workers` processes) and summarise.

    A trial that raises or loses its worker is retried `retries` times, then written as a failed-trial
    line (`error`, `attempts`) that the summary leaves out and a rerun tries again. `observe` gives
    each trial an observer (e.g. a recorder). A physical-world sweep also writes the contract audit,
    replaying `audit_config.false_reject_samples` rejected memories to estimate false rejects: announced
    before the trials and counted in their progress line and its ETA (the audit's settings belong to the
    run's identity). `out_dir` must hold nothing or this same run (`RunMismatch` otherwise) unless
    `force_new`, which moves the previous run's files aside. A failed append (a full disk) keeps every
    line before it."""
    out = Path(out_dir)
    audit_config = audit_config or AuditConfig()
    wanted = make_tasks(scenarios, policies, trials, base_seed)
    identity = run_identity(spec, policies, trials, base_seed, audit_config)
    moved = open_run(out, identity, force_new)
    results = out / "results.jsonl"
    key_of = {t: trial_key(scenarios[t.scenario_index].id, t.policy, t.trial, spec.world, spec.profile) for t in wanted}
    asked = set(key_of.values())
    finished = [TrialSummary.from_json(r) for r in read_results(results) if r.get("key") in asked and not r.get("error")]
    done = {t.key for t in finished}
    tasks = [t for t in wanted if key_of[t] not in done]
    audit_path = out / "audit.json"
    replays = 0
    if spec.world_spec.measured and (tasks or not _audit_current(audit_path, _audit_basis(done, audit_config))):
        replays = audit_config.false_reject_samples  # at most: the rejections found decide
    if replays and progress:
        announce(f"{spec.world} audit: after the trials, up to {replays} rejected memories are replayed "
                 "counterfactually, one trial each, counted below (--audit-replays N; 0 for none)")
    bar = Progress(len(tasks) + replays, "trials and audit replays" if replays else "trials", enabled=progress)
    failed = 0
    if tasks:
        job = _job(scenarios, spec, partial(_line, with_steps=with_steps), observe, policies)
        with fit_workers(backend or LocalBackend(workers), len(tasks)).open(job) as session, \
                open(results, "a", encoding="utf-8") as fh:
            for outcome in run_tasks(session, tasks, retries):
                if isinstance(outcome, Done):
                    line, head = outcome.value
                    finished.append(TrialSummary.from_json(head))
                else:
                    failed += 1
                    task = tasks[outcome.index]
                    line = _failed_line(scenarios[task.scenario_index], spec, task, outcome)
                _append(fh, line, results)
                bar.advance()
    summary = {**_summarise(finished, policies), "run": identity.to_json()}
    write_json_atomic(out / "summary.json", summary)
    if spec.world_spec.measured:
        rows = [r for r in read_results(results) if r.get("key") in asked and not r.get("error")]
        _write_audit(audit_path, rows, scenarios, spec, audit_config, backend or LocalBackend(workers), bar)
    if bar.done < bar.total:  # fewer replays than planned: the line ends at what was done
        bar.total = bar.done
        bar.advance(0)
    if render_table is not None:
        write_text_atomic(out / "table.md", render_table(summary))
    return EvalOutcome(out, len(tasks), len(done), failed, summary, moved)


def rollouts(scenarios: Sequence[Scenario], policy: str, trials: int, base_seed: int, spec: RunSpec,
             workers: int = 1, progress: bool = True) -> list[tuple[Scenario, TrialResult]]:
    """Full trial records in (scenario, trial) order — the input of memory extraction."""
    tasks = make_tasks(scenarios, [policy], trials, base_seed, ceiling=MAX_ROLLOUTS)
    if not tasks:
        return []
    bar = Progress(len(tasks), "rollouts", enabled=progress)
    results: list[TrialResult | None] = [None] * len(tasks)
    with LocalBackend(min(workers, len(tasks))).open(_job(scenarios, spec, _whole, policies=[policy])) as session:
        for outcome in run_tasks(session, tasks):
            if isinstance(outcome, Failed):
                task = tasks[outcome.index]
                raise RuntimeError(f"rollout {scenarios[task.scenario_index].id} trial {task.trial} ({policy}) "
                                   f"failed {outcome.attempts} times: {outcome.error}\n{outcome.traceback}")
            results[outcome.index] = outcome.value
            bar.advance()
    return [(scenarios[t.scenario_index], r) for t, r in zip(tasks, results)]


def _run(scenarios: Sequence[Scenario], tasks: Sequence[TrialTask], spec: RunSpec, emit: Callable[[TrialResult], Any],
         backend: Backend, observe: Callable[[Scenario, TrialTask], Any] | None = None,
         bar: Progress | None = None) -> list[Any | None]:
    """`emit` of each task's trial, in task order (None for a trial that failed every attempt), each
    finished one advancing `bar`."""
    values: list[Any | None] = [None] * len(tasks)
    if tasks:
        job = _job(scenarios, spec, emit, observe, sorted({t.policy for t in tasks}))
        with fit_workers(backend, len(tasks)).open(job) as session:
            for outcome in run_tasks(session, tasks):
                if isinstance(outcome, Done):
                    values[outcome.index] = outcome.value
                if bar is not None:
                    bar.advance()
    return values


def _audit_basis(keys: Iterable[str], config: AuditConfig) -> dict:
    """What an audit.json was computed from: the trials' keys and the audit's settings."""
    return {"trials": hashlib.sha256("\n".join(sorted(keys)).encode()).hexdigest()[:20], "config": asdict(config)}


def _audit_current(path: Path, basis: dict) -> bool:
    if not path.is_file():
        return False
    try:
        return json.loads(path.read_text(encoding="utf-8")).get("basis") == basis
    except (OSError, ValueError, AttributeError):
        return False  # unreadable or another format: computed again


def _write_audit(path: Path, rows: list[dict], scenarios: Sequence[Scenario], spec: RunSpec, config: AuditConfig,
                 backend: Backend, bar: Progress) -> None:
    """audit.json, its counterfactual replays run on the sweep's backend, each advancing `bar`. Kept as it
    is when it was computed from the same trials with the same settings (a resumed sweep with nothing new
    replays nothing)."""
    basis = _audit_basis((r["key"] for r in rows), config)
    if _audit_current(path, basis):
        return

    def run(tasks: Sequence[TrialTask]) -> list[TrialResult | None]:
        bar.total = bar.done + len(tasks)  # the sample is drawn now: the ETA counts what is left
        return _run(scenarios, tasks, spec, _whole, backend, bar=bar)
    replays = estimate_false_rejects(rows, scenarios, spec, config, run)
    write_json_atomic(path, {**audit(rows, spec.config, replays, config), "basis": basis})


def _head(result: TrialResult) -> dict:
    """A replayed trial's results line without its steps: what a re-run is checked against."""
    return trial_json(result, with_steps=False)


def replay(scenarios: Sequence[Scenario], tasks: Sequence[TrialTask], spec: RunSpec,
           observe: Callable[[Scenario, TrialTask], Any], backend: Backend | None = None) -> list[dict | None]:
    """Run `tasks` again, each with its observer (e.g. a recorder), and return their results-line heads in
    task order (None for one that failed). A trial is a function of its seed, so a trial a sweep found
    interesting can be recorded afterwards instead of recording the whole sweep."""
    return _run(scenarios, tasks, spec, _head, backend or LocalBackend(1), observe)
