"""Failed steps by reason in a results.jsonl line, from the closed failure taxonomy."""

import json

from memoguard.actions import Action, Command
from memoguard.policies import Decision
from memoguard.records import (Execution, StepRecord, TrialMetrics, TrialResult, TrialSummary, count_failures,
                               step_failures, sum_failures, trial_json)
from memoguard.state import RobotState
from memoguard.vocabulary import FailureReason

METRICS = TrialMetrics(mission_success=False, target_inspected=False, battery_depletion=False,
                       safety_violation=False, fallback_calls=0, execution_cost=1.0)


def _step(i: int, success: bool, reason: FailureReason | None = None) -> StepRecord:
    ex = Execution(from_node="Base", to_node="Hallway", result_node="Hallway" if success else "Base",
                   success=success, battery_before=50.0, action_cost=1.0, reasoning_cost=0.0, battery_after=49.0,
                   confidence_before=1.0, confidence_after=1.0, target_inspected=False, predicted_cost=1.0,
                   realized_cost=1.0, failure_reason=reason)
    return StepRecord(i, Decision(Command(Action.FOLLOW_PLANNER, "Hallway"), "follow_planner", "planner"), ex)


def _trial(*steps: tuple[bool, FailureReason | None]) -> TrialResult:
    return TrialResult("s1", "Linear_Corridor", "block_edges", "follow_planner", "physical", "default", 0, 7,
                       "max_steps_reached", RobotState("Base", 49.0, 1.0), tuple(_step(i, *s) for i, s in enumerate(steps)),
                       METRICS)


FAILING = _trial((False, FailureReason.TIMEOUT), (True, None), (False, FailureReason.BLOCKED),
                 (False, FailureReason.TIMEOUT), (False, None), (False, FailureReason.INSPECTION_FAILED))


def test_a_line_counts_its_failed_steps_by_reason_in_enum_order_with_and_without_steps():
    expected = {"inspection_failed": 1, "blocked": 1, "timeout": 2}  # FailureReason declaration order
    for with_steps in (True, False):
        line = json.loads(json.dumps(trial_json(FAILING, with_steps)))
        assert ("steps" in line) is with_steps
        assert line["failures"] == expected and list(line["failures"]) == list(expected)
        assert line["steps_failed"] == 5  # the paper profile's reasonless failed step counts here only
    clean = trial_json(_trial((True, None), (True, None)), with_steps=False)
    assert clean["failures"] == {} and clean["steps_failed"] == 0


def test_a_step_failed_means_not_successful():
    assert _step(0, False, FailureReason.STUCK).execution.failed and _step(0, False).execution.failed
    assert not _step(0, True).execution.failed
    assert step_failures(s.execution for s in FAILING.steps) == ({"inspection_failed": 1, "blocked": 1,
                                                                  "timeout": 2}, 5)


def test_counts_keep_enum_order_and_put_unknown_reasons_last():
    assert list(count_failures(["stranded", "blocked", "zz_old", "movement_failed", "blocked"])) == [
        "movement_failed", "blocked", "stranded", "zz_old"]
    assert sum_failures([{"timeout": 1, "blocked": 2}, {}, {"blocked": 1, "lost": 0}]) == {"blocked": 3, "timeout": 1}
    assert list(sum_failures([{"timeout": 1}, {"blocked": 2}])) == ["blocked", "timeout"]


def test_the_summary_head_reads_failures_and_older_lines_still_parse():
    head = {k: v for k, v in trial_json(FAILING, with_steps=False).items()}
    t = TrialSummary.from_json(head)
    assert t.failures == {"inspection_failed": 1, "blocked": 1, "timeout": 2} and t.steps_failed == 5
    old = {k: v for k, v in trial_json(FAILING).items() if k not in ("failures", "steps_failed")}
    from_steps = TrialSummary.from_json(old)  # an older line with steps: counted from them
    assert (from_steps.failures, from_steps.steps_failed) == (t.failures, 5)
    del old["steps"]  # an older --no-steps line: nothing to count
    bare = TrialSummary.from_json(old)
    assert bare.failures == {} and bare.steps_failed == 0 and bare.metrics == METRICS
