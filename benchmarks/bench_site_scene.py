"""A real site's scene cost: reading a big map, merging its walls, placing beacons, and stepping MuJoCo among them.

    python benchmarks/bench_site_scene.py [--noise 0.15] [--steps 4000]

Writes a synthetic 30 x 50 m warehouse at 3 cm (1000 x 1667 px: outer walls, two blocks of shelving
rows with a cross aisle, pillars; optionally jagged by `--noise`, the share of wall-side free pixels
turned occupied, as a SLAM scan's edges are) to a temporary folder as map.yaml + map.png, plus a
route graph along its aisles (~80 lanes). Times read_map, the clearance field, wall_boxes
and place_beacons, and prints the box count (and the depot's, when
../shared/sites/depot, or $MEMOGUARD_SITES/depot, is there). Then, with MuJoCo: the mj_step rate of a free box (a robot-sized
body resting on a plane) among the warehouse's wall boxes against among 165 boxes (a generated
layout's size), as a ratio, and the cost of nine rays (`mj_multiRay`) among each. Prints ratios,
asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from memoguard.sim.geometry.beacons import place_beacons
from memoguard.sim.geometry.grid_walls import WallBox, wall_boxes
from memoguard.sim.geometry.site_config import SiteConfig
from memoguard.sim.scenarios.map_server import read_map

RES = 0.03
WIDTH_M, HEIGHT_M = 50.0, 30.0
DEPOT = Path(os.environ.get("MEMOGUARD_SITES") or Path(__file__).resolve().parents[2] / "shared" / "sites") / "depot" / "depot.yaml"


def warehouse(folder: Path, noise: float, seed: int = 0) -> tuple[Path, dict[str, tuple[float, float]],
                                                                  list[tuple[tuple[float, float], tuple[float, float]]]]:
    """Write the warehouse map (PNG, trinary) and return its YAML path, node positions and lanes."""
    from PIL import Image

    rows, cols = round(HEIGHT_M / RES), round(WIDTH_M / RES)
    img = np.full((rows, cols), 254, np.uint8)  # image row 0 is the top (y = 30 m)

    def block(x0: float, y0: float, x1: float, y1: float, value: int = 0) -> None:
        r0, r1 = rows - round(y1 / RES), rows - round(y0 / RES)
        img[max(r0, 0):max(r1, 0), round(x0 / RES):round(x1 / RES)] = value

    block(0, 0, WIDTH_M, 0.2)
    block(0, HEIGHT_M - 0.2, WIDTH_M, HEIGHT_M)
    block(0, 0, 0.2, HEIGHT_M)
    block(WIDTH_M - 0.2, 0, WIDTH_M, HEIGHT_M)
    aisles = [2.0 + 4.0 * k for k in range(7)]  # aisle centre lines; racks between them
    for y in aisles[:-1]:
        for x0, x1 in ((5.0, 24.5), (28.5, 45.0)):
            block(x0, y + 1.4, x1, y + 2.6)  # a 1.2 m deep rack, 2.8 m aisles
            block(x0 + 0.05, y + 1.45, x1 - 0.05, y + 2.55, 205)  # its unseen inside
    for x in (10.0, 20.0, 34.0, 40.0):
        block(x - 0.2, 27.0, x + 0.2, 27.4)  # pillars beyond the last aisle
    if noise:
        rng = np.random.default_rng(seed)
        free = img == 254
        wall = ~free
        edge = free & (np.roll(wall, 1, 0) | np.roll(wall, -1, 0) | np.roll(wall, 1, 1) | np.roll(wall, -1, 1))
        img[edge & (rng.random(img.shape) < noise)] = 0
    Image.fromarray(img).save(folder / "map.png")
    yaml = folder / "map.yaml"
    yaml.write_text("image: map.png\nmode: trinary\nresolution: 0.03\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                    "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    xs = [2.5, 8.0, 13.0, 18.0, 23.0, 26.5, 32.0, 37.0, 42.0, 47.0]
    positions = {f"N{i}_{j}": (x, y) for i, y in enumerate(aisles) for j, x in enumerate(xs)}
    lanes = [(positions[f"N{i}_{j}"], positions[f"N{i}_{j + 1}"]) for i in range(len(aisles)) for j in range(len(xs) - 1)]
    lanes += [(positions[f"N{i}_{j}"], positions[f"N{i + 1}_{j}"]) for i in range(len(aisles) - 1) for j in (0, 5, 9)]
    return yaml, positions, lanes


def timed(label: str, fn, *args):
    start = time.perf_counter()
    out = fn(*args)
    print(f"  {label:<28} {time.perf_counter() - start:7.3f} s")
    return out


def depot_graph() -> tuple[dict[str, tuple[float, float]], list[tuple[tuple[float, float], tuple[float, float]]]]:
    """The depot's route graph as node positions and undirected lanes."""
    data = json.loads((DEPOT.parent / "depot_graph.geojson").read_text())
    positions = {str(f["properties"]["id"]): tuple(f["geometry"]["coordinates"][:2]) for f in data["features"]
                 if f["geometry"]["type"] == "Point"}
    pairs = {frozenset((str(f["properties"]["startid"]), str(f["properties"]["endid"]))) for f in data["features"]
             if f["geometry"]["type"] == "LineString"}
    return positions, [tuple(positions[n] for n in sorted(p)) for p in sorted(pairs, key=sorted)]


def site(yaml: Path, positions, lanes, cfg: SiteConfig) -> tuple[tuple[WallBox, ...], tuple[WallBox, ...]]:
    """(the bounded boxes, the exact cover before any coarsening), timing every step."""
    start = time.perf_counter()
    grid = timed("read_map", read_map, yaml).grid
    timed("clearance", lambda: grid.clearance)
    boxes = timed("wall_boxes", wall_boxes, grid, cfg)
    beacons = timed(f"place_beacons ({len(lanes)} lanes)", place_beacons, grid, positions, lanes, cfg) if lanes else ()
    print(f"  {'total':<28} {time.perf_counter() - start:7.3f} s   {grid.rows} x {grid.cols} cells: "
          f"{len(boxes)} boxes (bound {cfg.max_wall_boxes}), {len(beacons)} beacons "
          f"({sum(grid.is_free(*b) for b in beacons)} on posts)")
    exact = wall_boxes(grid, dataclasses.replace(cfg, max_wall_boxes=10**9))
    print(f"  {'exact cover (no coarsening)':<28} {len(exact)} boxes")
    return boxes, exact


def scene_rates(boxes: list[tuple[tuple[float, float], tuple[float, float], float]], robot: tuple[float, float],
                steps: int) -> tuple[float, float]:
    """(mj_step per second, seconds per nine-ray mj_multiRay) of a free box on a plane among `boxes`."""
    import mujoco

    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1])
    for (x, y), (hx, hy), yaw in boxes:
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[x, y, 0.5], size=[hx, hy, 0.5],
                                quat=[math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    body = spec.worldbody.add_body(pos=[robot[0], robot[1], 0.12])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.28, 0.22, 0.1], mass=20)
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qvel[0] = 0.5  # drive it along the aisle so contacts and the broad phase are exercised
    mujoco.mj_forward(model, data)
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    rate = steps / (time.perf_counter() - start)
    angles = np.linspace(-math.pi / 3, math.pi / 3, 9)
    vec = np.stack((np.cos(angles), np.sin(angles), np.zeros(9)), axis=1).ravel()
    geomid = np.zeros(9, np.int32)
    dist = np.zeros(9)
    pnt = np.array([robot[0], robot[1], 0.3])
    geomgroup = np.array([1, 1, 1, 1, 1, 1], np.uint8)
    reps = 2000
    start = time.perf_counter()
    for _ in range(reps):
        mujoco.mj_multiRay(model, data, pnt, vec, geomgroup, 1, -1, geomid, dist, None, 9, 4.0)
    return rate, (time.perf_counter() - start) / reps


def generated_boxes(count: int, keep_clear: tuple[float, float]) -> list[tuple[tuple[float, float], tuple[float, float], float]]:
    """`count` wall panels (0.1 m thick, 1-5 m long, any heading) spread over the same floor, none within
    2 m of `keep_clear` (where the robot drives)."""
    rng = np.random.default_rng(1)
    out = []
    while len(out) < count:
        x, y = rng.uniform(0, WIDTH_M), rng.uniform(0, HEIGHT_M)
        half, yaw = float(rng.uniform(0.5, 2.5)), float(rng.uniform(0, math.pi))
        if abs(y - keep_clear[1]) > 2.0 + half or not keep_clear[0] - 2 - half < x < keep_clear[0] + 6 + half:
            out.append(((float(x), float(y)), (half, 0.05), yaw))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noise", type=float, default=0.15)
    parser.add_argument("--steps", type=int, default=4000)
    args = parser.parse_args()
    cfg = SiteConfig()
    from scipy import ndimage, spatial  # noqa: F401  (imported before the clock starts)

    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, noise in (("clean", 0.0), (f"noise {args.noise}", args.noise)):
            folder = Path(tmp) / label.replace(" ", "_")
            folder.mkdir()
            yaml, positions, lanes = warehouse(folder, noise)
            print(f"warehouse 30 x 50 m at 3 cm, {label}:")
            results[label], exact = site(yaml, positions, lanes, cfg)
            if len(exact) > len(results[label]):
                results[f"{label}, exact"] = exact
    depot_robot = None
    if DEPOT.is_file():
        print("depot:")
        positions, lanes = depot_graph()
        results["depot"], _ = site(DEPOT, positions, lanes, cfg)
        depot_robot = positions[min(positions)]
    robot = (26.5, 2.0)  # the front cross aisle
    rates = {}
    for label, boxes in results.items():
        rates[label] = scene_rates([(b.center, b.half_size, b.yaw) for b in boxes],
                                   depot_robot if label == "depot" else robot, args.steps)
    rates["165 boxes"] = scene_rates(generated_boxes(165, robot), robot, args.steps)
    base_rate, base_rays = rates["165 boxes"]
    print("scene                 boxes   mj_step/s  vs 165 boxes   9 rays (µs)  vs 165 boxes")
    for label, (rate, rays) in rates.items():
        n = 165 if label == "165 boxes" else len(results[label])
        print(f"{label:<20} {n:>6} {rate:>11.0f} {rate / base_rate:>13.2f} {rays * 1e6:>13.1f} {rays / base_rays:>13.2f}")


if __name__ == "__main__":
    main()
