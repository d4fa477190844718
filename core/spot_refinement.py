"""Octree refinement at the low spots of a finished mesh (the transition moves away).

When the optimiser has stalled, the lowest hexes often form spots of transition-template hexes
(face, edge templates) around a 2:1 level change of the octree, one or two layers under the
buffer layer: the template's topology, not the node positions, sets the floor (restarting the
optimiser on the spot returns the same minimum). Splitting the *coarse* leaves of such a spot
(those coarser than the spot's finest leaf) moves the level change one cell away, where the
templates have room; the dual mesh, the clearing and the final stage are then rebuilt on the
new octree and the better mesh is kept (see :mod:`.final`).

Measured on glass2 at default density (first mesh 0.6025, its three lowest spots of face
templates at the 7/8 level change): splitting the 35 level-7 leaves of the spots and running
the whole pipeline again cold gave 0.6415 (with the full budget); splitting every leaf of the
spots (also the fine ones, which makes a new 8/9 change there) gave 0.6067 only. In the final
stage (warm, the budget handed over after the first polish cycle): 0.5999 -> 0.6128 -> 0.6362
in two refinements; bunny at the authors' count 0.5676 -> 0.5922 -> 0.6119.

The split set is then widened by :func:`fill_concave_notches`: a level change around an inner
edge or corner of the finer region puts concave templates there, whose floor is lower than a
straight change's (holes3 at the authors' count: its refinement stalled at 0.5676 with the
spots' 234 leaves, reached 0.6659 with the 512 of the filled set).

Conventions: grid units as in :mod:`.frame` (dual coordinates are multiples of 1/125 grid
unit); the spots are the connected groups (through shared nodes) of hexes within ``band`` of
the minimum scaled Jacobian.
"""

from __future__ import annotations

import numpy as np

from .cellkeys import point_keys
from .octree import INTERNAL, LEAF, Octree
from .recut import SPOT_BAND, low_spots
from .unique import unique, unique_rows

def leaves_containing(octree: Octree, points_grid) -> np.ndarray:
    """(n,) index of the leaf containing each point (grid units), -1 outside the root. A point
    on a face between leaves gets the leaf on its + side (the cell index is the floor)."""
    p = np.asarray(points_grid, dtype=np.float64).reshape(-1, 3)
    out = np.full(len(p), -1, dtype=np.int64)
    for level in unique(octree.leaf_level).tolist():
        ijk = np.floor(p / float(octree.frame.cell_size(level))).astype(np.int64)
        state, leaf = octree.classify(level, ijk)
        hit = (state == LEAF) & (out < 0)
        out[hit] = leaf[hit]
    return out


def coarse_leaves_of_spots(octree: Octree, sj, hexes, node_grid, band=SPOT_BAND) -> np.ndarray:
    """Leaves to split: for every low spot of the mesh ``hexes`` (per-hex ``sj``), the leaves
    holding its nodes that are coarser than the finest of them (none for a spot inside one
    level). ``node_grid`` (n_nodes, 3): where each node came from in the octree (grid units),
    e.g. its dual point (a surface node: its core partner's). Sorted unique leaf indices,
    leaves at the octree's deepest level excluded (they cannot split)."""
    low, label = low_spots(sj, hexes, band)
    if low.size == 0:
        return np.zeros(0, dtype=np.int64)
    hexes = np.asarray(hexes, dtype=np.int64)
    node_spot = np.repeat(label, 8)
    leaf = leaves_containing(octree, np.asarray(node_grid)[hexes[low].ravel()])
    ok = leaf >= 0
    leaf, node_spot = leaf[ok], node_spot[ok]
    level = octree.leaf_level[leaf]
    finest = np.full(int(label.max()) + 1, -1, dtype=np.int64)
    np.maximum.at(finest, node_spot, level)
    split = unique(leaf[level < finest[node_spot]])
    return split[octree.leaf_level[split] < octree.frame.max_level]


#: passes of :func:`fill_concave_notches` (each adds the leaves in the notches the last one left)
FILL_PASSES = 8
#: a leaf with at least this many finer face neighbours (after the split) lies in a notch
NOTCH_FINE_FACES = 2
#: the passes stop before the one that would make the set larger than this many times the
#: leaves asked for (along a staircase every filled notch opens the next one)
FILL_MAX_GROWTH = 3.0
_FACE_STEPS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64)


def fill_concave_notches(octree: Octree, leaves, passes=FILL_PASSES, min_fine=NOTCH_FINE_FACES,
                         max_growth=FILL_MAX_GROWTH) -> np.ndarray:
    """``leaves`` (leaf indices to split) plus the leaves that would sit in a notch of the
    finer region they make: a leaf next to one of them, at its level, with at least
    ``min_fine`` of its six same-level face neighbours finer than it once ``leaves`` are split
    (an inner edge or corner of the fine region, or a one-leaf gap in it), repeated up to
    ``passes`` times and stopped before a pass that would make the set larger than
    ``max_growth`` times ``leaves``. Sorted unique indices; leaves at the deepest level are
    left out.

    Why: a 2:1 level change around a concave edge or corner of the finer side puts concave
    templates there, whose best geometry is lower than a straight or convex change's. Measured
    on synthetic octrees (a level-3 grid with a refined region four cells wide inside, the
    dual mesh's boundary fixed, 20 work s): box 0.701, L-shape 0.650, box with a corner
    notch 0.629. On holes3 at the authors' count the spot refinement (234 leaves) made such
    notches and stalled at 0.5676, below the mesh it refined (0.6112); with 3 passes (377
    leaves) 0.6101, with 8 (512 leaves) 0.6659. Without the growth cap 8 passes took the
    bunny's first refinement from 20 to 586 leaves (final 0.578 instead of 0.5905) and glass2
    at the authors' count to 0.616; with it 0.5865 and 0.6226.
    """
    split = unique(np.asarray(leaves, dtype=np.int64))
    cap = max_growth * split.size
    for _ in range(int(passes)):
        if split.size == 0:
            break
        in_split = np.zeros(octree.n_leaves, dtype=bool)
        in_split[split] = True
        level = octree.leaf_level[split]
        state, nb = octree.classify(np.repeat(level[:, None], 6, axis=1),
                                    octree.leaf_ijk[split][:, None, :] + _FACE_STEPS[None])
        cand = unique(nb[(state == LEAF) & (nb >= 0)])
        cand = cand[~in_split[cand] & (octree.leaf_level[cand] < octree.frame.max_level)]
        if cand.size == 0:
            break
        state, nb = octree.classify(np.repeat(octree.leaf_level[cand][:, None], 6, axis=1),
                                    octree.leaf_ijk[cand][:, None, :] + _FACE_STEPS[None])
        finer = (state == INTERNAL) | ((state == LEAF) & in_split[np.maximum(nb, 0)] & (nb >= 0))
        add = cand[finer.sum(axis=1) >= min_fine]
        if add.size == 0 or split.size + add.size > cap:
            break
        split = unique(np.concatenate([split, add]))
    return split[octree.leaf_level[split] < octree.frame.max_level] if split.size else split


def match_points(old_q, new_q) -> np.ndarray:
    """(n_new,) index of each new integer point (n_new, 3) among ``old_q`` (n_old, 3), -1 when
    it is not there. Exact integer comparison (dual coordinates in 1/125 grid units)."""
    old_q = np.asarray(old_q, dtype=np.int64).reshape(-1, 3)
    new_q = np.asarray(new_q, dtype=np.int64).reshape(-1, 3)
    try:  # packed keys: a sort and a binary search instead of np.unique over rows (~10x faster)
        old_k, new_k = point_keys(old_q), point_keys(new_q)
    except ValueError:  # coordinates beyond the packing: compare rows
        return _match_rows(old_q, new_q)
    order = np.argsort(old_k, kind="stable")
    sorted_k = old_k[order]
    pos = np.searchsorted(sorted_k, new_k, side="right") - 1  # the last of equal old points
    found = pos >= 0
    found[found] = sorted_k[pos[found]] == new_k[found]
    out = np.full(len(new_k), -1, dtype=np.int64)
    out[found] = order[pos[found]]
    return out


def _match_rows(old_q, new_q):
    """:func:`match_points` by ``np.unique`` over rows (any int64 coordinates)."""
    both = np.concatenate([old_q, new_q])
    _, inverse = unique_rows(both, return_inverse=True)
    inverse = inverse.reshape(-1)
    where_old = np.full(inverse.max() + 1 if inverse.size else 0, -1, dtype=np.int64)
    where_old[inverse[: len(old_q)]] = np.arange(len(old_q))
    return where_old[inverse[len(old_q):]]


__all__ = ["leaves_containing", "coarse_leaves_of_spots", "fill_concave_notches", "match_points"]
