"""Failing and recovering an approach: when it has failed (blocked, no passage, stuck after backing off
to unstick), and the Nav2-style recovery that re-approaches a bounded number of times before the edge
is given up and the robot backs out to its source room."""

from __future__ import annotations

import math
from typing import Protocol

from memoguard.sim.physics.drive_control import WheelController, turn_rate
from memoguard.sim.physics.drive_map import DebrisMap
from memoguard.sim.physics.drive_outcome import DriveOutcome
from memoguard.sim.physics.drive_plan import Leg
from memoguard.sim.physics.sensing import wrap_angle
from memoguard.sim.physics.settings import PhysicsConfig


class StallMonitor:
    """One approach's failure detection. Blocked: no feasible path, stopped in front of it long enough
    to have mapped it well. Stuck: commanded forward without progress along the corridor over the
    window; the first `attempts` times the robot backs off for `unstick_reverse_s` instead."""

    def __init__(self, cfg: PhysicsConfig, attempts: int, now: float):
        self.cfg, self.attempts = cfg, attempts
        self.reverse_until = self.blocked_since = -1.0
        self.ref_s, self.ref_t = -math.inf, now

    def reversing(self, now: float) -> bool:
        """Backing off to unstick (pulling forward when the leg is driven in reverse)."""
        return now < self.reverse_until

    def check(self, now: float, s: float, gap: float | None, v_goal: float, leg: Leg) -> DriveOutcome | None:
        """This tick's verdict at `s` along `leg` with the planner's `gap`: the failure, or None to go on."""
        return self._blocked(now, s, gap, leg) or self._stuck(now, s, v_goal)

    def _blocked(self, now: float, s: float, gap: float | None, leg: Leg) -> DriveOutcome | None:
        cfg = self.cfg
        if gap is not None and gap < cfg.blocked_stop_distance_m + cfg.plan_slice_m:
            if self.blocked_since < 0:
                self.blocked_since = now
            elif now - self.blocked_since >= cfg.blocked_confirm_s:
                spans = leg.spans_width(s, s + gap + cfg.plan_slice_m)
                return DriveOutcome.BLOCKED if spans else DriveOutcome.NO_PASSAGE
        else:
            self.blocked_since = -1.0
        return None

    def _stuck(self, now: float, s: float, v_goal: float) -> DriveOutcome | None:
        cfg = self.cfg
        if s > self.ref_s + cfg.stuck_min_progress_m or v_goal <= cfg.creep_speed_mps or now < self.reverse_until:
            self.ref_s, self.ref_t = s, now
        elif now - self.ref_t > cfg.stuck_window_s:
            if self.attempts <= 0:
                return DriveOutcome.STUCK
            self.attempts -= 1
            self.reverse_until = now + cfg.unstick_reverse_s
        return None


class Drivable(Protocol):
    """What recovery drives through (`drive._Driver`)."""

    cfg: PhysicsConfig
    control: WheelController
    debris: DebrisMap

    @property
    def sim_time(self) -> float:
        """Simulation time, s."""

    def pose(self) -> tuple[float, float, float]:
        """The pose the controller steers by."""

    def tick(self, v: float, w: float) -> None:
        """One control period commanding (v, w)."""

    def hold(self, duration_s: float) -> None:
        """Brake to rest and stay there, wall fixes going on."""

    def run_leg(self, leg: Leg, timeout_s: float, attempts: int, from_room: bool = True) -> DriveOutcome:
        """One approach along `leg`."""


def recover(drv: Drivable, leg: Leg) -> None:
    """Recovery after a failed approach along `leg`: back off along the corridor, stand still
    `recovery_relocalize_s` for wall and beacon fixes, then clear the debris mapped ahead of the
    robot's rear (cells mapped from a drifted pose are the usual cause of a gap that is not there). The
    re-approach maps it again from the re-localized pose; what lies behind the robot stays mapped for
    the way back.

    The back-off is the planner's run-up across the corridor's usable width (it shifts one cell per
    slice), at least `recovery_backoff_m`, and never behind the source node: from there the
    re-approach can reach a gap on any line, not only one near where the last approach stopped."""
    cfg = drv.cfg
    backoff = max(cfg.recovery_backoff_m, leg.run_up)
    s_back = max(0.0, leg.to_local(*drv.pose()[:2])[0] - backoff)
    t_end = drv.sim_time + 2 * backoff / cfg.slow_speed_mps  # pinned: give up
    sign = 1.0 if leg.reverse else -1.0
    drv.control.reset()
    while drv.sim_time < t_end and leg.to_local(*drv.pose()[:2])[0] > s_back:
        w = turn_rate(wrap_angle(leg.heading - drv.pose()[2]), cfg)
        drv.tick(sign * drv.control.ramp(cfg.slow_speed_mps), w)
    drv.hold(cfg.recovery_relocalize_s)
    drv.debris.clear_ahead(leg, leg.to_local(*drv.pose()[:2])[0] - leg.ext[1])


def approach(drv: Drivable, leg: Leg, timeout_s: float) -> tuple[DriveOutcome, int]:
    """Drive `leg` from its source room, recovering a recoverable failure up to `recovery_attempts`
    times: (the last approach's outcome, recoveries made)."""
    cfg = drv.cfg
    outcome = drv.run_leg(leg, timeout_s, cfg.unstick_attempts)
    recoveries = 0
    while outcome.recoverable and recoveries < cfg.recovery_attempts:
        recoveries += 1
        recover(drv, leg)
        outcome = drv.run_leg(leg, timeout_s, cfg.unstick_attempts, from_room=False)
    return outcome, recoveries
