"""Integer keys for octree cells and grid points, and sorted-array lookups.

A cell is ``(level, i, j, k)`` with ``0 <= i, j, k < 2**level``. Its key packs the four
integers into one int64: ``level << 57 | i << 38 | j << 19 | k`` (levels up to 19).
Lookups use ``np.searchsorted`` on sorted key arrays: memory is proportional to the number of
cells, never to the full lattice.
"""

from __future__ import annotations

import numpy as np

from .unique import unique, unique_rows

AXIS_BITS = 19
MAX_LEVEL = AXIS_BITS
_MASK = (1 << AXIS_BITS) - 1


def cell_keys(level, ijk: np.ndarray) -> np.ndarray:
    """Pack levels (scalar or (n,)) and indices (n,3) into int64 keys."""
    ijk = np.asarray(ijk, dtype=np.int64)
    lev = np.asarray(level, dtype=np.int64)
    return (
        (lev << (3 * AXIS_BITS))
        | (ijk[..., 0] << (2 * AXIS_BITS))
        | (ijk[..., 1] << AXIS_BITS)
        | ijk[..., 2]
    )


def unpack_cell_keys(keys: np.ndarray):
    """Inverse of :func:`cell_keys`: returns ``(level (n,), ijk (n,3))``."""
    keys = np.asarray(keys, dtype=np.int64)
    level = keys >> (3 * AXIS_BITS)
    ijk = np.stack(
        [(keys >> (2 * AXIS_BITS)) & _MASK, (keys >> AXIS_BITS) & _MASK, keys & _MASK], axis=-1
    )
    return level, ijk


def sorted_contains(sorted_keys: np.ndarray, queries: np.ndarray):
    """For each query key: ``(found (bool), position in sorted_keys)``."""
    queries = np.asarray(queries, dtype=np.int64)
    if sorted_keys.size == 0:
        return np.zeros(queries.shape, dtype=bool), np.zeros(queries.shape, dtype=np.int64)
    pos = np.searchsorted(sorted_keys, queries)
    pos_clipped = np.minimum(pos, sorted_keys.size - 1)
    return sorted_keys[pos_clipped] == queries, pos_clipped


def point_keys(q: np.ndarray) -> np.ndarray:
    """Pack non-negative integer points (n,3) into int64 keys (21 bits per axis).

    Raises ``ValueError`` when a coordinate does not fit; callers then fall back to
    :func:`unique_rows`.
    """
    q = np.asarray(q, dtype=np.int64)
    if q.size and (q.min() < 0 or q.max() >= (1 << 21)):
        raise ValueError("point coordinates out of range for 21-bit packing")
    return (q[..., 0] << 42) | (q[..., 1] << 21) | q[..., 2]


def unpack_point_keys(keys: np.ndarray) -> np.ndarray:
    """Inverse of :func:`point_keys`: ``(n, 3)`` int64 points."""
    keys = np.asarray(keys, dtype=np.int64)
    mask = (1 << 21) - 1
    return np.stack([keys >> 42, (keys >> 21) & mask, keys & mask], axis=-1)


def unique_points(q: np.ndarray):
    """Deduplicate integer points (n,3): returns ``(unique (u,3), inverse (n,))``."""
    q = np.asarray(q, dtype=np.int64)
    try:
        keys = point_keys(q)
    except ValueError:
        uniq, inverse = unique_rows(q, return_inverse=True)
        return uniq, inverse.reshape(-1)
    ukeys, first, inverse = unique(keys, return_index=True, return_inverse=True)
    return q[first], inverse.reshape(-1)
