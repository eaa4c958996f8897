"""What `memoguard check` writes for people and CI: `report.md`, a JUnit file, the safety–efficiency plot.

The report links each claim to the recordings of trials that bear on it (relative links, so the
folder can be uploaded as one CI artifact). The JUnit file has one test case per claim: a failing
claim is a `<failure>`, an inconclusive one a `<skipped>` unless `--inconclusive fail` makes it a
failure, so CI systems show the verdicts natively.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Mapping, Sequence

from memoguard.atomic import write_bytes_atomic, write_text_atomic
from memoguard.claims import PERCENT_METRICS, ClaimResult, Verdict
from memoguard.jsonfile import read_json
from memoguard.sim.eval.check import (MAX_ACCEPTED_VIOLATIONS, SWEEP_FILE, CheckedClaim, CheckOutcome, Inconclusive,
                                      PolicyPoint, Recording, SweepSettings)
from memoguard.viz.tables import metrics_table

REPORT = "report.md"
PLOT = "safety_efficiency.png"
COMPARISON = "comparison"
LINKED = 3
"""Recordings linked in a claim's row (the Recordings section lists them all)."""
VERDICT_MARK = {Verdict.HOLDS: "✅ holds", Verdict.FAILS: "❌ fails", Verdict.INCONCLUSIVE: "❔ inconclusive"}
AUDIT_SHOWN = ("median_abs_cost_error_pct", "p90_abs_cost_error_pct", "accepted_reuses", "false_accepts",
               "false_accept_rate")


def write_reports(outcome: CheckOutcome, junit: Path | None, inconclusive: str = Inconclusive.REPORT) -> None:
    """report.md and the plot in the check folder (with the graph-vs-physical comparison when both ran),
    and the JUnit file at `junit` unless None."""
    out = outcome.out
    comparison = None
    worlds = outcome.sweep.claims.worlds
    if "graph" in worlds and "physical" in worlds:
        from memoguard.sim.eval.compare import compare, run_from_lines
        from memoguard.viz.compare import write_comparison
        policies = outcome.sweep.claims.policies
        runs = [run_from_lines(w, outcome.rows[w], policies, (_json(out / w / "summary.json") or {}).get("failures"))
                for w in ("graph", "physical")]  # the rows check already read, not the files again
        comparison = compare(*runs, seed=outcome.sweep.claims.seed)
        write_comparison(comparison, out / f"{COMPARISON}.md", out / f"{COMPARISON}.json")
    write_bytes_atomic(out / PLOT, safety_efficiency_png(outcome.points))
    write_text_atomic(out / REPORT, render_report(outcome, comparison, inconclusive))
    if junit is not None:
        write_text_atomic(junit, junit_xml(outcome, inconclusive))


# --- report.md -----------------------------------------------------------------------------------
def _num(x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    return f"{x:.3g}" if abs(x) < 0.01 and x != 0 else f"{x:.2f}"


def _interval(result: ClaimResult) -> str:
    lo, hi = result.interval
    return f"{_num(result.margin)} [{_num(lo)}, {_num(hi)}]"


def _link(rec: Recording, out: Path) -> str:
    return f"[{rec.policy} t{rec.trial} {rec.scenario_id}]({os.path.relpath(rec.path, out)})"


def _claim_row(c: CheckedClaim, out: Path) -> str:
    links = [_link(r, out) for r in c.recordings[:LINKED]]
    if len(c.recordings) > LINKED:
        links.append(f"+{len(c.recordings) - LINKED} more")
    expr = c.claim.expr.text.replace("|", "\\|")
    if c.reason:
        values = f"n/a | n/a | {c.reason}"
    else:
        values = f"{_num(c.result.value_lhs)} | {_num(c.result.value_rhs)} | {_interval(c.result)}"
    return f"| {VERDICT_MARK[c.verdict]} | {c.claim.name} | `{expr}` | {values} | {'<br>'.join(links) or '—'} |"


def _summary_line(outcome: CheckOutcome, inconclusive: str) -> str:
    counts = {v: sum(c.verdict == v for c in outcome.claims) for v in Verdict}
    code = outcome.exit_code(inconclusive)
    return (f"**{counts[Verdict.HOLDS]} hold, {counts[Verdict.FAILS]} fail, {counts[Verdict.INCONCLUSIVE]} "
            f"inconclusive** → exit {code}.")


def render_report(outcome: CheckOutcome, comparison: Mapping[str, Any] | None,
                  inconclusive: str = Inconclusive.REPORT) -> str:
    sweep, out = outcome.sweep, outcome.out
    c = sweep.claims
    lines = [f"# memoguard check: {sweep.claims_path.name}", "", _summary_line(outcome, inconclusive), "",
             "A claim holds (fails) when the 95 % percentile-bootstrap interval of its margin over scenarios "
             "lies wholly on the holding (failing) side; the margin is positive when the claim holds "
             "(`a <= b`: b − a). Otherwise it is inconclusive: the sweep cannot tell.", "",
             "## Claims", "",
             "| Verdict | Claim | Expression | Left | Right | Margin [95 % CI] | Recordings |",
             "|---|---|---|---:|---:|---:|---|"]
    lines += [_claim_row(cc, out) for cc in outcome.claims]
    lines += ["", "## Sweep", "",
              f"{outcome.scenarios} scenarios from "
              f"{', '.join(f'`{p}`' for p in c.scenarios)}; memory bank `{c.memory}`; seed {c.seed}; policies "
              f"{', '.join(c.policies)}" + ("" if outcome.sweep.guard is None else
                                            f"; MemoGuard+ guard threshold {outcome.sweep.guard:.4f}") + ".", "",
              "| World | Trials per scenario and policy | Folder |", "|---|---:|---|"]
    # the sweep's, not this call's (stdout says what ran): a resume that ran nothing writes the same report
    lines += [f"| {w} | {c.trials[w]} | [{w}/]({w}/) |" for w in c.worlds]
    lines += ["", _settings_line(outcome.settings)]
    for world in c.worlds:
        summary = _json(out / world / "summary.json")
        if summary is None:
            continue
        lines += ["", f"## Results: {world} world", "", metrics_table(summary["overall"])]
        lines += _failure_table(summary)
        audit = _json(out / world / "audit.json")
        if audit is not None:
            lines += ["", f"Contract audit ({world}): " + ", ".join(
                f"{k} {_num(float(audit[k])) if audit.get(k) is not None else 'n/a'}" for k in AUDIT_SHOWN)
                + f" ([audit.json]({world}/audit.json))."]
            lines += _contract_table(audit)
    if comparison is not None:
        lines += ["", "## Graph vs physical, paired", "",
                  f"{comparison['pairs']} paired trials over {comparison['scenarios']} scenarios; each cell: graph → "
                  "physical (difference, 95 % CI over scenarios). Full comparison: "
                  f"[{COMPARISON}.md]({COMPARISON}.md)."]
        lines += _comparison_tables(comparison)
    lines += ["", "## Safety vs efficiency", "", f"![safety violations against fallback calls]({PLOT})"]
    lines += _recordings_section(outcome)
    return "\n".join(lines) + "\n"


def _settings_line(settings: SweepSettings) -> str:
    every = f"every {settings.rrd_every}-th trial recorded" if settings.rrd_every else "no trial recorded by cadence"
    return (f"The sweep's settings (kept in [sweep.json]({SWEEP_FILE}); a rerun without flags keeps them): "
            f"{settings.audit_replays} audit replays, {settings.record_failed} failed trials recorded per policy "
            f"and world, {every}.")


def _json(path: Path) -> Any:
    return read_json(path, path.stem) if path.is_file() else None


def _failure_table(summary: Mapping[str, Any]) -> list[str]:
    failures = summary.get("failures") or {}
    reasons = [r for p in failures for r in failures[p]]
    reasons = list(dict.fromkeys(reasons))
    if not reasons:
        return ["", "No step failed."]
    out = ["", "Failed steps by reason:", "", "| Policy | " + " | ".join(reasons) + " | all failed steps |",
           "|---|" + "---:|" * (len(reasons) + 1)]
    steps_failed = summary.get("steps_failed") or {}
    return out + [f"| {p} | " + " | ".join(str(failures[p].get(r, 0)) for r in reasons)
                  + f" | {steps_failed.get(p, 0)} |" for p in failures]


def _pct(rate: float | None, ci: Sequence[float] | None) -> str:
    if rate is None:
        return "n/a"
    return f"{100 * rate:.1f} %" + (f" [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]" if ci else "")


def _contract_table(audit: Mapping[str, Any]) -> list[str]:
    """Per contract: its promise, how often accepted reuses broke it, and how often a rejection replayed
    counterfactually would have been fine (95 % Wilson intervals)."""
    contracts = audit.get("contracts") or {}
    if not contracts:
        return []
    out = ["", "| Contract | Promise | Accepted reuses | Broken | Rejections | Replayed | Would have been fine |",
           "|---|---|---:|---:|---:|---:|---:|"]
    for name, c in contracts.items():
        out.append(f"| {name} | {c.get('promise', '')} | {c.get('accepted_reuses', 0)} | "
                   f"{c.get('violations', 0)}: {_pct(c.get('violation_rate'), c.get('violation_ci95'))} | "
                   f"{c.get('rejections', 0)} | {c.get('false_rejects_sampled', 0)} | "
                   f"{c.get('false_rejects', 0)}: {_pct(c.get('false_reject_rate'), c.get('false_reject_ci95'))} |")
    return out


def _comparison_tables(doc: Mapping[str, Any]) -> list[str]:
    from memoguard.viz.compare import GROUPS, cell_text
    lines = []
    for title, metrics in GROUPS:
        digits = 1 if metrics is PERCENT_METRICS else 2
        lines += ["", f"{title}:", "", "| Policy | " + " | ".join(metrics) + " |", "|---|" + "---|" * len(metrics)]
        lines += [f"| {p} | " + " | ".join(cell_text(cells[m], digits) for m in metrics) + " |"
                  for p, cells in doc["by_policy"].items()]
    return lines


def _recordings_section(outcome: CheckOutcome) -> list[str]:
    out = outcome.out
    lines = ["", "## Recordings", ""]
    found = ", ".join(f"{n} in the {w} world" for w, n in outcome.accepted_violations.items())
    lines.append(f"Trials in which a memory the contracts accepted ended in a safety violation: {found or 'none'} "
                 f"(every one is recorded, up to {MAX_ACCEPTED_VIOLATIONS} per world), plus a seeded sample of failed "
                 "missions per policy. Open one with `rerun FILE.rrd`.")
    if not outcome.recordings:
        return lines + ["", "No trial needed recording."]
    lines += ["", "| World | Trial | Why | Re-run reproduced the sweep's trial | Claims it bears on |",
              "|---|---|---|---|---|"]
    for rec in outcome.recordings:
        claims = [cc.claim.name for cc in outcome.claims if rec in cc.recordings]
        lines.append(f"| {rec.world} | {_link(rec, out)} | {rec.why} | {'yes' if rec.reproduced else '**no**'} | "
                     f"{'; '.join(claims) or '—'} |")
    return lines


# --- JUnit ---------------------------------------------------------------------------------------
def _detail(c: CheckedClaim) -> str:
    if c.reason:
        return f"{c.claim.expr.text}: {c.reason}"
    r = c.result
    lo, hi = r.interval
    text = (f"{r.expr_text}: left {_num(r.value_lhs)}, right {_num(r.value_rhs)}, margin {_num(r.margin)} "
            f"(95 % CI {_num(lo)} … {_num(hi)})")
    if c.recordings:
        text += "; recordings: " + ", ".join(str(rec.path) for rec in c.recordings)
    return text


def junit_xml(outcome: CheckOutcome, inconclusive: str = Inconclusive.REPORT) -> str:
    """One <testcase> per claim under one <testsuite> named after the claims file."""
    claims = outcome.claims
    failing = [c for c in claims if c.verdict == Verdict.FAILS
               or (c.verdict == Verdict.INCONCLUSIVE and inconclusive == Inconclusive.FAIL)]
    skipped = [c for c in claims if c.verdict == Verdict.INCONCLUSIVE and inconclusive != Inconclusive.FAIL]
    name = f"memoguard check {outcome.sweep.claims_path.name}"
    suites = ET.Element("testsuites", name=name, tests=str(len(claims)), failures=str(len(failing)),
                        errors="0", skipped=str(len(skipped)))
    suite = ET.SubElement(suites, "testsuite", name=name, tests=str(len(claims)), failures=str(len(failing)),
                          errors="0", skipped=str(len(skipped)))
    for c in claims:
        case = ET.SubElement(suite, "testcase", classname=f"memoguard.check.{outcome.sweep.claims_path.stem}",
                             name=c.claim.name)
        detail = _detail(c)
        if c in failing:
            ET.SubElement(case, "failure", message=f"{c.verdict}: {c.claim.expr.text}", type=str(c.verdict)).text = detail
        elif c in skipped:
            ET.SubElement(case, "skipped", message=f"inconclusive: {detail}")
        ET.SubElement(case, "system-out").text = detail
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, encoding="unicode") + "\n"


# --- the plot ------------------------------------------------------------------------------------
WORLD_COLORS = {"graph": "#4c72b0", "physical": "#dd8452"}
MARKERS = "osD^vP*X"


def safety_efficiency_png(points: Sequence[PolicyPoint]) -> bytes:
    """Safety violations (%) against fallback calls per trial, one marker per policy, one colour per world,
    95 % intervals as error bars (the paper's Fig. 3 plane: down and left is better)."""
    import io
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    fig = Figure(figsize=(8.0, 4.4), dpi=110)
    ax = fig.add_subplot()
    policies = list(dict.fromkeys(p.policy for p in points))
    handles = []
    for p in points:
        xerr = [[p.fallback_calls - p.calls_ci[0]], [p.calls_ci[1] - p.fallback_calls]]
        yerr = [[p.safety_violation - p.safety_ci[0]], [p.safety_ci[1] - p.safety_violation]]
        marker, color = MARKERS[policies.index(p.policy) % len(MARKERS)], WORLD_COLORS.get(p.world, "#555555")
        ax.errorbar(p.fallback_calls, p.safety_violation, xerr=xerr, yerr=yerr, fmt=marker, color=color, capsize=3,
                    markersize=7)
        # the legend shows the bare marker: drawn over its error-bar stubs a circle reads as a square
        handles.append(Line2D([], [], marker=marker, color=color, linestyle="none", markersize=6,
                              label=f"{p.policy} · {p.world}"))
    ax.set_xlabel("fallback calls per trial")
    ax.set_ylabel("safety violations (% of trials)")
    ax.set_title("Safety vs efficiency (95 % CI over scenarios)", fontsize=10)
    ax.margins(0.08)  # points at 0 calls or 0 % violations stay clear of the axes
    ax.grid(alpha=0.3)
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the plane
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
