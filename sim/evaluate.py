"""Batch evaluation: trials as tasks over a local process pool, results appended as they finish.

`results.jsonl` holds one finished trial a line and is the source of truth: a rerun skips every key
already there (scenario × policy × trial × world × profile), so an interrupted sweep resumes without
losing or duplicating a trial. Summaries are recomputed from that file, sorted by key, so they do not
depend on the order in which workers finished.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

from memoguard.atomic import write_json_atomic, write_text_atomic
from memoguard.metrics import aggregate
from memoguard.policies import make_policy
from memoguard.records import TrialResult, TrialSummary, trial_json, trial_key
from sim.runner import run_episode, trial_seed
from sim.scenario import Scenario
from sim.worlds import RunSpec, build_runtime, make_world


@dataclass(frozen=True)
class TrialTask:
    scenario_index: int
    policy: str
    trial: int
    seed: int


# --- worker side -----------------------------------------------------------------------------------
_WORKER: dict = {}


def _init_worker(scenarios: Sequence[Scenario], spec: RunSpec) -> None:
    _WORKER.clear()
    _WORKER.update(scenarios=scenarios, spec=spec, runtime=build_runtime(spec), world=make_world(spec))


def _run(task: TrialTask) -> TrialResult:
    scenario = _WORKER["scenarios"][task.scenario_index]
    policy = make_policy(task.policy, _WORKER["runtime"])
    return run_episode(_WORKER["world"], policy, scenario, task.seed, trial=task.trial,
                       profile=_WORKER["spec"].profile)


def _run_to_line(task: TrialTask, with_steps: bool) -> tuple[str, bool]:
    """A finished trial as its results.jsonl line (and whether it failed); an exception becomes a failed-trial line."""
    try:
        return json.dumps(trial_json(_run(task), with_steps), separators=(",", ":")), False
    except Exception as err:  # a broken trial must not stop the sweep
        scenario = _WORKER["scenarios"][task.scenario_index]
        spec: RunSpec = _WORKER["spec"]
        line = {"key": trial_key(scenario.id, task.policy, task.trial, spec.world, spec.profile),
                "scenario_id": scenario.id, "family": scenario.family, "trap": scenario.trap_type,
                "policy": task.policy, "world": spec.world, "profile": spec.profile, "trial": task.trial,
                "seed": task.seed, "error": f"{type(err).__name__}: {err}",
                "traceback": traceback.format_exc(limit=5)}
        return json.dumps(line, separators=(",", ":")), True


def _run_line_star(args: tuple[TrialTask, bool]) -> tuple[str, bool]:
    return _run_to_line(*args)


def _run_result(task: TrialTask) -> TrialResult:
    return _run(task)


def map_tasks(fn: Callable, tasks: Sequence, scenarios: Sequence[Scenario], spec: RunSpec,
              workers: int, ordered: bool) -> Iterator:
    """Run `fn` over tasks in `workers` processes (in-process for 1), each worker built once."""
    if workers <= 1 or len(tasks) <= 1:
        _init_worker(scenarios, spec)
        yield from map(fn, tasks)
        return
    ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    with ctx.Pool(workers, initializer=_init_worker, initargs=(scenarios, spec)) as pool:
        chunk = max(1, min(16, len(tasks) // (workers * 8)))
        it = pool.imap(fn, tasks, chunk) if ordered else pool.imap_unordered(fn, tasks, chunk)
        yield from it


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
    good = sorted((TrialSummary.from_json(r) for r in rows if not r.get("error")), key=lambda t: t.key)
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
             progress: bool = True, render_table: Callable[[dict], str] | None = None) -> EvalOutcome:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = out / "results.jsonl"
    done = {r["key"] for r in read_results(results) if not r.get("error")}
    tasks = [t for t in make_tasks(scenarios, policies, trials, base_seed)
             if trial_key(scenarios[t.scenario_index].id, t.policy, t.trial, spec.world, spec.profile) not in done]
    failed = 0
    bar = Progress(len(tasks), enabled=progress)
    if tasks:
        build_runtime(spec)  # fail fast (bad bank, unreachable reasoner) before spawning workers
        with open(results, "a") as fh:
            for line, trial_failed in map_tasks(_run_line_star, [(t, with_steps) for t in tasks], scenarios, spec,
                                         workers, ordered=False):
                fh.write(line + "\n")
                fh.flush()
                failed += trial_failed
                bar.advance()
    rows = read_results(results)
    summary = summarise(rows, policies)
    write_json_atomic(out / "summary.json", summary)
    if render_table is not None:
        write_text_atomic(out / "table.md", render_table(summary))
    return EvalOutcome(out, len(tasks), len(done), failed, summary)


def rollouts(scenarios: Sequence[Scenario], policy: str, trials: int, base_seed: int, spec: RunSpec,
             workers: int = 1, progress: bool = True) -> list[tuple[Scenario, TrialResult]]:
    """Full trial records in (scenario, trial) order — the input of memory extraction."""
    tasks = make_tasks(scenarios, [policy], trials, base_seed)
    bar = Progress(len(tasks), "rollouts", enabled=progress)
    out = []
    for task, result in zip(tasks, map_tasks(_run_result, tasks, scenarios, spec, workers, ordered=True)):
        out.append((scenarios[task.scenario_index], result))
        bar.advance()
    return out

