"""Calibration: the table's schema, its acceptance figures, its cache, and graph-cost predictions."""

from __future__ import annotations

import json

import pytest

from memoguard.config import SimConfig
from memoguard.errors import MemoGuardError
from memoguard.sim.calibrate import EdgeCostModel, calibrate, model_hash
from memoguard.sim.layout import LAYOUTS

FAMILY = ("Linear_Corridor",)
COSTS = (2.0, 6.0)
ROW_KEYS = {"family", "edge", "direction", "obstacle", "battery_cost", "outcome", "energy_units", "time_s", "distance_m"}
pytestmark = pytest.mark.slow  # the module's table is 72 MuJoCo drives (~7 s)

SUMMARY_KEYS = {"median_abs_error_pct_clear", "partial_over_clear_energy_ratio", "blocked_failure_rate",
                "physics_rate_ratio"}


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("calibration")


@pytest.fixture(scope="module")
def table(cache):
    return calibrate(1, 0, cache_dir=cache, families=FAMILY, costs=COSTS)


def test_schema_is_exactly_the_documented_one(table):
    assert set(table) == {"edges", "summary"}
    assert set(table["summary"]) == SUMMARY_KEYS
    assert all(set(r) == ROW_KEYS for r in table["edges"])
    n_dir = 2 * len(LAYOUTS[FAMILY[0]].corridors)
    assert len(table["edges"]) == n_dir * len(COSTS) * 3
    directions = {r["direction"] for r in table["edges"]}
    assert len(directions) == n_dir
    json.dumps(table)  # plain JSON


def test_acceptance_figures(table):
    s = table["summary"]
    assert s["median_abs_error_pct_clear"] <= 15
    assert s["partial_over_clear_energy_ratio"] >= 1.10
    assert s["blocked_failure_rate"] == 1.0
    assert s["physics_rate_ratio"] > 0  # its >= 0.5 acceptance is measured by benchmarks/bench_physics.py
    clear = [r for r in table["edges"] if r["obstacle"] == "none"]
    assert all(r["outcome"] == "success" for r in clear)


def test_the_table_is_cached_by_model_hash(table, cache):
    files = list(cache.glob("*.json"))
    assert [f.stem for f in files] == [model_hash(1, 0, FAMILY, COSTS)]
    marked = dict(table, summary=dict(table["summary"], physics_rate_ratio=-1.0))
    files[0].write_text(json.dumps(marked))
    assert calibrate(1, 0, cache_dir=cache, families=FAMILY, costs=COSTS) == marked
    files[0].write_text(json.dumps(table))
    assert model_hash(1, 1, FAMILY, COSTS) != model_hash(1, 0, FAMILY, COSTS)
    assert model_hash(2, 0, FAMILY, COSTS) != model_hash(1, 0, FAMILY, COSTS)


def test_predictions_from_the_table(table):
    model = EdgeCostModel.from_table(table, SimConfig())
    for cost in COSTS:
        assert model.predict_units(cost, "none") == pytest.approx(cost, rel=0.15)
        assert model.predict_units(cost, "partial_blockage") > model.predict_units(cost, "none")
    assert model.predict_units(4.0, "none", "low") > model.predict_units(4.0, "none", "high")
    assert model.success_probability("none") == 1.0
    assert model.success_probability("blocked") == 0.0
    assert 0.0 < model.success_probability("partial_blockage") <= 1.0
    with pytest.raises(MemoGuardError, match="no 'blocked' edges"):
        EdgeCostModel.from_table({"edges": [r for r in table["edges"] if r["obstacle"] != "blocked"]},
                                 SimConfig()).predict_units(1.0, "blocked")


def test_bad_requests_are_clear_errors(cache):
    with pytest.raises(MemoGuardError, match="--trials"):
        calibrate(0, 0, cache_dir=cache)
    with pytest.raises(MemoGuardError, match="unknown family"):
        calibrate(1, 0, cache_dir=cache, families=("Spiral",))
