"""The graph world's transition model (`GraphWorldConfig`) and its measurement in the physical world."""

from __future__ import annotations

import json
import random
from dataclasses import replace
from types import MappingProxyType

import pytest

from memoguard.config import OBSTACLES, VISIBILITIES, SimConfig, profile_named
from memoguard.errors import MemoGuardError
from memoguard.policies import make_policy
from memoguard.records import trial_json
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.scenarios.generate import generate_family
from memoguard.sim.worlds.graph_world import GraphWorld
from memoguard.sim.worlds.graph_params import FORMAT, graph_world_config, load_graph_world_config
from memoguard.sim.worlds.runner import run_episode
from memoguard.sim.eval.runspec import RunSpec, build_runtime
from memoguard.sim.worlds.world import load_world_config, make_world, world_spec
from memoguard.sim.worlds.settings import GraphWorldConfig


@pytest.fixture(scope="module")
def scenarios():
    rng = random.Random(5)
    return [s for name in sorted(FAMILIES) for s in generate_family(FAMILIES[name], 2, rng)]


def _records(world, scenarios, policy="always_reasoning"):
    runtime = build_runtime(RunSpec(profile="paper"))
    return [trial_json(run_episode(world, make_policy(policy, runtime), s, seed, profile="paper"))
            for s in scenarios for seed in (1, 2, 3)]


def test_the_default_config_reproduces_the_paper_world_exactly(scenarios):
    paper = profile_named("paper")
    implicit = _records(GraphWorld(SimConfig(), paper), scenarios)
    explicit = _records(GraphWorld(SimConfig(), paper, GraphWorldConfig()), scenarios)
    registered = _records(make_world("graph", SimConfig(), paper), scenarios)
    assert implicit == explicit == registered
    assert GraphWorldConfig() == GraphWorldConfig.from_sim_config(SimConfig())
    assert world_spec("graph").default_config() is None  # the run identity of a default graph run is unchanged


def test_zero_success_on_partial_blockage_fails_every_partial_crossing(scenarios):
    zero = MappingProxyType({v: 0.0 for v in VISIBILITIES})
    base = GraphWorldConfig()
    config = replace(base, obstacle_success=MappingProxyType({**base.obstacle_success, "partial_blockage": zero}))
    world = GraphWorld(SimConfig(), profile_named("paper"), config)
    partial = 0
    for row in _records(world, scenarios, "follow_planner") + _records(world, scenarios):
        for step in row["steps"]:
            ex = step
            if ex.get("obstacle") == "partial_blockage":
                partial += 1
                assert not ex["success"] and ex["success_probability"] == 0.0
    assert partial > 0


def test_a_settings_file_sets_the_graph_world(tmp_path):
    f = tmp_path / "g.toml"
    f.write_text('source = "mine"\n[obstacle_success.partial_blockage]\nlow = 0.5\n')
    config = load_world_config("graph", f)
    assert config.obstacle_success["partial_blockage"]["low"] == 0.5 and config.source == "mine"
    assert config.obstacle_success["partial_blockage"]["high"] == 0.8
    f.write_text("[obstacle_success.partial]\nlow = 0.5\n")
    with pytest.raises(MemoGuardError, match="obstacle_success.partial: unknown key"):
        load_world_config("graph", f)


def _table(cells) -> dict:
    return {"format": FORMAT, "version": 1, "model_hash": "abc123", "cells": cells}


def _cell(rate, energy, change, attempts=10):
    return {"attempts": attempts, "success_rate": rate, "success_ci95": [0, 1], "energy_ratio": energy,
            "time_s": 12.0, "confidence_change": change, "retry_success_rate": None}


def test_a_table_becomes_a_config():
    table = _table({o: {v: _cell(0.9 if o == "none" else 0.45, 1.1 if o == "none" else 1.65, 0.01 * (i + 1))
                        for v in VISIBILITIES} for i, o in enumerate(OBSTACLES)})
    config = graph_world_config(table)
    assert config.source == "abc123"
    for o in OBSTACLES:
        for v in VISIBILITIES:
            assert config.crossing_success(o, v) == pytest.approx(0.9 if o == "none" else 0.45)
            assert config.energy_multiplier(o, v) == pytest.approx(1.1 if o == "none" else 1.65)
    assert all(config.confidence_change[v] == pytest.approx(0.02) for v in VISIBILITIES)  # pooled, equal weights
    assert config.inspection_success == SimConfig().visibility_success  # not measured: the paper's
    # a partial table keeps the paper's other cells; the JSON file is recognised by its format
    partial = graph_world_config(_table({"partial_blockage": {"low": _cell(0.0, 1.3, -0.05)}}))
    assert partial.crossing_success("partial_blockage", "low") == 0.0
    assert partial.crossing_success("partial_blockage", "high") == pytest.approx(0.8)
    assert partial.crossing_success("none", "low") == pytest.approx(0.85)
    assert partial.confidence_change["low"] == -0.05 and partial.confidence_change["high"] == 0.05
    assert load_graph_world_config(table, "t") == config


def test_the_measured_call_cost_reaches_the_config_and_a_table_without_it_keeps_the_paper_unit(golden_scenario):
    cells = {"none": {"low": _cell(0.9, 1.0, 0.0)}}
    assert graph_world_config(_table(cells)).reasoning_cost == SimConfig().reasoning_cost == 1.0
    assert graph_world_config(_table(cells)).charger_reasoning_cost is None
    call = {"latency_s": 0.922, "energy_j": 9.288, "node": "Base", "units": 0.139, "charger": "Safe_WP",
            "charger_units": -0.35}
    config = graph_world_config({**_table(cells), "fallback_call": call})
    assert config.reasoning_cost == 0.139 and config.charger_reasoning_cost == -0.35
    assert config.call_cost("Hallway") == 0.139 and config.call_cost("Safe_WP") == -0.35
    no_pad = graph_world_config({**_table(cells), "fallback_call": {**call, "charger_units": None}})
    assert no_pad.call_cost("Safe_WP") == 0.139
    # the calibrated world charges it: an always-reasoning episode pays 0.139 a call, 1.0 without the entry
    from memoguard.sim.worlds.runner import fallback_charge
    from memoguard.actions import Action, Command
    from memoguard.policies import Decision
    scenario = golden_scenario
    for cfg, units in ((config, 0.139), (graph_world_config(_table(cells)), 1.0)):
        world = GraphWorld(SimConfig(), profile_named("default"), cfg)
        world.reset(scenario, 0)
        decision = Decision(Command(Action.FOLLOW_PLANNER, world.state.node, True), "t", "t")
        assert world.step(decision.command, fallback_charge(decision, SimConfig())).execution.reasoning_cost == units


def test_the_measured_confidence_replaces_the_saturated_cells_and_sets_standing_still():
    cells = {o: {v: _cell(1.0, 1.0, -0.01) for v in VISIBILITIES} for o in OBSTACLES}
    saturated = graph_world_config(_table(cells))
    assert all(saturated.confidence_change[v] == pytest.approx(-0.01) for v in VISIBILITIES)
    assert saturated.idle_confidence_change is None  # a table without "confidence": every step, as the paper
    assert saturated.confidence_change_after("high", drove=False) == pytest.approx(-0.01)
    measured = {v: {"attempts": 20, "start_confidences": [0.7, 0.8], "confidence_change": c, "idle_steps": 40,
                    "idle_confidence_change": 0.0} for v, c in zip(VISIBILITIES, (0.057, 0.009, -0.077))}
    config = graph_world_config({**_table(cells), "confidence": measured})
    assert [config.confidence_change[v] for v in VISIBILITIES] == [0.057, 0.009, -0.077]
    assert [config.confidence_change_after(v, drove=False) for v in VISIBILITIES] == [0.0, 0.0, 0.0]
    assert config.confidence_change_after("near_zero", drove=True) == -0.077
    with pytest.raises(MemoGuardError, match="confidence: expected a table per visibility"):
        graph_world_config({**_table(cells), "confidence": {"high": measured["high"]}})
    with pytest.raises(MemoGuardError, match="confidence.low.idle_confidence_change: expected a finite"):
        graph_world_config({**_table(cells), "confidence": {**measured, "low": {**measured["low"],
                                                                              "idle_confidence_change": None}}})


def test_the_cells_energy_is_per_unit_of_the_scenarios_cost_and_localization_comes_by_start_level():
    old = _cell(1.0, 0.96, 0.0)
    new = {**old, "energy_per_unit": 1.005}
    assert graph_world_config(_table({"none": {"high": old}})).energy_multiplier("none", "high") == 0.96
    assert graph_world_config(_table({"none": {"high": new}})).energy_multiplier("none", "high") == 1.005
    level = lambda n, k: {"attempts": n, "successes": k, "success_ci95": [0, 1]}  # noqa: E731
    confidence = {v: {"attempts": 20, "start_confidences": [0.7, 0.9], "confidence_change": 0.01, "idle_steps": 40,
                      "idle_confidence_change": 0.0, "by_start_level": {"high": level(8, 8), "medium": level(12, 9)}}
                  for v in VISIBILITIES}
    config = graph_world_config({**_table({"none": {"high": new}}), "confidence": confidence})
    assert config.crossing_localization_success == {"high": 1.0, "medium": 0.75, "low": 0.7}  # low: no start there
    assert config.crossing_localization(SimConfig(), 0.7) == 0.75 and config.crossing_localization(SimConfig(), 0.5) == 0.7
    without = {v: {k: x for k, x in row.items() if k != "by_start_level"} for v, row in confidence.items()}
    assert graph_world_config({**_table({"none": {"high": new}}), "confidence": without}).crossing_localization_success is None
    bad = {**confidence, "low": {**confidence["low"], "by_start_level": {"medium": level(3, 4)}}}
    with pytest.raises(MemoGuardError, match="by_start_level.medium.successes: 4 is above attempts 3"):
        graph_world_config({**_table({"none": {"high": new}}), "confidence": bad})


@pytest.mark.parametrize("change, cause", [
    ({"format": "other"}, "not a graph-parameters table"),
    ({"version": 2}, "version 2"),
    ({"cells": {"rubble": {}}}, "cells.rubble: unknown obstacle"),
    ({"cells": {"none": {"low": {**_cell(1.2, 1.0, 0.0)}}}}, "success_rate: 1.2 is above 1"),
    ({"cells": {"none": {"low": {**_cell(0.5, "x", 0.0)}}}}, "energy_ratio: expected a finite number"),
    ({"fallback_call": {"units": -0.1}}, "fallback_call.units: expected a finite number >= 0"),
    ({"fallback_call": {"units": 0.1, "charger_units": "x"}}, "fallback_call.charger_units: expected a finite"),
    ({"fallback_call": 3}, "fallback_call: expected a table"),
])
def test_a_bad_table_is_refused_naming_the_entry(change, cause):
    table = {**_table({"none": {"low": _cell(0.5, 1.0, 0.0)}}), **change}
    with pytest.raises(MemoGuardError, match=cause):
        graph_world_config(table)


def test_the_cli_refuses_a_bad_parameters_file_in_one_line(tmp_path, capsys):
    from memoguard.viz.cli import main
    f = tmp_path / "p.json"
    f.write_text(json.dumps(_table({"none": {"low": _cell(1.5, 1.0, 0.0)}})))
    fixture = str(__import__("pathlib").Path(__file__).parents[2] / "fixtures" / "golden_linear_corridor.json")
    assert main(["eval", fixture, "--policies", "always_reasoning", "--world", "graph", "--world-config", str(f),
                 "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "success_rate: 1.5 is above 1" in err[0]


def test_a_calibrated_run_has_its_own_identity(tmp_path):
    from memoguard.sim.eval.manifest import run_identity
    f = tmp_path / "p.json"
    f.write_text(json.dumps(_table({"partial_blockage": {"low": _cell(0.2, 1.5, -0.03)}})))
    plain = run_identity(RunSpec(), ["always_reasoning"], 1, 0)
    calibrated = run_identity(RunSpec(world_config=load_world_config("graph", f)), ["always_reasoning"], 1, 0)
    assert plain.world_config != calibrated.world_config and plain.sim_config == calibrated.sim_config


@pytest.mark.slow
def test_a_tiny_physical_measurement_has_the_schema(tmp_path, monkeypatch):
    pytest.importorskip("mujoco")
    from test_physical_quick import write_tiny_table
    from memoguard.sim.eval.graph_calibration import CELL_FIELDS, measure_graph_parameters
    cache = tmp_path / "cache"
    write_tiny_table(cache)
    monkeypatch.setenv("MEMOGUARD_CACHE", str(cache))
    cells = [("none", "high"), ("partial_blockage", "near_zero")]
    table = measure_graph_parameters(2, 0, cells=cells, progress=False)
    assert table["format"] == FORMAT and table["version"] == 1 and table["model_hash"]
    for o, v in cells:
        cell = table["cells"][o][v]
        assert set(CELL_FIELDS) <= set(cell) and cell["attempts"] == 2
        assert 0.0 <= cell["success_rate"] <= 1.0 and cell["energy_ratio"] > 0 and cell["time_s"] > 0
    assert measure_graph_parameters(2, 0, cells=cells, progress=False) == table  # cached by model hash
    assert list((cache / "calibration").glob("graph-*.json"))
    config = graph_world_config(table)
    assert config.crossing_success("none", "high") == table["cells"]["none"]["high"]["success_rate"]
    # the call cost is the physical world's own accounting: compute energy + hotel load over the latency
    from memoguard.sim.eval.graph_calibration import CALL_FIELDS
    from memoguard.sim.physics.settings import PhysicsConfig
    call, physics, paper = table["fallback_call"], PhysicsConfig(), SimConfig()
    assert set(CALL_FIELDS) <= set(call) and call["charger"] == "Safe_WP"
    assert call["units"] == pytest.approx(
        (paper.llm_call_energy_j + physics.hotel_power_w * paper.llm_call_latency_s) / physics.joules_per_unit, abs=1e-6)
    assert call["charger_units"] < 0 < call["units"] < SimConfig().reasoning_cost  # the pad out-charges the call
    assert config.reasoning_cost == call["units"] and config.charger_reasoning_cost == call["charger_units"]
    # confidence: crossings from the scenarios' start confidences, and none while standing still
    from memoguard.sim.eval.graph_calibration import CONFIDENCE_FIELDS, start_confidences
    for v in VISIBILITIES:
        row = table["confidence"][v]
        assert set(CONFIDENCE_FIELDS) <= set(row) and row["attempts"] == 2 and row["idle_steps"] == 4
        assert row["start_confidences"] == list(start_confidences()) and max(start_confidences()) < 1.0
        assert row["idle_confidence_change"] == 0.0 == config.idle_confidence_change[v]
        assert config.confidence_change[v] == row["confidence_change"]
        assert sum(r["attempts"] for r in row["by_start_level"].values()) == 2
    for o, v in cells:  # the graph world's multiplier is per unit of the scenario's own cost
        assert config.energy_multiplier(o, v) == pytest.approx(table["cells"][o][v]["energy_per_unit"])
    assert table["confidence"]["high"]["confidence_change"] > 0 > table["confidence"]["near_zero"]["confidence_change"]
