"""Faults outside a scenario's meaning, at the library level: malformed scenario JSON (a seeded fuzz),
a worker killed mid-trial (local pool and Ray), a physics NaN injected mid-trial.

The fuzz is a seeded mutator rather than hypothesis: the documents are small and the mutations are
structural (deletions, type swaps, huge and tiny numbers, unicode, deep nesting, byte damage), so a
few lines give 2,500 reproducible cases in about a second, without a test dependency.
"""

from __future__ import annotations

import copy
import json
import os
import random
import signal
import sys
from functools import partial
from pathlib import Path

import pytest

from memoguard import policies as policy_registry
from memoguard.errors import MemoGuardError
from memoguard.jsonfile import decode_json
from memoguard.policies import FollowPlanner
from memoguard.sim.eval.backends import LocalBackend
from memoguard.sim.eval.evaluate import evaluate, read_results
from memoguard.sim.eval.runspec import RunSpec
from memoguard.sim.scenarios.scenario import load_scenario, scenario_from_json

from conftest import fixture_path

FUZZ_CASES = 2500
GOLDEN = json.loads(fixture_path("golden_linear_corridor.json").read_text())

ODD_VALUES = (None, True, False, 0, -1, 1.5, -0.0, "", "x", [], {}, [1, 2], {"a": 1}, 2 ** 63, -2 ** 70)
ODD_NUMBERS = (1e308, -1e308, 5e-324, -5e-324, 1e-300, float("nan"), float("inf"), float("-inf"), 10 ** 300,
               -10 ** 300, 0, 100.0000001, -1e-9)
ODD_TEXT = ("", " ", "Base ", "base", "é", "节点", "Базa", "\u0000", "\u202e", "🤖" * 300, "x" * 100_000,
            "Base\nHallway", "\\", '"', "null")


def _slots(doc, depth: int = 0):
    """Every (container, key) of the document's first levels (not into nesting a mutation made)."""
    if depth > 4:
        return
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in list(items):
        yield doc, k
        yield from _slots(v, depth + 1)


def _nested(rng: random.Random):
    depth = rng.choice((10, 100, 1500))
    value: object = rng.choice(ODD_VALUES)
    for _ in range(depth):
        value = [value] if rng.random() < 0.5 else {"k": value}
    return value


def mutate(rng: random.Random) -> object:
    """The golden scenario with one to four structural mutations."""
    doc = copy.deepcopy(GOLDEN)
    for _ in range(rng.randint(1, 4)):
        slots = list(_slots(doc))
        if not slots:
            break
        box, key = rng.choice(slots)
        op = rng.randrange(7)
        if op == 0:
            del box[key]
        elif op == 1:
            box[key] = copy.deepcopy(rng.choice(ODD_VALUES))
        elif op == 2:
            box[key] = rng.choice(ODD_NUMBERS)
        elif op == 3:
            box[key] = rng.choice(ODD_TEXT)
        elif op == 4:
            box[key] = _nested(rng)
        elif op == 5 and isinstance(box, dict):
            box[rng.choice(ODD_TEXT)] = box.pop(key)
        elif op == 6 and isinstance(box, list):
            box.extend(list(box))  # duplicates: nodes, edges, alternate viewpoints
    if rng.random() < 0.02:
        return rng.choice((None, [], "scenario", 3, [GOLDEN]))
    return doc


def damage(text: str, rng: random.Random) -> bytes:
    """Byte-level damage a file can have: truncation, invalid UTF-8, a 5,000-digit integer, 100k brackets."""
    raw = text.encode("utf-8", "surrogatepass")
    op = rng.randrange(5)
    if op == 0:
        return raw[: rng.randrange(len(raw) + 1)]
    if op == 1:
        at = rng.randrange(len(raw) + 1)
        return raw[:at] + rng.choice((b"\xff", b"\xc3", b"\x00", b"\xed\xa0\x80")) + raw[at:]
    if op == 2:
        return raw.replace(b"100", b"1" * 5000, 1)
    if op == 3:
        return b"[" * 100_000 + b"]" * 100_000
    return raw


def _one_line(err: MemoGuardError, case: int) -> None:
    assert "\n" not in str(err) and len(str(err)) < 600, (case, str(err)[:300])


@pytest.mark.slow  # hundreds of fuzzed files (~2.5 s)
def test_fuzzed_scenario_json_never_raises_anything_but_a_one_line_error(tmp_path):
    """Zero tracebacks over 2,500 mutated documents, each as an object and as damaged file bytes (every
    25th also through a real file)."""
    rng = random.Random(17)
    accepted = refused = 0
    target = tmp_path / "scenario_fuzz.json"
    for case in range(FUZZ_CASES):
        doc = mutate(rng)
        try:
            scenario_from_json(doc, f"case {case}")
            accepted += 1
        except MemoGuardError as err:
            _one_line(err, case)
            refused += 1
        try:
            text = json.dumps(doc)
        except (RecursionError, ValueError):
            text = json.dumps(GOLDEN)
        raw = damage(text, rng)
        try:
            if case % 25:
                scenario_from_json(decode_json(raw, f"case {case}", "scenario"))
            else:
                target.write_bytes(raw)
                load_scenario(target)
        except MemoGuardError as err:
            _one_line(err, case)
    assert accepted + refused == FUZZ_CASES and accepted > 50 and refused > FUZZ_CASES // 2


@pytest.mark.slow  # a graph-world trial per accepted mutant, a CLI run of every 10th (~2 s, more under load)
def test_fuzzed_scenarios_that_load_also_run_or_fail_in_one_line(tmp_path, capsys):
    """Mutants the parser accepts go through a graph-world trial (and every 10th through the CLI's
    `run`): any exception other than a one-line error is a failure."""
    from memoguard.config import SimConfig
    from memoguard.sim.worlds.graph_world import GraphWorld
    from memoguard.sim.worlds.runner import run_episode
    from memoguard.sim.eval.runspec import build_runtime, make_world
    from memoguard.policies import make_policy
    from memoguard.viz.cli import main
    rng = random.Random(23)
    spec = RunSpec()
    runtime, world = build_runtime(spec), make_world(spec)
    assert isinstance(world, GraphWorld) and spec.config == SimConfig()
    ran = 0
    for case in range(FUZZ_CASES):
        doc = mutate(rng)
        try:
            scenario = scenario_from_json(doc)
        except MemoGuardError:
            continue
        try:
            run_episode(world, make_policy("always_reasoning", runtime), scenario, case)
        except MemoGuardError as err:
            assert "\n" not in str(err)
        ran += 1
        if ran % 10 == 0:
            path = tmp_path / "scenario_case.json"
            path.write_text(json.dumps(doc))
            assert main(["run", str(path), "--policy", "top1_reuse" if ran % 20 else "always_reasoning",
                         "--seed", str(case)]) in (0, 2)
            capsys.readouterr()
    assert ran > 50


# --- killed workers ------------------------------------------------------------------------------------
class _DiesMidTrial(FollowPlanner):
    """follow_planner that SIGKILLs its own process at its third decision, once (a marker file says when)."""

    name = "dies_mid_trial"

    def __init__(self, runtime, marker: str):
        super().__init__(runtime)
        self.marker, self.decisions = marker, 0

    def _decide(self, state, graph, mission, nav):
        self.decisions += 1
        if self.decisions == 3:
            try:
                os.close(os.open(self.marker, os.O_CREAT | os.O_EXCL))
                os.kill(os.getpid(), signal.SIGKILL)
            except FileExistsError:
                pass
        return super()._decide(state, graph, mission, nav)


def install_dying(marker: str) -> None:
    policy_registry.POLICIES.register("dies_mid_trial", partial(_DiesMidTrial, marker=marker), replace=True)


def _killed_sweep(backend, tmp_path: Path, golden) -> list[dict]:
    evaluate([golden], ["follow_planner", "dies_mid_trial"], 2, 0, RunSpec(), tmp_path / "eval", with_steps=False,
             progress=False, backend=backend)
    return read_results(tmp_path / "eval" / "results.jsonl")


def _check_killed_sweep(rows: list[dict], marker: Path) -> None:
    assert marker.exists()  # the worker was killed mid-trial
    assert len(rows) == len({r["key"] for r in rows}) == 4 and not any(r.get("error") for r in rows)
    by = {(r["policy"], r["trial"]): {k: v for k, v in r.items() if k not in ("key", "policy")} for r in rows}
    for trial in range(2):  # the retried trial is exactly the trial that was never killed
        assert by[("dies_mid_trial", trial)] == by[("follow_planner", trial)]


@pytest.mark.solo
@pytest.mark.slow  # a 2-process pool and a replacement worker (~3 s)
def test_local_worker_killed_mid_trial_is_retried_and_the_sweep_completes(tmp_path, golden_scenario):
    marker = tmp_path / "killed"
    rows = _killed_sweep(LocalBackend(2, partial(install_dying, str(marker))), tmp_path, golden_scenario)
    _check_killed_sweep(rows, marker)


@pytest.mark.solo
@pytest.mark.slow  # starts a local Ray instance (~15 s)
def test_ray_worker_killed_mid_trial_is_retried_and_the_sweep_completes(tmp_path, golden_scenario):
    ray = pytest.importorskip("ray")
    from memoguard.sim.eval.backends import RayBackend
    ray.init(address="local", num_cpus=2, object_store_memory=100 * 1024 * 1024, include_dashboard=False,
             logging_level="warning")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        marker = tmp_path / "killed"
        rows = _killed_sweep(RayBackend(2, worker_init=partial(install_dying, str(marker))), tmp_path, golden_scenario)
        _check_killed_sweep(rows, marker)
    finally:
        ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
        ray.shutdown()


# --- a physics NaN mid-trial ------------------------------------------------------------------------------
@pytest.mark.slow  # real MuJoCo trials (the shipped energy model: no calibration) (~10 s)
def test_physics_nan_mid_trial_fails_that_trial_with_a_reason_and_the_sweep_goes_on(tmp_path, monkeypatch,
                                                                                     golden_scenario):
    pytest.importorskip("mujoco")
    from memoguard.sim.physics import drive
    from memoguard.sim.worlds.physical_world import PhysicalWorld
    monkeypatch.chdir(tmp_path)  # MuJoCo logs the divergence to ./MUJOCO_LOG.TXT
    poisoned = {"seed": None, "now": None}
    reset, step = PhysicalWorld.reset, drive._Driver._step

    def tracking_reset(self, scenario, seed):
        poisoned["now"] = seed
        return reset(self, scenario, seed)

    def nan_step(self, volts):
        if poisoned["now"] == poisoned["seed"] and self.steps > 200:
            self.d.qvel[:] = float("nan")  # the simulation blows up mid-drive
        step(self, volts)

    monkeypatch.setattr(PhysicalWorld, "reset", tracking_reset)
    monkeypatch.setattr(drive._Driver, "_step", nan_step)
    from memoguard.sim.worlds.runner import trial_seed
    poisoned["seed"] = trial_seed(0, golden_scenario.id, 0)
    out = evaluate([golden_scenario], ["follow_planner"], 2, 0, RunSpec(world="physical"), tmp_path / "eval",
                   with_steps=False, progress=False, retries=1)
    rows = {r["trial"]: r for r in read_results(tmp_path / "eval" / "results.jsonl")}
    assert out.failed == 1 and rows[0]["attempts"] == 2
    assert "MuJoCo warnings" in rows[0]["error"] or "non-finite" in rows[0]["error"], rows[0]["error"]
    assert not rows[1].get("error"), rows[1]["error"]
    assert out.summary["overall"]["follow_planner"]["trials"] == 1
