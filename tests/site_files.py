"""Small sites the site tests write themselves: a map_server map (PGM + YAML) of a few rooms and corridors,
and a Nav2 Route Server graph (GeoJSON) over it; and two maps with no graph (an office, an L-shaped warehouse)
for deriving one.

The map (12 x 8 m at 5 cm): rooms A (lower left), B (lower right), C (upper left), D (upper right);
corridors A-B 1 m wide, C-D 2 m wide, A-C 2 m wide, B-D 1 m wide. The graph: one node per room centre,
one in the middle of each horizontal corridor, and a dead end in room D — a loop of six with a spur.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

DEPOT = Path(os.environ.get("MEMOGUARD_SITES") or Path(__file__).resolve().parents[2] / "shared" / "sites") / "depot"
"""The real site beside the repository (../shared/sites/depot, or under $MEMOGUARD_SITES); tests skip when it is absent."""

FREE, OCCUPIED, UNKNOWN = 254, 0, 205
RESOLUTION = 0.05
SIZE_M = (12.0, 8.0)
ROOMS = {"A": (0.5, 0.5, 4.5, 3.5), "B": (7.5, 0.5, 11.5, 3.5), "C": (0.5, 4.5, 4.5, 7.5),
         "D": (7.5, 4.5, 11.5, 7.5)}
CORRIDORS = {"AB": (4.5, 1.5, 7.5, 2.5), "CD": (4.5, 5.0, 7.5, 7.0), "AC": (1.5, 3.5, 3.5, 4.5),
             "BD": (9.0, 3.5, 10.0, 4.5)}
NODES = {0: (2.5, 2.0), 1: (9.5, 2.0), 2: (2.5, 6.0), 3: (9.5, 6.0), 4: (6.0, 6.0), 5: (6.0, 2.0),
         6: (10.5, 6.8)}
EDGES = ((0, 5), (5, 1), (0, 2), (1, 3), (2, 4), (4, 3), (3, 6))


OFFICE_SIZE_M = (16.0, 10.0)
OFFICE = (
    (0.5, 4.0, 15.5, 6.0),  # the corridor, 2 m wide
    *((x, 0.5, x + 3.0, 3.5) for x in (0.5, 4.5, 8.5, 12.5)),  # four offices below it
    *((x, 6.5, x + 3.0, 9.5) for x in (0.5, 4.5, 8.5, 12.5)),  # and four above
    *((x + 1.0, 3.5, x + 2.0, 4.0) for x in (0.5, 4.5, 8.5, 12.5)),  # their 1 m doors
    *((x + 1.0, 6.0, x + 2.0, 6.5) for x in (0.5, 4.5, 8.5, 12.5)),
    (11.5, 1.5, 12.5, 2.5), (3.5, 7.5, 4.5, 8.5),  # a door between two offices below, and two above
)
"""An office (16 x 10 m): eight 3 x 3 m rooms off a 2 m corridor, each through a 1 m door; two pairs of offices
share a door too (two loops: a site needs a detour for its traps)."""
HALL_SIZE_M = (20.0, 14.0)
HALL = ((0.5, 0.5, 19.5, 6.5), (0.5, 0.5, 6.5, 13.5))
HALL_BLOCKS = ((8.0, 3.0, 17.0, 4.0), (3.0, 9.0, 4.0, 10.0))
"""An L-shaped warehouse (20 x 14 m): a rack 9 m long in its long arm, with 2.5 m aisles round it (a loop),
and a pillar in its short arm."""
HALL_RESOLUTION = 0.04


def site_pixels(rects: Iterable[tuple[float, float, float, float]] | None = None,
                size_m: tuple[float, float] = SIZE_M, resolution: float = RESOLUTION,
                blocks: Iterable[tuple[float, float, float, float]] = ()) -> np.ndarray:
    """The map image (first row the top, as map_server stores it): occupied, with `rects` (x0, y0, x1, y1
    metres from the lower-left corner) free, then `blocks` occupied, and the outer 0.2 m unknown."""
    cols, rows = round(size_m[0] / resolution), round(size_m[1] / resolution)
    image = np.full((rows, cols), OCCUPIED, np.uint8)
    band = round(0.2 / resolution)
    image[:band, :] = image[-band:, :] = UNKNOWN
    image[:, :band] = image[:, -band:] = UNKNOWN
    for value, boxes in ((FREE, rects if rects is not None else (*ROOMS.values(), *CORRIDORS.values())),
                         (OCCUPIED, blocks)):
        for x0, y0, x1, y1 in boxes:
            r0, r1 = rows - round(y1 / resolution), rows - round(y0 / resolution)
            image[r0:r1, round(x0 / resolution):round(x1 / resolution)] = value
    return image


def write_office(folder: Path) -> Path:
    return write_map(folder, "office", site_pixels(OFFICE, OFFICE_SIZE_M))


def write_hall(folder: Path) -> Path:
    return write_map(folder, "hall", site_pixels(HALL, HALL_SIZE_M, HALL_RESOLUTION, HALL_BLOCKS), HALL_RESOLUTION)


def write_map(folder: Path, name: str = "site", image: np.ndarray | None = None,
              resolution: float = RESOLUTION, origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Path:
    """`folder/name.yaml` and `folder/name.pgm` (P5, trinary); the YAML's path."""
    image = site_pixels() if image is None else image
    folder.mkdir(parents=True, exist_ok=True)
    rows, cols = image.shape
    (folder / f"{name}.pgm").write_bytes(f"P5\n{cols} {rows}\n255\n".encode() + image.tobytes())
    yaml = folder / f"{name}.yaml"
    yaml.write_text(f"image: {name}.pgm\nmode: trinary\nresolution: {resolution}\n"
                    f"origin: [{origin[0]}, {origin[1]}, {origin[2]}]\nnegate: 0\noccupied_thresh: 0.65\n"
                    f"free_thresh: 0.25\n")
    return yaml


def graph_doc(nodes: Mapping[int, tuple[float, float]] = NODES, edges: Iterable[tuple[int, int]] = EDGES,
              both_ways: bool = True, node_props: Mapping[int, dict[str, Any]] | None = None) -> dict[str, Any]:
    """A Route Server FeatureCollection: a Point per node, a LineString per direction of each edge."""
    features = [{"type": "Feature", "properties": {"id": n, **(node_props or {}).get(n, {})},
                 "geometry": {"type": "Point", "coordinates": list(p)}} for n, p in nodes.items()]
    edge_id = 1000
    for a, b in edges:
        for start, end in ((a, b), (b, a)) if both_ways else ((a, b),):
            features.append({"type": "Feature", "properties": {"id": edge_id, "startid": start, "endid": end},
                             "geometry": {"type": "LineString",
                                          "coordinates": [list(nodes[start]), list(nodes[end])]}})
            edge_id += 1
    return {"type": "FeatureCollection", "name": "graph", "features": features}


def write_graph(path: Path, doc: Mapping[str, Any] | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(graph_doc() if doc is None else doc, indent=1))
    return path


def use_shipped_fit(monkeypatch) -> None:
    """Price corridors with the shipped coefficients as they are: the importer asks
    `shipped_calibration.energy_model`, which recalibrates (minutes) whenever the physics code has changed
    since the shipped fit; the importer's tests are about the import, not the fit."""
    from importlib import resources

    from memoguard.sim.physics import shipped_calibration
    from memoguard.sim.physics.energy_model import CrossingEnergyModel
    doc = json.loads((resources.files("memoguard.models") / "energy_model.json").read_text())
    model = CrossingEnergyModel(tuple(float(c) for c in doc["coefficients"]))
    monkeypatch.setattr(shipped_calibration, "energy_model", lambda trials, seed, cfg=None: model)
