"""Adaptive, strongly balanced, paired octree around a triangle surface (sparse storage).

The tree is stored as the set of *internal* (subdivided) cells per level, as sorted int64 keys
(:mod:`.cellkeys`); the leaves are the children of internal cells that are not internal
themselves. Memory is proportional to the number of cells, never to the full lattice (the
authors' code allocates the whole 1024^3 lattice, about 31 GB).

Refinement rule (top-down, per level ``l``): a cell is split when its *enlarged box* (same
centre, twice the side, as the authors' ``CELL_DETECT = 1``) overlaps a triangle whose target
size (see :mod:`.sizing`) is smaller than the cell. Then:

* **pairing rule**: when a cell is split, its 7 siblings are split too, so every internal cell
  has either 8 leaf children or 8 internal children;
* **strong balance**: leaves that share a face, an edge or a vertex differ by at most one
  level. Enforced exactly, in one pass from the finest level to the coarsest: every internal
  cell's 26 neighbours must exist as cells, i.e. their parents must be internal (plus pairing
  and ancestor closure at each level). Unlike the authors' check at valence-8 vertices only,
  this also covers hanging vertices and the root boundary.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .cellkeys import cell_keys, sorted_contains, unpack_cell_keys
from .frame import OctreeFrame
from .triangle_box import triangles_overlap_cubes
from .unique import unique, unique_rows

LEAF, INTERNAL, COARSER, OUTSIDE = 1, 2, 3, 0
CHILD_OFFSETS = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=np.int64)
NEIGHBOUR_OFFSETS = np.array(
    [[x, y, z] for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1) if (x, y, z) != (0, 0, 0)],
    dtype=np.int64,
)
_PAIR_CHUNK = 400_000


@dataclass
class Octree:
    """A balanced, paired octree. Leaves are listed in ``leaf_level`` / ``leaf_ijk``.

    ``leaf_ijk[n]`` is the integer index of leaf n at its own level (0 <= i < 2**level);
    its minimum corner in grid units is ``leaf_ijk[n] * frame.cell_size(leaf_level[n])``.
    """

    frame: OctreeFrame
    surface_level: int
    internal_keys: np.ndarray  # sorted int64 keys of every internal cell (all levels)
    leaf_level: np.ndarray  # (N,) int64
    leaf_ijk: np.ndarray  # (N,3) int64
    leaf_keys_sorted: np.ndarray = field(init=False)
    leaf_sort_order: np.ndarray = field(init=False)

    def __post_init__(self):
        keys = cell_keys(self.leaf_level, self.leaf_ijk)
        self.leaf_sort_order = np.argsort(keys, kind="stable")
        self.leaf_keys_sorted = keys[self.leaf_sort_order]

    @property
    def n_leaves(self) -> int:
        return int(self.leaf_level.shape[0])

    def leaf_size(self) -> np.ndarray:
        """(N,) leaf sides in grid units."""
        return self.frame.cell_size(self.leaf_level)

    def leaf_centres(self) -> np.ndarray:
        """(N,3) int64 leaf centres in grid units (exact: every side is at least 2)."""
        size = self.leaf_size()
        return self.leaf_ijk * size[:, None] + size[:, None] // 2

    def leaf_min_corners(self) -> np.ndarray:
        """(N,3) int64 minimum corners in grid units."""
        return self.leaf_ijk * self.leaf_size()[:, None]

    def classify(self, level, ijk):
        """State of the cells ``(level, ijk)``: LEAF, INTERNAL, COARSER (inside a bigger
        leaf) or OUTSIDE the root; plus the leaf index where the state is LEAF (else -1)."""
        ijk = np.asarray(ijk, dtype=np.int64)
        level = np.broadcast_to(np.asarray(level, dtype=np.int64), ijk.shape[:-1])
        n_axis = np.left_shift(1, level)
        inside = np.all((ijk >= 0) & (ijk < n_axis[..., None]), axis=-1)
        keys = cell_keys(level, np.where(inside[..., None], ijk, 0))
        is_leaf, pos = sorted_contains(self.leaf_keys_sorted, keys)
        is_internal, _ = sorted_contains(self.internal_keys, keys)
        state = np.full(keys.shape, COARSER, dtype=np.int8)
        state[is_internal] = INTERNAL
        state[is_leaf] = LEAF
        state[~inside] = OUTSIDE
        leaf = np.where(is_leaf & inside, self.leaf_sort_order[pos], -1)
        return state, leaf


def _candidate_pairs(lo, hi):
    """Expand integer index boxes ``[lo, hi]`` (n,3) into (box index, ijk) pairs."""
    counts = np.maximum(hi - lo + 1, 0)
    per_box = counts.prod(axis=1)
    owner = np.repeat(np.arange(lo.shape[0]), per_box)
    if owner.size == 0:
        return owner, np.zeros((0, 3), dtype=np.int64)
    start = np.cumsum(per_box) - per_box
    local = np.arange(owner.size) - start[owner]
    cy = counts[owner, 1]
    cz = counts[owner, 2]
    dz = local % cz
    dy = (local // cz) % cy
    dx = local // (cz * cy)
    ijk = lo[owner] + np.stack([dx, dy, dz], axis=1)
    return owner, ijk


def _cells_needing_split(level, cells_ijk, cell_size, tri_grid, active):
    """Mask over ``cells_ijk`` (level ``level``, sorted by key) of cells whose enlarged box
    overlaps one of the ``active`` triangles. ``tri_grid``: (T,3,3) in grid units."""
    need = np.zeros(cells_ijk.shape[0], dtype=bool)
    idx = np.flatnonzero(active)
    if idx.size == 0 or cells_ijk.shape[0] == 0:
        return need
    cell_sorted_keys = cell_keys(level, cells_ijk)
    tri = tri_grid[idx]
    lo = tri.min(axis=1)
    hi = tri.max(axis=1)
    s = float(cell_size)
    n_axis = 1 << level
    lo_i = np.clip(np.ceil((lo - 1.5 * s) / s).astype(np.int64), 0, n_axis - 1)
    hi_i = np.clip(np.floor((hi + 0.5 * s) / s).astype(np.int64), 0, n_axis - 1)
    # process triangles in chunks so that the candidate-pair arrays stay bounded
    per_tri = np.maximum(hi_i - lo_i + 1, 0).prod(axis=1)
    bounds = np.searchsorted(np.cumsum(per_tri), np.arange(_PAIR_CHUNK, per_tri.sum() + _PAIR_CHUNK, _PAIR_CHUNK))
    start = 0
    for stop in unique(np.append(bounds + 1, idx.size)):
        stop = int(min(stop, idx.size))
        if stop <= start:
            continue
        owner, ijk = _candidate_pairs(lo_i[start:stop], hi_i[start:stop])
        owner += start
        found, pos = sorted_contains(cell_sorted_keys, cell_keys(level, ijk))
        owner, ijk, pos = owner[found], ijk[found], pos[found]
        pos_todo = ~need[pos]
        owner, ijk, pos = owner[pos_todo], ijk[pos_todo], pos[pos_todo]
        if owner.size:
            centres = (ijk + 0.5) * s
            t = tri[owner]
            hit = triangles_overlap_cubes(centres, s, t[:, 0], t[:, 1], t[:, 2])
            need[pos[hit]] = True
        start = stop
    return need


def _children(ijk):
    """(n,3) parents -> (8n,3) children, grouped by parent."""
    return (2 * ijk[:, None, :] + CHILD_OFFSETS[None, :, :]).reshape(-1, 3)


def _sibling_closure(level, ijk):
    """All 8 siblings of the given cells at ``level`` (unique, sorted by key)."""
    if ijk.shape[0] == 0:
        return ijk
    parents = unique_rows(ijk >> 1)
    kids = _children(parents)
    keys = cell_keys(level, kids)
    _, first = unique(keys, return_index=True)
    return kids[first]


def _unique_cells(level, ijk):
    keys = cell_keys(level, ijk)
    _, first = unique(keys, return_index=True)
    return ijk[first]


def refine(tri_grid, target_size_grid, frame: OctreeFrame):
    """Top-down refinement; returns a list ``internal[l]`` of (n_l,3) int64 arrays.

    ``tri_grid``: (T,3,3) triangle corners in grid units; ``target_size_grid``: (T,) the
    largest acceptable cell side near each triangle, in grid units.
    """
    internal = []
    cells = np.zeros((1, 3), dtype=np.int64)  # the root
    for level in range(frame.max_level):
        size = int(frame.cell_size(level))
        active = target_size_grid < size * (1.0 - 1e-9)
        need = _cells_needing_split(level, cells, size, tri_grid, active)
        split = _sibling_closure(level, cells[need]) if level > 0 else cells[need]
        internal.append(split)
        if split.shape[0] == 0:
            break
        kids = _children(split)
        cells = _unique_cells(level + 1, kids)
    while len(internal) < frame.max_level:
        internal.append(np.zeros((0, 3), dtype=np.int64))
    return internal


def balance(internal, max_level):
    """Strong 2:1 balance with the pairing rule, in place on the ``internal`` list.

    One pass from fine to coarse is exact: cells added at level ``l - 1`` only constrain
    coarser levels (see module docstring).
    """
    for level in range(max_level - 1, 0, -1):
        cur = internal[level]
        if cur.shape[0] == 0:
            continue
        n_axis = 1 << level
        nb = (cur[:, None, :] + NEIGHBOUR_OFFSETS[None, :, :]).reshape(-1, 3)
        nb = nb[np.all((nb >= 0) & (nb < n_axis), axis=1)]
        required_parents = np.concatenate([nb >> 1, cur >> 1])  # neighbours' and own parents
        need = np.concatenate([internal[level - 1], required_parents])
        need = _unique_cells(level - 1, need)
        if level - 1 > 0:
            need = _sibling_closure(level - 1, need)
        internal[level - 1] = need
    return internal


def leaves_from_internal(internal, max_level):
    """Leaf (levels, ijk) from the per-level internal cell lists."""
    levels, ijks = [], []
    if internal[0].shape[0] == 0:
        return np.zeros(1, dtype=np.int64), np.zeros((1, 3), dtype=np.int64)
    for level in range(1, max_level + 1):
        kids = _children(internal[level - 1])
        if level < max_level and internal[level].shape[0]:
            is_int, _ = sorted_contains(np.sort(cell_keys(level, internal[level])), cell_keys(level, kids))
            kids = kids[~is_int]
        levels.append(np.full(kids.shape[0], level, dtype=np.int64))
        ijks.append(kids)
    return np.concatenate(levels), np.concatenate(ijks)


def _octree_from_internal(internal, frame: OctreeFrame, surface_level: int) -> Octree:
    """Balance the per-level ``internal`` lists (in place) and collect the leaves."""
    balance(internal, frame.max_level)
    leaf_level, leaf_ijk = leaves_from_internal(internal, frame.max_level)
    all_internal = [cell_keys(level, ijk) for level, ijk in enumerate(internal) if ijk.shape[0]]
    internal_keys = np.sort(np.concatenate(all_internal)) if all_internal else np.zeros(0, np.int64)
    return Octree(
        frame=frame,
        surface_level=surface_level,
        internal_keys=internal_keys,
        leaf_level=leaf_level,
        leaf_ijk=leaf_ijk,
    )


def build_octree(tri_grid, target_size_grid, frame: OctreeFrame, surface_level: int) -> Octree:
    """Refine, balance and collect leaves. Inputs as for :func:`refine`."""
    return _octree_from_internal(refine(tri_grid, target_size_grid, frame), frame, surface_level)


def split_leaves(octree: Octree, leaves) -> Octree:
    """A new octree in which the leaves ``leaves`` (indices into ``octree``'s leaf list) are
    subdivided, closed under the pairing rule (their siblings split too) and strongly balanced
    again; leaves at ``frame.max_level`` cannot be split and are skipped. Same frame."""
    frame = octree.frame
    leaves = np.asarray(leaves, dtype=np.int64)
    leaves = leaves[octree.leaf_level[leaves] < frame.max_level]
    level, ijk = unpack_cell_keys(octree.internal_keys)
    internal = [ijk[level == lv] for lv in range(frame.max_level)]
    for lv in unique(octree.leaf_level[leaves]).tolist():
        cells = np.concatenate([internal[lv], octree.leaf_ijk[leaves][octree.leaf_level[leaves] == lv]])
        cells = _unique_cells(lv, cells)
        internal[lv] = _sibling_closure(lv, cells) if lv > 0 else cells
    return _octree_from_internal(internal, frame, octree.surface_level)


def build_octree_from_seeds(frame: OctreeFrame, seed_levels, seed_ijk, surface_level: int = 0) -> Octree:
    """Octree in which every seed cell ``(level, ijk)`` is subdivided (with its ancestors),
    closed under pairing and balanced. Used for synthetic trees (tests, uniform grids)."""
    seed_levels = np.asarray(seed_levels, dtype=np.int64)
    seed_ijk = np.asarray(seed_ijk, dtype=np.int64).reshape(-1, 3)
    internal = [np.zeros((0, 3), dtype=np.int64) for _ in range(frame.max_level)]
    carry = np.zeros((0, 3), dtype=np.int64)
    for level in range(frame.max_level - 1, -1, -1):
        cells = np.concatenate([seed_ijk[seed_levels == level], carry])
        if cells.shape[0]:
            cells = _unique_cells(level, cells)
            if level > 0:
                cells = _sibling_closure(level, cells)
        internal[level] = cells
        carry = cells >> 1
    balance(internal, frame.max_level)
    leaf_level, leaf_ijk = leaves_from_internal(internal, frame.max_level)
    parts = [cell_keys(level, ijk) for level, ijk in enumerate(internal) if ijk.shape[0]]
    keys = np.sort(np.concatenate(parts)) if parts else np.zeros(0, np.int64)
    return Octree(frame=frame, surface_level=surface_level, internal_keys=keys, leaf_level=leaf_level, leaf_ijk=leaf_ijk)


__all__ = [
    "build_octree_from_seeds",
    "Octree",
    "build_octree",
    "split_leaves",
    "refine",
    "balance",
    "leaves_from_internal",
    "LEAF",
    "INTERNAL",
    "COARSER",
    "OUTSIDE",
    "unpack_cell_keys",
]
