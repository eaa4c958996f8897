"""Wheel commands toward a leg's end: pure pursuit of the planner's line (heading error, turn rate,
speed) and the wheel speed loop that turns a unicycle command into motor voltages."""

from __future__ import annotations

import math

from memoguard.sim.physics.drive_plan import Leg
from memoguard.sim.physics.sensing import wrap_angle
from memoguard.sim.physics.settings import PhysicsConfig


def heading_error(leg: Leg, pose: tuple[float, float, float], remaining: float, d: float, target_d: float,
                  cfg: PhysicsConfig) -> float:
    """Of the leading end, toward the look-ahead point on the planner's line (the leg's end once nearer)."""
    aim = (remaining, -d) if remaining < cfg.lookahead_m else (cfg.lookahead_m, target_d - d)
    return wrap_angle(leg.heading + math.atan2(aim[1], aim[0]) - pose[2])


def turn_rate(err: float, cfg: PhysicsConfig) -> float:
    """Proportional heading control, saturated at `max_turn_rate_rps`."""
    return max(-cfg.max_turn_rate_rps, min(cfg.max_turn_rate_rps, cfg.heading_gain * err))


def approach_speed(err: float, remaining: float, near: bool, gap: float | None, cfg: PhysicsConfig) -> float:
    """Forward speed: cruise, slowed by the heading error, to stop at the end, near debris and short of a gap."""
    v_goal = min(cfg.cruise_speed_mps * math.cos(err),
                 math.sqrt(cfg.max_accel_mps2 * remaining) + cfg.creep_speed_mps)
    if near:
        v_goal = min(v_goal, cfg.slow_speed_mps)
    if gap is not None:
        v_goal = min(v_goal, max(0.0, gap - cfg.blocked_stop_distance_m))
    return v_goal


class WheelController:
    """The commanded speed's acceleration ramp, and per wheel a speed loop: back-EMF feed-forward + PI,
    current limited. `reset` before each manoeuvre."""

    def __init__(self, cfg: PhysicsConfig):
        self.cfg, self.dt = cfg, cfg.control_dt_s
        self.kg = cfg.wheel_torque_constant
        self.integ = [0.0, 0.0]
        self.v_cmd = 0.0

    def reset(self) -> None:
        """From rest: integrators and commanded speed at zero."""
        self.integ = [0.0, 0.0]
        self.v_cmd = 0.0

    def ramp(self, v_goal: float) -> float:
        """The commanded speed one control period nearer `v_goal`, within `max_accel_mps2`."""
        step = self.cfg.max_accel_mps2 * self.dt
        self.v_cmd += max(-step, min(step, v_goal - self.v_cmd))
        return self.v_cmd

    def volts(self, v: float, w: float, wheel_speed: tuple[float, float]) -> tuple[float, float]:
        """Unicycle command -> wheel speed references -> voltages, given the wheels' measured speeds."""
        cfg = self.cfg
        half_track, r = cfg.wheel_track_m / 2, cfg.wheel_radius_m
        kg, lim, ilim = self.kg, cfg.current_limit_a * cfg.motor_resistance_ohm, cfg.wheel_speed_integral_limit_rad
        out = []
        for i, ref in enumerate(((v - w * half_track) / r, (v + w * half_track) / r)):
            speed = wheel_speed[i]
            err = ref - speed
            self.integ[i] = max(-ilim, min(ilim, self.integ[i] + err * self.dt))
            volt = kg * ref + cfg.wheel_speed_kp * err + cfg.wheel_speed_ki * self.integ[i]
            emf = kg * speed
            volt = max(emf - lim, min(emf + lim, volt))
            out.append(max(-cfg.supply_voltage_v, min(cfg.supply_voltage_v, volt)))
        return out[0], out[1]
