"""Normal restriction of the core mesh: delete hexes until the boundary can be pushed outward.

A core boundary vertex is *valid* when its outward corner normals (one per incident boundary
quad, ``(next - v) x (prev - v)`` for the outward-oriented quad) lie in a common open
hemisphere with a margin: some unit ``u`` has ``u . n >= cos_margin * |n|`` for all of them.
Vertices on a non-manifold boundary edge (used by more than two boundary quads) or at a
non-manifold boundary vertex (more than one fan of quads) are invalid too. While invalid
vertices exist, each deletes one boundary hex around it: the one with the fewest faces shared
with other hexes (ties: lowest index), so protruding hexes go first.

The hemisphere test is exact where it is easy (the normalised mean direction is a witness for
almost every vertex) and falls back to ``n_directions`` quasi-uniform sample directions plus
each normal and each pairwise bisector for the rest. A returned witness is always a true
witness, so no invalid vertex is accepted.

Unlike the authors (one hex per round, full recomputation), every round deletes one hex per
invalid vertex, fully vectorised; rounds are few.
"""

from __future__ import annotations

import numpy as np

from .topology import face_table
from .unique import unique, unique_rows

COS_MARGIN = 0.01


def fibonacci_directions(n: int) -> np.ndarray:
    """(n,3) quasi-uniform unit vectors on the sphere."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    phi = np.pi * (1 + 5**0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def corner_normals(points, quads):
    """Per boundary-quad corner: ``(vertex (4Q,), unit outward normal (4Q,3), quad (4Q,))``."""
    v = quads
    nxt = np.roll(quads, -1, axis=1)
    prv = np.roll(quads, 1, axis=1)
    n = np.cross(points[nxt] - points[v], points[prv] - points[v]).reshape(-1, 3)
    norm = np.linalg.norm(n, axis=1)
    n = n / np.where(norm > 0, norm, 1.0)[:, None]
    n[norm == 0] = 0.0  # a zero normal never admits a witness (u . 0 >= margin * 0 is false below)
    quad = np.repeat(np.arange(quads.shape[0]), 4)
    return v.reshape(-1), n, quad, norm == 0


def hemisphere_valid(vertex, normals, degenerate, n_vertices, n_directions=512):
    """(n_vertices,) bool: True where the normals of a vertex admit a common direction.

    Vertices without normals are True (not on the boundary).
    """
    valid = np.ones(n_vertices, dtype=bool)
    if vertex.size == 0:
        return valid
    bad_vertex = np.zeros(n_vertices, dtype=bool)
    bad_vertex[vertex[degenerate]] = True
    mean = np.zeros((n_vertices, 3))
    np.add.at(mean, vertex, normals)
    ml = np.linalg.norm(mean, axis=1)
    m = mean / np.where(ml > 0, ml, 1.0)[:, None]
    dots = np.einsum("ij,ij->i", normals, m[vertex])
    worst = np.full(n_vertices, np.inf)
    np.minimum.at(worst, vertex, dots)
    on_boundary = np.zeros(n_vertices, dtype=bool)
    on_boundary[vertex] = True
    ok_mean = on_boundary & (worst >= COS_MARGIN) & (ml > 0)
    valid[on_boundary] = ok_mean[on_boundary]
    todo = np.flatnonzero(on_boundary & ~ok_mean & ~bad_vertex)
    if todo.size:
        sel = np.isin(vertex, todo)
        vv, nn = vertex[sel], normals[sel]
        order = np.argsort(vv, kind="stable")
        vv, nn = vv[order], nn[order]
        starts = np.flatnonzero(np.r_[True, vv[1:] != vv[:-1]])
        dirs = fibonacci_directions(n_directions)
        found = np.zeros(starts.size, dtype=bool)
        # global sample directions
        for chunk in np.array_split(np.arange(dirs.shape[0]), max(1, dirs.shape[0] // 64)):
            d = nn @ dirs[chunk].T  # (pairs, c)
            mins = np.minimum.reduceat(d, starts, axis=0)
            found |= (mins >= COS_MARGIN).any(axis=1)
        # per-vertex candidates: each of its normals, nudged toward the mean direction
        ends = np.r_[starts[1:], vv.size]
        owner = np.repeat(np.arange(starts.size), ends - starts)
        cands = nn + 1e-3 * m[vv]
        cands /= np.maximum(np.linalg.norm(cands, axis=1), 1e-300)[:, None]
        for shift in range(int((ends - starts).max())):
            u = cands[np.minimum(starts + shift, ends - 1)][owner]
            found |= np.minimum.reduceat(np.einsum("ij,ij->i", nn, u), starts) >= COS_MARGIN
        valid[vv[starts]] = found
    valid[bad_vertex] = False
    return valid


def non_manifold_vertices(quads, n_vertices):
    """(n_vertices,) bool: on an edge with more than two quads, or with more than one fan."""
    bad = np.zeros(n_vertices, dtype=bool)
    if quads.shape[0] == 0:
        return bad
    e = np.sort(np.stack([quads, np.roll(quads, -1, axis=1)], axis=-1).reshape(-1, 2), axis=1)
    uniq, inv, cnt = unique_rows(e, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    bad[uniq[cnt > 2].ravel()] = True
    # fans: corners (quad, vertex) linked when their quads share a manifold edge at that vertex
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n_corner = quads.size
    corner_vertex = quads.reshape(-1)
    # edge k of quad q joins corner (q,k) and (q,k+1): each edge is incident to two corners
    qidx = np.repeat(np.arange(quads.shape[0]), 4)
    k = np.tile(np.arange(4), quads.shape[0])
    c_a = qidx * 4 + k
    c_b = qidx * 4 + (k + 1) % 4
    # corners at the same vertex on the two quads of a shared edge are the same fan
    order = np.argsort(inv, kind="stable")
    eid = inv[order]
    first = np.r_[True, eid[1:] != eid[:-1]]
    starts = np.flatnonzero(first)
    sizes = np.diff(np.r_[starts, eid.size])
    two = starts[sizes == 2]
    h1, h2 = order[two], order[two + 1]
    # match each corner of the first quad with the corner of the second quad at the same vertex
    ca1, cb1, ca2, cb2 = c_a[h1], c_b[h1], c_a[h2], c_b[h2]
    match_a = np.where(corner_vertex[ca2] == corner_vertex[ca1], ca2, cb2)
    match_b = np.where(corner_vertex[cb2] == corner_vertex[cb1], cb2, ca2)
    rows = np.concatenate([ca1, cb1])
    cols = np.concatenate([match_a, match_b])
    g = coo_matrix((np.ones(rows.size), (rows, cols)), shape=(n_corner, n_corner))
    _, label = connected_components(g, directed=False)
    pairs = unique_rows(np.stack([corner_vertex, label], axis=1))
    fans = np.bincount(pairs[:, 0], minlength=n_vertices)
    bad |= fans > 1
    return bad


def _invalid_among(points, quads, vertices, n_vertices):
    """Validity of ``vertices`` given ``quads``: all boundary quads touching any of them."""
    vertex, normals, _, degenerate = corner_normals(points, quads)
    valid = hemisphere_valid(vertex, normals, degenerate, n_vertices)
    invalid = ~valid | non_manifold_vertices(quads, n_vertices)
    return invalid[vertices]


def invalid_boundary_vertices(points, hexes):
    """Boolean mask over vertices of invalid core-boundary vertices (full computation)."""
    ft = face_table(hexes)
    quads = ft.quads[ft.face_count == 1]
    everything = np.arange(points.shape[0])
    return _invalid_among(points, quads, everything, points.shape[0])


def restrict(points, hexes, max_rounds=500):
    """Normal restriction; returns ``(keep (H,) bool, report dict)``.

    Incremental: the face table is built once; after each round only the vertices of the
    deleted hexes are re-tested (their boundary quads are the only ones that changed).
    """
    from scipy.sparse import csr_matrix

    n_hex = hexes.shape[0]
    n_vertices = points.shape[0]
    ft = face_table(hexes)
    alive = np.ones(n_hex, dtype=bool)
    alive_count = ft.group_count.copy()
    n_faces = ft.quads.shape[0]
    # vertex -> faces incidence (every face of every hex)
    inc = csr_matrix(
        (np.ones(4 * n_faces, dtype=np.int8), (ft.quads.ravel(), np.repeat(np.arange(n_faces), 4))),
        shape=(n_vertices, n_faces),
    )

    def boundary_face_mask():
        return alive[ft.owner] & (alive_count[ft.group] == 1)

    invalid = np.zeros(n_vertices, dtype=bool)
    dirty = unique(hexes.ravel())
    deleted_total = 0
    rounds = 0
    while True:
        bmask = boundary_face_mask()
        if dirty.size:
            faces = unique(inc[dirty].indices)
            faces = faces[bmask[faces]]
            quads = ft.quads[faces]
            invalid[dirty] = _invalid_among(points, quads, dirty, n_vertices) if faces.size else False
        if not invalid.any() or rounds >= max_rounds:
            break
        rounds += 1
        bfaces = np.flatnonzero(bmask)
        quads = ft.quads[bfaces]
        owner = ft.owner[bfaces]
        shared = 6 - np.bincount(owner, minlength=n_hex)
        has_bad = invalid[quads]
        qv = quads[has_bad]
        qo = np.repeat(owner, 4).reshape(-1, 4)[has_bad]
        # per invalid vertex, its candidate with the fewest shared faces (ties: lowest index)
        order = np.lexsort((qo, shared[qo], qv))
        qv, qo = qv[order], qo[order]
        first = np.r_[True, qv[1:] != qv[:-1]]
        victims = unique(qo[first])
        alive[victims] = False
        np.subtract.at(alive_count, ft.group[(victims[:, None] * 6 + np.arange(6)).ravel()], 1)
        deleted_total += victims.size
        dirty = unique(hexes[victims].ravel())
        invalid[dirty] = False
    left = int(invalid.sum())
    return alive, {"rounds": rounds, "deleted": deleted_total, "invalid_left": left}
