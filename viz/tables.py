"""Markdown tables of an evaluation summary, with the paper's derived claims."""

from __future__ import annotations

from memoguard.config import SimConfig
from memoguard.records import sum_failures

COLUMNS = (("mission_success", "Mission Success (%)", "{:.1f}"), ("target_inspected", "Target Inspected (%)", "{:.1f}"),
           ("battery_depletion", "Battery Depletion (%)", "{:.1f}"), ("safety_violation", "Safety Violation (%)", "{:.1f}"),
           ("fallback_calls", "Fallback Calls", "{:.2f}"), ("execution_cost", "Execution Cost", "{:.2f}"),
           ("trials", "Trials", "{}"))


def metrics_table(rows: dict[str, dict], first_column: str = "Policy") -> str:
    head = f"| {first_column} | " + " | ".join(label for _, label, _ in COLUMNS) + " |"
    sep = "|---|" + "---:|" * len(COLUMNS)
    body = [f"| {name} | " + " | ".join(fmt.format(m[key]) for key, _, fmt in COLUMNS) + " |"
            for name, m in rows.items()]
    return "\n".join([head, sep, *body])


def fewer(pct: float) -> str:
    """A relative change as words: "76.6 % fewer" (a reduction), "12.0 % more" (an increase), never "+76.6 % cut"."""
    return f"{pct:.1f} % fewer" if pct >= 0 else f"{-pct:.1f} % more"


def claims(overall: dict[str, dict], config: SimConfig | None = None) -> list[str]:
    """The paper's headline comparisons, where the policies needed are present."""
    c = config or SimConfig()
    out = []
    mg, top1, ar = overall.get("memo_guard"), overall.get("top1_reuse"), overall.get("always_reasoning")
    if mg and top1 and top1["safety_violation"] > 0:
        cut = 100 * (top1["safety_violation"] - mg["safety_violation"]) / top1["safety_violation"]
        out.append(f"MemoGuard vs Top-1 reuse: safety violations {top1['safety_violation']:.1f} % → "
                   f"{mg['safety_violation']:.1f} % ({fewer(cut)}, paper 76.6 % fewer).")
    if mg and ar and ar["fallback_calls"] > 0:
        saved = ar["fallback_calls"] - mg["fallback_calls"]
        cut = 100 * saved / ar["fallback_calls"]
        measured_time = ar.get("fallback_time_s", 0) - mg.get("fallback_time_s", 0)
        measured_energy = ar.get("fallback_energy_j", 0) - mg.get("fallback_energy_j", 0)
        if measured_time or measured_energy:
            cost = f"{measured_time:.2f} s and {measured_energy:.2f} J saved per trial (measured)"
        else:
            cost = (f"{saved * c.llm_call_latency_s:.2f} s and {saved * c.llm_call_energy_j:.2f} J saved per trial "
                    f"at {c.llm_call_latency_s} s / {c.llm_call_energy_j} J per call")
        out.append(f"MemoGuard vs Always Reasoning: fallback calls {ar['fallback_calls']:.2f} → "
                   f"{mg['fallback_calls']:.2f} ({fewer(cut)}, paper 21.4 % fewer); {cost}; mission success "
                   f"{mg['mission_success'] - ar['mission_success']:+.1f} points.")
    return out


UNCLASSIFIED = "unclassified"
"""The column of failed steps without a reason (the paper profile drops a refused command's reason)."""


def _count(n: int, trials: int) -> str:
    return f"{n} ({n / trials:.2f}/trial)" if n and trials else str(n)


def failures_table(summary: dict) -> list[str]:
    """The "Failed steps by reason" section: a row per policy, a column per reason that occurs in any policy
    (in FailureReason order), each cell the count and its rate per trial; no lines when no step failed."""
    failures, overall = summary.get("failures", {}), summary["overall"]
    total = summary.get("steps_failed", {})
    failed = {p: total.get(p, sum(failures.get(p, {}).values())) for p in overall}
    if not any(failed.values()):
        return []
    reasons = list(sum_failures(failures.get(p, {}) for p in overall))  # any policy's, in FailureReason order
    unclassified = {p: failed[p] - sum(failures.get(p, {}).values()) for p in overall}
    columns = reasons + ([UNCLASSIFIED] if any(unclassified.values()) else [])
    run = summary.get("run") or {}
    where = ", ".join(f"{run[k]} {k}" for k in ("world", "profile") if run.get(k))
    head = "## Failed steps by reason" + (f" ({where})" if where else "")
    rows = [f"| Policy | {' | '.join(columns)} | All failed steps |", "|---|" + "---:|" * (len(columns) + 1)]
    for p, m in overall.items():
        counts = {**failures.get(p, {}), UNCLASSIFIED: unclassified[p]}
        rows.append(f"| {p} | " + " | ".join(_count(counts.get(c, 0), m["trials"]) for c in columns) +
                    f" | {_count(failed[p], m['trials'])} |")
    note = ([f"*{UNCLASSIFIED}*: failed steps whose record carries no reason (the paper profile does not keep "
             "the reason of a refused command)."] if UNCLASSIFIED in columns else [])
    return ["", head, "", *rows, *([""] + note if note else [])]


def render_summary(summary: dict, title: str = "MemoGuard evaluation") -> str:
    parts = [f"# {title}", "", "## Overall", "", metrics_table(summary["overall"])]
    lines = claims(summary["overall"])
    if lines:
        parts += ["", *[f"* {line}" for line in lines]]
    parts += failures_table(summary)
    for section, key, label in (("By trap type", "by_trap", "trap"), ("By map family", "by_family", "family")):
        groups = summary.get(key, {})
        if len(groups) > 0:
            parts += ["", f"## {section}"]
            for name, rows in groups.items():
                parts += ["", f"### {label}: {name}", "", metrics_table(rows)]
    return "\n".join(parts) + "\n"
