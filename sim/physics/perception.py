"""The range fan's two readings a scan: what the rangefinders read, and which mapped wall each beam would
meet from the *estimated* pose.

The first is the model's own rangefinder sensors (MuJoCo casts each beam in C against every geom). The
second is cast by `mj_multiRay` (every beam in one C call) against a static copy of the scene's mapped
walls alone — debris, barriers, beacons and the robot left out — keeping only the walls within reach
(`NearbyCast`): the distance and the face's normal give the estimator a range to a known line
(`drive_localize.WallFixes`).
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
CULL_SQUARE_HALF_M = 0.5
"""A cast's nearby geoms are chosen for a square this half-size around the point they were chosen at, and
chosen again when a cast starts outside it: about every metre of travel. Larger keeps more geoms per cast;
smaller re-chooses more often."""
SENSOR_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
"""Set on the model while the physics steps: its sensors are evaluated only for a scan (`RangeFan.scan`)."""
_NEARBY, _FAR = 0, 1
"""Geom groups of a `NearbyCast`'s model: only the first is cast against."""


class NearbyCast:
    """`mj_multiRay` against a static model, out-of-reach geoms left out.

    Exact: a beam of length ≤ `reach` cast from inside the current square can only meet a geom whose
    bounding box comes within `reach` of the square, so the geoms kept give the same nearest hit as all
    of them. Hits beyond `reach` are reported as none (-1), wherever the square is. (MuJoCo's cost is per
    geom kept: it bounds each geom's extent in angle from the ray origin before testing beams.)"""

    def __init__(self, spec: mujoco.MjSpec, n_beams: int, reach: float):
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)
        self.reach = reach
        # Each geom's world bounding box in the plane (its local box, rotated): centre and half extents.
        local_centre, local_half = self.model.geom_aabb[:, :3], self.model.geom_aabb[:, 3:]
        rotations = self.data.geom_xmat.reshape(-1, 3, 3)
        self._centres = (self.data.geom_xpos + np.einsum("gij,gj->gi", rotations, local_centre))[:, :2]
        self._halves = np.einsum("gij,gj->gi", np.abs(rotations), local_half)[:, :2]
        planes = self.model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE
        self._halves[planes] = np.inf
        self._square = (math.inf, math.inf, -math.inf, -math.inf)
        self._groups = np.zeros(mujoco.mjNGROUP, np.uint8)
        self._groups[_NEARBY] = 1
        self.n = n_beams
        self._geom = np.zeros(n_beams, np.int32)
        self._dist = np.zeros(n_beams)
        self._normal = np.zeros(3 * n_beams)

    def cast(self, point: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance per beam, -1 for none within reach; the face's normal as x, y, z per beam) of the beams
        `directions` (unit, x0, y0, z0, x1, …) from `point` (world, 3). Both arrays are this cast's buffers,
        overwritten by the next cast."""
        x0, y0, x1, y1 = self._square
        if not (x0 <= point[0] <= x1 and y0 <= point[1] <= y1):
            self._choose_nearby(float(point[0]), float(point[1]))
        mujoco.mj_multiRay(self.model, self.data, point, directions, self._groups, 1, -1, self._geom, self._dist,
                           self._normal, self.n, self.reach)
        np.putmask(self._dist, self._dist > self.reach, -1.0)
        return self._dist, self._normal

    def _choose_nearby(self, x: float, y: float) -> None:
        h = CULL_SQUARE_HALF_M
        self._square = (x - h, y - h, x + h, y + h)
        gap = np.maximum(np.abs(self._centres - (x, y)) - h - self._halves, 0.0)
        near = np.hypot(gap[:, 0], gap[:, 1]) <= self.reach
        self.model.geom_group[:] = np.where(near, _NEARBY, _FAR)


def _walls_copy(model: mujoco.MjModel) -> mujoco.MjSpec:
    """A model of `model`'s mapped walls alone (world-body geoms named `wall/…`), shapes only."""
    spec = mujoco.MjSpec()
    spec.modelname = "mapped_walls"
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == 0 and (model.geom(g).name or "").startswith(WALL_PREFIX):
            spec.worldbody.add_geom(type=mujoco.mjtGeom(int(model.geom_type[g])), size=model.geom_size[g],
                                    pos=model.geom_pos[g], quat=model.geom_quat[g], contype=0, conaffinity=0)
    return spec


class RangeFan:
    """The rangefinders of a scene's robot, and its mapped walls copied once per scene for the match."""

    def __init__(self, model: mujoco.MjModel, handles: RobotHandles, cfg: PhysicsConfig):
        self.model = model
        self.n = handles.n_ranges
        self._ranges = slice(handles.range_adr, handles.range_adr + self.n)
        walls = _walls_copy(model)
        self.walls = NearbyCast(walls, self.n, cfg.rangefinder_cutoff_m + MATCH_REACH_MARGIN_M)
        self.origin = handles.range_origin
        self.angles = tuple(math.atan2(cy, cx) for cx, cy in handles.range_dirs)
        self._dirs = handles.range_dirs
        site = model.site("range_0").id
        self._height = float(model.site_pos[site][2]) + cfg.wheel_radius_m  # the chassis frame is at axle height
        self._vec = np.zeros(3 * self.n)
        self._point = np.zeros(3)

    def scan(self, data: mujoco.MjData) -> list[float]:
        """The ranges the fan reads in `data` (metres; -1, or the cutoff, when nothing is within it): the
        scene model's rangefinder sensors, evaluated for this call only (the physics steps with sensors off).
        MuJoCo casts each beam against every geom with a cheap bound per geom, which beats a culled
        `NearbyCast` over the thirty-odd geoms a scan has within reach (measured: docs/performance.md)."""
        model, opt = self.model, self.model.opt
        opt.disableflags &= ~SENSOR_OFF
        mujoco.mj_sensorPos(model, data)
        opt.disableflags |= SENSOR_OFF
        return data.sensordata[self._ranges].tolist()

    def walls_from(self, pose: tuple[float, float, float]) -> tuple[tuple[float, float], np.ndarray, np.ndarray,
                                                                        np.ndarray]:
        """From the planar `pose`: (sensor position, beam directions as x0, y0, z0, x1, …, the distance to the
        mapped wall each beam meets (-1: none within reach), that face's normal as x, y, z per beam); the
        arrays are overwritten by the next call. A drawn panel's ends are walls too: a beam past a doorway's
        edge meets one."""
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
        dist, normal = self.walls.cast(point, self._vec)
        return (px, py), self._vec, dist, normal
