"""core.topology: grouping identical rows (the face table under boundary quads and conformity)."""

import numpy as np
import pytest

from core.topology import group_rows


def _group_rows_by_unique(rows):
    """The definition: group ids in the lexicographic order of the distinct rows."""
    _, group, counts = np.unique(rows, axis=0, return_inverse=True, return_counts=True)
    return group.reshape(-1), counts


@pytest.mark.parametrize("case", ["packed", "wide", "negative", "three_columns"])
def test_group_rows_numbers_the_groups_in_lexicographic_order(case):
    """The packed four-column path (ids below 2**21) and the lexsort path agree with
    ``np.unique(axis=0)``, repeated rows included."""
    rng = np.random.default_rng(11)
    rows = {"packed": rng.integers(0, 2**21, (3000, 4)), "wide": rng.integers(0, 2**30, (3000, 4)),
            "negative": rng.integers(-5, 5, (3000, 4)), "three_columns": rng.integers(0, 6, (3000, 3))}[case]
    rows = np.concatenate([rows, rows[::3], rows[:7]])
    if case == "packed":  # rows equal in their first three columns, differing only in the last
        rows[:50, :3] = rows[0, :3]
        rows[:50, 3] = rng.integers(0, 2**21, 50)
        rows[0, :] = (1 << 21) - 1  # the largest packable values
    group, counts = group_rows(rows)
    want_group, want_counts = _group_rows_by_unique(rows)
    assert np.array_equal(group, want_group) and np.array_equal(counts, want_counts)
    assert counts.sum() == len(rows) and counts.max() >= 2


def test_a_node_mask_grows_by_hex_rings():
    from core.topology import grown_by_hex_rings

    # a row of 4 hexes along x: nodes 0..19, hex i on the node columns i and i + 1
    cols = np.arange(5)[:, None] * 4 + np.arange(4)[None, :]  # 4 nodes per column
    hexes = np.array([[c[0], n[0], n[1], c[1], c[3], n[3], n[2], c[2]] for c, n in zip(cols[:-1], cols[1:])])
    start = np.zeros(20, dtype=bool)
    start[0] = True  # one corner node of the first hex
    assert np.array_equal(np.flatnonzero(grown_by_hex_rings(start, hexes, 0)), [0])
    assert np.array_equal(np.flatnonzero(grown_by_hex_rings(start, hexes, 1)), np.arange(8))
    assert np.array_equal(np.flatnonzero(grown_by_hex_rings(start, hexes, 2)), np.arange(12))
    assert grown_by_hex_rings(start, hexes, 9).all() and start.sum() == 1  # the input is not changed
