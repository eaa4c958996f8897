"""Calibrating MemoGuard+'s acceptance threshold: counterfactual labels, Learn-then-Test, held-out check.

1. Split the scenarios by their clean source (so a trap's siblings never straddle the split) into a
   calibration and a held-out part.
2. Run MemoGuard+ on the calibration part. One decision at which it reused a memory (a candidate
   passed the contracts), drawn uniformly from the trial's reuses with a seed of the trial, is the
   trial's calibration point, with the candidate's rank as its score: one point per trial, because
   the reuses of one trial share its battery history and are far from exchangeable (with every reuse
   as a point the held-out rate exceeded the certified bound).
3. Label each point by a counterfactual rollout with the same seed: MemoGuard+ up to and including
   that reuse, then the fallback heuristic (uncharged) for the rest of the mission. The reuse is a
   *false accept* if the world refused its step, or the mission ended below the safe floor — the
   contracts' promise (an executable hop; a battery that stays above the floor on the way it commits to).
4. `conformal.learn_then_test` picks the threshold; then MemoGuard+ runs with it on the held-out part
   and its reuses are labelled the same way: the measured false-accept rate with its exact interval.
"""

from __future__ import annotations

import hashlib
import math
import random
from dataclasses import dataclass, replace
from typing import Sequence

from memoguard.conformal import Calibration, clopper_pearson, learn_then_test
from memoguard.config import SimConfig
from memoguard.policies import Decision, Policy, Runtime, make_policy
from memoguard.sim.runner import run_episode, trial_seed
from memoguard.sim.runspec import RunSpec, build_runtime, make_world
from memoguard.sim.scenario import Scenario
from memoguard.sim.world import World
from memoguard.step import REFUSED_REASONS
from memoguard.vocabulary import DecisionSource

POLICY = "memo_guard_plus"
CONTINUATION = "oracle"
"""The planner heuristic without call costs: a competent continuation that does not pay for its own
thinking in battery, so a violation is the reuse's doing, not the continuation's."""


@dataclass(frozen=True)
class Point:
    """One reuse in a calibration trial: where, its score, and whether its counterfactual broke a contract."""

    scenario: str
    trial: int
    step: int
    score: float
    resource_margin: float
    bad: bool


def split(scenarios: Sequence[Scenario], fraction: float, seed: int) -> tuple[list[Scenario], list[Scenario]]:
    """(calibration, held-out) by a hash of the clean source id: stable, and siblings stay together."""
    cal, held = [], []
    for s in scenarios:
        source = s.trap.source_id if s.trap else s.id
        u = int.from_bytes(hashlib.sha256(f"{seed}|{source}".encode()).digest()[:8], "big") / 2 ** 64
        (cal if u < fraction else held).append(s)
    return cal, held


class _Counterfactual:
    """MemoGuard+ up to step `until` (inclusive), then the fallback policy: what reusing there led to."""

    def __init__(self, runtime: Runtime, until: int):
        self.plus, self.then, self.until = make_policy(POLICY, runtime), make_policy(CONTINUATION, runtime), until
        self.config, self.name = runtime.config, POLICY

    def decide(self, state, graph, mission) -> Decision:
        return (self.plus if state.step <= self.until else self.then).decide(state, graph, mission)


def _label(world: World, runtime: Runtime, scenario: Scenario, seed: int, step: int, config: SimConfig) -> bool:
    result = run_episode(world, _Counterfactual(runtime, step), scenario, seed)  # type: ignore[arg-type]
    forced = result.steps[step].execution
    refused = not forced.success and forced.failure_reason in REFUSED_REASONS
    return refused or result.final_state.battery < config.safe_floor


def points(scenarios: Sequence[Scenario], trials: int, base_seed: int, spec: RunSpec) -> list[Point]:
    """One MemoGuard+ reuse per trial (uniformly drawn), labelled by its counterfactual rollout."""
    runtime = build_runtime(spec)
    world = make_world(spec)
    out: list[Point] = []
    for s in scenarios:
        for t in range(trials):
            seed = trial_seed(base_seed, s.id, t)
            policy: Policy = make_policy(POLICY, runtime)
            result = run_episode(world, policy, s, seed, trial=t)
            reuses = [rec for rec in result.steps if rec.decision.source == DecisionSource.MEMORY
                      and rec.decision.explanation is not None and rec.decision.explanation.chosen is not None]
            if not reuses:
                continue
            rec = random.Random(seed).choice(reuses)
            ex = rec.decision.explanation
            chosen = ex.candidates[ex.chosen]
            out.append(Point(s.id, t, rec.step, chosen.rank, chosen.verdict.check("resource_trajectory").score,
                             _label(world, runtime, s, seed, rec.step, spec.config)))
    return out


@dataclass(frozen=True)
class GuardReport:
    calibration: Calibration
    held_out_accepted: int
    held_out_bad: int
    held_out_interval: tuple[float, float]
    calibration_scenarios: int
    held_out_scenarios: int
    trials: int

    def to_json(self) -> dict:
        c = self.calibration
        rate = self.held_out_bad / self.held_out_accepted if self.held_out_accepted else None
        return {"format": "memoguard.guard", "version": 1, "policy": POLICY,
                "score": "MemoGuard+ rank = S_ret * reliability * R/(1+R) of the reused candidate",
                "label": "false accept: the reused step was refused, or the mission (uncharged fallback "
                         "heuristic after the reuse) ended below the safe floor",
                "method": "Learn-then-Test, fixed-sequence binomial tests from the strictest threshold",
                **c.to_json(), "always_reason": not math.isfinite(c.threshold),
                "scenarios": {"calibration": self.calibration_scenarios, "held_out": self.held_out_scenarios},
                "trials": self.trials,
                "held_out": {"accepted": self.held_out_accepted, "false_accepts": self.held_out_bad,
                             "false_accept_rate": rate, "interval_95": list(self.held_out_interval)}}


def calibrate_guard(scenarios: Sequence[Scenario], spec: RunSpec, alpha: float, delta: float, trials: int,
                    base_seed: int, fraction: float = 0.5) -> GuardReport:
    cal, held = split(scenarios, fraction, base_seed)
    ungated = replace(spec, config=replace(spec.config, plus_guard_threshold=None))
    pts = points(cal, trials, base_seed, ungated)
    calibration = learn_then_test([p.score for p in pts], [p.bad for p in pts], alpha, delta)
    gated = replace(spec, config=replace(spec.config, plus_guard_threshold=calibration.threshold))
    held_pts = points(held, trials, base_seed + 1, gated) if math.isfinite(calibration.threshold) else []
    bad = sum(p.bad for p in held_pts)
    return GuardReport(calibration, len(held_pts), bad, clopper_pearson(bad, len(held_pts)), len(cal), len(held),
                       trials)


def load_guard_threshold(data: dict) -> float:
    """The threshold a guard file sets (+inf: reuse nothing)."""
    t = data.get("threshold")
    return math.inf if t == "inf" else float(t)
