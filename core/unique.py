"""``np.unique`` for integer arrays, by one sort: the same results, 5-50x faster.

numpy 2.3+ finds the unique values of an integer array with a hash table, which on this
project's arrays (node and hex indices, packed cell keys, 10^4-10^6 values) takes 15-50 times
as long as sorting them (1.2M int64: 1.0 s vs 0.02 s); with ``return_index`` /
``return_inverse`` its stable sort is about 6 times slower than numpy's default one. The
functions here return exactly what ``np.unique`` returns (sorted values; first-occurrence
indices; the inverse shaped as the installed numpy shapes it; counts), so callers can switch without changing a
result. Non-integer input goes to ``np.unique`` itself.
"""

from __future__ import annotations

import numpy as np

#: whether this numpy's ``np.unique(..., return_inverse=True)`` keeps the input's shape (2.x)
#: or flattens it (1.x): the inverse here does what the installed numpy does
_INVERSE_KEEPS_SHAPE = np.unique(np.zeros((1, 2), dtype=np.int64), return_inverse=True)[1].shape == (1, 2)


def unique(values, return_index=False, return_inverse=False, return_counts=False):
    """Like ``np.unique(values, ...)`` (``axis=None``): the sorted unique values of the
    flattened array, plus, as asked, the index of each value's first occurrence, the inverse
    (``unique[inverse] == values``; the input's shape with numpy 2, flat with numpy 1, as
    ``np.unique``) and the counts (all ``intp``)."""
    a = np.asarray(values)
    if a.dtype.kind not in "iub":
        return np.unique(a, return_index=return_index, return_inverse=return_inverse, return_counts=return_counts)
    flat = a.reshape(-1)
    need_order = return_index or return_inverse
    if need_order:
        order = np.argsort(flat)  # any order within equal values: the first index is a minimum below
        s = flat[order]
    else:
        s = np.sort(flat)
    first = np.empty(s.shape[0], dtype=bool)
    first[:1] = True
    np.not_equal(s[1:], s[:-1], out=first[1:])
    out = [s[first]]
    starts = np.flatnonzero(first)
    if return_index:
        out.append(np.minimum.reduceat(order, starts).astype(np.intp) if starts.size else np.zeros(0, np.intp))
    if return_inverse:
        inverse = np.empty(flat.shape[0], dtype=np.intp)
        inverse[order] = np.cumsum(first) - 1
        out.append(inverse.reshape(a.shape) if _INVERSE_KEEPS_SHAPE else inverse)
    if return_counts:
        out.append(np.diff(np.append(starts, s.shape[0])).astype(np.intp))
    return out[0] if len(out) == 1 else tuple(out)


def unique_rows(rows, return_index=False, return_inverse=False, return_counts=False):
    """Like ``np.unique(rows, axis=0, ...)`` for a 2-D integer array: rows in lexicographic
    order. Rows of non-negative values that fit together in 63 bits are packed into one key
    each (then :func:`unique`); other rows go to ``np.unique``. The inverse is 1-D."""
    r = np.asarray(rows)
    if r.ndim != 2 or r.dtype.kind not in "iub" or r.shape[0] == 0 or r.shape[1] == 0:
        return np.unique(r, axis=0, return_index=return_index, return_inverse=return_inverse,
                         return_counts=return_counts)
    r64 = r.astype(np.int64, copy=False)
    lo, hi = r64.min(axis=0), r64.max(axis=0)
    bits = [int(h).bit_length() for h in hi]
    if lo.min() < 0 or sum(bits) > 63:
        return np.unique(r, axis=0, return_index=return_index, return_inverse=return_inverse,
                         return_counts=return_counts)
    key = np.zeros(r.shape[0], dtype=np.int64)
    for j, b in enumerate(bits):
        key = (key << b) | r64[:, j]
    res = unique(key, return_index=return_index, return_inverse=return_inverse, return_counts=return_counts)
    res = list(res) if isinstance(res, tuple) else [res]
    uniq_keys = res[0]
    cols = []
    for j in range(r.shape[1] - 1, -1, -1):
        cols.append(uniq_keys & ((1 << bits[j]) - 1))
        uniq_keys = uniq_keys >> bits[j]
    res[0] = np.stack(cols[::-1], axis=1).astype(r.dtype, copy=False)
    if return_inverse:
        k = 1 + int(return_index)
        res[k] = res[k].reshape(-1)
    return res[0] if len(res) == 1 else tuple(res)


def isin(values, test):
    """Like ``np.isin(values, test)`` for integer arrays, by one sort of ``test`` and a binary
    search (numpy 2.3+ hashes when the value range is too wide for its table method: 0.37 s
    vs 0.10 s for 336k packed edge keys); the same boolean array, ``values``' shape."""
    a, b = np.asarray(values), np.asarray(test)
    if a.dtype.kind not in "iub" or b.dtype.kind != a.dtype.kind:  # signed vs unsigned would meet as floats
        return np.isin(a, b)
    if b.size == 0:
        return np.zeros(a.shape, dtype=bool)
    s = np.sort(b.reshape(-1))
    flat = a.reshape(-1)
    pos = np.minimum(np.searchsorted(s, flat), s.size - 1)
    return (s[pos] == flat).reshape(a.shape)
