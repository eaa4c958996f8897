import random
from dataclasses import replace

import numpy as np
import pytest

from memoguard.actions import ALL_ACTIONS, Action, allowed_actions
from memoguard.config import SimConfig
from memoguard.memory import MemoryBank, battery_range
from memoguard.retrieval import CONFIDENCE_RANK, OBSTACLE_RANK, VISIBILITY_RANK, Retriever
from memoguard.state import RobotState
from memoguard.sim.traps import reduce_battery

from builders import memory


def test_golden_retrieval_score(golden_scenario):
    trap = reduce_battery(golden_scenario)
    assert trap.battery == 55
    r = Retriever(MemoryBank([memory()]), SimConfig())
    state = RobotState("Corridor_A", 52.3, 0.83)
    (hit,) = r.retrieve(state, trap.graph(SimConfig()), trap.mission, allowed_actions(False))
    assert hit.one_step == pytest.approx(0.4444444, abs=1e-6)
    assert hit.agent_status == pytest.approx(0.6731, abs=1e-4)
    assert hit.score == pytest.approx(0.49017, abs=1e-5)


def test_battery_range_bins():
    assert battery_range(52.3) == (50, 55) and battery_range(70) == (70, 75) and battery_range(0) == (0, 5)


def _scalar_score(m, state, graph, config):
    """A direct transcription of spec §15.3, to check the vectorised retriever against."""
    def rank(table, a, b):
        return 1 - abs(table[a] - table[b]) / 2
    edge = graph.edge(state.node, m.to_node) if m.to_node not in (None, state.node) else None
    vis = rank(VISIBILITY_RANK, m.key.visibility, graph.nodes[state.node].visibility)
    obs = rank(OBSTACLE_RANK, m.key.obstacle, edge.obstacle if edge else "none")
    a, b = m.key.edge_cost, (edge.battery_cost if edge else None)
    cost = 1.0 if a is None and b is None else 0.0 if a is None or b is None else \
        min(1, max(0, 1 - abs(a - b) / max(a, b, 1)))
    lo, hi = battery_range(state.battery)
    bat = min(1, max(0, 1 - abs((m.key.battery_low + m.key.battery_high) / 2 - (lo + hi) / 2)
                     / max(m.key.battery_high, hi, 1)))
    loc = rank(CONFIDENCE_RANK, m.key.confidence_level, config.confidence_level(state.confidence))
    return (8.0 * ((vis + obs + cost) / 3) + 2.0 * ((bat + loc) / 2)) / 10.0


def _random_bank(rng, scenario, n):
    g = scenario.graph(SimConfig())
    nodes = list(g.nodes)
    out = []
    for i in range(n):
        node = rng.choice(nodes)
        action = rng.choice(ALL_ACTIONS)
        to = rng.choice([None, node, *g.neighbors(node)])
        lo = 5 * rng.randrange(0, 20)
        out.append(memory(node=node, action=action, to_node=to, visibility=rng.choice(list(VISIBILITY_RANK)),
                          obstacle=rng.choice(list(OBSTACLE_RANK)), edge_cost=rng.choice([None, 1.0, 2.0, 5.0]),
                          level=rng.choice(list(CONFIDENCE_RANK)), battery=(lo, lo + 5),
                          successes=rng.randrange(1, 4), failures=rng.randrange(0, 3), scenario=f"s{i % 7}"))
    return out


@pytest.mark.parametrize("seed", range(5))
def test_vectorised_retrieval_matches_scalar_definition(golden_scenario, seed):
    rng = random.Random(seed)
    memories = _random_bank(rng, golden_scenario, 400)
    r = Retriever(MemoryBank(memories), SimConfig())
    g, mission, config = golden_scenario.graph(SimConfig()), golden_scenario.mission, SimConfig()
    for _ in range(20):
        state = RobotState(rng.choice(list(g.nodes)), rng.uniform(0, 100), rng.uniform(0, 1),
                           target_inspected=rng.random() < 0.5)
        allowed = allowed_actions(state.target_inspected)
        eligible = [(i, m) for i, m in enumerate(memories) if m.key.node == state.node and m.action in allowed]
        got = r.retrieve(state, g, mission, allowed, k=5)
        expected = [m for _, m in sorted(eligible, key=lambda im: (
            -_scalar_score(im[1], state, g, config), -im[1].outcome.success_rate, -im[1].outcome.successes, im[0]))][:5]
        assert [h.memory for h in got] == expected
        for h in got:
            assert h.score == pytest.approx(_scalar_score(h.memory, state, g, config), abs=1e-12)
        top1 = r.retrieve(state, g, mission, allowed, k=1)
        assert [h.memory for h in top1] == expected[:1]


def test_ties_keep_bank_order_and_min_score_filters(golden_scenario):
    a, b = memory(scenario="first"), memory(scenario="second")
    r = Retriever(MemoryBank([a, b]), SimConfig())
    state = RobotState("Corridor_A", 62.0, 0.9)
    g, mission = golden_scenario.graph(SimConfig()), golden_scenario.mission
    assert r.retrieve(state, g, mission, allowed_actions(False))[0].memory is a
    assert r.retrieve(state, g, mission, allowed_actions(False), min_score=0.99) == []


def test_eligibility_needs_same_target_node_and_allowed_action(golden_scenario):
    bank = MemoryBank([memory(target="Corridor_G"), memory(node="Corridor_B"),
                       memory(action=Action.ABORT_MISSION)])
    r = Retriever(bank, SimConfig())
    state = RobotState("Corridor_A", 62.0, 0.9)
    assert r.retrieve(state, golden_scenario.graph(SimConfig()), golden_scenario.mission, allowed_actions(False)) == []


def test_paper_subsample_is_seeded_and_bounded(golden_scenario):
    memories = _random_bank(random.Random(3), golden_scenario, 50)
    a = Retriever(MemoryBank(memories), SimConfig(), sample=20)
    b = Retriever(MemoryBank(memories), SimConfig(), sample=20)
    assert len(a) == 20 and a.memories == b.memories
    assert len(Retriever(MemoryBank(memories), SimConfig())) == 50
