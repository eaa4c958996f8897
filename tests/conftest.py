"""Shared fixtures: small committed scenario files (tests/fixtures/), the optional reference data and builders.

Every test that needs a scenario of the reference format reads one from tests/fixtures/, so the suite
stands alone. Only tests that compare against the reference data itself (all 179 filtered scenarios,
the reference trap files) read it, from ../shared/reference or from $MEMOGUARD_REFERENCE, and skip
when it is absent (`MEMOGUARD_REFERENCE=/nonexistent` simulates that).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

FIXTURES = Path(__file__).resolve().parent / "fixtures"
REFERENCE = Path(os.environ.get("MEMOGUARD_REFERENCE") or Path(__file__).resolve().parents[2] / "shared" / "reference")


def reference_available(*parts: str) -> bool:
    return REFERENCE.joinpath(*parts).exists()


def reference_path(*parts: str) -> Path:
    path = REFERENCE.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"reference data not available at {path}")
    return path


def fixture_path(*parts: str) -> Path:
    return FIXTURES.joinpath(*parts)


@pytest.fixture
def golden_scenario():
    """clean_linear_corridor_0_10, the scenario of the spec's golden values (§20), written from the
    spec's text as tests/fixtures/golden_linear_corridor.json."""
    from memoguard.sim.scenarios.scenario import load_scenario
    return load_scenario(fixture_path("golden_linear_corridor.json"))


@pytest.fixture
def generated_scenarios():
    """A few generated clean scenarios of every family (no reference data needed)."""
    import random
    from memoguard.sim.scenarios.families import FAMILIES
    from memoguard.sim.scenarios.generate import generate_family
    rng = random.Random(7)
    return {name: generate_family(fam, 3, rng) for name, fam in FAMILIES.items()}
