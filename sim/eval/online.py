"""Online learning during a sweep: trials run one by one in trial-key order, and after each one the
outcomes of its reused steps (`memoguard.learning`) are folded into the ledger the next trials decide
with. Each results.jsonl line carries its `reuse_outcomes`, so a `--no-steps` sweep still learns and resumes.

Sequential on purpose: trial n+1 depends on trial n, so the order is part of the result; ordering by
trial key (never by completion) makes it deterministic and lets a rerun resume — the finished lines
of results.jsonl are a key-ordered prefix whose outcomes are applied again before continuing.
"""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path
from typing import Callable, Sequence

from memoguard.atomic import write_json_atomic, write_text_atomic
from memoguard.errors import MemoGuardError
from memoguard.learning import apply, outcome_json, outcomes_of, seed_ledger, updated_bank
from memoguard.memory import MemoryBank
from memoguard.policies import make_policy
from memoguard.records import TrialSummary, trial_json, trial_key
from memoguard.sim.eval.evaluate import EvalOutcome, _summarise, make_tasks, read_results
from memoguard.sim.progress import Progress
from memoguard.sim.worlds.runner import run_episode
from memoguard.sim.eval.runspec import RunSpec, build_runtime, make_world
from memoguard.sim.scenarios.scenario import Scenario


def evaluate_online(scenarios: Sequence[Scenario], policy: str, trials: int, base_seed: int, spec: RunSpec,
                    out_dir: str | os.PathLike, bank_out: str | os.PathLike, with_steps: bool = True,
                    progress: bool = True, render_table: Callable[[dict], str] | None = None) -> EvalOutcome:
    """Run `policy` learning online; write results.jsonl, summary.json and the learned bank `bank_out`."""
    if spec.bank_path is None:
        raise MemoGuardError("online learning needs a memory bank (--memory)")
    bank = MemoryBank.load(spec.bank_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = out / "results.jsonl"
    rows = [r for r in read_results(results) if not r.get("error")]
    ledger = seed_ledger(bank)
    for row in sorted(rows, key=lambda r: r["key"]):
        apply(ledger, outcomes_of(row, spec.config))
    done = {r["key"] for r in rows}

    def key(t) -> str:
        return trial_key(scenarios[t.scenario_index].id, t.policy, t.trial, spec.world, spec.profile)

    tasks = sorted(make_tasks(scenarios, [policy], trials, base_seed), key=key)
    pending = [t for t in tasks if key(t) not in done]
    if done and pending and key(pending[0]) < max(done):
        raise MemoGuardError(f"{results}: finished trials are not a key-ordered prefix of this sweep; "
                             "online results depend on order, use a fresh --out")
    runtime = replace(build_runtime(spec, bank), ledger=ledger)
    world = make_world(spec)
    bar = Progress(len(pending), enabled=progress)
    with open(results, "a") as fh:
        for t in pending:
            s = scenarios[t.scenario_index]
            result = run_episode(world, make_policy(t.policy, runtime), s, t.seed, trial=t.trial, profile=spec.profile)
            row = trial_json(result)
            outs = outcomes_of(row, spec.config)  # from the step records, before they may be dropped
            apply(ledger, outs)
            if not with_steps:
                del row["steps"]
            row["reuse_outcomes"] = [outcome_json(o) for o in outs]
            fh.write(json.dumps(row, separators=(",", ":")) + "\n")
            fh.flush()
            rows.append({k: v for k, v in row.items() if k != "steps"})
            bar.advance()
    summary = _summarise([TrialSummary.from_json(r) for r in rows], [policy])
    write_json_atomic(out / "summary.json", summary)
    if render_table is not None:
        write_text_atomic(out / "table.md", render_table(summary))
    learned, _ = updated_bank(bank, rows, spec.config, {"update": "online", "from": str(results),
                                                        "policy": policy, "seed": base_seed})
    learned.save(bank_out)
    return EvalOutcome(out, len(pending), len(done), 0, summary)
