import json

import pytest

from memoguard.sim.eval.evaluate import evaluate, make_tasks, read_results, summarise
from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps
from memoguard.sim.worlds.runner import trial_seed
from memoguard.sim.eval.runspec import RunSpec
from memoguard.viz.tables import render_summary

POLICIES = ("top1_reuse", "always_reasoning", "memo_guard")


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    import random
    from memoguard.sim.scenarios.families import FAMILIES
    from memoguard.sim.scenarios.generate import generate_family
    rng = random.Random(2)
    clean = [s for fam in FAMILIES.values() for s in generate_family(fam, 2, rng)]
    bank_path = tmp_path_factory.mktemp("bank") / "bank.json"
    build_bank(clean, NOMINAL_BANK_POLICIES, 3, 0, RunSpec(), progress=False).save(bank_path)
    return make_traps(clean, 1), RunSpec(bank_path=str(bank_path))


def test_summary_schema_and_pooling(small_set, tmp_path):
    traps, spec = small_set
    out = evaluate(traps, POLICIES, 2, 0, spec, tmp_path, render_table=render_summary, progress=False)
    s = out.summary
    assert set(s) == {"overall", "by_trap", "by_family", "failures", "steps_failed", "run"}  # "run": sim.eval.manifest
    assert set(s["by_trap"]) == {"remove_alt_viewpoint", "block_edges", "reduce_battery"}
    assert set(s["by_family"]) == {"Linear_Corridor", "Alternate_Path", "Long_Return_Cost"}
    for m in s["overall"].values():
        assert {"mission_success", "target_inspected", "battery_depletion", "safety_violation", "fallback_calls",
                "execution_cost", "trials"} <= set(m)
        assert m["trials"] == len(traps) * 2
    rows = read_results(tmp_path / "results.jsonl")
    for p, m in s["overall"].items():  # percentages of the trials the file holds
        trials = [r["metrics"] for r in rows if r["policy"] == p]
        assert len(trials) == m["trials"]
        for key in ("mission_success", "target_inspected", "battery_depletion", "safety_violation"):
            assert m[key] == pytest.approx(100 * sum(t[key] for t in trials) / len(trials)), (p, key)
    # pooled overall = trial-weighted mean of the trap groups
    for p in POLICIES:
        groups = [s["by_trap"][t][p] for t in s["by_trap"]]
        assert s["overall"][p]["execution_cost"] == pytest.approx(
            sum(g["execution_cost"] * g["trials"] for g in groups) / sum(g["trials"] for g in groups))
    # failed steps by reason: the per-policy sums of the lines' counts, which are their steps' reasons
    for p in s["overall"]:
        mine = [r for r in rows if r["policy"] == p]
        steps = [st for r in mine for st in r["steps"] if not st["success"]]
        assert s["steps_failed"][p] == sum(r["steps_failed"] for r in mine) == len(steps)
        reasons = [st["failure_reason"] for st in steps if "failure_reason" in st]
        assert s["failures"][p] == {r: reasons.count(r) for r in s["failures"][p]} and sum(s["failures"][p].values()) == len(reasons)
    assert list(s["failures"]) == list(s["steps_failed"]) == list(s["overall"])
    assert json.loads((tmp_path / "summary.json").read_text()) == s
    assert "| memo_guard |" in (tmp_path / "table.md").read_text()


def _row(policy: str, trial: int, failures: dict | None, steps_failed: int | None = None, **extra) -> dict:
    row = {"key": f"s|{policy}|{trial}|graph|default", "scenario_id": "s", "family": "Linear_Corridor",
           "trap": "block_edges", "policy": policy, "error": None, **extra,
           "metrics": {"mission_success": True, "target_inspected": True, "battery_depletion": False,
                       "safety_violation": False, "fallback_calls": 1, "execution_cost": 2.0}}
    if failures is not None:
        row["failures"] = failures
        row["steps_failed"] = sum(failures.values()) if steps_failed is None else steps_failed
    return row


def test_summarise_sums_failed_steps_per_policy_and_keeps_the_other_tables():
    rows = [_row("a", 0, {"blocked": 1, "timeout": 2}), _row("a", 1, {"movement_failed": 1, "blocked": 1}, 3),
            _row("b", 0, {}), _row("a", 2, None, error="RuntimeError: x")]
    s = summarise(rows, ["b", "a"])
    assert s["failures"] == {"b": {}, "a": {"movement_failed": 1, "blocked": 2, "timeout": 2}}
    assert list(s["failures"]["a"]) == ["movement_failed", "blocked", "timeout"]  # FailureReason order
    assert s["steps_failed"] == {"b": 0, "a": 6}  # one of a's failed steps carries no reason
    plain = [{k: v for k, v in r.items() if k not in ("failures", "steps_failed")} for r in rows]
    without = summarise(plain, ["b", "a"])  # older lines: no counts, the same tables
    assert without["failures"] == {"b": {}, "a": {}} and without["steps_failed"] == {"b": 0, "a": 0}
    assert {k: without[k] for k in ("overall", "by_trap", "by_family")} == {
        k: s[k] for k in ("overall", "by_trap", "by_family")}


def test_resume_runs_each_trial_exactly_once(small_set, tmp_path):
    traps, spec = small_set
    full = evaluate(traps, POLICIES, 2, 0, spec, tmp_path / "full", progress=False)
    part = tmp_path / "part"
    evaluate(traps[:4], POLICIES, 2, 0, spec, part, progress=False)
    lines = (part / "results.jsonl").read_text().splitlines(keepends=True)
    (part / "results.jsonl").write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])  # torn write
    resumed = evaluate(traps, POLICIES, 2, 0, spec, part, progress=False)
    keys = [r["key"] for r in read_results(part / "results.jsonl")]
    assert len(keys) == len(set(keys)) == len(traps) * len(POLICIES) * 2
    assert resumed.skipped == len(lines) - 1
    assert resumed.summary == full.summary
    again = evaluate(traps, POLICIES, 2, 0, spec, part, progress=False)
    assert again.ran == 0


def test_workers_do_not_change_results(small_set, tmp_path):
    traps, spec = small_set
    one = evaluate(traps, POLICIES, 2, 0, spec, tmp_path / "one", workers=1, progress=False)
    two = evaluate(traps, POLICIES, 2, 0, spec, tmp_path / "two", workers=2, progress=False)
    assert one.summary == two.summary
    rows = lambda d: sorted(read_results(d / "results.jsonl"), key=lambda r: r["key"])  # noqa: E731
    assert rows(tmp_path / "one") == rows(tmp_path / "two")


def test_trial_seeds_do_not_depend_on_list_position(small_set):
    traps, _ = small_set
    forward = {(traps[t.scenario_index].id, t.trial): t.seed for t in make_tasks(traps, ["x"], 3, 9)}
    backward = {(traps[::-1][t.scenario_index].id, t.trial): t.seed for t in make_tasks(traps[::-1], ["x"], 3, 9)}
    assert forward == backward
    assert trial_seed(9, traps[0].id, 0) != trial_seed(10, traps[0].id, 0)


def test_step_records_carry_decision_details(small_set, tmp_path):
    traps, spec = small_set
    evaluate(traps[:3], ["memo_guard"], 1, 0, spec, tmp_path, progress=False)
    steps = [s for r in read_results(tmp_path / "results.jsonl") for s in r["steps"]]
    assert steps and all({"action", "from_node", "to_node", "result_node", "success", "battery_before",
                          "battery_after", "predicted_cost", "realized_cost", "confidence_before",
                          "confidence_after", "decision"} <= set(s) for s in steps)
    guarded = [s for s in steps if "verdict" in s["decision"]]
    assert guarded and all(len(s["decision"]["verdict"]["checks"]) == 3 for s in guarded)


def test_a_sweep_too_big_to_hold_is_refused_before_anything_is_written(tmp_path, golden_scenario):
    from memoguard.errors import MemoGuardError
    from memoguard.sim.eval.evaluate import MAX_SWEEP_TRIALS
    spec, scenario = RunSpec(), golden_scenario
    with pytest.raises(MemoGuardError, match="--trials: 1 scenarios × 2 policies"):
        evaluate([scenario], ["always_reasoning", "follow_planner"], MAX_SWEEP_TRIALS, 0, spec, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert len(make_tasks([scenario], ["always_reasoning"], 3, 0)) == 3
