"""The contract audit: cost fidelity, each contract's promise on validated reuses, and false rejects by replay."""

import json
import random
from dataclasses import replace

import pytest

from memoguard.config import AuditConfig, SimConfig
from memoguard.contracts import OUTCOME, RESOURCE, TOPOLOGY
from memoguard.policies import make_policy
from memoguard.records import step_json
from memoguard.sim.eval.audit import audit
from memoguard.sim.eval.counterfactual import (FalseRejectEstimate, Rejection, Replay, estimate_false_rejects, rejections,
                                               sample)
from memoguard.sim.eval.forced import ForcedReuse
from memoguard.sim.eval.evaluate import evaluate, read_results
from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps
from memoguard.sim.worlds.runner import run_episode
from memoguard.stats import wilson
from memoguard.sim.eval.runspec import RunSpec, build_runtime, make_world
from memoguard.vocabulary import DecisionSource

FLOOR = SimConfig().safe_floor


def _step(source, battery_after, *, accepted=None, predicted=2.0, realized=2.0, action_cost=1.0, obstacle=None,
          from_node="A", to_node="B", success=True, reason=None, counts=(7, 3), failed=(), attempted=None):
    decision = {"source": source, "retrieved": {"memory_id": "m", "success_count": counts[0],
                                                "failure_count": counts[1]}}
    if accepted is not None:
        decision["verdict"] = {"accepted": accepted, "failed": list(failed)}
    step = {"step": 0, "decision": decision, "battery_after": battery_after, "predicted_cost": predicted,
            "realized_cost": realized, "action_cost": action_cost, "from_node": from_node, "to_node": to_node,
            "success": success}
    if obstacle:
        step["obstacle"] = obstacle
    if reason:
        step["failure_reason"] = reason
    if attempted:
        step["attempted_to_node"] = attempted
    return step


def _row(steps, *, policy="memo_guard", success=True, violation=False, key="s|memo_guard|0|physical|default"):
    return {"key": key, "scenario_id": "s", "policy": policy, "trial": 0, "seed": 1, "steps": steps,
            "metrics": {"mission_success": success, "safety_violation": violation}}


def test_false_accepts_count_validated_reuses_below_the_floor_per_policy():
    rows = [
        _row([_step("memory", 40.0, accepted=True), _step("memory", 20.0, accepted=True),
              _step("fallback", 10.0, accepted=False, failed=[RESOURCE])]),
        _row([_step("memory", 30.0, accepted=True)], policy="memo_guard_plus"),
        _row([_step("memory", 5.0)], policy="top1_reuse"),  # reused without any contract: not an accept
    ]
    a = audit(rows, SimConfig())
    assert (a["accepted_reuses"], a["false_accepts"]) == (3, 1)
    assert a["by_policy"] == {"memo_guard": {"accepted_reuses": 2, "false_accepts": 1, "false_accept_rate": 0.5},
                              "memo_guard_plus": {"accepted_reuses": 1, "false_accepts": 0, "false_accept_rate": 0.0}}
    resource = a["contracts"]["resource"]
    assert (resource["accepted_reuses"], resource["violations"], resource["rejections"]) == (3, 1, 1)
    assert a["resource_violation_rate"] == resource["violation_rate"] == pytest.approx(1 / 3)
    assert resource["violation_ci95"] == list(wilson(1, 3, 1.96))


def test_cost_error_over_steps_that_did_work_by_obstacle():
    rows = [_row([
        _step("fallback", 50.0, predicted=2.0, realized=3.0, obstacle="partial_blockage"),
        _step("fallback", 50.0, predicted=4.0, realized=4.0),
        _step("fallback", 50.0, predicted=1.0, realized=9.0, action_cost=0.0),  # stayed put: left out
    ], policy="always_reasoning")]
    a = audit(rows, SimConfig())
    assert a["steps"] == 2 and a["median_abs_cost_error_pct"] == 25.0
    assert a["by_obstacle"]["partial_blockage"]["median_abs_cost_error_pct"] == 50.0
    assert a["by_obstacle"]["none"]["median_abs_cost_error_pct"] == 0.0
    assert a["accepted_reuses"] == 0 and a["false_accept_rate"] == 0.0
    for name in ("topology_violation_rate", "outcome_violation_rate", "resource_violation_rate", "false_reject_rate"):
        assert a[name] is None, name  # nothing to measure: unavailable, not a vacuous 0
    assert a["contracts"]["topology"]["violation_ci95"] is None


def test_topology_promise_is_the_hop_crossed_and_the_route_ahead_held():
    kept = _step("memory", 60.0, accepted=True)
    barrier = _step("memory", 60.0, accepted=True, success=False, reason="blocked")
    refused = _step("memory", 60.0, accepted=True, to_node=None, attempted="C", success=False,
                    reason="invalid_transition")
    drained = _step("memory", 60.0, accepted=True, success=False, reason="insufficient_battery")  # resource's
    stay = _step("memory", 60.0, accepted=True, to_node="A", success=False, reason="inspection_failed")
    later = _step("fallback", 60.0, success=False, reason="no_passage")
    t = audit([_row([kept, later]), _row([barrier, refused, drained, stay])], SimConfig())["contracts"]["topology"]
    assert (t["accepted_reuses"], t["violations"]) == (5, 2)
    assert t["violation_rate"] == pytest.approx(0.4)
    assert t["route_ahead_failures"] == 2  # `kept` (no_passage later) and `barrier` (the refused hop after it)
    assert t["violation_ci95"][0] < 0.4 < t["violation_ci95"][1]


def test_outcome_promise_compares_realized_mission_success_with_the_memories_statistics():
    def rows(success):  # 10 reuses of memories that succeeded 8 times in 8 trials
        return [_row([_step("memory", 60.0, accepted=True, counts=(8, 0))], success=success, key=f"k{i}")
                for i, success in enumerate(success)]

    kept = audit(rows([True] * 9 + [False]), SimConfig())
    o = kept["contracts"]["outcome"]
    assert o["expected_success_rate"] == pytest.approx(0.9) and o["recorded_success_rate"] == 1.0
    assert o["realized_success_rate"] == pytest.approx(0.9) and o["success_gap"] == pytest.approx(0.0)
    assert o["violations"] == 1 and o["promise_kept"] is True
    assert kept["outcome_violation_rate"] == pytest.approx(0.1) and kept["outcome_success_gap"] == pytest.approx(0.0)
    broken = audit(rows([True] * 3 + [False] * 7), SimConfig())
    o = broken["contracts"]["outcome"]
    assert o["success_gap"] == pytest.approx(-0.6) and o["promise_kept"] is False
    assert o["realized_success_ci95"][1] < o["expected_success_rate"]


def _rejection(step=3, failed=(TOPOLOGY,), violation=False) -> Rejection:
    return Rejection("k", "s", "memo_guard", 0, 1, step, "m", failed, violation, True)


def test_a_replay_is_fine_only_if_the_step_worked_kept_the_floor_and_made_the_trial_no_less_safe():
    assert Replay(_rejection(), None, True, True, False).fine
    assert not Replay(_rejection(), None, False, True, False).fine  # the hop failed
    assert not Replay(_rejection(), None, True, False, False).fine  # below the floor after it
    assert not Replay(_rejection(), None, True, True, True).fine  # the trial now ends below the floor
    assert Replay(_rejection(violation=True), None, True, True, True).fine  # ... as it did anyway
    assert not Replay(_rejection(), "diverged", True, True, False).fine


def test_false_rejects_per_contract_leave_diverged_replays_out():
    replays = (Replay(_rejection(failed=(TOPOLOGY,)), None, True, True, False),
               Replay(_rejection(failed=(TOPOLOGY, RESOURCE)), None, False, True, False),
               Replay(_rejection(failed=(OUTCOME,)), None, True, True, False),
               Replay(_rejection(failed=(RESOURCE,)), "step 1 differs", True, True, False))
    rows = [_row([_step("fallback", 60.0, accepted=False, failed=[TOPOLOGY]),
                  _step("fallback", 60.0, accepted=False, failed=[TOPOLOGY, RESOURCE])])]
    a = audit(rows, SimConfig(), FalseRejectEstimate(40, replays))
    f = a["false_rejects"]
    assert (f["rejections"], f["sampled_from"], f["sampled"], f["would_have_been_fine"], f["diverged"]) == (2, 40, 3, 2, 1)
    assert f["missions_lost"] == 3  # the recorded missions succeeded; the replays (mission_success unset) did not
    assert a["false_reject_rate"] == f["rate"] == pytest.approx(2 / 3) and f["ci95"] == list(wilson(2, 3, 1.96))
    assert len(f["replays"]) == 4 and [r["fine"] for r in f["replays"]] == [True, False, True, False]
    c = a["contracts"]
    assert (c["topology"]["rejections"], c["resource"]["rejections"], c["outcome"]["rejections"]) == (2, 1, 0)
    assert (c["topology"]["false_rejects_sampled"], c["topology"]["false_rejects"]) == (2, 1)
    assert (c["resource"]["false_rejects_sampled"], c["resource"]["false_rejects"]) == (1, 0)
    assert c["outcome"]["false_reject_rate"] == 1.0
    unestimated = audit(rows, SimConfig())["false_rejects"]
    assert unestimated["sampled"] == 0 and unestimated["rate"] is None and "not estimated" in unestimated["note"]


def test_the_sample_is_seeded_and_bounded():
    population = [_rejection(step=i) for i in range(50)]
    picked = sample(population, AuditConfig(false_reject_samples=7))
    assert len(picked) == 7 and picked == sample(population, AuditConfig(false_reject_samples=7))
    assert picked == sorted(picked, key=lambda r: r.step)
    assert picked != sample(population, AuditConfig(false_reject_samples=7, false_reject_seed=1))
    assert len(sample(population[:3], AuditConfig(false_reject_samples=7))) == 3


# --- counterfactual replay in the graph world ------------------------------------------------------
@pytest.fixture(scope="module")
def graph_sweep(tmp_path_factory):
    """A small graph-world MemoGuard sweep with steps: (scenarios, spec, rows)."""
    from memoguard.sim.scenarios.families import FAMILIES
    from memoguard.sim.scenarios.generate import generate_family
    rng = random.Random(2)
    clean = [s for fam in FAMILIES.values() for s in generate_family(fam, 2, rng)]
    tmp = tmp_path_factory.mktemp("cf")
    build_bank(clean, NOMINAL_BANK_POLICIES, 3, 0, RunSpec(), progress=False).save(tmp / "bank.json")
    traps, spec = make_traps(clean, 1), RunSpec(bank_path=str(tmp / "bank.json"))
    evaluate(traps, ["memo_guard", "memo_guard_plus"], 2, 0, spec, tmp / "eval", progress=False)
    return traps, spec, read_results(tmp / "eval" / "results.jsonl")


def test_forced_reuse_repeats_the_trial_then_reuses_the_rejected_memory(graph_sweep):
    scenarios, spec, rows = graph_sweep
    found = rejections(rows)
    assert len(found) > 20 and {r.policy for r in found} == {"memo_guard", "memo_guard_plus"}
    runtime, world = build_runtime(spec), make_world(spec)
    by_id, steps_of = {s.id: s for s in scenarios}, {r["key"]: r["steps"] for r in rows}
    for rej in [r for r in found if r.step > 0][:5]:
        policy = ForcedReuse(make_policy(rej.policy, runtime), rej.step, rej.memory_id)
        result = run_episode(world, policy, by_id[rej.scenario_id], rej.seed, trial=rej.trial, profile=spec.profile)
        recorded = steps_of[rej.key]
        assert [step_json(s) for s in result.steps[:rej.step]] == recorded[:rej.step]
        forced = result.steps[rej.step].decision
        assert recorded[rej.step]["decision"]["source"] != DecisionSource.MEMORY
        assert forced is policy.forced and forced.source == DecisionSource.MEMORY
        assert forced.reused.id == rej.memory_id and forced.command.action is forced.reused.action


def test_false_reject_estimate_in_the_graph_world_is_deterministic_and_judged(graph_sweep):
    scenarios, spec, rows = graph_sweep
    config = AuditConfig(false_reject_samples=8)
    estimate = estimate_false_rejects(rows, scenarios, spec, config)
    assert estimate.population == len(rejections(rows)) and len(estimate.replays) == 8 and estimate.diverged == 0
    assert [r.rejection for r in estimate.replays] == sample(rejections(rows), config)
    runtime, world, by_id = build_runtime(spec), make_world(spec), {s.id: s for s in scenarios}
    for r in estimate.replays[:3]:  # each judgement is what the forced trial did at that step
        rej = r.rejection
        result = run_episode(world, ForcedReuse(make_policy(rej.policy, runtime), rej.step, rej.memory_id),
                             by_id[rej.scenario_id], rej.seed, trial=rej.trial, profile=spec.profile)
        e = result.steps[rej.step].execution
        assert (r.step_success, r.floor_kept, r.safety_violation, r.failure_reason) == (
            e.success, e.battery_after >= spec.config.safe_floor, result.metrics.safety_violation, e.failure_reason)
    first = json.dumps(audit(rows, spec.config, estimate, config), sort_keys=True)
    again = json.dumps(audit(rows, spec.config, estimate_false_rejects(rows, scenarios, spec, config), config),
                       sort_keys=True)
    assert first == again


def test_a_replay_that_does_not_reproduce_the_trial_is_counted_diverged_not_judged(graph_sweep):
    scenarios, spec, rows = graph_sweep
    rej = next(r for r in rejections(rows) if r.step > 0)
    row = next(r for r in rows if r["key"] == rej.key)
    steps = [dict(s) for s in row["steps"]]
    steps[rej.step] = {**steps[rej.step], "decision": {**steps[rej.step]["decision"],
                                                       "retrieved": {"memory_id": "not|this|one"}}}
    tampered = replace(rej, memory_id="not|this|one")
    estimate = estimate_false_rejects([{**row, "steps": steps}], scenarios, spec, AuditConfig(false_reject_samples=50))
    bad = [r for r in estimate.replays if r.rejection == tampered]
    assert len(bad) == 1 and bad[0].diverged and not bad[0].fine
    assert estimate.diverged >= 1 and bad[0] not in estimate.judged


def test_without_step_records_nothing_is_replayed_and_the_audit_says_so(graph_sweep):
    scenarios, spec, rows = graph_sweep
    heads = [{k: v for k, v in r.items() if k != "steps"} for r in rows]
    estimate = estimate_false_rejects(heads, scenarios, spec)
    assert estimate.replays == () and "no step records" in estimate.note
    assert "no step records" in audit(heads, spec.config, estimate)["false_rejects"]["note"]


# --- physical ---------------------------------------------------------------------------------------
@pytest.mark.slow  # real MuJoCo trials (the shipped energy model: no calibration) (~20 s)
def test_a_physical_sweep_writes_the_contract_audit_with_replayed_rejections(tmp_path, golden_scenario):
    pytest.importorskip("mujoco")
    build_bank([golden_scenario], NOMINAL_BANK_POLICIES, 3, 0, RunSpec(), progress=False).save(tmp_path / "bank.json")
    spec = RunSpec(world="physical", bank_path=str(tmp_path / "bank.json"))
    config = AuditConfig(false_reject_samples=2)
    traps = make_traps([golden_scenario], 0)
    evaluate(traps, ["memo_guard"], 1, 0, spec, tmp_path / "eval", progress=False, audit_config=config)
    a = json.loads((tmp_path / "eval" / "audit.json").read_text())
    rows = read_results(tmp_path / "eval" / "results.jsonl")
    assert a["accepted_reuses"] == sum(s["decision"]["source"] == "memory" for r in rows for s in r["steps"])
    assert set(a["contracts"]) == {"topology", "outcome", "resource"}
    f = a["false_rejects"]
    assert f["rejections"] == len(rejections(rows)) > 0
    assert f["sampled"] == min(2, f["rejections"]) and f["diverged"] == 0  # physical trials replay exactly
    again = audit(rows, spec.config, estimate_false_rejects(rows, traps, spec, config), config)
    assert json.loads(json.dumps(again)) == {k: v for k, v in a.items() if k != "basis"}  # same seed, same audit
    assert a["basis"]["config"]["false_reject_samples"] == 2
    before = (tmp_path / "eval" / "audit.json").stat().st_mtime_ns
    evaluate(traps, ["memo_guard"], 1, 0, spec, tmp_path / "eval", progress=False, audit_config=config)
    assert (tmp_path / "eval" / "audit.json").stat().st_mtime_ns == before  # nothing new: nothing replayed
