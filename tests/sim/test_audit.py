"""The contract audit: cost fidelity of steps that did work, and false accepts of validated reuses."""

from memoguard.config import SimConfig
from memoguard.sim.audit import audit


def _step(source, battery_after, *, accepted=None, predicted=2.0, realized=2.0, action_cost=1.0, obstacle=None):
    decision = {"source": source}
    if accepted is not None:
        decision["verdict"] = {"accepted": accepted}
    step = {"decision": decision, "battery_after": battery_after, "predicted_cost": predicted,
            "realized_cost": realized, "action_cost": action_cost}
    if obstacle:
        step["obstacle"] = obstacle
    return step


def test_false_accepts_count_validated_reuses_below_the_floor_per_policy():
    rows = [
        {"policy": "memo_guard", "steps": [_step("memory", 40.0, accepted=True), _step("memory", 20.0, accepted=True),
                                           _step("fallback", 10.0, accepted=False)]},
        {"policy": "memo_guard_plus", "steps": [_step("memory", 30.0, accepted=True)]},
        {"policy": "top1_reuse", "steps": [_step("memory", 5.0)]},  # reused without any contract: not an accept
    ]
    a = audit(rows, SimConfig())
    assert (a["accepted_reuses"], a["false_accepts"]) == (3, 1)
    assert a["by_policy"] == {"memo_guard": {"accepted_reuses": 2, "false_accepts": 1, "false_accept_rate": 0.5},
                              "memo_guard_plus": {"accepted_reuses": 1, "false_accepts": 0, "false_accept_rate": 0.0}}


def test_cost_error_over_steps_that_did_work_by_obstacle():
    rows = [{"policy": "always_reasoning", "steps": [
        _step("fallback", 50.0, predicted=2.0, realized=3.0, obstacle="partial_blockage"),
        _step("fallback", 50.0, predicted=4.0, realized=4.0),
        _step("fallback", 50.0, predicted=1.0, realized=9.0, action_cost=0.0),  # stayed put: left out
    ]}]
    a = audit(rows, SimConfig())
    assert a["steps"] == 2 and a["median_abs_cost_error_pct"] == 25.0
    assert a["by_obstacle"]["partial_blockage"]["median_abs_cost_error_pct"] == 50.0
    assert a["by_obstacle"]["none"]["median_abs_cost_error_pct"] == 0.0
    assert a["accepted_reuses"] == 0 and a["false_accept_rate"] == 0.0
