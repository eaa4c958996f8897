"""The fidelity anchor (spec §21): Always Reasoning on the traps of the reference's 179 filtered
scenarios reproduces the paper's row, and does not depend on the memory bank."""

import pytest

from memoguard.sim.eval.evaluate import evaluate
from memoguard.sim.eval.pipeline import make_traps
from memoguard.sim.scenarios.scenario import load_scenarios
from memoguard.sim.eval.runspec import RunSpec

from conftest import reference_path

PAPER_ROW = {"mission_success": 83.5, "target_inspected": 98.6, "battery_depletion": 2.2,
             "safety_violation": 16.5, "fallback_calls": 18.58, "execution_cost": 63.03}


@pytest.fixture(scope="module")
def reference_traps():
    clean = load_scenarios([reference_path("filtered_scenarios")])
    assert len(clean) == 179
    traps = make_traps(clean, 0)
    assert len(traps) == 537
    return traps


@pytest.mark.slow
def test_always_reasoning_reproduces_the_paper_row(reference_traps, tmp_path):
    out = evaluate(reference_traps, ["always_reasoning"], 30, 0, RunSpec(profile="paper"), tmp_path,
                   workers=2, with_steps=False, progress=False)
    row = out.summary["overall"]["always_reasoning"]
    assert row["trials"] == 537 * 30
    for key in ("mission_success", "target_inspected", "battery_depletion", "safety_violation"):
        assert abs(row[key] - PAPER_ROW[key]) <= 2.0, key
    for key in ("fallback_calls", "execution_cost"):
        assert abs(row[key] / PAPER_ROW[key] - 1) <= 0.05, key


def test_always_reasoning_ignores_the_bank(reference_traps, tmp_path):
    from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank
    clean = load_scenarios([reference_path("filtered_scenarios", "clean_linear_corridor_0")])
    bank = tmp_path / "bank.json"
    build_bank(clean, NOMINAL_BANK_POLICIES, 2, 0, RunSpec(profile="paper"), progress=False).save(bank)
    subset = reference_traps[:30]
    without = evaluate(subset, ["always_reasoning"], 3, 0, RunSpec(profile="paper"), tmp_path / "a", progress=False)
    with_bank = evaluate(subset, ["always_reasoning"], 3, 0, RunSpec(profile="paper", bank_path=str(bank)),
                         tmp_path / "b", progress=False)
    metrics = lambda s: {k: v for k, v in s.items() if k != "run"}  # noqa: E731  (the manifests name the banks)
    assert metrics(without.summary) == metrics(with_bank.summary)
    assert without.summary["run"]["bank"] is None and with_bank.summary["run"]["bank"]
