"""Battery: exact DC-motor energy, the regeneration policy, hotel load, and the capacity calibration."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import pytest

from memoguard.config import SimConfig
from memoguard.sim.physics.battery import compute_call_energy_j, hotel_energy_j, motor_energy_j, pad_energy_j, state_of_charge, to_units
from memoguard.sim.physics.calibrate import uniform_scenario
from memoguard.sim.physics.drive import drive_edge, start_sim
from memoguard.sim.geometry.layout import LAYOUTS
from memoguard.sim.physics.settings import PhysicsConfig

CFG = PhysicsConfig()
from memoguard.sim.physics.scene import build_scene


def test_chunk_energy_equals_the_integral_of_terminal_power():
    """V * integral(i) from the wheel angle change matches V * i summed over fine physics steps.

    (At the 2 ms step the formula is what implicitfast actually applies: the motor force is
    integrated at the end-of-step velocity, whose sum of steps is the angle change.)
    """
    fine = replace(CFG, timestep_s=5e-5)
    scene = build_scene(uniform_scenario(LAYOUTS["Linear_Corridor"], 5.0, "none"), cfg=fine)
    m, h = scene.model, scene.handles
    data = start_sim(scene, "Base")
    for dof in h.wheel_dof:
        m.dof_frictionloss[dof] = fine.rolling_torque_nm(60.0)
    data.ctrl[list(h.motors)] = 9.0
    mujoco.mj_step(m, data, round(0.5 / fine.timestep_s))  # rolling at ~5 rad/s
    for volts in (11.0, 6.0, 9.0, 0.0):  # accelerate, brake (generating), cruise, short the motors
        q0 = data.qpos[h.wheel_qpos[0]]
        sampled = 0.0
        data.ctrl[list(h.motors)] = volts
        for _ in range(fine.control_substeps):
            mujoco.mj_step(m, data)
            sampled += volts * data.actuator_force[h.motors[0]] / fine.motor_kt * fine.timestep_s
        dq = data.qpos[h.wheel_qpos[0]] - q0
        exact = volts * (volts * fine.control_dt_s - fine.wheel_torque_constant * dq) / fine.motor_resistance_ohm
        assert exact == pytest.approx(sampled, rel=0.02, abs=1e-3)
        expected = exact / fine.driver_efficiency if exact > 0 else 0.0  # regeneration off by default
        assert motor_energy_j(volts, dq, fine.control_dt_s, fine) == pytest.approx(expected)


def test_regeneration_policy_is_explicit():
    generating = (5.0, 1.0, 0.02)  # 5 V while the wheel turns at 50 rad/s: back-EMF 90 V > 5 V
    assert motor_energy_j(*generating) == 0.0
    regen = replace(CFG, regen_efficiency=0.5)
    electrical = 5.0 * (5.0 * 0.02 - CFG.wheel_torque_constant * 1.0) / CFG.motor_resistance_ohm
    assert motor_energy_j(*generating, cfg=regen) == pytest.approx(electrical * CFG.driver_efficiency * 0.5)
    assert motor_energy_j(*generating, cfg=regen) < 0


def test_hotel_pad_and_compute_energy():
    assert hotel_energy_j(10.0) == pytest.approx(10 * CFG.hotel_power_w)
    wait = pad_energy_j(CFG.wait_duration_s) - hotel_energy_j(CFG.wait_duration_s)
    assert to_units(wait) == pytest.approx(SimConfig().recovery_amount, rel=0.1)
    call = compute_call_energy_j(SimConfig().llm_call_energy_j, SimConfig().llm_call_latency_s)
    assert call == pytest.approx(9.288 + 0.922 * CFG.hotel_power_w)


def test_state_of_charge_is_in_paper_units_and_bounded():
    assert state_of_charge(50.0, 10 * CFG.joules_per_unit) == pytest.approx(40.0)
    assert state_of_charge(99.0, -5 * CFG.joules_per_unit) == 100.0
    assert state_of_charge(99.0, -5 * CFG.joules_per_unit, capacity_units=None) == pytest.approx(104.0)
    assert state_of_charge(3.0, 10 * CFG.joules_per_unit) == 0.0


@pytest.mark.parametrize("family, u, v", [("Linear_Corridor", "Corridor_A", "Corridor_B"),
                                          ("Alternate_Path", "Corridor_F", "Corridor_G")])  # 5 m and 10 m
def test_a_clear_edge_of_cost_c_drains_about_c_units_and_energy_grows_with_cost(family, u, v):
    units = []
    for cost in (1.0, 2.0, 4.0, 7.0):
        scene = build_scene(uniform_scenario(LAYOUTS[family], cost, "none"))
        (ux, uy), (vx, vy) = scene.node_position(u), scene.node_position(v)
        t = drive_edge(scene, start_sim(scene, u, math.atan2(vy - uy, vx - ux)), u, v)
        assert t.success
        assert t.energy_units == pytest.approx(cost, rel=0.15)
        units.append(t.energy_units)
    assert units == sorted(units)
