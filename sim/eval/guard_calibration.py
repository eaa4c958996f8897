"""Calibrating MemoGuard+'s acceptance threshold: counterfactual labels, Learn-then-Test, held-out check.

1. Split the scenarios by their clean source (so a trap's siblings never straddle the split) into a
   calibration and a held-out part.
2. Run MemoGuard+ on the calibration part. One decision at which it reused a memory (a candidate
   passed the contracts), drawn uniformly from the trial's reuses with a seed of the trial, is the
   trial's calibration point, with the candidate's rank as its score: one point per trial, because
   the reuses of one trial share its battery history and are far from exchangeable (with every reuse
   as a point the held-out rate exceeded the certified bound).
3. Label each point by two counterfactual rollouts with the same seed. *Reuse*: MemoGuard+ up to and
   including that reuse, then the fallback heuristic (uncharged) for the rest of the mission; it
   *breaches* the contracts' promise (an executable hop; a battery that stays above the floor on the
   way it commits to) if the world refused the step or the mission ended below the safe floor.
   *Defer*: the same up to the step before, the fallback deciding from that step on — what rejecting
   the memory would have done. The reuse is a *false accept* if it breaches and deferring does not:
   the guard decides between accepting and deferring, so what it must bound is the harm of accepting.
   (Breach alone is the wrong label: on the reference traps 303 of 316 breaching reuses breach when
   deferred too — the mission was lost whatever the robot did at that step — so no score of the
   memory can separate them, and no threshold certified α = 0.05 with it.)
4. Points of one clean source are not independent either (one map, three traps, every trial): the
   source is the cluster, and `conformal.cluster_learn_then_test` picks the threshold with the
   cluster-level test on the effective sample, its bound covering the rate the held-out part (as
   many clusters as its share of the sources) will measure. The strictest tested threshold accepts
   `plus_guard_start` of the points.
5. Fixed point: the threshold changes the trajectories it is measured on (a refused reuse sends the
   robot elsewhere, and later reuses happen in other states). So the calibration part is run again
   *with* the threshold, new points drawn and labelled, and the test repeated on them; while it fails,
   the next stricter grid threshold is tried (`plus_guard_rounds` rounds at most, else always reason).
6. Then MemoGuard+ runs with the threshold on the held-out part and its reuses are labelled the same
   way: the measured false-accept rate, with its exact interval over points and the effective-sample
   interval over clusters.
"""

from __future__ import annotations

import hashlib
import math
import random
from dataclasses import dataclass, replace
from typing import Sequence

from memoguard.conformal import (Calibration, clopper_pearson, cluster_counts, cluster_learn_then_test, cluster_test,
                                 effective_size, intraclass_correlation, threshold_grid)
from memoguard.config import SimConfig
from memoguard.policies import Decision, Policy, Runtime, make_policy
from memoguard.sim.worlds.runner import run_episode, trial_seed
from memoguard.sim.eval.runspec import RunSpec, build_runtime, make_world
from memoguard.sim.scenarios.scenario import Scenario
from memoguard.sim.worlds.world import World
from memoguard.stats import CONFIDENCE
from memoguard.vocabulary import REFUSED_REASONS, DecisionSource

POLICY = "memo_guard_plus"
CONTINUATION = "oracle"
"""The planner heuristic without call costs: a competent continuation that does not pay for its own
thinking in battery, so a violation is the reuse's doing, not the continuation's."""


@dataclass(frozen=True)
class Point:
    """One reuse in a calibration trial: where, its score, and whether its counterfactual broke a contract."""

    scenario: str
    source: str
    """Its clean source: the cluster."""
    trial: int
    step: int
    score: float
    resource_margin: float
    bad: bool
    """A false accept: the reuse breached the contracts' promise and deferring would not have."""
    breach: bool
    """The reuse breached the promise, whether or not deferring would have (the mission's own risk too)."""


def source_of(s: Scenario) -> str:
    return s.trap.source_id if s.trap else s.id


def split(scenarios: Sequence[Scenario], fraction: float, seed: int) -> tuple[list[Scenario], list[Scenario]]:
    """(calibration, held-out) by a hash of the clean source id: stable, and siblings stay together."""
    cal, held = [], []
    for s in scenarios:
        source = source_of(s)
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


def _breaches(world: World, runtime: Runtime, scenario: Scenario, seed: int, step: int, until: int,
              config: SimConfig) -> bool:
    """Whether MemoGuard+ up to step `until`, then the fallback, has step `step` refused or ends below the floor."""
    result = run_episode(world, _Counterfactual(runtime, until), scenario, seed)  # type: ignore[arg-type]
    if step < len(result.steps):
        forced = result.steps[step].execution
        if not forced.success and forced.failure_reason in REFUSED_REASONS:
            return True
    return result.final_state.battery < config.safe_floor


def _label(world: World, runtime: Runtime, scenario: Scenario, seed: int, step: int,
           config: SimConfig) -> tuple[bool, bool]:
    """(false accept, breach) of the reuse at `step` (module doc, step 3)."""
    breach = _breaches(world, runtime, scenario, seed, step, step, config)
    return breach and not _breaches(world, runtime, scenario, seed, step, step - 1, config), breach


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
            out.append(Point(s.id, source_of(s), t, rec.step, chosen.rank, chosen.verdict.check("resource_trajectory").score,
                             *_label(world, runtime, s, seed, rec.step, spec.config)))
    return out


def _counts(pts: Sequence[Point], threshold: float) -> list[tuple[int, int]]:
    return cluster_counts([p.score for p in pts], [p.bad for p in pts], [p.source for p in pts], threshold)


def effective_interval(counts: Sequence[tuple[int, int]], confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Clopper–Pearson on the effective sample of clustered counts (`conformal.effective_size`)."""
    n, k = sum(a for a, _ in counts), sum(b for _, b in counts)
    if n == 0:
        return 0.0, 1.0
    n_eff = max(1, math.floor(effective_size(counts, intraclass_correlation(counts))))
    return clopper_pearson(round(k / n * n_eff), n_eff, confidence)


@dataclass(frozen=True)
class Round:
    """One fixed-point round: the candidate threshold, re-measured on trajectories run with it."""

    threshold: float
    points: int
    bad: int
    p_value: float
    bound: float

    def to_json(self) -> dict:
        return {"threshold": self.threshold, "points": self.points, "bad": self.bad, "p_value": self.p_value,
                "far_upper_bound": self.bound}


@dataclass(frozen=True)
class GuardReport:
    calibration: Calibration
    held_out_accepted: int
    held_out_bad: int
    held_out_interval: tuple[float, float]
    held_out_cluster_interval: tuple[float, float]
    calibration_scenarios: int
    held_out_scenarios: int
    held_out_clusters: int
    trials: int
    ungated: Calibration
    """The threshold picked on points of trajectories run without a guard (the fixed point's start)."""
    rounds: tuple[Round, ...] = ()
    held_out_breaches: int = 0
    """Held-out reuses that breached the promise, false accepts or not (deferring breached as well)."""

    def to_json(self) -> dict:
        c = self.calibration
        rate = self.held_out_bad / self.held_out_accepted if self.held_out_accepted else None
        rounds = [{**r.to_json(), "passed": r.p_value <= c.delta} for r in self.rounds]
        return {"format": "memoguard.guard", "version": 3, "policy": POLICY,
                "score": "MemoGuard+ rank = S_ret * reliability * R/(1+R) of the reused candidate",
                "label": "false accept: the reuse breached the contracts' promise (its step refused, or the mission "
                         "with the uncharged fallback heuristic after it ended below the safe floor) and deferring "
                         "to that heuristic at the same step, same seed, would not have",
                "method": "Learn-then-Test over clean-source clusters: fixed-sequence exact binomial tests on the "
                          "effective sample (Korn-Graubard / Kish design effect), bound covering the held-out measurement; threshold "
                          "re-tested on trajectories run with it (fixed point)",
                **c.to_json(), "always_reason": not math.isfinite(c.threshold),
                "ungated": self.ungated.to_json(), "rounds": rounds,
                "scenarios": {"calibration": self.calibration_scenarios, "held_out": self.held_out_scenarios},
                "trials": self.trials,
                "held_out": {"accepted": self.held_out_accepted, "false_accepts": self.held_out_bad,
                             "breaches": self.held_out_breaches,
                             "clusters": self.held_out_clusters, "false_accept_rate": rate,
                             "interval_95": list(self.held_out_interval),
                             "cluster_interval_95": list(self.held_out_cluster_interval)}}


def calibrate_guard(scenarios: Sequence[Scenario], spec: RunSpec, alpha: float, delta: float, trials: int,
                    base_seed: int, fraction: float = 0.5) -> GuardReport:
    """Module doc, steps 1–6: seeds base (calibration), base + 1 (held out), base + 2 + r (round r)."""
    config = spec.config
    cal, held = split(scenarios, fraction, base_seed)
    ratio = len({source_of(s) for s in held}) / max(1, len({source_of(s) for s in cal}))

    def run(part: Sequence[Scenario], seed: int, threshold: float | None) -> list[Point]:
        return points(part, trials, seed, replace(spec, config=replace(config, plus_guard_threshold=threshold)))

    pts = run(cal, base_seed, None)
    scores = [p.score for p in pts]
    ungated = cluster_learn_then_test(scores, [p.bad for p in pts], [p.source for p in pts], alpha, delta,
                                      start=config.plus_guard_start, held_out_ratio=ratio)
    grid = threshold_grid(scores, alpha, delta, start=config.plus_guard_start)
    calibration, rounds, lam = ungated, [], ungated.threshold
    while math.isfinite(lam):
        if len(rounds) == config.plus_guard_rounds:
            lam = math.inf
            break
        again = run(cal, base_seed + 2 + len(rounds), lam)
        counts = _counts(again, lam)
        icc = intraclass_correlation(counts)
        p, bound, _, _ = cluster_test(counts, alpha, delta, ratio, icc) if again else (1.0, 1.0, 0, 0)
        rounds.append(Round(lam, len(again), sum(q.bad for q in again), p, bound))
        if p <= delta:
            calibration = Calibration(lam, alpha, delta, len(again), len(again), rounds[-1].bad, p, bound,
                                      len({q.source for q in again}), icc)
            break
        lam = min((g for g in grid if g > lam), default=math.inf)
    if not math.isfinite(lam):
        calibration = replace(ungated, threshold=math.inf, accepted=0, bad=0, p_value=1.0, bound=1.0)
    held_pts = run(held, base_seed + 1, lam) if math.isfinite(lam) else []
    bad = sum(p.bad for p in held_pts)
    return GuardReport(calibration, len(held_pts), bad, clopper_pearson(bad, len(held_pts)),
                       effective_interval(_counts(held_pts, -math.inf)), len(cal), len(held),
                       len({p.source for p in held_pts}), trials, ungated, tuple(rounds),
                       sum(p.breach for p in held_pts))


def load_guard_threshold(data: dict) -> float:
    """The threshold a guard file sets (+inf: reuse nothing)."""
    t = data.get("threshold")
    return math.inf if t == "inf" else float(t)
