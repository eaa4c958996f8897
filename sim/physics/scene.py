"""A scenario becomes a MuJoCo scene: corridors, rooms, markers, beacons and physical edge states.

The scenario's layout (`sim.geometry.placement`: drawn for the paper families, generated for any other
topology, a real site's own) gives the geometry; the scenario's edges give each corridor its physics:
`battery_cost` sets the corridor's terrain resistance (sized by `PhysicsConfig.terrain_force_n`),
`partial_blockage` scatters askew debris boxes the robot must weave around, each in an apron of
rougher rubble, `blocked` puts a barrier across the corridor. A site (`RoomShape.WAYPOINT`) has no
drawn rooms or corridor walls: its walls are the occupancy grid's obstacles merged into wall-high boxes
(`sim.geometry.grid_walls`), and its lanes' terrain is sized from the fitted energy model, so a clear
crossing drains what the scenario's `battery_cost` says (the graph world's cost). The scene is built
with `mujoco.MjSpec` on top of the robot spec, so `spec.to_xml()` opens in MuJoCo's viewer. Terrain resistance is not a contact property (MuJoCo's
rolling friction would share the wheels' friction cone): it is a Coulomb torque on the wheel joints
that the drive loop sets from the patch under the robot (`Scene.terrain_patch_at`).
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np

from memoguard.atomic import write_text_atomic
from memoguard.errors import MemoGuardError
from memoguard.sim.geometry.grid_walls import WallBox, wall_boxes
from memoguard.sim.scenarios.occupancy import OccupancyGrid
from memoguard.sim.geometry.layout import Corridor, Layout, RoomShape
from memoguard.sim.geometry.site_config import SiteConfig
from memoguard.sim.physics.energy_model import CrossingEnergyModel
from memoguard.sim.physics.settings import PhysicsConfig, physics_or_default
from memoguard.sim.geometry.placement import layout_of
from memoguard.sim.physics.perception import RangeFan
from memoguard.sim.physics.sensing import ROUNDING_M
from memoguard.sim.physics.robot import RobotHandles, build_robot_spec
from memoguard.sim.scenarios.scenario import Scenario
from memoguard.sim.physics.static_scene import Segment
from memoguard.vocabulary import Obstacle, Visibility

VISIBILITY_RGBA = {Visibility.HIGH: [0.2, 0.75, 0.3, 1.0], Visibility.LOW: [0.9, 0.75, 0.2, 1.0],
                   Visibility.NEAR_ZERO: [0.85, 0.25, 0.2, 1.0]}
PAD_RGBA = [0.2, 0.4, 0.95, 1.0]
WALL_RGBA = [0.62, 0.62, 0.66, 1.0]
DEBRIS_RGBA = [0.55, 0.35, 0.2, 1.0]
BARRIER_RGBA = [0.8, 0.1, 0.1, 1.0]
RUBBLE_RGBA = [0.45, 0.33, 0.22, 1.0]
SITE = SiteConfig()
"""A site's wall and lane constants (the ones its layout was built with, `sim.geometry.placement`)."""
ROOM_PANEL_MAX_RAD = math.radians(15.0)
"""A circular room's wall is a ring of flat panels, none spanning more than this: at the largest room
(2.9 m) a panel's middle bows in by < 3 cm, far below the controller's wall tolerance."""


@dataclass(frozen=True)
class TerrainPatch:
    """A stretch of one corridor's floor between its rooms, with the extra rolling resistance it imposes.

    A rectangle in the corridor's own frame (corridors run at any heading): distances `s_lo`..`s_hi`
    from `origin` (node a's centre) along `direction`, and up to `half_width` either side.
    """

    edge: frozenset[str]
    origin: tuple[float, float]
    direction: tuple[float, float]
    s_lo: float
    s_hi: float
    half_width: float
    force_n: float

    def contains(self, x: float, y: float) -> bool:
        dx, dy = x - self.origin[0], y - self.origin[1]
        s = dx * self.direction[0] + dy * self.direction[1]
        d = dy * self.direction[0] - dx * self.direction[1]
        return self.s_lo <= s <= self.s_hi and -self.half_width <= d <= self.half_width

    def clearance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the patch (0 inside)."""
        dx, dy = x - self.origin[0], y - self.origin[1]
        s = dx * self.direction[0] + dy * self.direction[1]
        d = dy * self.direction[0] - dx * self.direction[1]
        return math.hypot(max(self.s_lo - s, 0.0, s - self.s_hi), max(abs(d) - self.half_width, 0.0)) / math.hypot(
            *self.direction)

    def corners(self) -> tuple[tuple[float, float], ...]:
        """The four corners in world coordinates (for drawing)."""
        (ox, oy), (ex, ey), w = self.origin, self.direction, self.half_width
        return tuple((ox + s * ex - d * ey, oy + s * ey + d * ex)
                     for s, d in ((self.s_lo, -w), (self.s_hi, -w), (self.s_hi, w), (self.s_lo, w)))


@dataclass(frozen=True)
class Box:
    """A static obstacle as placed in the scene, for logging and tests."""

    kind: str
    """debris or barrier"""
    edge: frozenset[str]
    center: tuple[float, float]
    half_size: tuple[float, float]
    yaw: float


@dataclass(frozen=True)
class Scene:
    scenario: Scenario
    layout: Layout
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    """Compiled once; the drive loop updates only the wheel frictionloss (the terrain under the robot)."""
    handles: RobotHandles
    terrain: tuple[TerrainPatch, ...]
    """Non-overlapping floor patches tiling every corridor between its rooms (rubble aprons are
    patches of their own)."""
    obstacles: tuple[Box, ...]
    walls: tuple[Segment, ...]
    """Every wall panel's centre line, for drawing the map (none on a site)."""
    cfg: PhysicsConfig
    wall_boxes: tuple[WallBox, ...] = ()
    """A site's walls: the occupancy grid's obstacles as built, geoms `wall/<k>` (none elsewhere)."""
    range_fan: RangeFan = field(init=False, repr=False, compare=False)
    """The rangefinders' static world: what the fan reads and which mapped wall each beam meets (`perception`)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "range_fan", RangeFan(self.model, self.handles, self.cfg))

    def node_position(self, node: str) -> tuple[float, float]:
        try:
            return self.layout.positions[node]
        except KeyError:
            raise MemoGuardError(f"{self.layout.family}: unknown node {node!r}") from None

    def corridor(self, u: str, v: str) -> Corridor:
        return self.layout.corridor(u, v)

    def terrain_patch_at(self, x: float, y: float) -> TerrainPatch | None:
        """The corridor floor under (x, y); None in a room (smooth floor)."""
        for patch in self.terrain:
            if patch.contains(x, y):
                return patch
        return None

    def on_charging_pad(self, x: float, y: float) -> bool:
        charger = self.layout.charger
        return charger is not None and math.dist((x, y), self.layout.positions[charger]) <= self.cfg.marker_radius_m

    def to_xml(self) -> str:
        return self.spec.to_xml()


@lru_cache(maxsize=8)
def _grid_walls(grid: OccupancyGrid) -> tuple[WallBox, ...]:
    """A site's wall boxes, once per grid (keyed by its content hash): every trial builds its scene afresh,
    the walls are the same."""
    return wall_boxes(grid, SITE)


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


class _Builder:
    """Adds the static world to a robot spec; one instance per scene."""

    def __init__(self, spec: mujoco.MjSpec, cfg: PhysicsConfig):
        self.spec, self.cfg, self.world = spec, cfg, spec.worldbody
        self.count = 0
        self.walls: list[Segment] = []

    def box(self, name: str, center: tuple[float, float], half: tuple[float, float], height: float,
            rgba: list[float], yaw: float = 0.0, solid: bool = True, z0: float = 0.0) -> None:
        self.world.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[half[0], half[1], height / 2],
                            pos=[center[0], center[1], z0 + height / 2], quat=_yaw_quat(yaw), rgba=rgba,
                            contype=1 if solid else 0, conaffinity=1 if solid else 0, group=0 if solid else 1)

    def floor_patch(self, name: str, patch: TerrainPatch, rgba: list[float]) -> None:
        """A visual-only decal showing a terrain patch (its resistance lives in `Scene.terrain`)."""
        s_mid = (patch.s_lo + patch.s_hi) / 2
        (ox, oy), (ex, ey) = patch.origin, patch.direction
        self.segment_box(name, (ox + s_mid * ex, oy + s_mid * ey), patch.direction, (patch.s_hi - patch.s_lo) / 2,
                         patch.half_width, 0.001, rgba, solid=False, z0=0.0005)

    def segment_box(self, name: str, center: tuple[float, float], direction: tuple[float, float], half_length: float,
                    half_across: float, height: float, rgba: list[float], solid: bool = True, z0: float = 0.0) -> None:
        """A box `half_length` along `direction` and `half_across` across it."""
        half, yaw = _oriented(direction, half_length, half_across)
        self.box(name, center, half, height, rgba, yaw=yaw, solid=solid, z0=z0)

    def wall(self, center: tuple[float, float], half: tuple[float, float], yaw: float = 0.0) -> None:
        """A wall panel; its centre line is kept for drawing (`Scene.walls`)."""
        self.count += 1
        self.box(f"wall/{self.count}", center, half, self.cfg.wall_height_m, WALL_RGBA, yaw)
        along = yaw if half[0] >= half[1] else yaw + math.pi / 2
        hl = max(half)
        dx, dy = hl * math.cos(along), hl * math.sin(along)
        self.walls.append(((center[0] - dx, center[1] - dy), (center[0] + dx, center[1] + dy)))

    def square_room_walls(self, layout: Layout, node: str) -> None:
        """Four walls around a drawn layout's square room, each with a doorway where a corridor leaves."""
        x, y = layout.positions[node]
        half, t = layout.room_radius(node), self.cfg.wall_thickness_m
        doors = {layout.side_of(node, c): c.width_m for c in layout.corridors if node in c.key}
        for side in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            off = half + t / 2
            cx, cy = x + side[0] * off, y + side[1] * off
            spans = [(-(half + t), half + t)]
            if side in doors:
                w = doors[side] / 2
                spans = [(-(half + t), -w), (w, half + t)]
            for lo, hi in spans:
                mid, hl = (lo + hi) / 2, (hi - lo) / 2
                if side[0]:
                    self.wall((cx, cy + mid), (t / 2, hl))
                else:
                    self.wall((cx + mid, cy), (hl, t / 2))

    def circular_room_walls(self, layout: Layout, node: str) -> None:
        """A ring of flat panels around a generated layout's circular room, open where each corridor
        arrives: the doorway spans the corridor's free width, the corridor's own walls close the rest."""
        (x, y), r, t = layout.positions[node], layout.room_radius(node), self.cfg.wall_thickness_m
        doors = sorted((math.atan2(far[1] - y, far[0] - x), math.asin(min(1.0, c.width_m / 2 / r)))
                       for c in layout.corridors if node in c.key for far in (c.ends_from(node)[1],))
        arcs = [(h + a, h_next - a_next + (2 * math.pi if k == len(doors) - 1 else 0.0))
                for k, ((h, a), (h_next, a_next)) in enumerate(zip(doors, doors[1:] + doors[:1]))]
        if not doors:
            arcs = [(0.0, 2 * math.pi)]
        for lo, hi in arcs:
            count = max(1, math.ceil((hi - lo) / ROOM_PANEL_MAX_RAD))
            step = (hi - lo) / count
            for k in range(count):
                mid = lo + (k + 0.5) * step
                self.wall((x + (r + t / 2) * math.cos(mid), y + (r + t / 2) * math.sin(mid)),
                          (r * math.tan(step / 2), t / 2), yaw=mid + math.pi / 2)  # inner corners meet

    def corridor_walls(self, layout: Layout, c: Corridor) -> None:
        """Both side walls, from room wall to room wall (into a circular room's ring, so no gap is left)."""
        p0, e, n = _frame(c)
        t, off = self.cfg.wall_thickness_m, c.width_m / 2 + self.cfg.wall_thickness_m / 2
        if layout.room_shape == RoomShape.SQUARE:
            lo, hi = layout.corridor_span(c, c.a)
        else:
            ra, rb = layout.room_radius(c.a), layout.room_radius(c.b)
            lo = math.sqrt(max(0.0, ra ** 2 - (c.width_m / 2 + t) ** 2))
            hi = c.length_m - math.sqrt(max(0.0, rb ** 2 - (c.width_m / 2 + t) ** 2))
        mid = p0 + (lo + hi) / 2 * e
        # upper / right wall first: the geom order drawn layouts always had, so they simulate bit for bit
        half, yaw = _oriented((float(e[0]), float(e[1])), (hi - lo) / 2, t / 2)
        for centre in sorted((mid + off * n, mid - off * n), key=lambda p: -(p[0] + p[1])):
            self.wall((float(centre[0]), float(centre[1])), half, yaw)


def _oriented(direction: tuple[float, float], half_length: float,
              half_across: float) -> tuple[tuple[float, float], float]:
    """(box half sizes, yaw) of a box lying along `direction`; axis-aligned directions get an unrotated
    box, so drawn layouts compile to exactly the geometry they always had."""
    ex, ey = direction
    if ey == 0.0:
        return (half_length, half_across), 0.0
    if ex == 0.0:
        return (half_across, half_length), 0.0
    return (half_length, half_across), math.atan2(ey, ex)


def _frame(c: Corridor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Origin (node a), unit direction a->b and left normal of a corridor."""
    p0, p1 = np.array(c.start), np.array(c.end)
    e = (p1 - p0) / np.linalg.norm(p1 - p0)
    return p0, e, np.array([-e[1], e[0]])


def _debris(c: Corridor, layout: Layout, cfg: PhysicsConfig,
            rng: np.random.Generator) -> list[tuple[Box, float, float]]:
    """Askew pieces against the walls, each leaving a passable gap by construction: (box, s along c, half length).

    A piece's free gap — measured at its narrowest, the skewed corner included — is drawn from
    `debris_gap_m`, whose floor is what the weaving planner needs plus a margin, so a partial blockage
    is passable as the scenario format says. Consecutive pieces go on opposite walls only when the free
    length between them holds the planner's S-bend from one gap to the other; otherwise on the same wall.
    On a site lane wider than `SiteConfig.partial_max_width_m` the pieces lie against the edges of a band
    that wide down the lane's middle (the lane beyond it stays open): the gap is then no farther aside than
    in the widest drawn corridor, which the weave reaches from a waypoint's short run-up.
    """
    p0, e, n = _frame(c)
    width = min(c.width_m, SITE.partial_max_width_m) if layout.room_shape == RoomShape.WAYPOINT else c.width_m
    lo, hi = layout.corridor_span(c, c.a)
    start, stop = lo + cfg.debris_end_clearance_m, hi - cfg.debris_end_clearance_m
    count = int(rng.integers(cfg.debris_count[0], cfg.debris_count[1] + 1))
    lengths = rng.uniform(*cfg.debris_length_m, size=count)
    slack = stop - start - float(lengths.sum()) - (count - 1) * cfg.debris_min_spacing_m
    while slack < 0 and count > 1:  # a short corridor holds fewer pieces
        count -= 1
        lengths = lengths[:count]
        slack = stop - start - float(lengths.sum()) - (count - 1) * cfg.debris_min_spacing_m
    offsets = np.sort(rng.uniform(0.0, max(slack, 0.0), size=count))
    yaw0 = math.atan2(e[1], e[0])
    robot_length = 2 * cfg.chassis_half_m[0] + 2 * cfg.obstacle_margin_m
    pieces: list[tuple[Box, float, float]] = []
    side, prev_end, prev_centre = (1.0 if rng.random() < 0.5 else -1.0), -math.inf, 0.0
    for k in range(count):
        hl = float(lengths[k]) / 2
        s_k = start + offsets[k] + float(lengths[:k].sum()) + k * cfg.debris_min_spacing_m + hl
        gap = float(rng.uniform(*cfg.debris_gap_m))
        skew = math.radians(float(rng.uniform(-cfg.debris_yaw_deg, cfg.debris_yaw_deg)))
        across = max((width - gap) / 2, cfg.wall_thickness_m / 2)  # half the width the piece may take
        hd = (across - hl * abs(math.sin(skew))) / math.cos(skew)
        if hd < cfg.wall_thickness_m / 2:  # too askew for so shallow a piece: lay it straighter
            skew = math.copysign(math.asin(min(1.0, max(0.0, across - cfg.wall_thickness_m / 2) / hl)), skew)
            hd = cfg.wall_thickness_m / 2
        gap_centre = -side * across  # lateral centre of the free gap, were the piece on `side`
        flip = 1.0 if rng.random() < 0.5 else -1.0
        if flip < 0 and (s_k - hl - prev_end) >= 2 * abs(-gap_centre - prev_centre) + robot_length:
            side, gap_centre = -side, -gap_centre  # room for the S-bend: the other wall
        prev_end, prev_centre = s_k + hl, gap_centre
        center = p0 + s_k * e + side * (width / 2 - across) * n
        box = Box("debris", c.key, (float(center[0]), float(center[1])), (hl, hd), yaw0 + skew)
        pieces.append((box, s_k, hl))
    return pieces


def _patch(c: Corridor, s_lo: float, s_hi: float, force_n: float) -> TerrainPatch:
    """The corridor's floor between distances s_lo and s_hi from node a."""
    p0, e, _ = _frame(c)
    return TerrainPatch(c.key, (float(p0[0]), float(p0[1])), (float(e[0]), float(e[1])), s_lo, s_hi,
                        c.width_m / 2, force_n)


def _barrier(c: Corridor, layout: Layout, cfg: PhysicsConfig) -> Box:
    p0, e, _ = _frame(c)
    center = p0 + 0.5 * sum(layout.corridor_span(c, c.a)) * e  # the middle of the corridor proper
    return Box("barrier", c.key, (float(center[0]), float(center[1])),
               (cfg.barrier_thickness_m / 2, c.width_m / 2 + cfg.wall_thickness_m), math.atan2(e[1], e[0]))


def _terrain_rgba(force_n: float, cfg: PhysicsConfig) -> list[float]:
    """Smooth concrete grey towards rubble brown with the corridor's resistance."""
    k = min(1.0, force_n / (7 * cfg.joules_per_unit))
    return [0.55 + 0.1 * k, 0.55 - 0.2 * k, 0.55 - 0.35 * k, 1.0]


def _check_topology(scenario: Scenario, layout: Layout) -> None:
    nodes, edges = {n.id for n in scenario.nodes}, {e.key for e in scenario.edges}
    if nodes != set(layout.positions) or edges != {c.key for c in layout.corridors}:
        raise MemoGuardError(f"{scenario.id}: its topology is not the {layout.family} layout's")


def site_lane_force_n(energy: CrossingEnergyModel, layout: Layout, corridor: Corridor, battery_cost: float,
                      cfg: PhysicsConfig) -> float:
    """Extra rolling resistance of a site lane, so that `energy` predicts a clear crossing at `battery_cost`:
    the lane's clear, terrain-free prediction (both directions, expected turns) is its base, and the terrain
    does the rest of the work (a cost below the base leaves the floor smooth)."""
    work = energy.coefficients[2] * layout.terrain_length_m(corridor)
    if work <= 0:
        raise MemoGuardError(f"{layout.family}: lane {corridor.a}-{corridor.b}: the energy model prices no "
                             f"terrain work (coefficient {energy.coefficients[2]!r})")
    return max(0.0, battery_cost - energy.clear_units(layout, corridor, cfg)) / work


def build_scene(scenario: Scenario, rng: np.random.Generator | None = None,
                cfg: PhysicsConfig | None = None, layout: Layout | None = None,
                energy: CrossingEnergyModel | None = None) -> Scene:
    """Compile the scene of `scenario` on `layout` (default: `sim.geometry.placement.layout_of(scenario)`);
    `rng` (default seed 0) places the debris. A site's lanes need the fitted `energy` model (the physical
    world's, `sim.physics.shipped_calibration.energy_model`); other layouts ignore it."""
    cfg = physics_or_default(cfg)
    rng = rng if rng is not None else np.random.default_rng(0)
    if layout is None:
        layout = layout_of(scenario)
    else:
        _check_topology(scenario, layout)
    site = layout.room_shape == RoomShape.WAYPOINT
    if site and (layout.grid is None or energy is None):
        raise MemoGuardError(f"{scenario.id}: a site scene needs its occupancy grid and the fitted energy model")
    spec = build_robot_spec(cfg)
    spec.modelname = f"memoguard_{scenario.id}"
    b = _Builder(spec, cfg)
    if site:  # the floor under the whole grid
        xs, ys = (list(v) for v in zip(*layout.grid.corners()))
        margin = cfg.floor_margin_m
    else:
        xs = [p[0] for p in layout.positions.values()]
        ys = [p[1] for p in layout.positions.values()]
        margin = 2 * max(layout.room_radius_m.values()) + cfg.floor_margin_m
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                            pos=[(min(xs) + max(xs)) / 2, (min(ys) + max(ys)) / 2, 0.0],
                            size=[(max(xs) - min(xs)) / 2 + margin, (max(ys) - min(ys)) / 2 + margin, 0.1],
                            rgba=[0.5, 0.5, 0.52, 1.0])
    spec.worldbody.add_light(name="sun", pos=[(min(xs) + max(xs)) / 2, (min(ys) + max(ys)) / 2, 15.0],
                             dir=[0.0, 0.0, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    visibility = {n.id: n.visibility for n in scenario.nodes}
    for node, (x, y) in layout.positions.items():
        if layout.room_shape == RoomShape.SQUARE:
            b.square_room_walls(layout, node)
        elif layout.room_shape == RoomShape.CIRCLE:
            b.circular_room_walls(layout, node)
        spec.worldbody.add_geom(name=f"node/{node}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                                size=[cfg.marker_radius_m, 0.001, 0], pos=[x, y, 0.002],
                                rgba=PAD_RGBA if node == layout.charger else VISIBILITY_RGBA[visibility[node]],
                                contype=0, conaffinity=0, group=1)
    boxes = _grid_walls(layout.grid) if site else ()
    for k, box in enumerate(boxes):
        b.box(f"wall/{k}", box.center, box.half_size, cfg.wall_height_m, WALL_RGBA, box.yaw)
    edges = {e.key: e for e in scenario.edges}
    terrain, obstacles = [], []
    floor_n = cfg.floor_rolling_coeff * cfg.robot_mass_kg * cfg.gravity
    for c in layout.corridors:
        edge = edges[c.key]
        if site:
            force = site_lane_force_n(energy, layout, c, edge.battery_cost, cfg)
            if edge.obstacle == Obstacle.PARTIAL and c.width_m < SITE.partial_min_width_m:
                raise MemoGuardError(f"{scenario.id}: edge {c.a}-{c.b}: partial_blockage on a {c.width_m} m lane "
                                     f"(debris needs at least {SITE.partial_min_width_m} m to leave a passable gap)")
        else:
            b.corridor_walls(layout, c)
            force = cfg.terrain_force_n(edge.battery_cost, c.length_m, layout.terrain_length_m(c))
        name = f"{c.a}--{c.b}"
        start, end = layout.corridor_span(c, c.a)
        aprons: list[tuple[float, float]] = []
        if edge.obstacle == Obstacle.PARTIAL:
            for k, (box, s_k, hl) in enumerate(_debris(c, layout, cfg, rng)):
                b.box(f"debris/{name}/{k}", box.center, box.half_size, cfg.debris_height_m, DEBRIS_RGBA, box.yaw)
                obstacles.append(box)
                aprons.append((max(start, s_k - hl - cfg.rubble_apron_m), min(end, s_k + hl + cfg.rubble_apron_m)))
        elif edge.obstacle == Obstacle.BLOCKED:
            box = _barrier(c, layout, cfg)
            b.box(f"barrier/{name}", box.center, box.half_size, cfg.wall_height_m, BARRIER_RGBA, box.yaw)
            obstacles.append(box)
        rubble_force = cfg.rubble_factor * force + (cfg.rubble_factor - 1) * floor_n
        s = start
        for k, (lo, hi) in enumerate(aprons + [(end, end)]):
            if lo - s > ROUNDING_M:  # smooth corridor floor up to the next apron (a rounding sliver is none)
                terrain.append(_patch(c, s, lo, force))
                b.floor_patch(f"terrain/{name}/{k}", terrain[-1], _terrain_rgba(force, cfg))
            if hi - max(lo, s) > ROUNDING_M:
                terrain.append(_patch(c, max(lo, s), hi, rubble_force))
                b.floor_patch(f"rubble/{name}/{k}", terrain[-1], RUBBLE_RGBA)
            s = max(s, hi)
    for k, (x, y) in enumerate(layout.beacons):
        spec.worldbody.add_geom(name=f"beacon/{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                                size=[cfg.beacon_radius_m, 0, 0], pos=[x, y, cfg.beacon_height_m],
                                rgba=[1.0, 1.0, 1.0, 1.0], contype=0, conaffinity=0, group=1)
    try:
        model = spec.compile()
    except ValueError as err:
        raise MemoGuardError(f"{scenario.id}: scene does not compile ({err})") from None
    return Scene(scenario=scenario, layout=layout, spec=spec, model=model, handles=RobotHandles.resolve(model, cfg),
                 terrain=tuple(terrain), obstacles=tuple(obstacles), walls=tuple(b.walls), cfg=cfg, wall_boxes=boxes)


def scene_seed(scenario: Scenario) -> int:
    """The scenario's part of a trial's debris seed: its id."""
    return int.from_bytes(hashlib.sha256(scenario.id.encode()).digest()[:8], "big") >> 1


def trial_debris_rng(scenario: Scenario, trial_seed: int) -> np.random.Generator:
    """Where a trial meets its debris: drawn per trial (its world seed, a results line's `seed`), within
    what the scenario file fixes (which corridors are partially blocked)."""
    return np.random.default_rng([scene_seed(scenario), trial_seed])


def export_scene_xml(scenario: Scenario, path: str | os.PathLike, trial_seed: int = 0,
                     cfg: PhysicsConfig | None = None, energy: CrossingEnergyModel | None = None) -> Path:
    """Write the MJCF that `scenario` becomes for the trial with world seed `trial_seed` (debris placed
    as the physical world places it; a site needs the world's `energy` model); returns the path written."""
    cfg = physics_or_default(cfg)
    path = Path(path)
    xml = build_scene(scenario, trial_debris_rng(scenario, trial_seed), cfg, energy=energy).to_xml()
    write_text_atomic(path, xml)  # no stray temporary file when `path` cannot be written
    return path
