"""The range fan's walls cast: culled to the walls within reach, it reads what a cast against every wall reads."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from memoguard.sim.geometry.layout import LAYOUTS
from memoguard.sim.physics.calibrate import uniform_scenario
from memoguard.sim.physics.scene import build_scene


def _poses(scene, rng, per_corridor=6):
    """Points along every corridor from room centre to room centre (debris and barriers in view), random headings."""
    pos = scene.layout.positions
    for c in scene.layout.corridors:
        (ax, ay), (bx, by) = pos[c.a], pos[c.b]
        for t in rng.uniform(0.0, 1.0, per_corridor):
            yield ax + t * (bx - ax), ay + t * (by - ay), rng.uniform(-math.pi, math.pi)


@pytest.mark.parametrize("family", sorted(LAYOUTS))
def test_culling_keeps_every_hit_within_reach(family):
    """Casts from points scattered over the map (the square re-chosen many times) equal the same casts with
    every geom kept."""
    scene = build_scene(uniform_scenario(LAYOUTS[family], 2.0, "partial_blockage"), np.random.default_rng(1))
    cast, rng = scene.range_fan.walls, np.random.default_rng(2)
    everything = np.zeros(mujoco.mjNGROUP, np.uint8) + 1
    geom, dist, normal = np.zeros(cast.n, np.int32), np.zeros(cast.n), np.zeros(3 * cast.n)
    for x, y, yaw in _poses(scene, rng, per_corridor=4):
        point = np.array((x + rng.normal(0, 0.5), y + rng.normal(0, 0.5), 0.12))
        angles = yaw + rng.uniform(-math.pi, math.pi, cast.n)
        directions = np.column_stack((np.cos(angles), np.sin(angles), np.zeros(cast.n))).ravel()
        culled, culled_normal = cast.cast(point, directions)
        mujoco.mj_multiRay(cast.model, cast.data, point, directions, everything, 1, -1, geom, dist, normal,
                           cast.n, cast.reach)
        for k, d in enumerate(dist.tolist()):
            expected = d if d <= cast.reach else -1.0
            assert culled[k] == expected
            if expected >= 0.0:
                assert culled_normal[3 * k:3 * k + 3].tolist() == normal[3 * k:3 * k + 3].tolist()
