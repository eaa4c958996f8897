"""Every constant of a real site's geometry (lanes, waypoints, walls, beacons), with its reason.

A site is the user's building: its walls come from an occupancy grid, its lanes are the route
graph's straight segments. The lane and beacon rules reuse the generated layouts' (`LayoutConfig`),
so a site corridor is held to the same passable-gap and coverage rules as a generated one.
"""

from __future__ import annotations

from dataclasses import dataclass

from memoguard.sim.geometry.autolayout import LayoutConfig

_LAYOUT = LayoutConfig()
_WAYPOINT_RADIUS_M = 0.6


@dataclass(frozen=True)
class SiteConfig:
    robot_half_width_m: float = 0.22
    """`PhysicsConfig.chassis_half_m[1]` (a test checks): a lane is free when the straight segment at
    this half width plus `lane_margin_m` crosses no obstacle cell."""
    robot_turn_radius_m: float = 0.39
    """What the chassis sweeps turning in place: its far corner, 0.28 + 0.04 m (the shell sits 4 cm ahead
    of the wheel axle) forward and 0.22 m aside, is 0.388 m from the axle's centre. A waypoint with less
    clearance is still driven (a warning says the robot will scrape turning there)."""
    lane_margin_m: float = 0.08
    """`PhysicsConfig.obstacle_margin_m`: the margin the weaving planner keeps from anything it sees."""
    max_lane_width_m: float = _LAYOUT.max_width_m
    """A lane through an open hall is still a lane: its width is the free clearance, capped here."""
    partial_min_width_m: float = _LAYOUT.min_width_m
    """Only a lane at least this wide may be given a partial blockage (debris leaves up to 1.0 m free)."""
    partial_max_width_m: float = 1.8
    """The drawn maps' widest corridor: in a wider lane debris against the lane's edges leaves its gap up to a
    metre aside, and a waypoint disc gives too short a run-up for the sideways weave (on the depot, lanes up
    to 1.65 m passed 88 of 88 ground-truth drives, lanes 2.05-2.75 m failed 38 of 56); so in a wider lane
    the debris lies against the edges of a band this wide down its middle (`sim.physics.scene`)."""
    partial_min_length_m: float = _LAYOUT.min_corridor_m + 2 * _WAYPOINT_RADIUS_M
    """Nor a lane shorter than this: between its waypoint discs (0.6 m) it needs the generated layouts'
    shortest corridor proper, room for debris 0.4 m clear of each end and the weave around it (on the
    depot a 1.6 m lane failed 24 of 36 crossings with no passage)."""
    waypoint_radius_m: float = _WAYPOINT_RADIUS_M
    """A waypoint's disc (where the robot counts as arrived, and where a lane's debris may not reach);
    shrunk on short lanes to `waypoint_lane_share` of the shortest lane that meets it."""
    waypoint_lane_share: float = 0.3
    min_waypoint_spacing_m: float = 1.0
    """Route-graph waypoints closer than this are one waypoint (the first, by id); said in a warning."""
    wall_band_m: float = 0.3
    """Obstacle cells deeper than this behind a free cell are never reached by the robot or a 4 m
    rangefinder beam through free space: only the band is built, so the geom count stays bounded."""
    max_wall_boxes: int = 1500
    """A scene's merged wall boxes are at most this many (a map that needs more is coarsened)."""
    coverage_range_m: float = _LAYOUT.coverage_range_m
    min_beacons: int = _LAYOUT.min_beacons
    beacon_spacing_m: float = _LAYOUT.beacon_spacing_m
    coverage_step_m: float = 0.5
    """Spacing of the lane sample points at which beacon coverage is checked."""
    max_nodes: int = 150
    """Largest route graph accepted: indoor sites' route graphs have up to ~100 waypoints; more would be a
    campus, whose generation and physical runs this has not been measured on."""
    beacon_offset_m: float = _LAYOUT.beacon_offset_min_m
    """Beacons keep this far off every lane centre line where the walls allow (near_zero visibility's
    0.8 m range then sees none from the lane), and a free-standing beacon post always does."""

    @property
    def lane_clearance_m(self) -> float:
        """What a waypoint and every point of a lane must keep clear: the robot's half width plus the margin."""
        return self.robot_half_width_m + self.lane_margin_m
