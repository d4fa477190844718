"""Connectivity of a triangle array for the repair steps: half-edge tables and components.

Half-edge h belongs to triangle h // 3 and runs from corner h % 3 to (h + 1) % 3; edges are
undirected, keyed ``lo * n + hi`` (n: the vertex count).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..unique import unique


def edge_table(t, n):
    """Half-edge table: ``(hfrom, hto, edge_of_halfedge, edge_counts, edge_keys)``.

    Half-edge h belongs to triangle h // 3 and runs from corner h % 3 to (h + 1) % 3; edges
    are undirected, keyed ``lo * n + hi``.
    """
    hfrom = t.reshape(-1)
    hto = t[:, [1, 2, 0]].reshape(-1)
    n = max(int(n), 1)
    key = np.minimum(hfrom, hto) * n + np.maximum(hfrom, hto)
    keys, inv, counts = unique(key, return_inverse=True, return_counts=True)
    return hfrom, hto, inv.reshape(-1), counts, keys


def edge_halfedges(inv, counts):
    """``(order, starts)``: half-edges sorted by edge; edge e owns ``order[starts[e]:starts[e] + counts[e]]``."""
    order = np.argsort(inv, kind="stable")
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    return order, starts


def components(n, a, b):
    """Connected components of an undirected graph on n nodes with edges (a[i], b[i])."""
    if n == 0:
        return 0, np.zeros(0, dtype=np.int64)
    g = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(n, n))
    k, labels = connected_components(g, directed=False)
    return int(k), labels.astype(np.int64)


def corner_pairs(h1, h2, hfrom):
    """Corner pairs joined by matching half-edges h1, h2 of the same edge (any directions)."""
    f1 = 3 * (h1 // 3) + h1 % 3
    t1 = 3 * (h1 // 3) + (h1 % 3 + 1) % 3
    f2 = 3 * (h2 // 3) + h2 % 3
    t2 = 3 * (h2 // 3) + (h2 % 3 + 1) % 3
    same = hfrom[h1] == hfrom[h2]
    a = np.concatenate([f1, t1])
    b = np.concatenate([np.where(same, f2, t2), np.where(same, t2, f2)])
    return a, b
