"""table.md: the "Failed steps by reason" section, from the closed failure taxonomy."""

from memoguard.viz.tables import UNCLASSIFIED, render_summary

M = {"mission_success": 50.0, "target_inspected": 100.0, "battery_depletion": 0.0, "safety_violation": 50.0,
     "fallback_calls": 1.0, "execution_cost": 2.0}


def _summary(failures: dict | None, steps_failed: dict | None = None, run: dict | None = None) -> dict:
    s = {"overall": {"a": {**M, "trials": 30}, "b": {**M, "trials": 10}}, "by_trap": {}, "by_family": {}}
    if failures is not None:
        s["failures"] = failures
        s["steps_failed"] = steps_failed or {p: sum(c.values()) for p, c in failures.items()}
    if run is not None:
        s["run"] = run
    return s


def test_failed_steps_section_counts_and_rates_per_policy_after_the_overall_table():
    md = render_summary(_summary({"a": {"blocked": 12, "timeout": 3}, "b": {"stuck": 1, "timeout": 1}},
                                 run={"world": "physical", "profile": "default", "seed": 0}))
    assert "## Failed steps by reason (physical world, default profile)" in md
    assert md.index("## Overall") < md.index("## Failed steps by reason")
    assert "| Policy | blocked | stuck | timeout | All failed steps |" in md  # FailureReason order
    assert "| a | 12 (0.40/trial) | 0 | 3 (0.10/trial) | 15 (0.50/trial) |" in md
    assert "| b | 0 | 1 (0.10/trial) | 1 (0.10/trial) | 2 (0.20/trial) |" in md
    assert UNCLASSIFIED not in md


def test_failed_steps_without_a_reason_get_their_own_column():
    md = render_summary(_summary({"a": {"blocked": 3}, "b": {}}, steps_failed={"a": 6, "b": 1}))
    assert "## Failed steps by reason\n" in md  # no run manifest (online summaries): no world named
    assert f"| Policy | blocked | {UNCLASSIFIED} | All failed steps |" in md
    assert "| a | 3 (0.10/trial) | 3 (0.10/trial) | 6 (0.20/trial) |" in md
    assert "| b | 0 | 1 (0.10/trial) | 1 (0.10/trial) |" in md


def test_no_failed_step_or_an_older_summary_has_no_section():
    for s in (_summary({"a": {}, "b": {}}), _summary(None)):
        md = render_summary(s)
        assert "Failed steps" not in md and "## Overall" in md
