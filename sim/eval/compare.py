"""Paired comparison of two eval runs (e.g. the graph and the physical world): the statistics behind
`memoguard compare` and `memoguard eval --world graph,physical` (the report is `viz.compare`'s).

Trials are paired by (scenario_id, policy, trial). Not by results.jsonl's `key`: it is
`scenario|policy|trial|world|profile` (`records.trial_key`), so it differs between the worlds (and
profiles) being compared. The trial seed depends on the base seed, the scenario and the trial only
(`runner.trial_seed`), so two runs of the same seed met the same draws in each pair. Only paired
trials count; failed-trial lines (`error`) are skipped.

For every policy × metric (the metrics claims can name, `claims.METRICS`): the value in A and in B over
the paired trials (rates: 100 × the mean of the 0/1 values; others: the mean), the difference B − A, and
its 95 % percentile bootstrap interval over scenarios: each replicate draws the scenarios with
replacement once, for every policy and metric and for both runs (paired), and pools the drawn
scenarios' trials as the point value does.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from memoguard.claims import METRICS, PERCENT_METRICS
from memoguard.errors import MemoGuardError, bounded
from memoguard.jsonfile import read_json
from memoguard.records import TrialMetrics
from memoguard.stats import BOOTSTRAP, CONFIDENCE, percentile_interval, pooled_means, resample_counts

DIGITS = 6
"""Decimals kept in comparison.json (so identical inputs give identical files, free of float noise)."""

Pair = tuple[str, str, int]
"""(scenario_id, policy, trial): what a trial is in either run."""
DEFAULTS = {f.name: f.default for f in fields(TrialMetrics) if f.default is not MISSING}
"""What a metric a results line lacks (written before lines carried it) reads as: TrialMetrics' default,
as the summary reads it."""


@dataclass(frozen=True)
class Run:
    """An eval folder as the comparison reads it."""

    label: str
    trials: Mapping[Pair, Mapping[str, Any]]
    """The finished (error-free) trials' metrics by pair."""
    policies: tuple[str, ...]
    """The policies in the run's order (its manifest's, else sorted)."""
    failures: Mapping[str, Mapping[str, int]] | None = None
    """summary.json's "failures" ({policy: {reason: count}}), None when absent."""


def run_from_lines(label: str, lines: Iterable[Mapping[str, Any]], policies: Sequence[str] = (),
                   failures: Mapping[str, Mapping[str, int]] | None = None) -> Run:
    """A Run from results.jsonl lines (failed-trial lines skipped; a repeated pair keeps its first line)."""
    trials: dict[Pair, Mapping[str, Any]] = {}
    for line in lines:
        if line.get("error"):
            continue
        try:
            pair = (str(line["scenario_id"]), str(line["policy"]), int(line["trial"]))
            metrics = line["metrics"]
        except (KeyError, TypeError, ValueError):
            raise MemoGuardError(f"{label}: a results line lacks scenario_id, policy, trial or metrics") from None
        trials.setdefault(pair, metrics)
    seen = {p for _, p, _ in trials}
    order = tuple(p for p in policies if p in seen) + tuple(sorted(seen - set(policies)))
    return Run(label, trials, order, failures)


def load_run(folder: str | Path, label: str | None = None) -> Run:
    """The eval folder's results.jsonl (required), manifest.json's policy order and summary.json's failures."""
    from memoguard.sim.eval.evaluate import read_results  # the sweep machinery, only once a folder is read
    folder = Path(folder)
    label = label if label is not None else str(folder)
    results = folder / "results.jsonl"
    if not folder.is_dir():
        raise MemoGuardError(f"{folder}: no such eval folder")
    if not results.is_file():
        raise MemoGuardError(f"{folder}: no results.jsonl (not an eval folder)")
    policies: Sequence[str] = ()
    manifest = folder / "manifest.json"
    if manifest.is_file():
        data = read_json(manifest, "run manifest")
        if isinstance(data, dict) and isinstance(data.get("policies"), list):
            policies = [str(p) for p in data["policies"]]
    failures = None
    summary = folder / "summary.json"
    if summary.is_file():
        data = read_json(summary, "summary")
        if isinstance(data, dict) and isinstance(data.get("failures"), dict):
            failures = data["failures"]
    return run_from_lines(label, read_results(results), policies, failures)


def _check_same_design(a: Run, b: Run) -> None:
    for what, of in (("policies", lambda r: {p for _, p, _ in r.trials}),
                     ("scenarios", lambda r: {s for s, _, _ in r.trials})):
        sa, sb = of(a), of(b)
        if sa != sb:
            parts = [f"only in {r.label}: {bounded(sorted(only))}" for r, only in ((a, sa - sb), (b, sb - sa)) if only]
            raise MemoGuardError(f"the two runs cover different {what} ({'; '.join(parts)})")


def _number(run: Run, pair: Pair, metric: str) -> float:
    value = run.trials[pair].get(metric, DEFAULTS.get(metric))
    if isinstance(value, (bool, int, float)) and math.isfinite(value):
        return float(value)
    raise MemoGuardError(f"{run.label}: trial {pair[0]} {pair[1]} #{pair[2]} has {metric} {value!r}, "
                         "not a finite number")


def _round(x: float) -> float | None:
    return None if not math.isfinite(x) else round(x, DIGITS) + 0.0  # + 0.0: no -0.0


def compare(a: Run, b: Run, *, bootstrap: int = BOOTSTRAP, seed: int = 0) -> dict:
    """The comparison of B with A (the comparison.json document)."""
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, int) or bootstrap < 1:
        raise MemoGuardError(f"--bootstrap: expected a whole number ≥ 1, got {bootstrap!r}")
    _check_same_design(a, b)
    pairs = sorted(set(a.trials) & set(b.trials))
    if not pairs:
        raise MemoGuardError(f"{a.label} and {b.label} share no trial (scenario, policy, trial number): "
                             "nothing to pair")
    scenarios = sorted({s for s, _, _ in pairs})
    index = {s: j for j, s in enumerate(scenarios)}
    counts = resample_counts(len(scenarios), bootstrap, seed)
    by_policy: dict[str, dict] = {}
    for policy in [p for p in a.policies if any(q == p for _, q, _ in pairs)]:
        mine = [pr for pr in pairs if pr[1] == policy]
        sizes = np.zeros(len(scenarios))
        for s, _, _ in mine:
            sizes[index[s]] += 1
        cells = {}
        for metric in METRICS:
            scale = 100.0 if metric in PERCENT_METRICS else 1.0
            sum_a, sum_b = np.zeros(len(scenarios)), np.zeros(len(scenarios))
            for pr in mine:
                sum_a[index[pr[0]]] += _number(a, pr, metric)
                sum_b[index[pr[0]]] += _number(b, pr, metric)
            n = sizes.sum()
            va, vb = scale * sum_a.sum() / n, scale * sum_b.sum() / n
            # a replicate that drew none of this policy's trials is left out of the interval
            reps = pooled_means(counts, sum_b - sum_a, sizes, scale)
            cells[metric] = {"a": _round(va), "b": _round(vb), "diff": _round(vb - va),
                             "ci": [_round(q) for q in percentile_interval(reps, CONFIDENCE, finite_only=True)]}
        by_policy[policy] = cells
    unpaired = {"a": len(set(a.trials) - set(pairs)), "b": len(set(b.trials) - set(pairs))}
    doc: dict[str, Any] = {"a": a.label, "b": b.label, "pairs": len(pairs), "unpaired": unpaired,
                           "scenarios": len(scenarios), "bootstrap": bootstrap, "seed": seed,
                           "confidence": CONFIDENCE, "by_policy": by_policy}
    if a.failures is not None or b.failures is not None:
        doc["failures"] = {"a": a.failures, "b": b.failures}
    return doc


def compare_folders(dir_a: str | Path, dir_b: str | Path, *, labels: tuple[str, str] | None = None,
                    bootstrap: int = BOOTSTRAP, seed: int = 0) -> dict:
    """`compare` of two eval folders (both read before anything is compared)."""
    la, lb = labels if labels is not None else (str(dir_a), str(dir_b))
    if la == lb:
        la, lb = f"A ({la})", f"B ({lb})"
    return compare(load_run(dir_a, la), load_run(dir_b, lb), bootstrap=bootstrap, seed=seed)
