"""The geometric crossing-energy model: expected turns, the least-squares fit, one cost per corridor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from memoguard.errors import MemoGuardError
from memoguard.sim.geometry.autolayout import LayoutConfig, generate_layout
from memoguard.sim.physics.energy_model import CrossingEnergyModel, CrossingFeatures, expected_turn_rad
from memoguard.sim.geometry.layout import LAYOUTS
from memoguard.sim.physics.settings import PhysicsConfig


def test_expected_turn_counts_every_way_in():
    layout = LAYOUTS["Linear_Corridor"]
    base = layout.corridor("Base", "Hallway")
    assert expected_turn_rad(layout, base, "Base") == pytest.approx(math.pi)  # a dead end: always turn round
    # Hallway: arrive from Base (straight on to Corridor_A) or from Corridor_A (turn round)
    ahead = layout.corridor("Hallway", "Corridor_A")
    assert expected_turn_rad(layout, ahead, "Hallway") == pytest.approx(math.pi / 2)


def test_the_fit_recovers_known_physics():
    truth = (0.3, 0.12, 0.011, 0.05)
    rng = np.random.default_rng(1)
    rows = []
    for _ in range(40):
        f = CrossingFeatures(float(rng.uniform(4, 18)), float(rng.uniform(0, 500)), float(rng.uniform(0, math.pi)))
        rows.append({"obstacle": "none", "energy_units": float(np.dot(truth, f.vector())), **f.to_json()})
    rows.append({"obstacle": "blocked", "energy_units": 99.0, **CrossingFeatures(5, 0, 0).to_json()})  # ignored
    model = CrossingEnergyModel.fit(rows)
    assert model.coefficients == pytest.approx(truth, rel=1e-3, abs=1e-4)
    with pytest.raises(MemoGuardError, match="no clear crossings"):
        CrossingEnergyModel.fit([r for r in rows if r["obstacle"] == "blocked"])


def test_a_corridor_costs_the_same_both_ways_and_more_when_longer_or_rougher():
    layout = generate_layout(["A", "B", "C", "D"], [("A", "B"), ("B", "C"), ("B", "D")],
                             positions={"A": (0, 0), "B": (6, 0), "C": (18, 0), "D": (6, 7)}, config=LayoutConfig())
    model = CrossingEnergyModel((0.2, 0.1, 0.01, 0.05))
    cfg = PhysicsConfig()
    short, long_ = layout.corridor("A", "B"), layout.corridor("B", "C")
    assert model.edge_units(layout, short, 2.0, cfg) < model.edge_units(layout, long_, 2.0, cfg)
    assert model.edge_units(layout, long_, 2.0, cfg) < model.edge_units(layout, long_, 6.0, cfg)
    f = CrossingFeatures.of(layout, long_, 6.0, -1.0, cfg)
    assert f.turn_rad == 1.0 and f.length_m == pytest.approx(12.0)
    assert f.terrain_work_j == pytest.approx(cfg.terrain_force_n(6.0, 12.0, layout.terrain_length_m(long_))
                                             * layout.terrain_length_m(long_))
