"""Paired comparison of two eval runs (e.g. the graph and the physical world): `memoguard compare` and
`memoguard eval --world graph,physical`.

Trials are paired by (scenario_id, policy, trial). Not by results.jsonl's `key`: it is
`scenario|policy|trial|world|profile` (`records.trial_key`), so it differs between the worlds (and
profiles) being compared. The trial seed depends on the base seed, the scenario and the trial only
(`runner.trial_seed`), so two runs of the same seed met the same draws in each pair. Only paired
trials count; failed-trial lines (`error`) are skipped.

For every policy × metric: the value in A and in B over the paired trials (rates: 100 × the mean of
the 0/1 values; others: the mean), the difference B − A, and its 95 % percentile bootstrap interval
over scenarios: each replicate draws the scenarios with replacement once, for every policy and metric
and for both runs (paired), and pools the drawn scenarios' trials as the point value does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from memoguard.claims import PERCENT_METRICS, scenario_resamples
from memoguard.errors import MemoGuardError, bounded

MEAN_METRICS = ("fallback_calls", "execution_cost")
METRICS = PERCENT_METRICS + MEAN_METRICS
GROUPS = (("Rates (%)", PERCENT_METRICS), ("Means per trial", MEAN_METRICS))
DEFAULT_BOOTSTRAP = 2000
CONFIDENCE = 0.95
DIGITS = 6
"""Decimals kept in comparison.json (so identical inputs give identical files, free of float noise)."""

Pair = tuple[str, str, int]
"""(scenario_id, policy, trial): what a trial is in either run."""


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
    from memoguard.jsonfile import read_json
    from memoguard.sim.eval.evaluate import read_results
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
    value = run.trials[pair].get(metric)
    if isinstance(value, (bool, int, float)) and math.isfinite(value):
        return float(value)
    raise MemoGuardError(f"{run.label}: trial {pair[0]} {pair[1]} #{pair[2]} has {metric} {value!r}, "
                         "not a finite number")


def _round(x: float) -> float | None:
    return None if not math.isfinite(x) else round(x, DIGITS) + 0.0  # + 0.0: no -0.0


def compare(a: Run, b: Run, *, bootstrap: int = DEFAULT_BOOTSTRAP, seed: int = 0) -> dict:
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
    counts = scenario_resamples(len(scenarios), bootstrap, seed)
    alpha = 1.0 - CONFIDENCE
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
            with np.errstate(divide="ignore", invalid="ignore"):  # a replicate may draw none of this policy's trials
                reps = scale * (counts @ (sum_b - sum_a)) / (counts @ sizes)
            reps = reps[np.isfinite(reps)]
            ci = ([_round(float(q)) for q in np.quantile(reps, [alpha / 2, 1 - alpha / 2])] if reps.size
                  else [None, None])
            cells[metric] = {"a": _round(va), "b": _round(vb), "diff": _round(vb - va), "ci": ci}
        by_policy[policy] = cells
    unpaired = {"a": len(set(a.trials) - set(pairs)), "b": len(set(b.trials) - set(pairs))}
    doc: dict[str, Any] = {"a": a.label, "b": b.label, "pairs": len(pairs), "unpaired": unpaired,
                           "scenarios": len(scenarios), "bootstrap": bootstrap, "seed": seed,
                           "confidence": CONFIDENCE, "by_policy": by_policy}
    if a.failures is not None or b.failures is not None:
        doc["failures"] = {"a": a.failures, "b": b.failures}
    return doc


# --- the Markdown report -------------------------------------------------------------------------
def _fmt(x: float | None, digits: int, sign: bool = False) -> str:
    if x is None:
        return "n/a"
    return f"{x:+.{digits}f}" if sign else f"{x:.{digits}f}"


def cell_text(cell: Mapping[str, Any], digits: int = 1) -> str:
    """`83.6 → 88.3 (+4.7, 95 % CI +1.2 … +8.0)`."""
    lo, hi = cell["ci"]
    return (f"{_fmt(cell['a'], digits)} → {_fmt(cell['b'], digits)} ({_fmt(cell['diff'], digits, True)}, "
            f"95 % CI {_fmt(lo, digits, True)} … {_fmt(hi, digits, True)})")


def _failure_lines(doc: Mapping[str, Any]) -> list[str]:
    fa, fb = (doc.get("failures") or {}).get("a") or {}, (doc.get("failures") or {}).get("b") or {}
    rows = []
    for policy in list(doc["by_policy"]) + sorted((set(fa) | set(fb)) - set(doc["by_policy"])):
        ra, rb = fa.get(policy) or {}, fb.get(policy) or {}
        rows += [(policy, reason, ra.get(reason, 0), rb.get(reason, 0))
                 for reason in list(ra) + [r for r in rb if r not in ra]]
    if not rows:
        return []
    out = ["## Failed steps by reason", "",
           "From each run's summary.json (all of its finished trials, paired or not).", "",
           f"| Policy | Reason | {doc['a']} | {doc['b']} |", "|---|---|---:|---:|"]
    return out + [f"| {p} | {r} | {x} | {y} |" for p, r, x, y in rows]


def render_markdown(doc: Mapping[str, Any]) -> str:
    a, b = doc["a"], doc["b"]
    lines = [f"# Paired comparison: {a} → {b}", "",
             f"{doc['pairs']} paired trials over {doc['scenarios']} scenarios; unpaired: "
             f"{doc['unpaired']['a']} in {a}, {doc['unpaired']['b']} in {b} (left out).", "",
             f"Each cell: value in {a} → value in {b} (difference {b} − {a}, 95 % CI). Trials are paired by "
             "(scenario, policy, trial number); the interval is the percentile bootstrap of the difference over "
             f"{doc['bootstrap']} replicates (seed {doc['seed']}), each drawing the scenarios with replacement "
             "once for both runs and every policy and metric (paired), pooling the drawn scenarios' trials.", ""]
    policies = list(doc["by_policy"])
    for title, metrics in GROUPS:
        digits = 1 if metrics is PERCENT_METRICS else 2
        lines += [f"## {title}", "", "| Policy | " + " | ".join(metrics) + " |",
                  "|---|" + "---|" * len(metrics)]
        lines += [f"| {p} | " + " | ".join(cell_text(doc["by_policy"][p][m], digits) for m in metrics) + " |"
                  for p in policies]
        lines.append("")
    lines += _failure_lines(doc)
    return "\n".join(lines).rstrip("\n") + "\n"


def write_comparison(doc: Mapping[str, Any], md_path: str | Path, json_path: str | Path | None = None) -> None:
    from memoguard.atomic import write_json_atomic, write_text_atomic
    if json_path is not None:
        write_json_atomic(json_path, doc)
    write_text_atomic(md_path, render_markdown(doc))


def compare_folders(dir_a: str | Path, dir_b: str | Path, *, labels: tuple[str, str] | None = None,
                    bootstrap: int = DEFAULT_BOOTSTRAP, seed: int = 0) -> dict:
    """`compare` of two eval folders (both read before anything is compared)."""
    la, lb = labels if labels is not None else (str(dir_a), str(dir_b))
    if la == lb:
        la, lb = f"A ({la})", f"B ({lb})"
    return compare(load_run(dir_a, la), load_run(dir_b, lb), bootstrap=bootstrap, seed=seed)
