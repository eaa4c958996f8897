"""Each world's own configuration — what a sweep can vary per world — importable without MuJoCo.

The graph world's is its transition model (`GraphWorldConfig`: success and energy per obstacle ×
visibility, confidence change per visibility; the paper's `SimConfig` values by default), set by a
TOML table of its fields or by a measured graph-parameters file (read by `sim.worlds.graph_params`, measured by `sim.eval.graph_calibration`). The
physical world's is three frozen
dataclasses: the physics (`PhysicsConfig`), the sensors and EKF (`LocalizationConfig`) and how
graph-level step semantics become physical (`PhysicalStepConfig`). `--world-config FILE` sets any of
them by a TOML table per part (`[physics]`, `[localization]`, `[step]`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Mapping

from memoguard.sim.physics.settings import CALIBRATION_SEED, CALIBRATION_TRIALS, PhysicsConfig
from memoguard.sim.physics.sensing_config import LocalizationConfig

if TYPE_CHECKING:
    from memoguard.config import SimConfig


@dataclass(frozen=True)
class PhysicalStepConfig:
    """How graph-level step semantics become physical."""

    camera_power_w: float = 14.0
    """Inspection camera + lights. With the 2 W hotel load over `scan_s` it spends ~2 units (the
    paper's inspect cost of 2) in clear air."""
    scan_s: float = 10.0
    """Base duration of an inspection scan; smoke lengthens it by the graph's visibility cost factor."""
    scan_attempts: int = 2
    """Scans of one inspect_target step at most: a scan that misses the marker (smoke, a poor aim) is
    re-aimed and repeated once before the step reports inspection_failed; each scan costs its energy."""
    calibration_trials: int = CALIBRATION_TRIALS
    calibration_seed: int = CALIBRATION_SEED
    target_marker_inset: float = 0.8
    """The inspection marker hangs on the room's +y wall, at this fraction of the half room size
    from the node centre (within every visibility's camera range)."""
    blocked_after_failures: int = 2
    """Failed crossings of a corridor (no passage found, stuck, timeout) before the supervisor's map
    marks it blocked, when no full-width obstacle was seen: one misjudgement is not evidence."""
    sample_every_ticks: int = 1
    """Keep every k-th 50 Hz control tick for recordings (1: all; the recorder thins to <= 50 Hz)."""


@dataclass(frozen=True)
class PhysicalWorldConfig:
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    localization: LocalizationConfig = field(default_factory=LocalizationConfig)
    step: PhysicalStepConfig = field(default_factory=PhysicalStepConfig)


def _paper() -> "SimConfig":
    from memoguard.config import SimConfig
    return SimConfig()


def _per_obstacle(table: Mapping[str, float]) -> Mapping[str, Mapping[str, float]]:
    """A per-obstacle factor as the same factor at every visibility."""
    from memoguard.config import OBSTACLES, VISIBILITIES
    return MappingProxyType({o: MappingProxyType({v: table[o] for v in VISIBILITIES}) for o in OBSTACLES})


@dataclass(frozen=True)
class GraphWorldConfig:
    """The graph world's transition model: what a move or an inspection does, per obstacle × visibility.

    The defaults are the paper's (`SimConfig`), so a graph world without settings runs exactly as the
    paper's. Only the world's dynamics read this; the supervisor (planner, contracts, memory scores)
    keeps believing `SimConfig`, so a calibrated world is the *real* world the paper's beliefs meet.

    A crossing of a corridor with obstacle state `o`, leaving a node of visibility `v`, succeeds with
    probability `visibility_success[v] × obstacle_success[o][v] × SimConfig.localization_factor(confidence)`
    and costs `battery_cost × visibility_cost[v] × obstacle_cost[o][v]`: the per-cell tables are
    factored as the clear corridor's value at that visibility times the obstacle's factor at it (the
    paper's factor does not depend on visibility). The factoring keeps the paper's arithmetic exactly
    (same floats, same draws) and says what a wait's visibility bonus raises: `visibility_success[v]`
    (capped at 1). The localization factor stays on top — `SimConfig`'s, or the measured
    `crossing_localization_success` per confidence level when set —: a calibrated cell is the success
    of a well-localized robot. `confidence_change[v]` is added to the confidence after every
    step ending at a node of visibility `v` (`idle_confidence_change[v]` instead after a step that drives
    nothing, when set). An inspection succeeds with `inspection_success[v]` × the
    localization factor and costs `inspect_cost × inspection_cost[v]`. A fallback call draws
    `reasoning_cost` units (`charger_reasoning_cost` at the Safe_WP charger, when set). `source` names
    where the numbers come from: "paper", or the graph-parameters file's model hash (`sim.eval.graph_calibration`).
    """

    visibility_success: Mapping[str, float] = field(default_factory=lambda: _paper().visibility_success)
    obstacle_success: Mapping[str, Mapping[str, float]] = field(
        default_factory=lambda: _per_obstacle(_paper().obstacle_success))
    visibility_cost: Mapping[str, float] = field(default_factory=lambda: _paper().visibility_cost)
    obstacle_cost: Mapping[str, Mapping[str, float]] = field(
        default_factory=lambda: _per_obstacle(_paper().obstacle_cost))
    confidence_change: Mapping[str, float] = field(default_factory=lambda: _paper().confidence_change)
    inspection_success: Mapping[str, float] = field(default_factory=lambda: _paper().visibility_success)
    inspection_cost: Mapping[str, float] = field(default_factory=lambda: _paper().visibility_cost)
    reasoning_cost: float = field(default_factory=lambda: _paper().reasoning_cost)
    """Battery units one fallback call draws (the paper's flat 1.0; measured: the robot idling through
    the call's latency while its computer spends the call's energy, `sim.eval.graph_calibration`)."""
    idle_confidence_change: Mapping[str, float] | None = None
    """Confidence change of a step that drives nothing (wait, inspection, a refused command), per
    visibility of the node; None: `confidence_change`, as the paper (which changes it after every
    step). The physical EKF only moves while the robot drives: measured, it is 0."""
    crossing_localization_success: Mapping[str, float] | None = None
    """Factor on a crossing's success by the confidence level before it (high/medium/low); None:
    `SimConfig.localization_success`, as the paper. Inspections keep `SimConfig`'s."""
    charger_reasoning_cost: float | None = None
    """Battery units of a call made at the Safe_WP charger, where the pad charges through the call's
    latency (negative: the call's idle time puts back more than the call spends); None: `reasoning_cost`
    everywhere, as in the paper (whose graph has no pad)."""
    source: str = "paper"

    def __post_init__(self) -> None:
        from memoguard.config import OBSTACLES, VISIBILITIES
        for name in ("visibility_success", "visibility_cost", "confidence_change", "inspection_success",
                     "inspection_cost", "obstacle_success", "obstacle_cost"):
            table = getattr(self, name)
            rows = {o: table[o] for o in OBSTACLES} if name.startswith("obstacle") else {"": table}
            for o, row in rows.items():
                where = f"{name}.{o}" if o else name
                missing = [v for v in VISIBILITIES if v not in row]
                if missing:
                    raise ValueError(f"{where}: no value for visibility {missing[0]!r}")
                bad = [v for v in VISIBILITIES if not math.isfinite(row[v])
                       or (name != "confidence_change" and row[v] < 0)]
                if bad:
                    raise ValueError(f"{where}.{bad[0]}: {row[bad[0]]!r} must be a finite number >= 0")
        if self.idle_confidence_change is not None:
            row = self.idle_confidence_change
            if not isinstance(row, Mapping) or any(v not in row for v in VISIBILITIES):
                raise ValueError(f"idle_confidence_change: expected a number per visibility, got {row!r}")
            bad = [v for v in VISIBILITIES if isinstance(row[v], bool) or not isinstance(row[v], (int, float))
                   or not math.isfinite(row[v])]
            if bad:
                raise ValueError(f"idle_confidence_change.{bad[0]}: {row[bad[0]]!r} must be a finite number")
        if self.crossing_localization_success is not None:
            from memoguard.config import CONFIDENCE_LEVELS
            row = self.crossing_localization_success
            if not isinstance(row, Mapping) or any(c not in row for c in CONFIDENCE_LEVELS):
                raise ValueError(f"crossing_localization_success: expected a number per confidence level "
                                 f"({', '.join(CONFIDENCE_LEVELS)}), got {row!r}")
            bad = [c for c in CONFIDENCE_LEVELS if isinstance(row[c], bool) or not isinstance(row[c], (int, float))
                   or not 0.0 <= row[c] <= 1.0]
            if bad:
                raise ValueError(f"crossing_localization_success.{bad[0]}: {row[bad[0]]!r} must be in [0, 1]")
        for name, value, lo in (("reasoning_cost", self.reasoning_cost, 0.0),
                                ("charger_reasoning_cost", self.charger_reasoning_cost, None)):
            if name == "charger_reasoning_cost" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (
                    lo is not None and value < lo):
                raise ValueError(f"{name}: {value!r} must be a finite number{'' if lo is None else ' >= 0'}")

    @classmethod
    def from_sim_config(cls, config: "SimConfig", source: str = "paper") -> "GraphWorldConfig":
        """The transition model `config` describes (the defaults: `SimConfig()`'s)."""
        return cls(visibility_success=config.visibility_success, obstacle_success=_per_obstacle(config.obstacle_success),
                   visibility_cost=config.visibility_cost, obstacle_cost=_per_obstacle(config.obstacle_cost),
                   confidence_change=config.confidence_change, inspection_success=config.visibility_success,
                   inspection_cost=config.visibility_cost, reasoning_cost=config.reasoning_cost, source=source)

    def crossing_success(self, obstacle: str, visibility: str) -> float:
        """P(a crossing succeeds | obstacle, source visibility) before the localization factor."""
        return min(1.0, self.visibility_success[visibility] * self.obstacle_success[obstacle][visibility])

    def energy_multiplier(self, obstacle: str, visibility: str) -> float:
        """Units of one crossing attempt per unit of the edge's battery cost."""
        return self.visibility_cost[visibility] * self.obstacle_cost[obstacle][visibility]

    def confidence_change_after(self, visibility: str, drove: bool) -> float:
        """Confidence change of a step ending at a node of `visibility`; `drove`: it attempted a crossing."""
        if drove or self.idle_confidence_change is None:
            return self.confidence_change[visibility]
        return self.idle_confidence_change[visibility]

    def crossing_localization(self, config: "SimConfig", confidence: float) -> float:
        """The localization factor of a crossing at `confidence` (`config`'s unless measured)."""
        if self.crossing_localization_success is None:
            return config.localization_factor(confidence)
        return self.crossing_localization_success[config.confidence_level(confidence)]

    def call_cost(self, node: str) -> float:
        """Battery units of one fallback call made at `node` (before the step's action)."""
        from memoguard.config import SAFE_WAYPOINT
        if node == SAFE_WAYPOINT and self.charger_reasoning_cost is not None:
            return self.charger_reasoning_cost
        return self.reasoning_cost
