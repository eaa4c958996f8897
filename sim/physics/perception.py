"""The range fan's two readings a scan: what the rangefinders read, and which mapped wall each beam would
meet from the *estimated* pose.

The first is the model's own rangefinder sensors (MuJoCo casts each beam in C against every geom). The
second is cast by `mj_multiRay` (every beam in one C call) against a static copy of the scene's mapped
walls alone — debris, barriers, beacons and the robot left out: the distance and the face's normal
give the estimator a range to a known line (`drive_localize.WallFixes`).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from memoguard.sim.physics.robot import RobotHandles
from memoguard.sim.physics.settings import PhysicsConfig

WALL_PREFIX = "wall/"
"""Geoms named so are the map's walls (drawn panels or a site's grid boxes)."""
MATCH_REACH_MARGIN_M = 1.0
"""The walls cast reaches this far past the rangefinders' cutoff: a beam read just inside the cutoff
still finds its wall from an estimate that is off (its innovation then fails the gate if it is far)."""
SENSOR_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
"""Set on the model while the physics steps: its sensors are evaluated only for a scan (`RangeFan.scan`)."""


class RangeFan:
    """The rangefinders of a scene's robot, and its mapped walls compiled once per scene for the match."""

    def __init__(self, model: mujoco.MjModel, handles: RobotHandles, cfg: PhysicsConfig):
        spec = mujoco.MjSpec()
        spec.modelname = "mapped_walls"
        for g in range(model.ngeom):
            if model.geom_bodyid[g] == 0 and (model.geom(g).name or "").startswith(WALL_PREFIX):
                spec.worldbody.add_geom(type=mujoco.mjtGeom(int(model.geom_type[g])), size=model.geom_size[g],
                                        pos=model.geom_pos[g], quat=model.geom_quat[g], contype=0, conaffinity=0)
        self.model = model
        self.walls = spec.compile()
        self._walls_data = mujoco.MjData(self.walls)
        mujoco.mj_kinematics(self.walls, self._walls_data)
        self.n = handles.n_ranges
        self._ranges = slice(handles.range_adr, handles.range_adr + self.n)
        self.reach = cfg.rangefinder_cutoff_m + MATCH_REACH_MARGIN_M
        self.origin = handles.range_origin
        self.angles = tuple(math.atan2(cy, cx) for cx, cy in handles.range_dirs)
        self._dirs = handles.range_dirs
        site = model.site("range_0").id
        self._height = float(model.site_pos[site][2]) + cfg.wheel_radius_m  # the chassis frame is at axle height
        self._vec = np.zeros(3 * self.n)
        self._point = np.zeros(3)
        self._geom = np.zeros(self.n, np.int32)
        self._dist = np.zeros(self.n)
        self._normal = np.zeros(3 * self.n)

    def scan(self, data: mujoco.MjData) -> list[float]:
        """The ranges the fan reads in `data` (metres; -1, or the cutoff, when nothing is within it): the
        scene model's rangefinder sensors, evaluated for this call only (the physics steps with sensors off)."""
        model, opt = self.model, self.model.opt
        opt.disableflags &= ~SENSOR_OFF
        mujoco.mj_sensorPos(model, data)
        opt.disableflags |= SENSOR_OFF
        return data.sensordata[self._ranges].tolist()

    def walls_from(self, pose: tuple[float, float, float]) -> tuple[tuple[float, float], list[float], list[float],
                                                                        list[float]]:
        """From the planar `pose`: (sensor position, beam directions as x0, y0, z0, x1, …, the distance to the
        mapped wall each beam meets (-1: none within reach), that face's normal as x, y, z per beam). A drawn
        panel's ends are walls too: a beam past a doorway's edge meets one."""
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        ox, oy = self.origin
        px, py = x + c * ox - s * oy, y + s * ox + c * oy
        point = self._point
        point[0], point[1], point[2] = px, py, self._height
        directions = []
        for ca, sa in self._dirs:
            directions += (c * ca - s * sa, s * ca + c * sa, 0.0)
        self._vec[:] = directions
        mujoco.mj_multiRay(self.walls, self._walls_data, point, self._vec, None, 1, -1, self._geom, self._dist,
                           self._normal, self.n, self.reach)
        return (px, py), directions, self._dist.tolist(), self._normal.tolist()
