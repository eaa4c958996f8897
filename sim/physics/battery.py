"""Battery energy from actuator effort: DC-motor electrics, regeneration policy, hotel load, charging.

The wheel motors are MuJoCo `dcmotor` actuators in their quasi-static form (v = iR + Ke*w). With the
terminal voltage V held over a control step of length dt, the current integrates exactly from the
wheel's angle change: integral(i) = (V*dt - Ke*G*dq) / R, so the electrical energy V*integral(i)
(shaft work plus copper loss i^2 R) needs no per-physics-step sampling. The driver's losses and the
regeneration policy turn motor energy into battery energy. State of charge is in the paper's
0-100 units, one unit being `PhysicsConfig.joules_per_unit`.
"""

from __future__ import annotations

from memoguard.sim.physics.settings import PhysicsConfig, physics_or_default


def motor_energy_j(voltage: float, wheel_dq_rad: float, dt: float, cfg: PhysicsConfig | None = None) -> float:
    """Battery energy one wheel motor used over `dt` at constant terminal `voltage` (negative: regenerated)."""
    cfg = physics_or_default(cfg)
    charge_c = (voltage * dt - cfg.wheel_torque_constant * wheel_dq_rad) / cfg.motor_resistance_ohm
    electrical_j = voltage * charge_c
    if electrical_j >= 0.0:
        return electrical_j / cfg.driver_efficiency
    return electrical_j * cfg.driver_efficiency * cfg.regen_efficiency


def hotel_energy_j(dt: float, cfg: PhysicsConfig | None = None) -> float:
    cfg = physics_or_default(cfg)
    return cfg.hotel_power_w * dt


def pad_energy_j(dt: float, cfg: PhysicsConfig | None = None) -> float:
    """Energy the charging pad puts into the battery over `dt` (positive)."""
    cfg = physics_or_default(cfg)
    return cfg.pad_power_w * cfg.pad_efficiency * dt


def compute_call_energy_j(call_energy_j: float, latency_s: float, cfg: PhysicsConfig | None = None) -> float:
    """A fallback call: the computer's measured energy plus the hotel load idling through its latency."""
    cfg = physics_or_default(cfg)
    return call_energy_j + hotel_energy_j(latency_s, cfg)


def to_units(energy_j: float, cfg: PhysicsConfig | None = None) -> float:
    cfg = physics_or_default(cfg)
    return energy_j / cfg.joules_per_unit


def state_of_charge(soc_units: float, energy_j: float, cfg: PhysicsConfig | None = None,
                    capacity_units: float | None = 100.0) -> float:
    """Charge after drawing `energy_j` (negative: charging), floored at 0 and capped at `capacity_units`
    (None: uncapped, as the paper profile's battery)."""
    cfg = physics_or_default(cfg)
    soc = max(0.0, soc_units - to_units(energy_j, cfg))
    return soc if capacity_units is None else min(capacity_units, soc)
