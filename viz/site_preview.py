"""A picture of an imported site, to judge its route graph before generating scenarios from it: the map (free
light grey, occupied black, unknown dark grey), every lane drawn at its width, every node labelled with its
name, and Base, Safe_WP, the targets and the alternate viewpoints in their own colours."""

from __future__ import annotations

import io
import os
from dataclasses import dataclass

import numpy as np

from memoguard.atomic import write_bytes_atomic
from memoguard.sim.scenarios.occupancy import Cell
from memoguard.sim.sites.importer import SiteImport

RGB = tuple[int, int, int]


@dataclass(frozen=True)
class PreviewConfig:
    free: RGB = (222, 222, 222)
    occupied: RGB = (0, 0, 0)
    unknown: RGB = (110, 110, 110)
    lane: tuple[int, int, int, int] = (60, 120, 220, 90)
    """Lanes are translucent bands at their width, so the walls they pass stay visible."""
    lane_line: RGB = (30, 70, 160)
    node: RGB = (255, 255, 255)
    base: RGB = (30, 160, 60)
    charger: RGB = (240, 140, 20)
    target: RGB = (210, 30, 30)
    alternate: RGB = (140, 60, 190)
    text: RGB = (20, 20, 20)
    long_side_px: int = 1600
    """The map is scaled up by a whole factor to about this on its long side (a label needs ~10 px)."""
    node_radius_px: int = 6
    font_px: int = 13


def write_preview(site: SiteImport, path: str | os.PathLike, cfg: PreviewConfig = PreviewConfig()) -> None:
    """The preview of `site` as a PNG at `path` (written atomically)."""
    write_bytes_atomic(path, preview_png(site, cfg))


def preview_png(site: SiteImport, cfg: PreviewConfig = PreviewConfig()) -> bytes:
    from PIL import Image, ImageDraw

    grid = site.grid
    scale = max(1, round(cfg.long_side_px / max(grid.rows, grid.cols)))
    colours = np.zeros((len(Cell), 3), dtype=np.uint8)
    colours[[Cell.FREE, Cell.OCCUPIED, Cell.UNKNOWN]] = cfg.free, cfg.occupied, cfg.unknown
    cells = colours[np.flipud(grid.cells)]  # image rows run top-down
    image = Image.fromarray(cells, "RGB").resize((grid.cols * scale, grid.rows * scale), Image.NEAREST)
    per_m = scale / grid.resolution

    def pixel(n: int) -> tuple[float, float]:
        u, v = grid.to_grid(*site.graph.nodes[n].position)
        return u * per_m, (grid.rows * scale) - v * per_m

    bands = Image.new("RGBA", image.size, (0, 0, 0, 0))
    draw_bands = ImageDraw.Draw(bands)
    for lane in site.lanes:
        draw_bands.line([pixel(lane.a), pixel(lane.b)], fill=cfg.lane, width=max(1, round(lane.width_m * per_m)))
    image = Image.alpha_composite(image.convert("RGBA"), bands).convert("RGB")
    draw = ImageDraw.Draw(image)
    for lane in site.lanes:
        draw.line([pixel(lane.a), pixel(lane.b)], fill=cfg.lane_line, width=1)
    font = _font(cfg.font_px)
    role = {site.base: cfg.base, site.charger: cfg.charger, **{t: cfg.target for t in site.targets},
            **{a: cfg.alternate for a in site.alternates}}
    r = cfg.node_radius_px
    dots = {n: (*pixel(n), r + 3 if n in role else r) for n in site.graph.nodes}
    taken = [(x - big, y - big, x + big, y + big) for x, y, big in dots.values()]
    for n, (x, y, big) in dots.items():
        draw.ellipse([x - big, y - big, x + big, y + big], fill=role.get(n, cfg.node), outline=cfg.text)
    for n, (x, y, big) in dots.items():
        anchor, box = _label_box(draw, font, site.names[n], x, y, big, image.size, taken)
        taken.append(box)
        draw.text(anchor, site.names[n], fill=role.get(n, cfg.text), font=font, stroke_width=2,
                  stroke_fill=cfg.node)
    legend = [("Base", cfg.base), ("Safe_WP", cfg.charger), ("target", cfg.target), ("alternate", cfg.alternate),
              (f"{site.name}: {site.nodes} nodes, {site.corridors} lanes", cfg.text)]
    for i, (label, colour) in enumerate(legend):
        y = 4 + i * (cfg.font_px + 4)
        draw.rectangle([4, y, 4 + cfg.font_px, y + cfg.font_px], fill=colour)
        draw.text((8 + cfg.font_px, y), label, fill=cfg.text, font=font, stroke_width=2, stroke_fill=cfg.node)
    out = io.BytesIO()
    image.save(out, "PNG", optimize=True)
    return out.getvalue()


Box = tuple[float, float, float, float]
"""(left, top, right, bottom) in image pixels."""


def _label_box(draw, font, text: str, x: float, y: float, big: float, size: tuple[int, int],
               taken: list[Box]) -> tuple[tuple[float, float], Box]:
    """(where to draw, the box the glyphs cover) of a node's label: right of the dot, else left, above or
    below — the first place inside the image that covers no dot or label already drawn, else the one that
    covers the least."""
    left, top, right, bottom = draw.textbbox((0, 0), text, font=font, stroke_width=2)
    w, h = right - left, bottom - top
    gap = big + 2
    places = [(x + gap, y - h / 2), (x - gap - w, y - h / 2), (x - w / 2, y - gap - h), (x - w / 2, y + gap)]

    def cost(place: tuple[float, float]) -> tuple[float, float]:
        u, v = place
        outside = max(0.0, -u) + max(0.0, u + w - size[0]) + max(0.0, -v) + max(0.0, v + h - size[1])
        overlap = sum(max(0.0, min(u + w, b[2]) - max(u, b[0])) * max(0.0, min(v + h, b[3]) - max(v, b[1]))
                      for b in taken)
        return outside, overlap

    u, v = min(places, key=cost)  # min keeps the first of equals: right of the dot when it is free
    return (u - left, v - top), (u, v, u + w, v + h)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # a Pillow without FreeType: its one bitmap size
        return ImageFont.load_default()
