"""Self-intersection search for triangle surfaces (used by :mod:`core.repair`).

Conventions
-----------
* ``vertices`` float64 (n, 3) in model units, ``triangles`` int64 (m, 3) 0-based; orientation
  does not matter here. Triangles of zero area never intersect anything (repair drops them
  before this search).
* ``tol`` is an absolute distance in model units (default ``1e-12`` times the bounding-box
  diagonal). Touching counts as intersecting: two triangles closer than ``tol`` somewhere
  (other than at the vertices or the edge they legitimately share) are reported.
* ``vertex_ids`` (optional, (n,)) says which vertices are the same point: triangles whose
  vertices have equal ids "share" that vertex even if their indices differ (repair passes the
  ids from before splitting non-manifold vertices, so two cubes touching at a corner do not
  count as intersecting there).

Method
------
Candidates: every triangle lies within its bounding sphere (centroid, largest centroid-corner
distance). Triangles are grouped by radius into classes (power-of-four bounds); per pair of classes a
``cKDTree`` query finds every pair of centroids closer than the sum of the class radii; the
pairs are then filtered by their own spheres and bounding boxes. Exact tests, vectorised over
the pairs (in chunks), by the number of shared vertices:

* 0 shared: two triangles meet iff an edge of one meets the other (6 segment-triangle tests;
  coplanar pairs are tested in their plane: segment end points inside, edge-edge crossings);
* 1 shared vertex v: they meet elsewhere than at v iff the edge opposite v of one meets the
  other (folded-over fans);
* 2 shared vertices (a shared edge): only a flat fold counts, the third vertex of one lying in
  the plane of the other on the same side of the edge;
* 3 shared: coincident triangles (the same points under different indices), reported
  (repair has removed triangles that repeat the same vertex indices before).
Sheets that cross exactly along an edge they share (all pairs there only touch along it) are
found separately, by the angular order of the triangles around that edge.
The reported point is a point of the intersection (mean of the segment hits).
"""

from dataclasses import dataclass

import numpy as np

from scipy.spatial import cKDTree

from .unique import unique, unique_rows

__all__ = ["MAX_CANDIDATES", "SelfIntersections", "candidate_pair_chunks", "candidate_pairs", "find_self_intersections"]

_CHUNK = 50_000  # query points per kd-tree chunk
_PAIR_CHUNK = 100_000  # triangle pairs per vectorised exact test
_MAX_CHUNK = 2_000_000  # candidate pairs enumerated at once
#: the search gives up beyond this many candidate pairs (about 50 s of exact tests; the shared
#: models have 5-6 per triangle, a 1M-triangle scan would have about 6M): such a surface is a
#: triangle soup or tangled all over (a hex mesh's boundary shaken by 5% of its diagonal: 80k
#: triangles filled 24 GB with candidates before this limit)
MAX_CANDIDATES = 50_000_000


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


@dataclass
class SelfIntersections:
    """``pairs`` (k, 2) int64 triangle indices ``i < j`` that intersect; ``points`` (k, 3) float64
    a point of each intersection (model units)."""

    pairs: np.ndarray
    points: np.ndarray
    #: false when the search stopped early: ``max_found`` pairs found, or more than
    #: ``max_candidates`` candidate pairs (``pairs`` then holds those found so far)
    complete: bool = True
    #: candidate pairs examined
    n_candidates: int = 0

    def __len__(self):
        return len(self.pairs)


# ---------------------------------------------------------------------------------------------
# candidates


def candidate_pair_chunks(vertices, triangles, tol=0.0, max_chunk=None):
    """Yield the pairs ``i < j`` of triangles whose bounding spheres and boxes overlap (within
    ``tol``) as (k, 2) int64 arrays of at most about ``max_chunk`` pairs (default
    ``_MAX_CHUNK``) each, so memory stays bounded whatever the surface: the neighbours of each
    block of query centroids are counted first (``query_ball_point(return_length=True)``) and
    the block is cut where the count would exceed it."""
    max_chunk = _MAX_CHUNK if max_chunk is None else int(max_chunk)
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    if len(t) < 2:
        return
    tri = v[t]
    c = tri.mean(axis=1)
    r = np.sqrt(((tri - c[:, None, :]) ** 2).sum(axis=2).max(axis=1))
    lo = tri.min(axis=1) - tol
    hi = tri.max(axis=1) + tol
    rmax = float(r.max())
    floor = rmax * 2.0**-24 if rmax > 0 else 1.0
    level = np.floor(0.5 * np.log2(np.maximum(r, floor))).astype(np.int64)  # radius classes of ratio 4
    classes = unique(level)
    members = [np.flatnonzero(level == k) for k in classes]
    radii = [float(r[ids].max()) for ids in members]
    trees = [cKDTree(c[ids]) for ids in members]
    for a, ida in enumerate(members):
        for b in range(a, len(members)):
            idb = members[b]
            radius = radii[a] + radii[b] + tol
            for s in range(0, len(ida), _CHUNK):
                block = ida[s:s + _CHUNK]
                counts = trees[b].query_ball_point(c[block], radius, return_length=True)
                piece = np.cumsum(counts) // max(max_chunk, 1)  # consecutive pieces of about max_chunk
                for p in unique(piece):
                    sub = block[piece == p]
                    sdm = cKDTree(c[sub]).sparse_distance_matrix(trees[b], radius, output_type="ndarray")
                    gi, gj = sub[sdm["i"]], idb[sdm["j"]]
                    if a == b:  # each pair twice and each triangle with itself: keep i < j
                        once = gi < gj
                        gi, gj = gi[once], gj[once]
                    if gi.size == 0:
                        continue
                    d2 = ((c[gi] - c[gj]) ** 2).sum(axis=1)
                    keep = d2 <= (r[gi] + r[gj] + tol) ** 2
                    keep &= np.all((lo[gi] <= hi[gj]) & (lo[gj] <= hi[gi]), axis=1)
                    if keep.any():
                        yield np.stack([np.minimum(gi[keep], gj[keep]), np.maximum(gi[keep], gj[keep])],
                                       axis=1).astype(np.int64)


def candidate_pairs(vertices, triangles, tol=0.0):
    """(k, 2) pairs ``i < j`` of triangles whose bounding spheres and boxes overlap (within tol)."""
    chunks = list(candidate_pair_chunks(vertices, triangles, tol))
    return np.concatenate(chunks) if chunks else np.zeros((0, 2), dtype=np.int64)


# ---------------------------------------------------------------------------------------------
# exact tests (all arrays (k, 3); ``nu`` unit normals, zero for zero-area triangles)


def _unit_normals(t0, t1, t2):
    n = np.cross(t1 - t0, t2 - t0)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, ln, out=np.zeros_like(n), where=ln > 0), ln[:, 0] > 0


def _inside(x, t0, t1, t2, nu, tol):
    """Point x within tol of the (closed) triangle, measured in its plane."""
    ok = np.ones(len(x), dtype=bool)
    for p, q in ((t0, t1), (t1, t2), (t2, t0)):
        e = q - p
        le = np.linalg.norm(e, axis=1)
        s = _dot(np.cross(e, x - p), nu)
        ok &= s >= -tol * le
    return ok


def _coplanar_segment_triangle(a, b, t0, t1, t2, nu, tol):
    """Segment ab in the plane of the triangle: candidate points of the intersection are the
    end points inside the triangle and the crossings with its edges; hit if any."""
    cand = []
    valid = []
    for x in (a, b):
        cand.append(x)
        valid.append(_inside(x, t0, t1, t2, nu, tol))
    r = b - a
    lr = np.linalg.norm(r, axis=1)
    for p, q in ((t0, t1), (t1, t2), (t2, t0)):
        w = q - p
        lw = np.linalg.norm(w, axis=1)
        den = _dot(np.cross(r, w), nu)
        ok = np.abs(den) > 1e-300
        safe = np.where(ok, den, 1.0)
        qp = p - a
        s = _dot(np.cross(qp, w), nu) / safe
        u = _dot(np.cross(qp, r), nu) / safe
        es = tol / np.maximum(lr, 1e-300)
        eu = tol / np.maximum(lw, 1e-300)
        ok &= (s >= -es) & (s <= 1 + es) & (u >= -eu) & (u <= 1 + eu)
        cand.append(a + r * np.clip(s, 0.0, 1.0)[:, None])
        valid.append(ok)
    cand = np.stack(cand, axis=1)  # (k, 5, 3)
    valid = np.stack(valid, axis=1)
    nvalid = valid.sum(axis=1)
    point = (cand * valid[:, :, None]).sum(axis=1) / np.maximum(nvalid, 1)[:, None]
    return nvalid > 0, point


def _segment_triangle(a, b, t0, t1, t2, nu, tol):
    """Does segment ab meet triangle (t0, t1, t2) (unit normal nu)? Returns (hit, point)."""
    da = _dot(a - t0, nu)
    db = _dot(b - t0, nu)
    da = np.where(np.abs(da) <= tol, 0.0, da)
    db = np.where(np.abs(db) <= tol, 0.0, db)
    za, zb = da == 0, db == 0
    coplanar = za & zb
    crosses = da * db < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(crosses, da / np.where(crosses, da - db, 1.0), 0.0)
    x = np.where(crosses[:, None], a + (b - a) * w[:, None], np.where(za[:, None], a, b))
    hit = (crosses | (za ^ zb)) & _inside(x, t0, t1, t2, nu, tol)
    cp = np.flatnonzero(coplanar)
    if cp.size:
        h, p = _coplanar_segment_triangle(a[cp], b[cp], t0[cp], t1[cp], t2[cp], nu[cp], tol)
        hit[cp] = h
        x[cp] = p
    return hit, x


def _combine(tests):
    hits = np.stack([h for h, _ in tests], axis=1)
    pts = np.stack([p for _, p in tests], axis=1)
    n = hits.sum(axis=1)
    point = (pts * hits[:, :, None]).sum(axis=1) / np.maximum(n, 1)[:, None]
    return n > 0, point


def _test_disjoint(P, Q, nuP, nuQ, tol):
    """Pairs sharing no vertex: (k, 3, 3) corner arrays; an edge of one meets the other."""
    okP = np.any(nuP != 0, axis=1)
    okQ = np.any(nuQ != 0, axis=1)
    tests = []
    for A, B, nuB in ((P, Q, nuQ), (Q, P, nuP)):
        for i in range(3):
            tests.append(_segment_triangle(A[:, i], A[:, (i + 1) % 3], B[:, 0], B[:, 1], B[:, 2], nuB, tol))
    hit, point = _combine(tests)
    return hit & okP & okQ, point


def _test_one_shared(P, Q, nuP, nuQ, tol):
    """Pairs sharing exactly vertex 0 of both (rotated so): the opposite edges are tested.

    If the edge opposite v of one triangle lies strictly on one side of the other's plane, the
    two meet only at v: such pairs (nearly all neighbours) are rejected before the full test.
    """
    okP = np.any(nuP != 0, axis=1)
    okQ = np.any(nuQ != 0, axis=1)
    apart = np.zeros(len(P), dtype=bool)
    for A, B, nuB in ((P, Q, nuQ), (Q, P, nuP)):
        d1 = _dot(A[:, 1] - B[:, 0], nuB)
        d2 = _dot(A[:, 2] - B[:, 0], nuB)
        apart |= ((d1 > tol) & (d2 > tol)) | ((d1 < -tol) & (d2 < -tol))
    hit = np.zeros(len(P), dtype=bool)
    point = np.zeros((len(P), 3))
    s = np.flatnonzero(~apart & okP & okQ)
    if s.size:
        P, Q, nuP, nuQ = P[s], Q[s], nuP[s], nuQ[s]
        tests = [
            _segment_triangle(P[:, 1], P[:, 2], Q[:, 0], Q[:, 1], Q[:, 2], nuQ, tol),
            _segment_triangle(Q[:, 1], Q[:, 2], P[:, 0], P[:, 1], P[:, 2], nuP, tol),
        ]
        hit[s], point[s] = _combine(tests)
    return hit, point


def _test_shared_edge(a, b, c, d, nu, tol):
    """Triangles (a, b, c) and (a, b, d) sharing edge ab: flat fold (d in the plane of abc, unit
    normal nu, on the same side of ab as c)."""
    ok = np.any(nu != 0, axis=1)
    e = b - a
    dist = _dot(d - a, nu)
    side = _dot(np.cross(e, c - a), np.cross(e, d - a))
    hit = ok & (np.abs(dist) <= tol) & (side > 0)
    return hit, (a + b + c + d) / 4.0


# ---------------------------------------------------------------------------------------------
# sheets crossing along a shared edge


def _crossing_edges(v, t, ids, tol):
    """Surfaces crossing (or touching face to face) exactly along an edge they both contain.

    Two triangles that share an edge meet only along it, so a pairwise test cannot see two
    sheets crossing there (e.g. overlapping grid-aligned boxes). Around every geometric edge
    (by ``ids``) used by triangles of two or more different index edges ("sheets", each with
    two triangles), the triangles are sorted by angle; two sheets cross iff their triangles
    interleave (a, b, a, b), and coinciding angles mean coincident triangles. Returns
    ``(pairs (k, 2), points (k, 3))``, one triangle of each sheet per crossing.
    """
    hfrom = t.reshape(-1)
    hto = t[:, [1, 2, 0]].reshape(-1)
    gf, gt = ids[hfrom], ids[hto]
    big = int(ids.max()) + 1
    gkey = np.minimum(gf, gt) * big + np.maximum(gf, gt)
    nv = int(t.max()) + 1
    ikey = np.minimum(hfrom, hto) * nv + np.maximum(hfrom, hto)
    order = np.lexsort((ikey, gkey))
    gs, is_ = gkey[order], ikey[order]
    gstart = np.flatnonzero(np.r_[True, gs[1:] != gs[:-1]])
    gcount = np.diff(np.r_[gstart, len(gs)])
    nsheet = np.add.reduceat(np.r_[True, (is_[1:] != is_[:-1]) | (gs[1:] != gs[:-1])].astype(np.int64), gstart)
    cand = np.flatnonzero((gcount >= 4) & (nsheet >= 2))
    pairs, points = [], []
    for gi in cand:  # only at contacts between sheets: rare
        hs = order[gstart[gi]:gstart[gi] + gcount[gi]]
        sheet_keys, sheet = unique(ikey[hs], return_inverse=True)
        if np.bincount(sheet).max() != 2 or np.bincount(sheet).min() != 2:
            continue  # index-level non-manifold or boundary edges: handled elsewhere
        h0 = hs[0]
        lo, hi = v[hfrom[h0]], v[hto[h0]]
        if ids[hfrom[h0]] > ids[hto[h0]]:
            lo, hi = hi, lo
        e = hi - lo
        le = np.linalg.norm(e)
        if le == 0:
            continue
        e = e / le
        opp = v[t[hs // 3, (hs % 3 + 2) % 3]] - lo
        u = opp - np.outer(opp @ e, e)
        ref = np.zeros(3)
        ref[np.argmin(np.abs(e))] = 1.0
        bx = np.cross(e, ref)
        bx /= np.linalg.norm(bx)
        by = np.cross(e, bx)
        theta = np.arctan2(u @ by, u @ bx)
        srt = np.argsort(theta, kind="stable")
        th, sh = theta[srt], sheet[srt]
        gaps = np.diff(np.r_[th, th[0] + 2 * np.pi])
        ulen = np.linalg.norm(u, axis=1)[srt]
        coincide = np.any(gaps * np.minimum(ulen, np.roll(ulen, -1)) <= tol)
        crossing = coincide
        if not crossing:
            # sheet s occupies positions p < q; it crosses sheet r iff r has one triangle between
            pos = np.zeros((len(sheet_keys), 2), dtype=np.int64)
            for s_ in range(len(sheet_keys)):
                pos[s_] = np.flatnonzero(sh == s_)
            inside = (np.arange(len(sh))[None, :] > pos[:, :1]) & (np.arange(len(sh))[None, :] < pos[:, 1:])
            cnt = np.array([[np.count_nonzero(inside[a] & (sh == b)) for b in range(len(sheet_keys))]
                            for a in range(len(sheet_keys))])
            crossing = bool(np.any(cnt == 1))
        if crossing:
            a_tri = hs[sheet == 0][0] // 3
            b_tri = hs[sheet == 1][0] // 3
            pairs.append((min(a_tri, b_tri), max(a_tri, b_tri)))
            points.append(lo + 0.5 * le * e)
    if not pairs:
        return np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3))
    return np.array(pairs, dtype=np.int64), np.array(points)


# ---------------------------------------------------------------------------------------------


def find_self_intersections(vertices, triangles, vertex_ids=None, tol=None, max_found=None, max_candidates=None):
    """All intersecting triangle pairs of a surface; see the module docstring.

    Returns :class:`SelfIntersections` with pairs sorted lexicographically. The search stops
    early (``complete`` false) once ``max_found`` pairs are found (None: never) or before the
    examined candidate pairs would exceed ``max_candidates`` (None: :data:`MAX_CANDIDATES`).
    """
    max_candidates = MAX_CANDIDATES if max_candidates is None else int(max_candidates)
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    empty = SelfIntersections(np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3)))
    if len(t) < 2:
        return empty
    if tol is None:
        used = v[unique(t)]
        tol = 1e-12 * float(np.linalg.norm(used.max(axis=0) - used.min(axis=0)))
    ids = np.arange(len(v)) if vertex_ids is None else np.asarray(vertex_ids, dtype=np.int64)
    g = ids[t]  # geometric vertex ids per corner
    nu, _ = _unit_normals(v[t[:, 0]], v[t[:, 1]], v[t[:, 2]])
    found_pairs, found_points = [], []
    n_found = n_candidates = 0
    complete = True
    for pr in _pair_batches(candidate_pair_chunks(v, t, tol)):
        if (max_found is not None and n_found >= max_found) or n_candidates + len(pr) > max_candidates:
            complete = False
            break
        n_candidates += len(pr)
        gi, gj = g[pr[:, 0]], g[pr[:, 1]]
        eq = gi[:, :, None] == gj[:, None, :]  # (k, 3, 3): corner r of i equals corner c of j
        nshared = eq.sum(axis=(1, 2))
        hit = np.zeros(len(pr), dtype=bool)
        point = np.zeros((len(pr), 3))
        # no shared vertex
        sel = np.flatnonzero(nshared == 0)
        if sel.size:
            i, j = pr[sel, 0], pr[sel, 1]
            h, p = _test_disjoint(v[t[i]], v[t[j]], nu[i], nu[j], tol)
            hit[sel], point[sel] = h, p
        # one shared vertex: rotate both triangles so that it is corner 0
        sel = np.flatnonzero(nshared == 1)
        if sel.size:
            flat = eq[sel].reshape(-1, 9).argmax(axis=1)
            ri, rj = flat // 3, flat % 3
            rot = (np.arange(3)[None, :] + np.stack([ri, rj], 1)[:, :, None]) % 3  # (k, 2, 3)
            ti = np.take_along_axis(t[pr[sel, 0]], rot[:, 0], axis=1)
            tj = np.take_along_axis(t[pr[sel, 1]], rot[:, 1], axis=1)
            h, p = _test_one_shared(v[ti], v[tj], nu[pr[sel, 0]], nu[pr[sel, 1]], tol)
            hit[sel], point[sel] = h, p
        # a shared edge: flat folds only
        sel = np.flatnonzero(nshared == 2)
        if sel.size:
            e = eq[sel]
            ci = np.argmin(e.any(axis=2), axis=1)  # the corner of i not shared
            cj = np.argmin(e.any(axis=1), axis=1)
            ti, tj = t[pr[sel, 0]], t[pr[sel, 1]]
            k = np.arange(sel.size)
            a = v[ti[k, (ci + 1) % 3]]
            b = v[ti[k, (ci + 2) % 3]]
            h, p = _test_shared_edge(a, b, v[ti[k, ci]], v[tj[k, cj]], nu[pr[sel, 0]], tol)
            hit[sel], point[sel] = h, p
        # three shared: coincident triangles (different indices, same points) overlap entirely
        sel = np.flatnonzero(nshared >= 3)
        if sel.size:
            hit[sel] = True
            point[sel] = v[t[pr[sel, 0]]].mean(axis=1)
        if hit.any():
            found_pairs.append(pr[hit])
            found_points.append(point[hit])
            n_found += int(hit.sum())
    if complete:
        cp, cpts = _crossing_edges(v, t, ids, tol)
        if len(cp):
            found_pairs.append(cp)
            found_points.append(cpts)
    if not found_pairs:
        return SelfIntersections(empty.pairs, empty.points, complete, n_candidates)
    fp = np.concatenate(found_pairs)
    pts = np.concatenate(found_points)
    fp, first = unique_rows(fp, return_index=True)  # sorted lexicographically
    return SelfIntersections(fp, pts[first], complete, n_candidates)


def _pair_batches(chunks):
    """The candidate chunks cut into batches of at most ``_PAIR_CHUNK`` pairs."""
    for chunk in chunks:
        for s in range(0, len(chunk), _PAIR_CHUNK):
            yield chunk[s:s + _PAIR_CHUNK]
