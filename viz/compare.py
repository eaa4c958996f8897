"""The paired comparison as people read it: comparison.md's tables (and its JSON beside it) for
`memoguard compare`, `memoguard eval --world graph,physical` and the check report; the statistics are
`sim.eval.compare`'s."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from memoguard.claims import MEAN_METRICS, PERCENT_METRICS
from memoguard.sim.eval.compare import compare_folders

__all__ = ["GROUPS", "cell_text", "compare_folders", "render_markdown", "write_comparison"]

GROUPS = (("Rates (%)", PERCENT_METRICS), ("Means per trial", MEAN_METRICS))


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

