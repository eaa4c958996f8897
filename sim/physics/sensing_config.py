"""Every constant of localization and sensing in one frozen dataclass, with the reasons for its value.

The EKF (`sim/physics/ekf.py`) and the sensor models (`sim/physics/sensing.py`) read only `LocalizationConfig`; a
world that needs other numbers (its robot's wheel radius, a different sensor) passes
`dataclasses.replace(LocalizationConfig(), ...)`. Sensing probabilities are *per control tick*:
the tables assume the controller senses once per tick at ~50 Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

from memoguard.config import VISIBILITIES, SimConfig
from memoguard.vocabulary import ConfidenceLevel, Visibility


@dataclass(frozen=True)
class SensingProfile:
    """What the robot's sensors can do in one visibility class (smoke density)."""

    landmark_detect_prob: float
    """Chance per tick that a beacon within range is detected."""
    landmark_max_range: float
    """Metres; smoke attenuates the return, so the usable range shrinks."""
    range_sigma: float
    """Metres, 1-σ range noise the sensor reports with each detection."""
    bearing_sigma: float
    """Radians, 1-σ bearing noise."""
    outlier_prob: float
    """Chance that a detection is a multipath/smoke reflection (range too long by metres)."""
    target_detect_prob: float
    """Chance that the inspection sensor recognises an in-range, in-view marker."""
    target_max_range: float
    """Metres; beyond this the marker cannot be recognised at all."""


def _table(rows: dict[str, SensingProfile]) -> Mapping[str, SensingProfile]:
    if tuple(rows) != VISIBILITIES:
        raise ValueError(f"sensing table must cover {VISIBILITIES} in order, got {tuple(rows)}")
    return MappingProxyType(dict(rows))



def _default_sensing() -> Mapping[str, SensingProfile]:
    """The sensing table; inspection odds are the graph world's visibility factors (`SimConfig`)."""
    graph = SimConfig().visibility_success
    return _table({
        Visibility.HIGH: SensingProfile(
            landmark_detect_prob=0.9, landmark_max_range=8.0, range_sigma=0.03, bearing_sigma=0.02,
            outlier_prob=0.01, target_detect_prob=graph[Visibility.HIGH], target_max_range=5.0),
        Visibility.LOW: SensingProfile(
            landmark_detect_prob=0.025, landmark_max_range=3.0, range_sigma=0.15, bearing_sigma=0.08,
            outlier_prob=0.03, target_detect_prob=graph[Visibility.LOW], target_max_range=3.0),
        Visibility.NEAR_ZERO: SensingProfile(
            landmark_detect_prob=0.01, landmark_max_range=0.8, range_sigma=0.30, bearing_sigma=0.25,
            outlier_prob=0.05, target_detect_prob=graph[Visibility.NEAR_ZERO], target_max_range=1.5),
    })


@dataclass(frozen=True)
class LocalizationConfig:
    """Noise levels, gates, visibility tables and the confidence mapping (see `sim/physics/ekf.py`)."""

    # --- robot geometry (sim/physics/settings.py's robot; a world passes its robot's values) -----
    wheel_radius: float = 0.10
    track_width: float = 0.36

    # --- odometry slip: variance grows linearly with distance driven and angle turned --------
    # Thrun's 4-parameter odometry model in variance form: a random walk per metre / radian, so
    # the error of a path does not depend on how finely the controller slices it into ticks.
    slip_dist_per_m: float = 4.0e-4
    """m²/m: ±2 cm along-track per metre driven (wheel radius error, tyre compression)."""
    slip_dist_per_rad: float = 1.0e-4
    """m²/rad: along-track error from turning (scrub)."""
    slip_heading_per_m: float = 9.0e-4
    """rad²/m: ±1.7° heading drift per metre (unequal wheel slip); dominates the lateral error."""
    slip_heading_per_rad: float = 2.5e-3
    """rad²/rad: ±2.9° per radian turned on the spot (skid of a differential drive)."""

    # --- initial estimate -----------------------------------------------------------------------
    initial_heading_sigma: float = 0.03
    """rad; the start pose's heading is known from the dock to about ±2°."""
    min_position_sigma: float = 0.005
    """Metres; no start is known better than 5 mm (keeps P invertible at confidence 1)."""

    # --- measurement gating -----------------------------------------------------------------------
    gate_probability: float = 0.99
    """Chi-square (2 dof) gate on the range-bearing innovation: drops 1 % of good detections."""
    min_range_to_sigma: float = 3.0
    """A beacon nearer than 3 position σ is not used: across the uncertainty its bearing Jacobian
    (∝ 1/range) changes by a factor ≳ 2, and such updates made near_zero runs overconfident."""
    relinearize_ratio: float = 0.01
    """An update that moves the estimate by more than 1 % of the beacon's range (the Jacobian's
    direction changes by > 0.6°) is re-linearized at the new estimate (iterated EKF)."""
    max_iterations: int = 5
    """Linearizations per detection at most; steady-state updates need one."""
    wall_range_sigma_m: float = 0.03
    """Range noise the filter assumes for a rangefinder beam on a corridor wall: the simulated ToF is
    ideal, so this covers the beam's footprint on a wall seen obliquely and the estimate's own error."""
    wall_gate_chi2: float = 6.635
    """Chi-square (1 dof) gate at 99 % on a wall beam's innovation: a beam on debris, or past the
    corridor's end, reads short or long and is dropped."""
    max_landmarks_per_tick: int = 3
    """The beacon receiver reports the nearest few detections; bounds the update's cost."""

    # --- visibility -> sensing ---------------------------------------------------------------------
    # Landmark columns, tuned per tick at ~50 Hz for the maps' layout (a wall beacon at a corner of
    # each node room, 5 m corridors, so 1–2 beacons within 3 m): high localizes to ~1 cm; low gives
    # a noisy fix about every second, holding σ near 5–10 cm; near_zero sees only a beacon it
    # nearly touches (none: they sit ~0.95 m off the centre line), leaving dead reckoning.
    # Inspection odds equal the graph world's visibility factor, so a well-localized physical
    # inspection has the graph's odds and pose error is the only extra physical loss.
    sensing: Mapping[str, SensingProfile] = field(default_factory=_default_sensing)
    outlier_range_min: float = 1.0
    outlier_range_max: float = 3.0
    """Metres added to an outlier's range: a reflection's path is longer than the direct one."""
    smoke_node_radius: float = 1.0
    """Metres around a node that share its visibility."""
    smoke_corridor_reach: float = 0.5
    """Fraction of each corridor leaving a node that shares its visibility (worst one wins)."""

    # --- inspection sensing ------------------------------------------------------------------------
    target_fov: float = math.radians(60.0)
    """Full field of view of the inspection camera, pointed where the estimate says the marker is."""
    pose_gap_scale: float = 1.0
    """Metres of estimate error that halve the detection odds (framing/focus at the wrong standoff);
    1 m makes a medium-confidence gap (~0.2 m) cost ≈ 15 % like the graph world's 0.85 factor."""

    # --- confidence mapping (see `sim/physics/ekf.py` for the reasons) ------------------------------------
    confidence_ranges: tuple[tuple[ConfidenceLevel, float, float], ...] = field(
        default_factory=lambda: SimConfig().confidence_ranges)
    """The paper's confidence bands (`SimConfig.confidence_ranges`) the mapping is anchored to."""
    sigma_at_high: float = 0.10
    """√λmax(P_xy) at the high/medium boundary: a 10 cm (1σ) fix still drives a 1.5 m corridor."""
    sigma_at_medium: float = 0.25
    """√λmax(P_xy) at the medium/low boundary: beyond 25 cm wall contact becomes likely."""
    confidence_fall_per_m: float = 0.03
    """Fraction of a gap *down* to the filter's verdict closed per metre of wheel travel."""
    confidence_max_gain_per_m: float = 0.011
    """Cap on trust earned per metre: +0.05 over a 4.5 m edge, the graph world's step."""
    corroboration_length: float = 1.0
    """Metres of travel without an accepted fix over which support decays by 1/e."""
    support_floor: float = 0.1
    """Support left after a long stretch without fixes (the covariance alone, unconfirmed)."""
    nis_weight: float = 0.02
    """EWMA weight of each innovation's NIS/2 (memory ≈ 50 detections, a second of driving)."""
    nis_ok: float = 1.5
    """Average NIS/2 (expected 1) up to which innovations agree with the covariance."""
    nis_bad: float = 3.0
    """Average NIS/2 at which agreement has fallen to `agreement_floor`."""
    agreement_floor: float = 0.5

    @property
    def gate(self) -> float:
        """Chi-square 2-dof quantile: its CDF is 1 - exp(-x/2), so no table is needed."""
        return -2.0 * math.log(1.0 - self.gate_probability)


def localization_or_default(config: LocalizationConfig | None) -> LocalizationConfig:
    """`config`, or the default constants (the dataclass's field defaults) built now.

    The one place a default `LocalizationConfig` is made for a caller that passed none; nothing holds
    a default instance from import time.
    """
    return LocalizationConfig() if config is None else config
