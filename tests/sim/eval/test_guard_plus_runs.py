"""MemoGuard+ end to end in the graph world: the same seed gives the same records, learning from a
clean sweep changes no decision, online learning is deterministic and resumable, and guard
calibration produces a threshold with its report."""

import json
import math

import pytest

from memoguard.config import SimConfig
from memoguard.learning import updated_bank
from memoguard.memory import MemoryBank
from memoguard.records import trial_json
from memoguard.sim.eval.guard_calibration import _Counterfactual, calibrate_guard, points, split
from memoguard.sim.eval.online import evaluate_online
from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps
from memoguard.sim.worlds.runner import run_episode, trial_seed
from memoguard.sim.eval.runspec import RunSpec, build_runtime, make_world
from memoguard.policies import make_policy


def _setup(generated_scenarios, tmp_path):
    clean = [s for group in generated_scenarios.values() for s in group]
    bank = tmp_path / "bank.json"
    build_bank(clean, NOMINAL_BANK_POLICIES, 3, 0, RunSpec(), progress=False).save(bank)
    return make_traps(clean, 0), RunSpec(bank_path=str(bank))


def test_same_seed_same_records(generated_scenarios, tmp_path):
    traps, spec = _setup(generated_scenarios, tmp_path)
    runtime, world = build_runtime(spec), make_world(spec)
    for s in traps[:9]:
        a = trial_json(run_episode(world, make_policy("memo_guard_plus", runtime), s, 5))
        b = trial_json(run_episode(make_world(spec), make_policy("memo_guard_plus", build_runtime(spec)), s, 5))
        assert a == b and "explanation" in json.dumps(a)


def test_a_bank_learned_from_a_sweep_without_bad_memories_decides_as_before(generated_scenarios, tmp_path):
    """Step-level credit: the reused steps of clean missions keep their promise, nothing is demoted, and
    the learned bank gives the same records on the same seeds."""
    clean = [s for group in generated_scenarios.values() for s in group]
    _, spec = _setup(generated_scenarios, tmp_path)
    runtime, world = build_runtime(spec), make_world(spec)
    rows = [trial_json(run_episode(world, make_policy("memo_guard_plus", runtime), s, seed, trial=seed))
            for s in clean for seed in (11, 12)]
    learned, entry = updated_bank(MemoryBank.load(spec.bank_path), rows, SimConfig(), {})
    assert entry["reuse_outcomes"] > 0 and entry["demoted_after"] == 0
    learned.save(tmp_path / "learned.json")
    again = RunSpec(bank_path=str(tmp_path / "learned.json"))
    runtime, world = build_runtime(again), make_world(again)
    assert [trial_json(run_episode(world, make_policy("memo_guard_plus", runtime), s, seed, trial=seed))
            for s in clean for seed in (11, 12)] == rows


@pytest.mark.slow
def test_online_learning_is_deterministic_and_resumes(generated_scenarios, tmp_path):
    traps, spec = _setup(generated_scenarios, tmp_path)
    one = evaluate_online(traps, "memo_guard_plus", 2, 1, spec, tmp_path / "a", tmp_path / "a.json", progress=False)
    (tmp_path / "b").mkdir()
    full = (tmp_path / "a" / "results.jsonl").read_text().splitlines(keepends=True)
    (tmp_path / "b" / "results.jsonl").write_text("".join(full[: len(full) // 2]))  # interrupted halfway
    two = evaluate_online(traps, "memo_guard_plus", 2, 1, spec, tmp_path / "b", tmp_path / "b.json", progress=False)
    assert two.skipped == len(full) // 2
    lines = [(tmp_path / d / "results.jsonl").read_text().splitlines() for d in "ab"]
    assert lines[0] == lines[1] and one.summary == two.summary
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    assert a["memories"] == b["memories"] and a["provenance"][-1]["update"] == "online"
    assert a["provenance"][-1]["reuse_outcomes"] > 0 and a["provenance"][-1]["credit"] == "step"


@pytest.mark.slow
def test_calibrate_guard_reports_threshold_and_held_out_rate(generated_scenarios, tmp_path):
    traps, spec = _setup(generated_scenarios, tmp_path)
    cal, held = split(traps, 0.5, 0)
    assert {s.trap.source_id for s in cal}.isdisjoint({s.trap.source_id for s in held})
    report = calibrate_guard(traps, spec, 0.2, 0.2, 1, 0).to_json()
    assert report["ungated"]["calibration_points"] > 0 and report["held_out"]["interval_95"][0] >= 0
    assert report["ungated"]["calibration_clusters"] == len({s.trap.source_id for s in cal})
    if report["threshold"] != "inf":  # certified on trajectories run with the threshold (a fixed-point round)
        assert report["rounds"][-1]["passed"] and report["rounds"][-1]["threshold"] == report["threshold"]
        assert report["far_upper_bound"] <= 0.2 + 1e-9


def test_a_false_accept_is_a_breach_that_deferring_would_have_avoided(generated_scenarios, tmp_path):
    """The guard chooses between reusing and deferring, so a reuse is a false accept only if it breached
    the contracts' promise and deferring at that step (same seed) did not: a reuse of exactly what the
    fallback would have chosen can never be one, however the mission ends."""
    traps, spec = _setup(generated_scenarios, tmp_path)
    runtime, world = build_runtime(spec), make_world(spec)
    pts = points(traps[:24], 2, 0, spec)
    assert pts and all(p.breach for p in pts if p.bad)
    same = 0
    for p in pts:
        scenario = next(s for s in traps if s.id == p.scenario)
        seed = trial_seed(0, p.scenario, p.trial)
        reuse = run_episode(world, make_policy("memo_guard_plus", runtime), scenario, seed, trial=p.trial)
        deferred = run_episode(world, _Counterfactual(runtime, p.step - 1), scenario, seed)
        if deferred.steps[p.step].decision.command == reuse.steps[p.step].decision.command:
            same += 1
            assert not p.bad
    assert same > 0
