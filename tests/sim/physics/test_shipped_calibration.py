"""The shipped energy fit: current with this code, used without calibrating, and equal to a fresh fit."""

import pytest

pytest.importorskip("mujoco")

from memoguard.config import DEFAULT, SimConfig
from memoguard.sim.physics import shipped_calibration as sc
from memoguard.sim.physics.calibrate import calibrate
from memoguard.sim.physics.energy_model import CrossingEnergyModel
from memoguard.sim.worlds.settings import PhysicalWorldConfig

STEP = PhysicalWorldConfig().step


def test_the_shipped_fit_was_made_under_this_code():
    doc = sc.shipped()
    assert doc is not None, "models/energy_model.json is missing from the package"
    assert doc["model_hash"] == sc.plan_hash(STEP.calibration_trials, STEP.calibration_seed), (
        "the physics, scenes or driving code changed since models/energy_model.json was fitted: refresh it with "
        "`python -m memoguard.sim.physics.shipped_calibration models/energy_model.json` (one calibration, about 3 min)")
    assert (doc["trials"], doc["seed"]) == (STEP.calibration_trials, STEP.calibration_seed)


def test_the_physical_world_drives_with_it_and_calibrates_nothing(tmp_path, monkeypatch):
    from memoguard.sim.worlds.physical_world import PhysicalWorld
    monkeypatch.setenv("MEMOGUARD_CACHE", str(tmp_path))
    world = PhysicalWorld(SimConfig(), DEFAULT, PhysicalWorldConfig())
    assert world.energy.coefficients == tuple(sc.shipped()["coefficients"])
    assert not any(tmp_path.rglob("*.json")), "the world calibrated although the shipped fit is current"


def test_a_fit_made_under_other_code_is_not_used(monkeypatch):
    stale = {**sc.shipped(), "model_hash": "0" * 20, "coefficients": [9.0, 9.0, 9.0, 9.0]}
    monkeypatch.setattr(sc, "shipped", lambda: stale)
    calibrated = []
    monkeypatch.setattr(sc, "calibrate", lambda *a, **k: calibrated.append(a) or {"edges": [
        {"obstacle": "none", "energy_units": 1.0 + i, "length_m": 5.0 + i, "terrain_work_j": 0.0, "turn_rad": 0.0}
        for i in range(4)]})
    model = sc.energy_model(STEP.calibration_trials, STEP.calibration_seed)
    assert calibrated and model.coefficients != (9.0, 9.0, 9.0, 9.0)


CROSS_PLATFORM_RTOL = 1e-3
"""A fit made on another processor: its 1,080 crossings round differently in the last bits, which
accumulates through contacts to ~1e-4 of a coefficient (measured between two x86-64 vendors), far
below the model's own error (median 1.8 % on clear crossings)."""


@pytest.mark.slow  # the full calibration (about 3 min; CI's other physical tests share its cache)
def test_the_shipped_coefficients_are_the_fit_of_a_fresh_calibration():
    table = calibrate(STEP.calibration_trials, STEP.calibration_seed)
    fresh = CrossingEnergyModel.fit(table["edges"]).coefficients
    doc = sc.shipped()
    if doc.get("platform") == sc.platform_key():
        assert fresh == tuple(doc["coefficients"])
    else:
        assert fresh == pytest.approx(doc["coefficients"], rel=CROSS_PLATFORM_RTOL)
