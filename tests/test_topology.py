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
