"""Hex-mesh topology: faces, face matching, boundary quads and conformity checks.

Hex node order is VTK_HEXAHEDRON. ``HEX_FACES`` lists the 6 quads of a hex with their nodes
ordered so that the right-hand-rule normal points OUT of a positively oriented hex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .unique import unique, unique_rows

HEX_FACES = np.array(
    [
        [0, 3, 2, 1],  # z-
        [4, 5, 6, 7],  # z+
        [0, 1, 5, 4],  # y-
        [1, 2, 6, 5],  # x+
        [2, 3, 7, 6],  # y+
        [3, 0, 4, 7],  # x-
    ],
    dtype=np.int64,
)
HEX_EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]],
    dtype=np.int64,
)


@dataclass
class FaceTable:
    """All hex faces grouped by their vertex set.

    ``quads``: (6H,4) oriented quads (outward for their hex); ``owner``: (6H,) hex index;
    ``group``: (6H,) id of the unique vertex set; ``group_count``: (G,) how many hex faces
    share each vertex set.
    """

    quads: np.ndarray
    owner: np.ndarray
    group: np.ndarray
    group_count: np.ndarray

    @property
    def face_count(self) -> np.ndarray:
        """(6H,) number of hex faces with the same vertex set as each face."""
        return self.group_count[self.group]


def group_rows(rows: np.ndarray):
    """Group identical integer rows: ``(group id per row, count per group)``.

    Group ids follow the lexicographic order of the rows (like ``np.unique(axis=0)``, but a
    lexsort on the columns is several times faster on large arrays).
    """
    rows = np.asarray(rows, dtype=np.int64)
    if rows.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    order = _lexicographic_order(rows)
    srt = rows[order]
    new = np.ones(rows.shape[0], dtype=bool)
    new[1:] = np.any(srt[1:] != srt[:-1], axis=1)
    gid_sorted = np.cumsum(new) - 1
    group = np.empty(rows.shape[0], dtype=np.int64)
    group[order] = gid_sorted
    return group, np.bincount(gid_sorted)


def _lexicographic_order(rows):
    """``np.lexsort(rows.T[::-1])`` (stable); for four columns of values in [0, 2**21) the first
    three are packed into one key (two stable sorts instead of a four-key lexsort: 0.10 s
    instead of 0.31 s for the 1.27M face rows of a 211k-hex mesh), the same permutation."""
    if rows.shape[1] == 4 and rows.min() >= 0 and rows.max() < (1 << 21):
        head = (rows[:, 0] << 42) | (rows[:, 1] << 21) | rows[:, 2]
        order = np.argsort(rows[:, 3], kind="stable")
        return order[np.argsort(head[order], kind="stable")]
    return np.lexsort(rows.T[::-1])


def face_table(hexes: np.ndarray) -> FaceTable:
    hexes = np.asarray(hexes, dtype=np.int64)
    quads = hexes[:, HEX_FACES].reshape(-1, 4)
    owner = np.repeat(np.arange(hexes.shape[0], dtype=np.int64), 6)
    group, counts = group_rows(np.sort(quads, axis=1))
    return FaceTable(quads=quads, owner=owner, group=group, group_count=counts)


def boundary_quads(hexes: np.ndarray):
    """Quads used by exactly one hex, outward oriented: ``(quads (B,4), owner (B,))``."""
    ft = face_table(hexes)
    sel = ft.face_count == 1
    return ft.quads[sel], ft.owner[sel]


@dataclass
class ConformityReport:
    n_faces_shared_by_more_than_two: int
    n_shared_faces_same_orientation: int
    n_boundary_quads: int
    n_non_manifold_boundary_edges: int

    @property
    def ok(self) -> bool:
        return (
            self.n_faces_shared_by_more_than_two == 0
            and self.n_shared_faces_same_orientation == 0
            and self.n_non_manifold_boundary_edges == 0
        )


def conformity(hexes: np.ndarray) -> ConformityReport:
    """Check that the hexes form a conforming mesh.

    * no quad is shared by more than two hexes;
    * two hexes sharing a quad traverse it in opposite directions (consistent orientation);
    * every edge of the boundary surface is used by exactly two boundary quads.
    """
    ft = face_table(hexes)
    over = int((ft.group_count > 2).sum())
    # orientation: a shared quad's two copies must have opposite cyclic order
    shared = np.flatnonzero(ft.face_count == 2)
    same = 0
    if shared.size:
        order = np.argsort(ft.group[shared], kind="stable")
        pairs = shared[order].reshape(-1, 2)
        a = ft.quads[pairs[:, 0]]
        b = ft.quads[pairs[:, 1]]
        # directed edges of a; b must contain each reversed
        a_edges = np.stack([a, np.roll(a, -1, axis=1)], axis=-1)  # (P,4,2)
        b_edges = np.stack([b, np.roll(b, -1, axis=1)], axis=-1)
        rev = a_edges[:, :1, ::-1]  # first directed edge of a, reversed
        same = int((~np.any(np.all(b_edges == rev, axis=-1), axis=1)).sum())
    bq = ft.quads[ft.face_count == 1]
    nm = 0
    if bq.shape[0]:
        e = np.stack([bq, np.roll(bq, -1, axis=1)], axis=-1).reshape(-1, 2)
        _, cnt = unique_rows(np.sort(e, axis=1), return_counts=True)
        nm = int((cnt != 2).sum())
    return ConformityReport(over, same, int(bq.shape[0]), nm)


def quad_surface_components(quads: np.ndarray) -> np.ndarray:
    """Connected components of a quad surface (quads sharing an edge): (Q,) labels."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    quads = np.asarray(quads, dtype=np.int64)
    if quads.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    e = np.sort(np.stack([quads, np.roll(quads, -1, axis=1)], axis=-1).reshape(-1, 2), axis=1)
    owner = np.repeat(np.arange(quads.shape[0]), 4)
    _, edge_id = unique_rows(e, return_inverse=True)
    edge_id = edge_id.reshape(-1)
    n_e = int(edge_id.max()) + 1
    inc = coo_matrix((np.ones(owner.size), (owner, edge_id)), shape=(quads.shape[0], n_e)).tocsr()
    adj = inc @ inc.T
    _, labels = connected_components(adj, directed=False)
    return labels


def euler_characteristic(quads: np.ndarray) -> int:
    """V - E + F of a quad surface (2 per sphere-like closed component)."""
    quads = np.asarray(quads, dtype=np.int64)
    if quads.shape[0] == 0:
        return 0
    e = np.sort(np.stack([quads, np.roll(quads, -1, axis=1)], axis=-1).reshape(-1, 2), axis=1)
    n_e = unique_rows(e).shape[0]
    return int(unique(quads).size - n_e + quads.shape[0])


def hex_components(hexes: np.ndarray) -> np.ndarray:
    """Connected components of hexes sharing a face: (H,) labels."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    ft = face_table(hexes)
    n = int(np.asarray(hexes).shape[0])
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    inc = coo_matrix((np.ones(ft.owner.size), (ft.owner, ft.group)), shape=(n, ft.group_count.size)).tocsr()
    _, labels = connected_components(inc @ inc.T, directed=False)
    return labels


# CSR adjacency helpers (vertex -> hexes, vertex -> vertices), shared by the optimisers

def csr_pairs(src, dst, n):
    """CSR ``(indptr, indices)`` of the pairs (src, dst): rows sorted, each row sorted by dst."""
    src = np.asarray(src, dtype=np.int64)
    dst = np.asarray(dst, dtype=np.int64)
    order = np.lexsort((dst, src))
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=ptr[1:])
    return ptr, dst[order]


def gather_rows(ptr, idx, rows):
    """Concatenated CSR rows: ``(owner (k,) positions into rows, values (k,), counts)``."""
    starts = ptr[rows]
    counts = ptr[rows + 1] - starts
    total = int(counts.sum())
    owner = np.repeat(np.arange(len(rows), dtype=np.int64), counts)
    first = np.cumsum(counts) - counts
    pos = np.repeat(starts - first, counts) + np.arange(total, dtype=np.int64)
    return owner, idx[pos], counts


def grown_by_hex_rings(nodes: np.ndarray, hexes: np.ndarray, rings: int) -> np.ndarray:
    """The node mask ``nodes`` (V,) bool grown by ``rings`` rings of the hexes ``hexes``
    (H, 8): each ring adds every node of a hex that has a node in the mask (a new array)."""
    out = np.array(nodes, dtype=bool, copy=True)
    for _ in range(rings):
        out[hexes[out[hexes].any(axis=1)]] = True
    return out
