"""Shared fixtures: the reference data (tests skip when ../shared/reference is absent) and small builders."""

from __future__ import annotations

from pathlib import Path

import pytest

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference"


def reference_path(*parts: str) -> Path:
    path = REFERENCE.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"reference data not available at {path}")
    return path


@pytest.fixture
def golden_scenario():
    """clean_linear_corridor_0_10, the scenario of the spec's golden values."""
    from memoguard.sim.scenario import load_scenario
    return load_scenario(reference_path("filtered_scenarios", "clean_linear_corridor_0", "scenario_10.json"))


@pytest.fixture
def generated_scenarios():
    """A few generated clean scenarios of every family (no reference data needed)."""
    import random
    from memoguard.sim.families import FAMILIES
    from memoguard.sim.generate import generate_family
    rng = random.Random(7)
    return {name: generate_family(fam, 3, rng) for name, fam in FAMILIES.items()}
