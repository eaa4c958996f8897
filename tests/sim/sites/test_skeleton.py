"""The skeleton of free space: one pixel thin, down the middle, its topology kept (one loop round each island,
nothing cut), and its branches between junctions and dead ends."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from memoguard.sim.sites.skeleton import skeleton_graph, thin

EIGHT = np.ones((3, 3), bool)


def _holes(mask: np.ndarray) -> int:
    """Islands of background inside `mask` (4-connected background, the border's piece not counted)."""
    background, count = ndimage.label(np.pad(~mask, 1, constant_values=True))
    return count - 1


def test_a_corridor_thins_to_its_centre_line():
    mask = np.zeros((20, 60), bool)
    mask[5:14, 3:57] = True
    skel = thin(mask)
    rows, cols = np.nonzero(skel)
    assert set(rows) == {9} and cols.min() <= 8 and cols.max() >= 52  # ends kept, not eaten back


def test_the_topology_is_kept():
    rng = np.random.default_rng(3)
    mask = np.zeros((80, 120), bool)
    mask[5:75, 5:115] = True
    for _ in range(12):  # pillars and racks
        r, c = rng.integers(10, 70), rng.integers(10, 110)
        mask[r:r + rng.integers(2, 8), c:c + rng.integers(2, 15)] = False
    mask[40:42, :] = False  # a wall with a gap
    mask[40:42, 60:64] = True
    skel = thin(mask)
    assert ndimage.label(skel, EIGHT)[1] == ndimage.label(mask, EIGHT)[1] == 1
    assert _holes(skel) == _holes(mask)
    assert not (skel & ~mask).any()
    # thin: no pixel of it can go without cutting it or closing a loop (none is a 2 x 2 block)
    assert not (skel[:-1, :-1] & skel[1:, :-1] & skel[:-1, 1:] & skel[1:, 1:]).any()


def test_branches_join_junctions_and_dead_ends():
    mask = np.zeros((40, 60), bool)
    mask[5:15, 5:55] = True
    mask[5:35, 25:33] = True  # a T
    skel = thin(mask)
    graph = skeleton_graph(skel, np.zeros(skel.shape))
    assert sorted(graph.kinds) == ["dead_end", "dead_end", "dead_end", "junction"]
    junction = graph.kinds.index("junction")
    assert len(graph.branches) == 3 and all(junction in (b.a, b.b) for b in graph.branches)
    for branch in graph.branches:
        rows, cols = graph.cells(branch.pixels)
        assert skel[rows, cols].all()
        assert (np.abs(np.diff(rows)) <= 1).all() and (np.abs(np.diff(cols)) <= 1).all()


def test_a_loop_with_no_junction_is_marked():
    mask = np.zeros((30, 30), bool)
    mask[3:27, 3:27] = True
    mask[12:18, 12:18] = False
    graph = skeleton_graph(thin(mask), np.zeros(mask.shape))
    assert graph.kinds == ("marked",) and len(graph.branches) == 1
    (branch,) = graph.branches
    assert branch.a == branch.b == 0 and len(branch.pixels) > 20
