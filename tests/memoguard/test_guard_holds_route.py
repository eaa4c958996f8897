"""MemoGuard holds its fallback's route: a memory may not send the robot back across a corridor the
fallback just drove the other way (the guard/fallback ping-pong found on a real site)."""

from dataclasses import replace

import pytest

from memoguard.actions import Action
from memoguard.config import DEFAULT, PAPER, SimConfig
from memoguard.contracts import TOPOLOGY, UNDOES_FALLBACK_ROUTE, ContractChecker
from memoguard.fallback.planner import PlannerReasoner
from memoguard.memory import MemoryBank
from memoguard.pathrisk import path_risk_profile
from memoguard.policies import Runtime, make_policy
from memoguard.retrieval import Retriever
from memoguard.state import RobotState
from memoguard.vocabulary import DecisionSource

from builders import memory

CONFIG = replace(SimConfig(), guard_min_score=0.0, plus_min_score=0.0)  # chosen by contract, not by score
GUARDS = ["memo_guard", "memo_guard_plus"]


def _guard(memories, profile, name="memo_guard"):
    return make_policy(name, Runtime(CONFIG, profile, PlannerReasoner(CONFIG), Retriever(MemoryBank(memories), CONFIG)))


def _back_memory(scenario, at: str, back_to: str):
    """A reliable memory at `at` whose hop leads back to `back_to`, with `at`'s own path-risk profile."""
    m = memory(node=at, to_node=back_to, obstacle="none", edge_cost=1.0, battery=(90, 95), successes=9, failures=0)
    return replace(m, contract=path_risk_profile(scenario.graph(CONFIG), at, scenario.mission))


def _fallback_then_memory(scenario, profile, name="memo_guard"):
    """The fallback moves the robot on from Corridor_A; there a memory says go back."""
    g, mission = scenario.graph(CONFIG), scenario.mission
    start = RobotState("Corridor_A", 95.0, 0.9, step=3)
    first = _guard([memory(node="Hallway")], profile, name).decide(start, g, mission)  # nothing at Corridor_A
    arrived = first.command.to_node
    policy = _guard([_back_memory(scenario, arrived, "Corridor_A")], profile, name)
    assert policy.decide(start, g, mission).source == DecisionSource.FALLBACK
    return policy, policy.decide(RobotState(arrived, 93.0, 0.9, step=4), g, mission), arrived


@pytest.mark.parametrize("name", GUARDS)
def test_default_refuses_a_memory_that_undoes_the_fallback_move(golden_scenario, name):
    _, d, _ = _fallback_then_memory(golden_scenario, DEFAULT, name)
    assert d.source == DecisionSource.FALLBACK and d.fallback_call
    topology = d.verdict.check(TOPOLOGY)
    assert not topology.passed and topology.reason == UNDOES_FALLBACK_ROUTE
    assert d.verdict.failed == (TOPOLOGY,)  # the memory is otherwise sound: only the hold refuses it


@pytest.mark.parametrize("name", GUARDS)
def test_paper_profile_reuses_it_as_the_reference_does(golden_scenario, name):
    _, d, _ = _fallback_then_memory(golden_scenario, PAPER, name)
    assert d.source == DecisionSource.MEMORY and d.command.to_node == "Corridor_A"


def test_the_hold_lasts_the_mission_phase_and_the_episode(golden_scenario):
    policy, _, arrived = _fallback_then_memory(golden_scenario, DEFAULT)
    assert policy.held(RobotState(arrived, 80.0, 0.9, step=9)) == {"Corridor_A"}  # later visits too
    assert policy.held(RobotState(arrived, 80.0, 0.9, step=9, target_inspected=True)) == frozenset()
    assert policy.held(RobotState("Corridor_A", 80.0, 0.9, step=9)) == frozenset()
    g, mission = golden_scenario.graph(CONFIG), golden_scenario.mission
    policy.decide(RobotState("Base", 95.0, 0.9, step=0), g, mission)  # a new episode forgets the old route
    assert policy.held(RobotState(arrived, 80.0, 0.9, step=9)) == frozenset()


@pytest.mark.parametrize("action", [Action.WAIT_FOR_RECOVERY, Action.INSPECT_TARGET, Action.ABORT_MISSION])
def test_actions_without_the_remembered_hop_are_not_held(golden_scenario, action):
    checker = ContractChecker(CONFIG, DEFAULT)
    assert checker.undoes_route(memory(action=action, to_node="Corridor_A"), frozenset({"Corridor_A"})) is None
    held = checker.undoes_route(memory(to_node="Corridor_A"), frozenset({"Corridor_A"}))
    assert held is not None and held.reason == UNDOES_FALLBACK_ROUTE and not held.passed
