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
