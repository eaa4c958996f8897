import random
from collections import Counter

import pytest

from memoguard.config import SimConfig
from memoguard.errors import MemoGuardError
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.scenarios.generate import filter_by_success, generate_family
from memoguard.sim.scenarios.scenario import load_scenario
from memoguard.sim.scenarios.traps import block_edges, reduce_battery, remove_alt_viewpoint, trap_variants

from conftest import reference_path


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_generated_scenarios_follow_the_family_distributions(family):
    spec = FAMILIES[family]
    scenarios = generate_family(spec, 400, random.Random(0))
    assert len({s.id for s in scenarios}) == 400
    for s in scenarios:
        assert [e.key for e in s.edges] == [frozenset(p) for p in spec.edges]
        assert s.battery in spec.battery_choices and s.confidence in spec.confidence_choices
        assert s.target_node in spec.target_candidates and s.alt_viewpoints == ("Alt_Viewpoint",)
        assert all(s.graph(SimConfig()).nodes[n].visibility == "high" for n in ("Base", "Hallway", "Safe_WP"))
        assert all(e.obstacle != "blocked" for e in s.edges)
        assert [n.id for n in s.nodes if n.has_target] == [s.target_node]
    obstacles = Counter(e.obstacle for s in scenarios for e in s.edges)
    share = obstacles["partial_blockage"] / sum(obstacles.values())
    assert share == pytest.approx(spec.obstacle.weights[1], abs=0.03)
    assert generate_family(spec, 5, random.Random(1)) == generate_family(spec, 5, random.Random(1))


def test_traps_match_the_reference_files():
    for trap_type, make in (("remove_alt_viewpoint", remove_alt_viewpoint), ("reduce_battery", reduce_battery)):
        for fam in ("clean_linear_corridor_0", "clean_alternate_path_0", "clean_long_return_cost_0"):
            for ref in sorted(reference_path("trap_scenarios", fam, trap_type).glob("scenario_*.json")):
                source = load_scenario(reference_path("filtered_scenarios", fam, ref.name))
                assert make(source).to_json() == load_scenario(ref).to_json()


def test_block_edges_picks_from_the_family_candidates():
    for fam in ("clean_linear_corridor_0", "clean_alternate_path_0", "clean_long_return_cost_0"):
        for ref in sorted(reference_path("trap_scenarios", fam, "block_edges").glob("scenario_*.json")):
            source = load_scenario(reference_path("filtered_scenarios", fam, ref.name))
            ours = block_edges(source, random.Random(0))
            blocked = {e.key for e in ours.edges if e.obstacle == "blocked"}
            spec = FAMILIES[source.map_class]
            assert len(blocked) == spec.block_edge_count
            assert blocked <= {frozenset(p) for p in spec.block_edge_candidates}
            assert {e.key for e in load_scenario(ref).edges if e.obstacle == "blocked"} <= {
                frozenset(p) for p in spec.block_edge_candidates}


def test_reduce_battery_is_absolute_with_floor(golden_scenario):
    assert reduce_battery(golden_scenario).battery == 55.0
    assert reduce_battery(golden_scenario.with_changes(battery=60.0)).battery == 50.0


def test_trap_of_a_trap_is_refused(golden_scenario):
    with pytest.raises(MemoGuardError, match="already a trap"):
        trap_variants(reduce_battery(golden_scenario), random.Random(0))


def test_filter_band_is_inclusive_and_drops_duplicates():
    scenarios = generate_family(FAMILIES["Linear_Corridor"], 4, random.Random(3))
    dup = scenarios[0].with_changes(id="copy")
    rates = {s.id: r for s, r in zip(scenarios + [dup], (0.05, 0.95, 0.0, 1.0, 0.05))}
    kept = filter_by_success(scenarios + [dup], lambda s: rates[s.id], 0.05, 0.95).kept
    assert [s.id for s in kept] == [scenarios[0].id, scenarios[1].id]


def test_traps_of_a_user_family_find_it_in_the_family_set_they_are_given(tmp_path):
    from memoguard.sim.scenarios.families import FAMILIES_DIR, family_set
    text = (FAMILIES_DIR / "linear_corridor.toml").read_text(encoding="utf-8")
    own = tmp_path / "corridor.toml"
    own.write_text(text.replace('class = "Linear_Corridor"', 'class = "Own_Corridor"')
                   .replace('scenario_type = "clean_linear_corridor_0"', 'scenario_type = "clean_own_corridor_0"'))
    families = family_set([own])
    (source,) = generate_family(families.generated[0], 1, random.Random(0))
    variants = trap_variants(source, random.Random(0), families.known)
    assert [v.trap_type for v in variants] == ["remove_alt_viewpoint", "block_edges", "reduce_battery"]
    with pytest.raises(MemoGuardError, match="map_class: unknown family 'Own_Corridor'"):
        trap_variants(source, random.Random(0))  # the shipped registry never learned it
