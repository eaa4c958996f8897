"""The medial axis (skeleton) of free space, and its branches between junctions and dead ends.

The skeleton is taken by directional parallel thinning (Rosenfeld's): the north, south, east and west border
pixels are removed in turn, in parallel, when they are 8-simple and not end points. That keeps the topology
of the free space (one loop round every island, nothing cut) and leaves a line one pixel thin down the middle
of every corridor. Only the pixels next to a removed one are looked at again, so the cost grows with the
free area, not the area times the widest room's width: a 30 x 50 m map at 3 cm thins in about a second.
scikit-image's `skeletonize` would do the same thinning; this is short, exact and spares a dependency.

Pixels are flat indices into the image padded by one cell (`Skeleton.width` a row), so every pixel has eight
neighbours without a bounds check.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

RING = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))
"""The eight neighbours (row, col offsets), in order round the pixel: bit k of a pixel's code is RING[k]."""
FOUR = (0, 2, 4, 6)
"""The 4-neighbours' places in RING."""


@dataclass(frozen=True)
class Branch:
    """Skeleton pixels from node `a`'s pixel to node `b`'s (both included, 8-connected in between)."""

    a: int
    b: int
    pixels: tuple[int, ...]


@dataclass(frozen=True)
class Skeleton:
    shape: tuple[int, int]
    """The unpadded image's (rows, cols)."""
    nodes: tuple[int, ...]
    """Each node's pixel: a junction's (the pixel of its cluster the caller ranks first), a dead end's, or a
    pixel the caller asked for."""
    kinds: tuple[str, ...]
    """"junction", "dead_end" or "marked" (asked for, or a pixel that stands for a loop with no junction)."""
    branches: tuple[Branch, ...]
    marked: tuple[int, ...]
    """The node of each pixel the caller marked, in its order."""

    @property
    def width(self) -> int:
        return self.shape[1] + 2

    def cells(self, pixels) -> tuple[np.ndarray, np.ndarray]:
        return unpad_index(pixels, self.width)


def unpad_index(pixels, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the unpadded image for flat padded `pixels`."""
    rows, cols = np.divmod(np.asarray(pixels, dtype=np.int64), width)
    return rows - 1, cols - 1


def pad_index(rows: np.ndarray, cols: np.ndarray, width: int) -> np.ndarray:
    """Flat padded indices of unpadded (rows, cols)."""
    return (np.asarray(rows, dtype=np.int64) + 1) * width + np.asarray(cols, dtype=np.int64) + 1


def thin(mask: np.ndarray) -> np.ndarray:
    """The skeleton of `mask` (bool, rows x cols), one pixel thin and 8-connected where `mask` is."""
    rows, cols = mask.shape
    width = cols + 2
    img = np.pad(mask, 1).astype(np.uint8).ravel()
    ring = np.array([dr * width + dc for dr, dc in RING], dtype=np.int64)
    weights = (1 << np.arange(8)).astype(np.int64)
    deletable = _deletable()
    pixels = np.flatnonzero(img)
    pending = np.zeros(img.size, dtype=np.uint8)  # bit d: to be looked at in direction d
    pending[pixels[(img[pixels[:, None] + ring[list(FOUR)]] == 0).any(axis=1)]] = 0b1111
    idle, step = 0, 0
    while idle < 4:
        bit = np.uint8(1 << (step % 4))
        toward = ring[FOUR[step % 4]]
        step += 1
        candidates = np.flatnonzero(pending & bit)
        pending[candidates] &= ~bit
        candidates = candidates[(img[candidates] == 1) & (img[candidates + toward] == 0)]
        codes = img[candidates[:, None] + ring] @ weights
        gone = candidates[deletable[codes]]
        img[gone] = 0  # all at once: each was judged on the image before this pass
        pending[(gone[:, None] + ring).ravel()] = 0b1111  # a neighbour went: look again in every direction
        idle = idle + 1 if gone.size == 0 else 0
    return img.reshape(rows + 2, width)[1:-1, 1:-1].astype(bool)


@lru_cache(maxsize=1)
def _deletable() -> np.ndarray:
    """For each of the 256 neighbourhood codes: whether the pixel is 8-simple and not an end point (one
    8-connected piece of foreground around it, one 4-connected piece of background touching it)."""
    out = np.zeros(256, dtype=bool)
    for code in range(256):
        fg = {RING[k] for k in range(8) if code >> k & 1}
        bg = set(RING) - fg
        touching_bg = [p for p in bg if abs(p[0]) + abs(p[1]) == 1]
        out[code] = (len(fg) >= 2 and _pieces(fg, diagonal=True) == 1
                     and _pieces(bg, diagonal=False, seeds=touching_bg) == 1)
    return out


def _pieces(cells: set, diagonal: bool, seeds=None) -> int:
    """Connected pieces of `cells` (a part of the 3 x 3 ring), counting only those holding a seed if given."""
    left, count = set(cells), 0
    for seed in (sorted(left) if seeds is None else seeds):
        if seed not in left:
            continue
        count += 1
        stack = [seed]
        left.discard(seed)
        while stack:
            r, c = stack.pop()
            for p in list(left):
                if abs(p[0] - r) <= 1 and abs(p[1] - c) <= 1 and (diagonal or abs(p[0] - r) + abs(p[1] - c) == 1):
                    left.discard(p)
                    stack.append(p)
    return count


def skeleton_graph(skel: np.ndarray, rank: np.ndarray, marked: tuple[int, ...] = ()) -> Skeleton:
    """The skeleton's nodes and branches. A junction is an 8-connected cluster of pixels with three or more
    skeleton neighbours, stood for by its pixel of highest `rank` (an array like `skel`, e.g. the
    clearance; ties by pixel); a dead end is a pixel with one; `marked` pixels (flat padded) are nodes too
    (`Skeleton.marked` says which: a marked pixel in a junction's cluster is that junction)."""
    from scipy import ndimage

    rows, cols = skel.shape
    width = cols + 2
    padded = np.pad(skel, 1)
    flat = padded.ravel()
    ring = [dr * width + dc for dr, dc in RING]
    degree = ndimage.convolve(padded.astype(np.uint8), np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], np.uint8),
                              mode="constant").ravel() * flat
    node_of = np.full(flat.size, -1, dtype=np.int64)
    nodes: list[int] = []
    kinds: list[str] = []

    def add(pixels, pixel: int, kind: str) -> None:
        node_of[pixels] = len(nodes)
        nodes.append(int(pixel))
        kinds.append(kind)

    clusters = ndimage.label(degree.reshape(padded.shape) >= 3, structure=np.ones((3, 3), bool))[0].ravel()
    score = np.pad(rank, 1).ravel()
    members = np.flatnonzero(clusters)
    members = members[np.lexsort((members, -score[members], clusters[members]))]
    starts = np.flatnonzero(np.r_[True, np.diff(clusters[members]) != 0]) if members.size else members
    for begin, end in zip(starts, np.r_[starts[1:], members.size]):
        add(members[begin:end], members[begin], "junction")
    for pixel in sorted(set(marked)):
        if node_of[pixel] < 0:
            add(pixel, pixel, "marked")
    for pixel in np.flatnonzero(degree == 1):
        if node_of[pixel] < 0:
            add(pixel, pixel, "dead_end")
    branches: list[Branch] = []
    seen = np.zeros(flat.size, dtype=bool)
    adjacent: set[tuple[int, int]] = set()

    def trace(node: int) -> None:
        own = np.flatnonzero(node_of == node) if kinds[node] == "junction" else (nodes[node],)
        for start in own:
            for nxt in (int(start) + s for s in ring):
                if not flat[nxt] or seen[nxt] or node_of[nxt] == node:
                    continue
                if node_of[nxt] >= 0:  # two nodes side by side
                    other = int(node_of[nxt])
                    if (min(node, other), max(node, other)) not in adjacent:
                        adjacent.add((min(node, other), max(node, other)))
                        branches.append(Branch(node, other, (nodes[node], nodes[other])))
                    continue
                path = [nodes[node]] + ([int(start)] if start != nodes[node] else [])
                prev, cur = int(start), nxt
                while node_of[cur] < 0:
                    seen[cur] = True
                    path.append(cur)
                    ahead = [cur + s for s in ring if flat[cur + s] and cur + s != prev
                             and (node_of[cur + s] >= 0 or not seen[cur + s])]
                    if not ahead:  # a stray pixel off the line: no branch goes on from it
                        break
                    prev, cur = cur, min(ahead, key=lambda p: (node_of[p] < 0, p))
                if node_of[cur] < 0:
                    continue
                end = int(node_of[cur])
                path += [cur] + ([nodes[end]] if cur != nodes[end] else [])
                if end != node or len(path) > 4:  # not a step along a junction's own cluster
                    branches.append(Branch(node, end, tuple(int(p) for p in path)))

    for n in range(len(nodes)):
        trace(n)
    while True:  # loops with no junction on them: one pixel of each stands for it
        left = np.flatnonzero(flat & ~seen & (node_of < 0))
        if left.size == 0:
            break
        add(left[0], left[0], "marked")
        trace(len(nodes) - 1)
    return Skeleton((rows, cols), tuple(nodes), tuple(kinds), tuple(branches),
                    tuple(int(node_of[p]) for p in marked))
