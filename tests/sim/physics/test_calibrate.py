"""Calibration: the table's schema, its acceptance figures, its cache, and graph-cost predictions."""

from __future__ import annotations

import json

import pytest

from memoguard.errors import MemoGuardError
from memoguard.sim.physics.calibrate import CALIBRATION_WHEEL, calibrate, calibration_layouts, model_hash
from memoguard.sim.physics.drive_outcome import DriveOutcome
from memoguard.sim.physics.energy_model import CrossingEnergyModel, CrossingFeatures
from memoguard.sim.geometry.layout import LAYOUTS, RoomShape

FAMILY = ("Linear_Corridor",)
COSTS = (2.0, 6.0)
ROW_KEYS = {"family", "edge", "direction", "obstacle", "battery_cost", "outcome", "energy_units", "time_s", "distance_m",
            "length_m", "terrain_work_j", "turn_rad"}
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
    assert all(DriveOutcome(r["outcome"]) is DriveOutcome.SUCCESS for r in clear)


def test_the_table_is_cached_by_model_hash(table, cache):
    files = list(cache.glob("*.json"))
    assert [f.stem for f in files] == [model_hash(1, 0, FAMILY, COSTS)]
    marked = dict(table, summary=dict(table["summary"], physics_rate_ratio=-1.0))
    files[0].write_text(json.dumps(marked))
    assert calibrate(1, 0, cache_dir=cache, families=FAMILY, costs=COSTS) == marked
    files[0].write_text(json.dumps(table))
    assert model_hash(1, 1, FAMILY, COSTS) != model_hash(1, 0, FAMILY, COSTS)
    assert model_hash(2, 0, FAMILY, COSTS) != model_hash(1, 0, FAMILY, COSTS)


def test_geometric_predictions_from_the_table(table):
    """The fitted model predicts the table's own clear crossings, and grows with terrain and turning."""
    model = CrossingEnergyModel.fit(table["edges"])
    for r in table["edges"]:
        if r["obstacle"] == "none":
            assert model.predict_units(CrossingFeatures.from_json(r)) == pytest.approx(r["energy_units"], rel=0.15)
    base = CrossingFeatures(5.0, 100.0, 0.0)
    assert model.predict_units(CrossingFeatures(5.0, 300.0, 0.0)) > model.predict_units(base)
    assert any(r["turn_rad"] > 1.0 for r in table["edges"]), "drives start from arrival headings, some turned round"


def test_calibration_covers_generated_layouts():
    layouts = calibration_layouts()
    assert set(LAYOUTS) < set(layouts)
    generated = [lay for lay in layouts.values() if lay.room_shape == RoomShape.CIRCLE]
    assert len(generated) >= 2 and CALIBRATION_WHEEL in layouts
    lengths = [c.length_m for lay in generated for c in lay.corridors]
    assert min(lengths) < 6 and max(lengths) > 15
    assert any(not c.axis_aligned for lay in generated for c in lay.corridors)


def test_bad_requests_are_clear_errors(cache):
    with pytest.raises(MemoGuardError, match="--trials"):
        calibrate(0, 0, cache_dir=cache)
    with pytest.raises(MemoGuardError, match="unknown family"):
        calibrate(1, 0, cache_dir=cache, families=("Spiral",))
