"""The settings of a route graph derived from the map alone, each with its reason.

Kept apart from `SiteConfig` (whose module loads the layout code and numpy) so the command line can show
these defaults in `--help` without loading either. Defaults suit an indoor map at 2-5 cm a cell.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DeriveConfig:
    clearance_m: float | None = None
    """Free space is eroded by this before its skeleton is taken; None is `SiteConfig.lane_clearance_m`, what the
    importer requires of every waypoint and lane (less is refused: the derived graph would fail the import)."""
    room_clearance_m: float = 1.2
    """An open region is a room where the clearance reaches this: 2.4 m across, wider than the drawn maps' widest
    corridor (`SiteConfig.partial_max_width_m`, 1.8 m); a long open strip (an aisle) is told from a room by
    `max_room_radius_m`."""
    min_room_area_m2: float = 4.0
    """A room is one node at its centre when its open region (within `room_clearance_m` of where the clearance
    reaches `room_clearance_m`) covers at least this where the robot's centre can be (free space eroded by the
    clearance): a 3 x 3 m office gives 5.8 m², a 2.5 m square bay 3.6 m²."""
    max_room_radius_m: float = 3.0
    """Nor wider than this from its centre to its farthest open point: a wider open region is a hall, whose
    skeleton and the coverage fill give it nodes enough (one node could not be within reach of all of it)."""
    max_corridor_m: float = 5.0
    """No lane is longer, nor the skeleton between its ends (so a lane follows its corridor): along a corridor
    every point is then within 2.5 m of a node (`coverage_m`)."""
    spur_m: float = 1.5
    """A skeleton branch to a dead end shorter than this is a wall's corner or a dent of the scan, not a place
    (the corner spurs of a 3 m corridor reach 1.2 m); it is pruned."""
    coverage_m: float = 3.0
    """Every point where the robot fits is within this of a node (where no skeleton node is, a waypoint is added
    and joined by a straight free lane): a target or viewpoint is never far from the graph."""
    max_fill_nodes: int = 60
    """The coverage fill adds at most this many waypoints (a map needing more is a campus, not a building)."""


DERIVE_FLAGS = (("--clearance", "clearance_m", "M", "the erosion of free space (default: the importer's, the robot's "
                                                     "half width plus the lane margin)"),
                ("--min-room-area", "min_room_area_m2", "M2", "the least open area that is a room, one node"),
                ("--max-corridor", "max_corridor_m", "M", "the longest lane; longer branches get waypoints"),
                ("--spur", "spur_m", "M", "dead-end branches shorter than this are pruned"))
"""The settings `site import` takes as flags: (flag, `DeriveConfig` field, metavar, help)."""
