import random
from dataclasses import replace

import numpy as np
import pytest

from memoguard.actions import ALL_ACTIONS, Action, allowed_actions
from memoguard.config import SimConfig
from memoguard.memory import MemoryBank, battery_range
from memoguard.retrieval import CONFIDENCE_RANK, OBSTACLE_RANK, VISIBILITY_RANK, Retriever
from memoguard.state import RobotState
from memoguard.sim.scenarios.traps import reduce_battery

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


def _naive_ranking(memories, state, graph, mission, allowed, config, k, min_score):
    """The per-memory loop the columnar retriever replaces: every eligible memory scored by the spec."""
    scored = [(-_scalar_score(m, state, graph, config), -m.outcome.success_rate, -m.outcome.successes, i, m)
              for i, m in enumerate(memories)
              if m.key.node == state.node and m.intent.target == mission.target and m.action in allowed]
    return [m for s, *_, m in sorted(scored, key=lambda t: t[:4])
            if min_score is None or -s >= min_score][:k]


def _perturbed(graph, rng):
    """The same topology with other edge costs and obstacles: a graph the retriever has never seen."""
    from memoguard.graph import TopoGraph
    edges = [replace(e, battery_cost=rng.choice([e.battery_cost, 0.0, 0.5, rng.uniform(0, 12)]),
                     obstacle=rng.choice(list(OBSTACLE_RANK))) for e in graph.edges]
    return TopoGraph(graph.nodes.values(), edges, graph.config)


@pytest.mark.parametrize("seed", range(4))
def test_cell_ranking_equals_the_naive_loop_on_random_banks_and_new_graphs(golden_scenario, seed):
    """Cells, precomputed similarity tables and the first-query path give the naive loop's memories and floats."""
    rng = random.Random(100 + seed)
    config = SimConfig()
    memories = _random_bank(rng, golden_scenario, 600)
    memories += [replace(m, intent=replace(m.intent, target="Corridor_B")) for m in memories[:100]]
    memories += [replace(m, outcome=replace(m.outcome, successes=m.outcome.successes + rng.randrange(2)))
                 for m in rng.sample(memories, 200)]  # equal keys: ties broken by rate, count, bank order
    r = Retriever(MemoryBank(memories), config)
    base = golden_scenario.graph(config)
    for _ in range(12):
        graph = _perturbed(base, rng)
        for _ in range(8):
            state = RobotState(rng.choice([*graph.nodes, "Unknown_Node"]), rng.uniform(0, 105), rng.uniform(0, 1),
                               target_inspected=rng.random() < 0.3)
            allowed = allowed_actions(state.target_inspected)
            for k, min_score in ((1, None), (1, 0.8), (3, None), (10, 0.7)):
                got = r.retrieve(state, graph, golden_scenario.mission, allowed, k=k, min_score=min_score)
                assert [h.memory for h in got] == _naive_ranking(memories, state, graph, golden_scenario.mission,
                                                                  allowed, config, k, min_score)
                for h in got:
                    assert h.score == pytest.approx(_scalar_score(h.memory, state, graph, config), abs=1e-12)


def test_retrieval_is_the_same_from_a_columnar_file(golden_scenario, tmp_path):
    """A bank read from its columnar file indexes its stored columns: same answers as from the memories."""
    rng = random.Random(5)
    bank = MemoryBank(_random_bank(rng, golden_scenario, 300))
    bank.save(tmp_path / "bank.npz")
    loaded = MemoryBank.load(tmp_path / "bank.npz")
    g, mission, config = golden_scenario.graph(SimConfig()), golden_scenario.mission, SimConfig()
    a, b = Retriever(bank, config), Retriever(loaded, config, sample=200)
    c = Retriever(bank, config, sample=200)
    for _ in range(40):
        state = RobotState(rng.choice(list(g.nodes)), rng.uniform(0, 100), rng.uniform(0, 1))
        allowed = allowed_actions(False)
        assert b.retrieve(state, g, mission, allowed, k=4) == c.retrieve(state, g, mission, allowed, k=4)
        assert Retriever(loaded, config).retrieve(state, g, mission, allowed) == a.retrieve(state, g, mission, allowed)
