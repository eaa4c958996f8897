import random
from collections import Counter

import pytest

from memoguard.config import SimConfig
from memoguard.errors import MemoGuardError
from memoguard.sim.eval.pipeline import make_traps
from memoguard.sim.scenarios.families import FAMILIES, FAMILIES_DIR, load_family
from memoguard.sim.scenarios.generate import (FILES_PER_SCENARIO, MAX_PER_FAMILY, BandFilter, Request,
                                              check_generable, check_request, generate_family, output_bytes)
from memoguard.sim.scenarios.scenario import TRAP_TYPES, load_scenario, load_scenarios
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
        trap_variants(reduce_battery(golden_scenario), 0)


def test_filter_band_is_inclusive_drops_duplicates_and_says_why_it_removed_each():
    scenarios = generate_family(FAMILIES["Linear_Corridor"], 4, random.Random(3))
    dup = scenarios[0].with_changes(id="copy")
    band = BandFilter(0.05, 0.95)
    kept = [s for s, r in zip(scenarios + [dup], (0.05, 0.95, 0.0, 1.0, 0.05)) if band.keep(s, r)]
    assert [s.id for s in kept] == [scenarios[0].id, scenarios[1].id]
    report = band.report()
    assert (report.kept, report.too_easy, report.too_hard, report.duplicates) == (2, 1, 1, 1)
    assert report.line() == ("filtered out 3: 1 too easy (success > 0.95), 1 too hard (success < 0.05), "
                             "1 duplicates")


def test_a_trap_is_drawn_from_its_scenarios_id_and_the_seed_alone():
    clean = generate_family(FAMILIES["Linear_Corridor"], 30, random.Random(4))
    together = {t.id: t for t in make_traps(clean, 7)}
    alone = {t.id: t for s in reversed(clean) for t in make_traps([s], 7)}
    assert together == alone
    assert make_traps(clean, 7) != make_traps(clean, 8)


SHIPPED_TRAPS = {
    "clean_linear_corridor_0": {("Corridor_B", "Corridor_C"): 28, ("Corridor_B", "Alt_Viewpoint"): 31},
    "clean_alternate_path_0": {("Corridor_B", "Corridor_D"): 60, ("Corridor_C", "Corridor_D"): 60},
    "clean_long_return_cost_0": {("Corridor_E", "Corridor_F"): 27, ("Corridor_E", "Alt_Viewpoint"): 33},
}
"""Blocked corridors of the reference's shipped block-edge traps, per family (spec §7.2)."""


def _binomial_close(count: int, n: int, p: float, sigmas: float = 4.0) -> bool:
    return abs(count - n * p) <= sigmas * (n * p * (1 - p)) ** 0.5 + 1e-9


def test_trap_draws_keep_the_reference_distribution():
    """Per family × trap type one variant of every filtered scenario, as the reference made them, and each
    blocked corridor as often as in the shipped traps (binomial, 4 sigma), here and on 2,000 scenarios."""
    for fam, shipped in SHIPPED_TRAPS.items():
        sources = load_scenarios([reference_path("filtered_scenarios", fam)])
        traps = make_traps(sources, 0)
        assert Counter(t.trap_type for t in traps) == {t: len(sources) for t in TRAP_TYPES}
        blocked = Counter(e.key for t in traps if t.trap_type == "block_edges" for e in t.edges
                          if e.obstacle == "blocked")
        assert set(blocked) == {frozenset(pair) for pair in shipped}
        n = len(sources)
        for pair, count in shipped.items():
            assert _binomial_close(blocked[frozenset(pair)], n, count / n), (fam, pair, blocked)
    for family in FAMILIES.values():
        clean = generate_family(family, 2000, random.Random(1))
        blocked = Counter(e.key for t in make_traps(clean, 3) if t.trap_type == "block_edges" for e in t.edges
                          if e.obstacle == "blocked")
        share = family.block_edge_count / len(family.block_edge_candidates)
        assert all(_binomial_close(blocked[frozenset(p)], 2000, share) for p in family.block_edge_candidates)


def _family(tmp_path, **changes):
    text = (FAMILIES_DIR / "linear_corridor.toml").read_text(encoding="utf-8")
    for old, new in changes.items():
        text = text.replace(old, new)
    path = tmp_path / "family.toml"
    path.write_text(text, encoding="utf-8")
    return load_family(path)


@pytest.mark.parametrize("changes,cause", [
    ({'target_node_candidates = ["Corridor_C"]': 'target_node_candidates = ["Base"]'}, "the only target is Base"),
    ({'{ id = "Safe_WP", class = "Safe_Waypoint" },': "", '{ nodes = ["Corridor_A", "Safe_WP"] },': "",
      ', Safe_WP = "high"': ""}, "no 'Safe_WP', the charger"),
    ({'alt_viewpoint_candidates = ["Alt_Viewpoint"]': 'alt_viewpoint_candidates = ["Corridor_C"]'},
     "no alternate viewpoint"),
    ({'{ nodes = ["Corridor_B", "Alt_Viewpoint"] },': '{ nodes = ["Corridor_C", "Alt_Viewpoint"] },',
      '["Corridor_B", "Alt_Viewpoint"]]': '["Corridor_C", "Alt_Viewpoint"]]'}, "without passing the target"),
])
def test_a_family_that_can_generate_nothing_is_refused_naming_why(tmp_path, changes, cause):
    family = _family(tmp_path, **changes)
    with pytest.raises(MemoGuardError, match=cause):
        check_generable(family, "family.toml")


def test_the_shipped_families_can_generate():
    for family in FAMILIES.values():
        check_generable(family, family.scenario_type)


def test_a_request_is_bounded_by_its_ceilings_and_the_free_disk(tmp_path, monkeypatch):
    import shutil
    from types import SimpleNamespace
    families = tuple(FAMILIES.values())
    check_request(Request(families, 100, 20), tmp_path)
    with pytest.raises(MemoGuardError, match="--per-family: 100,000,000,000 is more than"):
        check_request(Request(families, 100_000_000_000, 20), tmp_path)
    with pytest.raises(MemoGuardError, match="filter rollouts, more than"):
        check_request(Request(families, MAX_PER_FAMILY, 1000), tmp_path)
    need = output_bytes(Request(families, 100, 20), 4096)
    assert 100 * 3 * FILES_PER_SCENARIO * 4096 <= need < 100 * 3 * FILES_PER_SCENARIO * 4 * 4096
    monkeypatch.setattr(shutil, "disk_usage", lambda path: SimpleNamespace(free=need - 1))
    with pytest.raises(MemoGuardError, match="MB free there"):
        check_request(Request(families, 100, 20), tmp_path / "not" / "yet")


def test_traps_of_a_user_family_find_it_in_the_family_set_they_are_given(tmp_path):
    from memoguard.sim.scenarios.families import FAMILIES_DIR, family_set
    text = (FAMILIES_DIR / "linear_corridor.toml").read_text(encoding="utf-8")
    own = tmp_path / "corridor.toml"
    own.write_text(text.replace('class = "Linear_Corridor"', 'class = "Own_Corridor"')
                   .replace('scenario_type = "clean_linear_corridor_0"', 'scenario_type = "clean_own_corridor_0"'))
    families = family_set([own])
    (source,) = generate_family(families.generated[0], 1, random.Random(0))
    variants = trap_variants(source, 0, families.known)
    assert [v.trap_type for v in variants] == ["remove_alt_viewpoint", "block_edges", "reduce_battery"]
    with pytest.raises(MemoGuardError, match="map_class: unknown family 'Own_Corridor'"):
        trap_variants(source, 0)  # the shipped registry never learned it
