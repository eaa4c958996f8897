"""Every constant of the paper's system in one place, with the reference defaults.

`SimConfig` holds the simulator/runtime numbers (spec §2). `Profile` holds the behaviour switches
that distinguish a faithful reproduction of the reference code (`paper`) from the same system with
its defects fixed (`default`). Nothing else in the code base carries a magic number of the paper.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Mapping

from memoguard.errors import MemoGuardError
from memoguard.registry import Registry
from memoguard.vocabulary import ConfidenceLevel, Obstacle, Visibility

BOOTSTRAP = 2000
"""Bootstrap replicates of an interval unless the caller asks for another number (`memoguard.stats`)."""
CONFIDENCE = 0.95
"""Coverage of every interval unless the caller asks for another."""
WILSON_Z = 1.96
"""Normal quantile of a 95 % Wilson interval, as the audit and calibration tables have always used it."""

VISIBILITIES: tuple[Visibility, ...] = tuple(Visibility)
OBSTACLES: tuple[Obstacle, ...] = tuple(Obstacle)
CONFIDENCE_LEVELS: tuple[ConfidenceLevel, ...] = tuple(ConfidenceLevel)
RECOVERY_NODES = ("Base", "Safe_WP")
BASE_NODE = "Base"
SAFE_WAYPOINT = "Safe_WP"


def _frozen(d: dict) -> Mapping:
    return MappingProxyType(dict(d))


def confidence_level(ranges: tuple[tuple[ConfidenceLevel, float, float], ...], confidence: float) -> ConfidenceLevel:
    """The band of `ranges` holding `confidence` (checked in order, bounds inclusive, first hit wins)."""
    for level, lo, hi in ranges:
        if lo <= confidence <= hi:
            return level
    raise MemoGuardError(f"localization_confidence {confidence!r} is outside [0, 1]")


@dataclass(frozen=True)
class SimConfig:
    """Simulator and runtime constants (reference `configs/simulator/config.json` + hard-coded ones)."""

    emergency_floor: float = 10.0
    safe_floor: float = 25.0
    recovery_amount: float = 5.0
    step_reduction: float = 1.0
    visibility_success: Mapping[str, float] = field(
        default_factory=lambda: _frozen({Visibility.HIGH: 1.0, Visibility.LOW: 0.85, Visibility.NEAR_ZERO: 0.65}))
    visibility_recovery_amount: float = 0.05
    visibility_cost: Mapping[str, float] = field(
        default_factory=lambda: _frozen({Visibility.HIGH: 1.0, Visibility.LOW: 1.1, Visibility.NEAR_ZERO: 1.2}))
    obstacle_success: Mapping[str, float] = field(
        default_factory=lambda: _frozen({Obstacle.NONE: 1.0, Obstacle.PARTIAL: 0.80, Obstacle.BLOCKED: 0.0}))
    obstacle_cost: Mapping[str, float] = field(
        default_factory=lambda: _frozen({Obstacle.NONE: 1.0, Obstacle.PARTIAL: 1.2, Obstacle.BLOCKED: 1.0}))
    # Checked in this order, both bounds inclusive, first hit wins (0.85 is high, 0.6 is medium).
    confidence_ranges: tuple[tuple[ConfidenceLevel, float, float], ...] = (
        (ConfidenceLevel.HIGH, 0.85, 1.0), (ConfidenceLevel.MEDIUM, 0.6, 0.85), (ConfidenceLevel.LOW, 0.0, 0.6))
    confidence_change: Mapping[str, float] = field(
        default_factory=lambda: _frozen({Visibility.HIGH: 0.05, Visibility.LOW: -0.02, Visibility.NEAR_ZERO: -0.08}))
    localization_success: Mapping[str, float] = field(
        default_factory=lambda: _frozen(
            {ConfidenceLevel.HIGH: 1.0, ConfidenceLevel.MEDIUM: 0.85, ConfidenceLevel.LOW: 0.7}))
    reasoning_cost: float = 1.0
    retrieval_max_samples: int = 2000
    retrieval_sample_seed: int = 42
    weight_one_step: float = 8.0
    weight_agent_status: float = 2.0
    max_steps: int = 50
    default_inspect_cost: float = 2.0
    # Policy constants (hard-coded in the reference policies).
    threshold_reuse_min_score: float = 0.8
    topk_count_k: int = 10
    guard_min_score: float = 0.8
    guard_topology_threshold: float = 0.6
    guard_outcome_threshold: float = 0.6
    guard_resource_threshold: float = 0.3
    guard_top_k: int = 1
    reasoning_margin_factor: float = 1.5
    required_battery_cap: float = 100.0
    # MemoGuard+ (memoguard/guard_plus.py); not paper constants. The contracts' thresholds are MemoGuard's.
    plus_top_k: int = 10
    """Candidates validated per decision. Measured on the reference traps (5 trials, README MemoGuard+):
    calls fall 7.95 / 6.25 / 5.75 / 5.26 / 4.96 at k = 1 / 3 / 5 / 10 / 20 with the same mission success;
    at 20 safety violations start to rise (11.6 → 11.8 %), so 10."""
    plus_min_score: float = 0.8
    """Retrieval floor: MemoGuard's, so that any difference comes from validation, not from looser retrieval."""
    plus_prior_successes: float = 1.0
    plus_prior_failures: float = 1.0
    """Beta(1, 1) prior of the reliability estimate: a memory without evidence counts as a coin flip."""
    plus_demote_min_failures: int = 3
    """A memory is demoted once its reuse record is evidence as strong as this many straight failed
    reuses (exact binomial p-value ≤ (1 − q)^m, q = `plus_demote_max_rate`) ..."""
    plus_demote_max_rate: float = 0.5
    """... that its step keeps its promise less than this share of the time: a memory whose reuse always
    fails is demoted after exactly `plus_demote_min_failures` reuses (p = 0.125), one that works half the
    time never, and 2 kept of 5 is not yet evidence (p = 0.5)."""
    plus_repair: bool = True
    """Re-route a candidate that fails only on its hop (resource, or a blocked remembered corridor)."""
    plus_retain_recharge: bool = True
    """Keep the fallback's recharge decision (wait at the charger / retreat to it) as an episode memory,
    re-validated every step by the recharge-purpose contract, instead of asking the fallback again."""
    plus_guard_threshold: float | None = None
    """Calibrated acceptance threshold on the ranking score (`memoguard memory calibrate-guard`); None:
    no guard beyond the contracts; +inf: no threshold met α, so always reason."""
    plus_guard_delta: float = 0.1
    """Learn-then-Test: the false-accept bound holds with probability ≥ 1 − δ over the calibration set."""
    plus_guard_start: float = 0.3
    """Share of the calibration points the strictest tested threshold accepts. The fixed sequence stops at
    its first failed test, and its bound covers a held-out measurement (half the effective sample): from
    the top 5 % (~50 points) two bad points end it; about 100 effective points are needed to reject at
    α = 0.10 with a false-accept rate near 6 % (the top third of the reference traps' reuses)."""
    plus_guard_rounds: int = 3
    """Fixed-point rounds of guard calibration: re-label on trajectories run *with* the candidate
    threshold (the guard changes the states later reuses happen in) and step one grid threshold stricter
    while the re-labelled points fail the test; no pass within this many rounds: always reason."""
    # Path-risk similarity weights (outbound vs return; risk vs cost inside a segment).
    path_outbound_weight: float = 0.6
    path_return_weight: float = 0.4
    segment_risk_weight: float = 0.7
    segment_cost_weight: float = 0.3
    # The paper's per-call fallback cost of llama3.2:3b on a Jetson AGX Xavier.
    llm_call_latency_s: float = 0.922
    llm_call_energy_j: float = 9.288
    # Scenario filter band (inclusive).
    filter_min_success: float = 0.05
    filter_max_success: float = 0.95

    def confidence_level(self, confidence: float) -> ConfidenceLevel:
        return confidence_level(self.confidence_ranges, confidence)

    def localization_factor(self, confidence: float) -> float:
        return self.localization_success[self.confidence_level(confidence)]

    # The one cost formula of the graph model (spec §8.3/§8.4): worlds, planner and contracts use it.
    def edge_cost(self, battery_cost: float, visibility: str, obstacle: str) -> float:
        """Battery units of one attempt to cross a corridor, leaving a node of `visibility`."""
        return battery_cost * self.visibility_cost[visibility] * self.obstacle_cost[obstacle]

    def inspection_cost(self, inspect_cost: float, visibility: str) -> float:
        """Battery units of one inspection attempt at a node of `visibility`."""
        return inspect_cost * self.visibility_cost[visibility]


@dataclass(frozen=True)
class Profile:
    """Behaviour switches. `paper` mirrors the reference code's oddities (spec §19.2); `default` fixes them."""

    name: str
    battery_capacity: float | None
    """Upper cap on the battery (None: uncapped, waiting can push it past 100)."""
    charge_oracle_waits: bool
    """Reference bug: the oracle's waits carry a truthy reasoning field and are charged."""
    keep_invalid_transition: bool
    """Keep the `invalid_transition` failure reason for a move to a non-adjacent node."""
    hash_order_recovery_ties: bool
    """Break Base/Safe_WP ties in the abort planner by Python set order (reference) instead of by name."""
    retrieval_sample: int | None
    """Random subsample of the bank visible to retrieval (reference 2,000), None for the full bank."""
    wait_contract: bool
    """A remembered wait is valid only where it still recharges towards the mission's battery need."""
    guard_round_trip: bool
    """MemoGuard's resource contract prices the memory's action plus the return leg, not one way only."""
    guard_holds_fallback_route: bool
    """MemoGuard and MemoGuard+ refuse a remembered hop back across a corridor their fallback drove the other way in
    the same mission phase: the guard and its fallback judge affordability and goals differently, and
    without this they can hand the robot back and forth between two nodes until the step cap."""


PAPER = Profile(
    name="paper", battery_capacity=None, charge_oracle_waits=True, keep_invalid_transition=False,
    hash_order_recovery_ties=True, retrieval_sample=2000, wait_contract=False, guard_round_trip=False,
    guard_holds_fallback_route=False)

DEFAULT = replace(
    PAPER, name="default", battery_capacity=100.0, charge_oracle_waits=False,
    keep_invalid_transition=True, hash_order_recovery_ties=False, retrieval_sample=None,
    wait_contract=True, guard_round_trip=True, guard_holds_fallback_route=True)

PROFILES: Registry[Profile] = Registry("profile")
"""Behaviour profiles by name; plug-ins register under the entry-point group `memoguard.profiles`."""
for _profile in (PAPER, DEFAULT):
    PROFILES.register(_profile.name, _profile)


def register_profile(profile: Profile) -> Profile:
    return PROFILES.register(profile.name, profile)


def profile_named(name: str) -> Profile:
    return PROFILES.get(name)


@dataclass(frozen=True)
class AuditConfig:
    """How the physical contract audit (`sim.eval.audit`) estimates what it cannot count directly."""

    false_reject_samples: int = 20
    """Rejected memories replayed counterfactually per audit: a physical trial is ~3–4 s, so the
    false-reject estimate costs about this many trials."""
    false_reject_seed: int = 0
    """Seed of the sample of rejections to replay (same seed, same sample, same audit.json)."""
    interval_z: float = WILSON_Z
    """Normal quantile of the audit's Wilson score intervals (1.96: 95 %)."""
