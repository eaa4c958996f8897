"""The differential-drive inspection robot as an MjSpec, and typed handles into its compiled model.

The robot is built in code from `PhysicsConfig` (one source of truth for its numbers);
`models/robot.xml` is the same spec exported for MuJoCo's viewer and is checked against the code
by the tests. Free-jointed chassis shell, two hinge wheels driven by `dcmotor` actuators (voltage
in), a frictionless rear ball caster, wheel encoders, a gyro and a forward fan of rangefinders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from memoguard.sim.physics.settings import PhysicsConfig, physics_or_default

ROBOT_XML = resources.files("memoguard.models") / "robot.xml"  # package data, also in a wheel
ROBOT = "robot"
WHEELS = ("left", "right")
_X_TO_Y = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0]  # cylinder axis z -> y


def build_robot_spec(cfg: PhysicsConfig | None = None) -> mujoco.MjSpec:
    """A spec holding simulation options and the robot, to which scenes add their world."""
    cfg = physics_or_default(cfg)
    spec = mujoco.MjSpec()
    spec.modelname = "memoguard_robot"
    spec.option.timestep = cfg.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, -cfg.gravity]
    hx, hy, hz = cfg.chassis_half_m
    r = cfg.wheel_radius_m
    body = spec.worldbody.add_body(name=ROBOT, pos=[0.0, 0.0, r])  # frame at the axle centre
    body.add_freejoint(name=f"{ROBOT}_root")
    # Shell bottom 4 cm above the floor; wheels sit in its wells (parent-child contacts are filtered).
    shell_z = cfg.caster_radius_m - r + hz
    body.add_geom(name="chassis", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, hz],
                  pos=[cfg.chassis_offset_x_m, 0.0, shell_z], mass=cfg.chassis_mass_kg,
                  rgba=[0.85, 0.55, 0.1, 1.0])
    body.add_geom(name="caster", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[cfg.caster_radius_m, 0, 0],
                  pos=[cfg.caster_x_m, 0.0, cfg.caster_radius_m - r], mass=0.0, condim=1, priority=1,
                  friction=[0.0, 0.0, 0.0], rgba=[0.3, 0.3, 0.3, 1.0])  # priority: its condim 1 wins
    body.add_site(name="imu", pos=[0.0, 0.0, shell_z])
    front = cfg.chassis_offset_x_m + hx
    for k, deg in enumerate(cfg.rangefinder_angles_deg):
        a = math.radians(deg)
        body.add_site(name=f"range_{k}", pos=[front, 0.0, shell_z], zaxis=[math.cos(a), math.sin(a), 0.0],
                      size=[0.01, 0, 0], rgba=[1.0, 0.1, 0.1, 1.0])
    for side, sign in zip(WHEELS, (1.0, -1.0)):
        wheel = body.add_body(name=f"wheel_{side}", pos=[0.0, sign * cfg.wheel_track_m / 2, 0.0])
        wheel.add_joint(name=f"wheel_{side}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 1.0, 0.0],
                        armature=cfg.rotor_inertia_kgm2 * cfg.gear_ratio ** 2)
        wheel.add_geom(name=f"wheel_{side}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                       size=[r, cfg.wheel_half_width_m, 0], quat=_X_TO_Y, mass=cfg.wheel_mass_kg,
                       friction=[cfg.wheel_friction, 0.005, 0.0001], rgba=[0.1, 0.1, 0.1, 1.0])
        motor = spec.add_actuator(name=f"motor_{side}", target=f"wheel_{side}",
                                  trntype=mujoco.mjtTrn.mjTRN_JOINT)
        motor.set_to_dcmotor(motorconst=[cfg.motor_kt, cfg.motor_kt], resistance=cfg.motor_resistance_ohm)
        motor.gear[0] = cfg.gear_ratio
        motor.ctrllimited = True
        motor.ctrlrange = [-cfg.supply_voltage_v, cfg.supply_voltage_v]
    for side in WHEELS:
        spec.add_sensor(name=f"encoder_{side}", type=mujoco.mjtSensor.mjSENS_JOINTPOS,
                        objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=f"wheel_{side}")
    for side in WHEELS:
        spec.add_sensor(name=f"wheelspeed_{side}", type=mujoco.mjtSensor.mjSENS_JOINTVEL,
                        objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=f"wheel_{side}")
    spec.add_sensor(name="gyro", type=mujoco.mjtSensor.mjSENS_GYRO, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname="imu")
    for k in range(len(cfg.rangefinder_angles_deg)):
        rf = spec.add_sensor(name=f"range_{k}", type=mujoco.mjtSensor.mjSENS_RANGEFINDER,
                             objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"range_{k}", cutoff=cfg.rangefinder_cutoff_m)
        rf.intprm[0] = 1  # output the distance only (the XML default, which the spec API leaves unset)
    return spec


def write_robot_xml(path: Path = ROBOT_XML, cfg: PhysicsConfig | None = None) -> None:
    """Regenerate the viewer asset from the code (run after changing the robot's constants)."""
    cfg = physics_or_default(cfg)
    path.write_text(build_robot_spec(cfg).to_xml())


@dataclass(frozen=True)
class RobotHandles:
    """Addresses into a compiled scene: resolved once per model, used every control step."""

    qpos_adr: int
    """Free joint: qpos[adr:adr+3] position, [adr+3:adr+7] quaternion (w, x, y, z)."""
    qvel_adr: int
    wheel_qpos: tuple[int, int]
    wheel_dof: tuple[int, int]
    """The wheel hinges' qpos and dof addresses: the drive reads its encoders (angle) and wheel speeds
    there, the values the model's jointpos / jointvel sensors report."""
    motors: tuple[int, int]
    range_adr: int
    """sensordata[adr:adr+n]: ranges of the fan (m; -1 when nothing within cutoff)."""
    n_ranges: int
    range_origin: tuple[float, float]
    """Sensor origin in the robot's planar frame (x forward, y left), metres."""
    range_dirs: tuple[tuple[float, float], ...]
    """Beam directions (cos, sin) in the robot's planar frame."""

    @classmethod
    def resolve(cls, model: mujoco.MjModel, cfg: PhysicsConfig | None = None) -> "RobotHandles":
        cfg = physics_or_default(cfg)
        def sensor(name: str) -> int:
            return int(model.sensor_adr[model.sensor(name).id])

        root = model.joint(f"{ROBOT}_root")
        wheels = [model.joint(f"wheel_{s}") for s in WHEELS]
        n = len(cfg.rangefinder_angles_deg)
        site = model.site("range_0")
        return cls(
            qpos_adr=int(root.qposadr[0]), qvel_adr=int(root.dofadr[0]),
            wheel_qpos=tuple(int(w.qposadr[0]) for w in wheels), wheel_dof=tuple(int(w.dofadr[0]) for w in wheels),
            motors=tuple(model.actuator(f"motor_{s}").id for s in WHEELS),
            range_adr=sensor("range_0"), n_ranges=n,
            range_origin=(float(model.site_pos[site.id][0]), float(model.site_pos[site.id][1])),
            range_dirs=tuple((math.cos(math.radians(a)), math.sin(math.radians(a))) for a in cfg.rangefinder_angles_deg))


def planar_pose(data: mujoco.MjData, h: RobotHandles) -> tuple[float, float, float]:
    """Ground-truth (x, y, yaw) of the robot frame."""
    px, py, _, w, x, y, z = data.qpos[h.qpos_adr:h.qpos_adr + 7].tolist()
    return px, py, math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def place_robot(model: mujoco.MjModel, data: mujoco.MjData, h: RobotHandles, x: float, y: float, yaw: float,
                cfg: PhysicsConfig | None = None) -> None:
    """Put the robot at rest at (x, y) facing `yaw`, wheels on the floor, and recompute derived state."""
    cfg = physics_or_default(cfg)
    a = h.qpos_adr
    data.qpos[a:a + 3] = (x, y, cfg.wheel_radius_m)
    data.qpos[a + 3:a + 7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    data.qvel[h.qvel_adr:h.qvel_adr + 6] = 0.0
    for i in range(2):
        data.qvel[h.wheel_dof[i]] = 0.0
    data.ctrl[list(h.motors)] = 0.0
    mujoco.mj_forward(model, data)


def check_healthy(data: mujoco.MjData) -> str | None:
    """None when the simulation is sound, else which MuJoCo warning fired or that the state is NaN."""
    counts = [(mujoco.mjtWarning(i).name, int(data.warning[i].number)) for i in range(len(data.warning))]
    fired = [name for name, n in counts if n]
    if fired:
        return "MuJoCo warnings: " + ", ".join(fired)
    if not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))):
        return "non-finite state"
    return None
