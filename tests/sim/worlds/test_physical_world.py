"""The MuJoCo world behind the World interface: induced graph, step semantics, determinism."""

from dataclasses import replace

import pytest

from memoguard.actions import Action, Command
from memoguard.config import DEFAULT, SimConfig
from memoguard.fallback import PlannerReasoner
from memoguard.fallback.base import FallbackResult
from memoguard.policies import Decision, Runtime, make_policy
from memoguard.records import trial_json
from memoguard.sim.worlds.runner import fallback_charge, run_episode

pytest.importorskip("mujoco")

# The module's world builds the full calibration table on first use (~90 s, then cached); the fast
# physical checks are in test_physical_quick.py.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def world():
    from memoguard.sim.worlds.physical_world import PhysicalWorld
    return PhysicalWorld(SimConfig(), DEFAULT)


@pytest.fixture(scope="module")
def linear():
    import random
    from memoguard.sim.scenarios.families import FAMILIES
    from memoguard.sim.scenarios.generate import generate_family
    s = generate_family(FAMILIES["Linear_Corridor"], 1, random.Random(4))[0]
    nodes = tuple(replace(n, visibility="high") for n in s.nodes)
    edges = tuple(replace(e, obstacle="none") for e in s.edges)
    return s.with_changes(nodes=nodes, edges=edges, battery=80.0, confidence=0.9)


def _do(world, action, to_node, charged=False, fallback=None):
    decision = Decision(Command(action, to_node, charged), "test", "test", fallback=fallback)
    return world.step(decision.command, fallback_charge(decision, world.config)).execution


def test_induced_graph_keeps_the_map_and_predicts_costs(world, linear):
    world.reset(linear, 0)
    g = world.graph()
    assert set(g.nodes) == {n.id for n in linear.nodes}
    assert {e.key for e in g.edges} == {e.key for e in linear.edges}
    assert all(n.position is not None for n in g.nodes.values())
    pairs = sorted((e.battery_cost, g.edge(e.a, e.b).battery_cost) for e in linear.edges)
    assert all(pred > 0 for _, pred in pairs)
    for (c1, p1), (c2, p2) in zip(pairs, pairs[1:]):
        assert c1 == c2 or p1 < p2, "predicted physical cost grows with graph cost"
        assert p1 == pytest.approx(c1, rel=0.25)


def test_a_clear_move_reaches_the_neighbour_and_costs_about_its_graph_cost(world, linear):
    world.reset(linear, 1)
    ex = _do(world, Action.FOLLOW_PLANNER, "Hallway")
    assert ex.success and ex.result_node == "Hallway"
    assert ex.realized_cost == pytest.approx(ex.predicted_cost, rel=0.15)
    assert ex.battery_after == pytest.approx(ex.battery_before - ex.realized_cost)
    assert ex.physics.sim_time_s > 0 and ex.physics.distance_m > 3 and ex.physics.pose_error_m < 0.2
    assert ex.physics.samples is not None and len(ex.physics.samples) > 10


def test_a_blocked_corridor_fails_back_at_the_source(world, linear):
    edges = tuple(replace(e, obstacle="blocked") if e.key == frozenset(("Base", "Hallway")) else e
                  for e in linear.edges)
    blocked = linear.with_changes(id=linear.id + "_blocked", edges=edges)
    world.reset(blocked, 2)
    ex = _do(world, Action.FOLLOW_PLANNER, "Hallway")
    assert not ex.success and ex.result_node == "Base" and ex.failure_reason == "blocked"
    assert ex.battery_after < ex.battery_before and ex.obstacle == "blocked"


def test_an_impassable_corridor_is_observed_blocked_until_the_next_trial(world, linear):
    edges = tuple(replace(e, obstacle="blocked") if e.key == frozenset(("Hallway", "Corridor_A")) else e
                  for e in linear.edges)
    scenario = linear.with_changes(id=linear.id + "_hidden_barrier", start_node="Hallway", edges=edges)
    world.reset(scenario, 5)
    believed = [replace(e, obstacle="partial_blockage") if e.key == frozenset(("Hallway", "Corridor_A")) else e
                for e in world.graph().edges]
    from memoguard.graph import TopoGraph
    world._prior_graph = world._graph = TopoGraph(world.graph().nodes.values(), believed, world.config)
    ex = _do(world, Action.FOLLOW_PLANNER, "Corridor_A")
    assert not ex.success and ex.failure_reason == "blocked"
    assert world.graph().edge("Hallway", "Corridor_A").obstacle == "blocked"
    world.reset(scenario, 6)
    assert world.graph().edge("Hallway", "Corridor_A").obstacle == "partial_blockage"


def test_waiting_on_the_pad_charges_up_to_capacity(world, linear):
    world.reset(linear.with_changes(start_node="Safe_WP", battery=60.0), 3)
    ex = _do(world, Action.WAIT_FOR_RECOVERY, "Safe_WP")
    assert ex.battery_after - ex.battery_before == pytest.approx(SimConfig().recovery_amount, abs=0.5)
    world.reset(linear.with_changes(start_node="Safe_WP", battery=98.0), 3)
    assert _do(world, Action.WAIT_FOR_RECOVERY, "Safe_WP").battery_after == 100.0


def test_inspection_senses_the_target_in_clear_air(world, linear):
    target = linear.target_node
    seen = 0
    for seed in range(5):
        world.reset(linear.with_changes(start_node=target), seed)
        ex = _do(world, Action.INSPECT_TARGET, target)
        seen += ex.target_inspected
        assert ex.realized_cost == pytest.approx(ex.predicted_cost, rel=0.15)
    assert seen >= 4


def test_a_fallback_call_idles_through_its_latency(world, linear):
    world.reset(linear, 4)
    call = FallbackResult(Command(Action.WAIT_FOR_RECOVERY, "Base"), "planner", "wait", 0.922, 9.288)
    ex = _do(world, Action.WAIT_FOR_RECOVERY, "Base", charged=True, fallback=call)
    assert ex.physics.fallback_time_s == pytest.approx(0.922, abs=0.01)
    assert ex.physics.fallback_energy_j == pytest.approx(9.288 + 2.0 * 0.922, rel=0.05)
    assert ex.reasoning_cost > 0
    # on the charging pad the call costs the same energy, but the pad puts some back into the battery
    world.reset(linear.with_changes(start_node="Safe_WP"), 4)
    on_pad = _do(world, Action.WAIT_FOR_RECOVERY, "Safe_WP", charged=True, fallback=call)
    assert on_pad.physics.fallback_energy_j == pytest.approx(ex.physics.fallback_energy_j)
    assert on_pad.reasoning_cost < ex.reasoning_cost  # (the pad out-charges the call: negative)


def test_same_seed_same_step_records(world, linear):
    config = SimConfig()
    runtime = Runtime(config, DEFAULT, PlannerReasoner(config))
    runs = [trial_json(run_episode(world, make_policy("always_reasoning", runtime), linear, 7)) for _ in range(2)]
    assert runs[0] == runs[1]
    # a clear, well-lit map with 80 units: the mission is flown, inspected and ended at a recovery node
    assert runs[0]["termination"] == "mission_completed"
    assert runs[0]["metrics"]["mission_success"] and runs[0]["metrics"]["target_inspected"]
    assert runs[0]["steps"][-1]["result_node"] in ("Base", "Safe_WP")
    assert all("physics" in s and "pose_error_m" in s["physics"] for s in runs[0]["steps"])
