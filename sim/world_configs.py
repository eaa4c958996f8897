"""Each world's own configuration — what a sweep can vary per world — importable without MuJoCo.

The graph world has none beyond the paper's `SimConfig`. The physical world's is three frozen
dataclasses: the physics (`PhysicsConfig`), the sensors and EKF (`LocalizationConfig`) and how
graph-level step semantics become physical (`PhysicalStepConfig`). `--world-config FILE` sets any of
them by a TOML table per part (`[physics]`, `[localization]`, `[step]`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from memoguard.sim.physics_config import PhysicsConfig
from memoguard.sim.sensing_config import LocalizationConfig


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
    calibration_trials: int = 1
    calibration_seed: int = 0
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
