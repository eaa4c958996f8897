from memoguard.actions import Action
from memoguard.config import SimConfig
from memoguard.sim.eval.bank import extract_memories
from memoguard.sim.eval.evaluate import rollouts
from memoguard.sim.eval.runspec import RunSpec


def test_memories_come_from_successful_missions_only(golden_scenario):
    runs = rollouts([golden_scenario], "always_reasoning", 20, 0, RunSpec(profile="paper"), progress=False)
    bank = extract_memories(runs, SimConfig())
    assert len(bank) > 0
    successes = sum(r.metrics.mission_success for _, r in runs)
    assert 0 < successes <= 20
    for m in bank:
        assert m.outcome.successes > 0 and m.outcome.trials <= sum(len(r.steps) for _, r in runs)
        assert m.intent.scenario_id == golden_scenario.id and m.intent.target == "Corridor_C"
        assert m.key.battery_high - m.key.battery_low == 5
        if m.action in (Action.WAIT_FOR_RECOVERY, Action.INSPECT_TARGET):
            assert m.key.edge_cost is None and m.key.obstacle == "none"


def test_bank_keys_are_unique_and_sorted(golden_scenario):
    runs = rollouts([golden_scenario], "oracle", 10, 0, RunSpec(profile="paper"), progress=False)
    bank = extract_memories(runs, SimConfig())
    keys = [(m.intent.scenario_id, m.key.node, m.key.visibility, m.key.obstacle, m.key.confidence_level,
             m.key.battery_low, m.action) for m in bank]
    assert len(keys) == len(set(keys))
    order = [(m.intent.scenario_id, m.action.value, m.key.node, f"[{m.key.battery_low}, {m.key.battery_high}]")
             for m in bank]
    assert order == sorted(order)


def test_outcome_counts_are_mission_level(golden_scenario):
    runs = rollouts([golden_scenario], "always_reasoning", 30, 1, RunSpec(profile="paper"), progress=False)
    bank = extract_memories(runs, SimConfig())
    start = [m for m in bank if m.key.node == "Base" and m.action is Action.RETURN_TO_SAFE_WAYPOINT
             and m.key.battery_low == 70 and m.key.confidence_level == "medium"]
    assert len(start) == 1  # the very first step of every trial shares one key
    outcomes = [r.metrics.mission_success for _, r in runs]
    counted = outcomes[outcomes.index(True):]  # failures before the first success are never recorded
    assert start[0].outcome.trials == len(counted)
    assert start[0].outcome.successes == sum(counted)


def test_a_bank_that_would_hold_no_memory_is_refused_naming_the_success_per_scenario(golden_scenario):
    import pytest
    from memoguard.errors import MemoGuardError
    from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank
    starved = [golden_scenario.with_changes(id=f"starved_{i}", battery=20.0) for i in range(12)]
    with pytest.raises(MemoGuardError, match=r"no nominal mission succeeded \(success per scenario: starved_0 0/6, "
                                             r"starved_1 0/6, .* … and 4 more\)"):
        build_bank(starved, NOMINAL_BANK_POLICIES, 3, 0, RunSpec(), progress=False)
    with pytest.raises(MemoGuardError, match="no mission of oracle succeeded"):
        build_bank(starved[:1], ["oracle"], 3, 0, RunSpec(), progress=False)


def test_a_bank_is_checked_against_the_scenarios_before_any_trial(golden_scenario, tmp_path):
    import random

    import pytest
    from memoguard.errors import MemoGuardError
    from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank
    from memoguard.sim.eval.run_options import check_bank_covers
    from memoguard.sim.scenarios.families import FAMILIES
    from memoguard.sim.scenarios.generate import generate_family
    path = tmp_path / "bank.json"
    build_bank([golden_scenario], NOMINAL_BANK_POLICIES, 3, 0, RunSpec(), progress=False).save(path)
    spec = RunSpec(bank_path=str(path))
    other = generate_family(FAMILIES["Alternate_Path"], 3, random.Random(0))
    with pytest.raises(MemoGuardError, match="no memory of the scenarios' map classes \\(the bank remembers map "
                                             "classes Linear_Corridor; the scenarios are of Alternate_Path\\)"):
        check_bank_covers(spec, ["top1_reuse"], other)
    warnings: list[str] = []
    check_bank_covers(spec, ["memo_guard"], [golden_scenario] + other, warnings.append)
    assert warnings == ["memoguard: warning: --memory " + str(path) + " covers 1 of 4 scenarios (25%): no memory of "
                        "Alternate_Path (the bank remembers map classes Linear_Corridor; the scenarios are of "
                        "Alternate_Path, Linear_Corridor)"]
    check_bank_covers(spec, ["memo_guard"], [golden_scenario], warnings.append)
    check_bank_covers(spec, ["always_reasoning"], other, warnings.append)  # no memory policy: the bank is not read
    assert len(warnings) == 1
