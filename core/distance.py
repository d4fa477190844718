"""Exact (certified) signed distance to a closed triangle surface.

Conventions
-----------
* Units: distances are in the units of the input vertices (model units).
* Orientation: the surface must be closed and consistently oriented with the right-hand-rule
  normal ``(b - a) x (c - a)`` of each triangle ``(a, b, c)`` pointing OUT OF THE MATERIAL.
* Sign: the signed distance is POSITIVE INSIDE the material and NEGATIVE outside; it is 0 exactly
  on the surface. A point ``x`` with closest surface point ``s`` is inside iff
  ``(x - s) . n < 0``, where ``n`` is the angle-weighted pseudo-normal of the feature containing
  ``s`` (Baerentzen & Aanaes 2005): the face normal in a face interior, the sum of the two
  adjacent face normals on an edge, the angle-weighted sum of the incident face normals at a
  vertex. No ray casting is used. The (rare) points whose pseudo-normal test is numerically
  undecidable (``|(x - s) . n|`` at rounding level while ``x`` is off the surface, e.g. next to a
  zero-area triangle) fall back to the generalised winding number.
* Feature codes (int8) of a closest point on triangle (a, b, c): 0 face interior, 1 edge ab,
  2 edge bc, 3 edge ca, 4 vertex a, 5 vertex b, 6 vertex c (see ``FEATURE_*``).

Exactness
---------
The closest point is the true global minimum over all triangles, not a heuristic. A balanced
bounding-volume hierarchy (median splits, 1-3 triangles per leaf) is traversed breadth-first,
vectorised over all (point, node) pairs of a level. Every node carries two rigorous lower bounds
for the distance to any of its triangles (its axis-aligned box, and a cylinder along its mean
normal that is tight for nearly flat patches) and one upper bound (distance to one of its
surface points). A node is dropped only if its lower bound exceeds the point's best upper bound
(with a relative rounding margin of 1e-12), so the node holding the closest triangle is never
dropped; all triangles of the surviving leaves are evaluated exactly with Ericson's
closest-point-on-triangle region method (slivers and zero-area triangles by a plane projection
with a scale-free inside test, or as segments). Far points are exact too.

Points near the surface (the optimiser's projections, the buffer layer, Hausdorff samples) take
a faster path with the same answer, bit for bit: a KD-tree (scipy ``cKDTree``) over samples of
the triangles, dense enough that every point of a triangle is within a cover radius R of one of
its own samples (large triangles are cut into similar sub-triangles). The triangles of a
point's nearest samples are evaluated exactly; a triangle without a sample among them is at
least ``s_k - R`` away (``s_k`` the farthest of those samples), which certifies the best
candidate when it is closer (points within R/2 that are not certified so get a second
query with 3x the samples). Ties go to the lowest BVH position, as in the
traversal. The rest (far points) use the BVH. Measured on bunny, wrench and kitten: 128 near
points in 1.4-2.3 ms instead of 5-8.7 ms (the traversal's 14 levels of numpy calls dominate
small batches), 8,192 in ~100 ms instead of ~300 ms; for points a cell or more away the tree
adds 10-25%, so :meth:`TriangleSurfaceDistance.signed_distance` (grids) skips it by default.

Work and memory are bounded by processing the queries in chunks (run in parallel threads;
numpy releases the GIL) and by splitting the traversal front when it grows beyond a fixed
number of pairs.

Points closer to the surface than about 1e-12 times the model size may get either sign (their
signed distance is then at rounding level anyway); points exactly on the surface get 0.
"""

import numpy as np

from .errors import SurfaceError
from .parallel import map_blocks, thread_count
from .unique import isin, unique

__all__ = [
    "FEATURE_FACE",
    "FEATURE_EDGE_AB",
    "FEATURE_EDGE_BC",
    "FEATURE_EDGE_CA",
    "FEATURE_VERTEX_A",
    "FEATURE_VERTEX_B",
    "FEATURE_VERTEX_C",
    "point_triangle_distance",
    "winding_number",
    "TriangleSurfaceDistance",
    "SignedDistance",
]

FEATURE_FACE = 0
FEATURE_EDGE_AB = 1
FEATURE_EDGE_BC = 2
FEATURE_EDGE_CA = 3
FEATURE_VERTEX_A = 4
FEATURE_VERTEX_B = 5
FEATURE_VERTEX_C = 6

# Pairs (query point, triangle or box) processed per vectorised step: bounds temporary memory to
# roughly PAIR_BUDGET * 200 bytes.
PAIR_BUDGET = 1 << 18
# Triangle pairs evaluated per kernel call (small enough for the temporaries to stay in cache).
EVAL_BUDGET = 1 << 15
# (point, triangle) pairs per step of the O(n*m) winding number.
WINDING_BUDGET = 1 << 16
#: nearest surface samples asked of the sample tree per query point (see ``_near_search``)
NEAR_SAMPLES = 12
#: the sample tree looks no farther than this many cover radii (farther points: BVH search)
NEAR_REACH = 3.0
#: uncertified points closer than this many cover radii ask for 3x the samples
SECOND_REACH = 0.5
#: the sample tree holds at most this many samples per triangle on average
SAMPLES_PER_TRIANGLE = 4
# Triangle shape classes, by q = |ab x ac|^2 / (longest edge)^4 = (2 area / l_max^2)^2:
# q < _DEGENERATE_Q: zero area (numerically) -> three segments;
# q < _SLIVER_Q: slivers, for which Ericson's barycentric algebra is ill-conditioned -> plane
# projection with a scale-free inside test, else three segments; otherwise Ericson's method.
_DEGENERATE_Q = 1e-20
_SLIVER_Q = 1e-8


def _dot(u, v):
    return np.einsum("ij,ij->i", u, v)


# Rows of the packed per-triangle table used by the kernel (shape (_T_ROWS, m)).
_T_ABAB, _T_ABAC, _T_ACAC, _T_GRAM, _T_KIND = 9, 10, 11, 12, 13
_T_ROWS = 14
_KIND_REGULAR, _KIND_SLIVER, _KIND_DEGENERATE = 0, 1, 2


def _run_starts(x):
    """Indices where a run of equal values of the 1-D array ``x`` (non-empty) starts
    (``np.concatenate``, not ``np.r_``: the traversal calls this per level, ``np.r_`` costs
    ~50 us a call)."""
    return np.flatnonzero(np.concatenate(([True], x[1:] != x[:-1])))


def _triangle_table(a, b, c):
    """Packed rows (14, m): a, b - a, c - a, |ab|^2, ab.ac, |ac|^2, |ab x ac|^2, shape class."""
    ab = b - a
    ac = c - a
    abab = _dot(ab, ab)
    abac = _dot(ab, ac)
    acac = _dot(ac, ac)
    cr = np.cross(ab, ac)
    gram = _dot(cr, cr)  # = abab*acac - abac**2, but accurate for slivers
    lmax2 = np.maximum(np.maximum(abab, acac), _dot(c - b, c - b))
    with np.errstate(divide="ignore", invalid="ignore"):
        q = gram / (lmax2 * lmax2)
    kind = np.where(q >= _SLIVER_Q, _KIND_REGULAR, _KIND_SLIVER)
    kind = np.where((q >= _DEGENERATE_Q) & (gram > 0), kind, _KIND_DEGENERATE)
    t = np.empty((_T_ROWS, len(a)))
    t[0:3] = a.T
    t[3:6] = ab.T
    t[6:9] = ac.T
    t[_T_ABAB] = abab
    t[_T_ABAC] = abac
    t[_T_ACAC] = acac
    t[_T_GRAM] = np.where(gram > 0, gram, 1.0)
    t[_T_KIND] = kind
    return t


def _closest_on_segments(ap, ab, ac):
    """Closest point from ``a + ap`` to the three edges of each triangle (a, a + ab, a + ac).

    Arrays (k, 3). Returns squared distance, the closest point relative to a (k, 3) and the
    feature code.
    """
    n = len(ap)
    best = np.full(n, np.inf)
    srel = np.zeros((n, 3))
    feat = np.zeros(n, dtype=np.int8)
    for start_p, seg, code, c0, c1 in (
        (ap, ab, FEATURE_EDGE_AB, FEATURE_VERTEX_A, FEATURE_VERTEX_B),
        (ap - ab, ac - ab, FEATURE_EDGE_BC, FEATURE_VERTEX_B, FEATURE_VERTEX_C),
        (ap - ac, -ac, FEATURE_EDGE_CA, FEATURE_VERTEX_C, FEATURE_VERTEX_A),
    ):
        ll = _dot(seg, seg)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(ll > 0, _dot(start_p, seg) / np.where(ll > 0, ll, 1.0), 0.0)
        t = np.clip(t, 0.0, 1.0)
        diff = start_p - t[:, None] * seg
        d2 = _dot(diff, diff)
        better = d2 < best
        best = np.where(better, d2, best)
        srel[better] = (ap - diff)[better]
        f = np.where(t <= 0.0, c0, np.where(t >= 1.0, c1, code)).astype(np.int8)
        feat = np.where(better, f, feat)
    return best, srel, feat


def _closest_robust(ap, ab, ac, degenerate):
    """Slivers and zero-area triangles: plane projection if it falls inside (scale-free signed
    sub-area test), otherwise the best of the three edges. Arrays (k, 3); returns like
    :func:`_closest_on_segments`."""
    d2, srel, feat = _closest_on_segments(ap, ab, ac)
    n = np.cross(ab, ac)
    nn = _dot(n, n)
    ok = ~degenerate & (nn > 0)
    if np.any(ok):
        k = np.flatnonzero(ok)
        nk, apk, abk, ack = n[k], ap[k], ab[k], ac[k]
        q = apk - (_dot(apk, nk) / nn[k])[:, None] * nk  # projection, relative to a
        lam_b = _dot(np.cross(q, ack), nk)  # sign of the sub-area opposite b (edge ca side)
        lam_c = _dot(np.cross(abk, q), nk)  # opposite c (edge ab side)
        lam_a = _dot(np.cross(abk - q, ack - q), nk)  # opposite a (edge bc side)
        inside = (lam_a >= 0) & (lam_b >= 0) & (lam_c >= 0)
        diff = apk - q
        pd2 = _dot(diff, diff)
        use = inside & (pd2 <= d2[k])
        ku = k[use]
        d2[ku] = pd2[use]
        srel[ku] = q[use]
        feat[ku] = FEATURE_FACE
    return d2, srel, feat


def _kernel(px, py, pz, t, want_feature=False):
    """Exact closest point on triangles, vectorised over k (point, triangle) pairs.

    ``px, py, pz`` (k,) point coordinates, ``t`` the (14, k) packed rows of the paired
    triangles (see :func:`_triangle_table`). Returns d2 = |p - s|^2 and, if ``want_feature``,
    also (s - a as rows (3, k), feature). Regular triangles use Ericson's region method (regions
    tested in his order: vertex a, b, edge ab, vertex c, edge ca, edge bc, face); slivers and
    zero-area triangles use :func:`_closest_robust`.
    """
    apx = px - t[0]
    apy = py - t[1]
    apz = pz - t[2]
    abx, aby, abz, acx, acy, acz = t[3], t[4], t[5], t[6], t[7], t[8]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    d3 = d1 - t[_T_ABAB]  # ab . (p - b)
    d4 = d2 - t[_T_ABAC]  # ac . (p - b)
    d5 = d1 - t[_T_ABAC]  # ab . (p - c)
    d6 = d2 - t[_T_ACAC]  # ac . (p - c)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    d43 = d4 - d3
    d56 = d5 - d6
    # Highest precedence last: later assignments override earlier ones.
    in_bc = (va <= 0) & (d43 >= 0) & (d56 >= 0)
    in_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    in_c = (d6 >= 0) & (d5 <= d6)
    in_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    in_b = (d3 >= 0) & (d4 <= d3)
    in_a = (d1 <= 0) & (d2 <= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = vb / t[_T_GRAM]
        w = vc / t[_T_GRAM]
        tt = d43 / (d43 + d56)
        v = np.where(in_bc, 1.0 - tt, v)
        w = np.where(in_bc, tt, w)
        w = np.where(in_ac, d2 / (d2 - d6), w)
        v = np.where(in_ac | in_c | in_a, 0.0, v)
        w = np.where(in_c, 1.0, w)
        v = np.where(in_ab, d1 / (d1 - d3), v)
        w = np.where(in_ab | in_b | in_a, 0.0, w)
        v = np.where(in_b, 1.0, v)
    sx = v * abx + w * acx
    sy = v * aby + w * acy
    sz = v * abz + w * acz
    dx = apx - sx
    dy = apy - sy
    dz = apz - sz
    dist2 = dx * dx + dy * dy + dz * dz
    feat = None
    if want_feature:
        feat = np.select(
            [in_a, in_b, in_ab, in_c, in_ac, in_bc],
            [FEATURE_VERTEX_A, FEATURE_VERTEX_B, FEATURE_EDGE_AB, FEATURE_VERTEX_C,
             FEATURE_EDGE_CA, FEATURE_EDGE_BC],
            FEATURE_FACE,
        ).astype(np.int8)
    kind = t[_T_KIND]
    if np.any(kind != _KIND_REGULAR):
        k = np.flatnonzero(kind != _KIND_REGULAR)
        ap = np.stack([apx[k], apy[k], apz[k]], axis=1)
        ab = np.stack([abx[k], aby[k], abz[k]], axis=1)
        ac = np.stack([acx[k], acy[k], acz[k]], axis=1)
        rd2, rs, rf = _closest_robust(ap, ab, ac, kind[k] == _KIND_DEGENERATE)
        dist2[k] = rd2
        if want_feature:
            sx[k], sy[k], sz[k] = rs.T
            feat[k] = rf
    if want_feature:
        return dist2, np.stack([sx, sy, sz]), feat
    return dist2


def _closest_from_rel(t, srel, feat, b, c):
    """Closest points a + srel (k, 3), with vertex features set to the exact vertices."""
    s = (t[0:3] + srel).T.copy()
    ma = feat == FEATURE_VERTEX_A
    s[ma] = t[0:3].T[ma]
    mb = feat == FEATURE_VERTEX_B
    s[mb] = b[mb]
    mc = feat == FEATURE_VERTEX_C
    s[mc] = c[mc]
    return s


def point_triangle_distance(points, a, b, c, return_feature=False):
    """Exact closest points from ``points`` to triangles (a, b, c), one triangle per point.

    ``points``, ``a``, ``b``, ``c`` are float arrays broadcastable to (k, 3) in model units; row i
    pairs point i with triangle (a[i], b[i], c[i]). Slivers and zero-area triangles (segments or
    points) are handled. Returns ``(closest (k, 3), squared_distance (k,))``, plus
    ``feature (k,) int8`` (``FEATURE_*`` codes: 0 face, 1 ab, 2 bc, 3 ca, 4 a, 5 b, 6 c) if
    ``return_feature``. Vertex features return the vertex coordinates exactly.
    """
    p, a, b, c = (np.asarray(x, dtype=np.float64) for x in (points, a, b, c))
    p, a, b, c = (np.ascontiguousarray(x) for x in np.broadcast_arrays(p, a, b, c))
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError("points and triangle corners must broadcast to shape (k, 3)")
    t = _triangle_table(a, b, c)
    d2, srel, feat = _kernel(p[:, 0], p[:, 1], p[:, 2], t, want_feature=True)
    s = _closest_from_rel(t, srel, feat, b, c)
    if return_feature:
        return s, d2, feat
    return s, d2


def _solid_angles_sum(p, v0, v1, v2):
    """Sum over triangles of the signed solid angle (steradians) subtended at each point in p."""
    out = np.empty(len(p))
    m = len(v0)
    step = max(1, WINDING_BUDGET // max(m, 1))
    for s in range(0, len(p), step):
        q = p[s:s + step]
        ax = v0[None, :, 0] - q[:, 0, None]
        ay = v0[None, :, 1] - q[:, 1, None]
        az = v0[None, :, 2] - q[:, 2, None]
        bx = v1[None, :, 0] - q[:, 0, None]
        by = v1[None, :, 1] - q[:, 1, None]
        bz = v1[None, :, 2] - q[:, 2, None]
        cx = v2[None, :, 0] - q[:, 0, None]
        cy = v2[None, :, 1] - q[:, 1, None]
        cz = v2[None, :, 2] - q[:, 2, None]
        la = np.sqrt(ax * ax + ay * ay + az * az)
        lb = np.sqrt(bx * bx + by * by + bz * bz)
        lc = np.sqrt(cx * cx + cy * cy + cz * cz)
        det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        den = (
            la * lb * lc
            + (ax * bx + ay * by + az * bz) * lc
            + (bx * cx + by * cy + bz * cz) * la
            + (cx * ax + cy * ay + cz * az) * lb
        )
        out[s:s + step] = 2.0 * np.arctan2(det, den).sum(axis=1)
    return out


def winding_number(vertices, triangles, points):
    """Generalised winding number of a triangle surface at ``points`` (Jacobson et al. 2013).

    Sum of the signed solid angles of the triangles over 4 pi (Van Oosterom-Strackee formula),
    exact O(n*m) evaluation chunked to bound memory. For a closed outward-oriented surface it is
    the number of material layers around the point: 1 inside, 0 outside (2 where two solids
    overlap); it is undefined on the surface itself. Returns float64 (n,).
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    return _solid_angles_sum(p, v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]) / (4.0 * np.pi)


def _unit_rows(x):
    n = np.linalg.norm(x, axis=1)
    out = np.zeros_like(x)
    ok = n > 0
    out[ok] = x[ok] / n[ok, None]
    return out


class TriangleSurfaceDistance:
    """Exact unsigned and signed distance queries against one closed triangle surface.

    Built once from ``vertices`` (n, 3) float (model units) and ``triangles`` (m, 3) int
    (0-based, outward oriented: right-hand-rule normals point out of the material). Unused
    vertices are harmless. Queries are vectorised and chunked; see the module docstring for
    the sign convention (positive inside the material) and the exactness guarantee.

    Attributes: ``vertices``, ``triangles``, ``face_normals`` (m, 3) unit, ``edge_normals``
    (m, 3, 3) unit pseudo-normal of edge j = (t[j], t[(j+1)%3]) of each triangle,
    ``vertex_normals`` (n, 3) unit angle-weighted pseudo-normals, ``closed`` (bool: every
    undirected edge is used once in each direction), ``bounds`` (2, 3).
    """

    def __init__(self, vertices, triangles, leaf_size=2, chunk_size=4096, workers=None):
        v = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64))
        t = np.ascontiguousarray(np.asarray(triangles).astype(np.int64, copy=False))
        if v.ndim != 2 or v.shape[1] != 3:
            raise SurfaceError(f"vertices must have shape (n, 3), got {v.shape}")
        if t.ndim != 2 or t.shape[1] != 3:
            raise SurfaceError(f"triangles must have shape (m, 3), got {t.shape}")
        if len(t) == 0:
            raise SurfaceError("the surface has no triangles")
        if t.min() < 0 or t.max() >= len(v):
            raise SurfaceError("triangle vertex index out of range")
        if not np.all(np.isfinite(v[unique(t)])):
            raise SurfaceError("non-finite vertex coordinates")
        self.vertices = v
        self.triangles = t
        if workers is None or workers < 0:
            workers = thread_count()
        self.workers = max(1, int(workers))
        self.chunk_size = int(chunk_size)
        nv, m = len(v), len(t)

        a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
        cr = np.cross(b - a, c - a)
        fn = _unit_rows(cr)
        self.face_normals = fn

        # Angle-weighted vertex pseudo-normals.
        def angle(u, w):
            return np.arctan2(np.linalg.norm(np.cross(u, w), axis=1), _dot(u, w))

        angles = (angle(b - a, c - a), angle(c - b, a - b), angle(a - c, b - c))
        vn = np.zeros((nv, 3))
        for j in range(3):
            for k in range(3):
                vn[:, k] += np.bincount(t[:, j], weights=angles[j] * fn[:, k], minlength=nv)
        self.vertex_normals = _unit_rows(vn)

        # Edge pseudo-normals: sum of the normals of the faces sharing the undirected edge.
        e0 = t.T.reshape(-1)  # edge j of triangle i at row j*m + i
        e1 = t[:, [1, 2, 0]].T.reshape(-1)
        key = np.minimum(e0, e1) * nv + np.maximum(e0, e1)
        uniq, inv = unique(key, return_inverse=True)
        inv = np.asarray(inv).reshape(-1)
        fn3 = np.tile(fn, (3, 1))
        en = np.stack([np.bincount(inv, weights=fn3[:, k], minlength=len(uniq)) for k in range(3)],
                      axis=1)
        self.edge_normals = _unit_rows(en)[inv].reshape(3, m, 3).transpose(1, 0, 2).copy()
        directed = e0 * nv + e1
        reverse = e1 * nv + e0
        self.closed = bool(
            unique(directed).size == directed.size and np.all(isin(reverse, directed))
        )
        used = v[unique(t)]
        self.bounds = np.stack([used.min(axis=0), used.max(axis=0)])
        self._scale = float(np.max(self.bounds[1] - self.bounds[0])) or 1.0
        self._tiny = (1e-13 * self._scale) ** 2  # absolute rounding margin on squared distances

        self._build_bvh(a, b, c, max(1, int(leaf_size)))

    # ------------------------------------------------------------------ construction
    def _build_bvh(self, a, b, c, leaf_size):
        m = len(a)
        cen = (a + b + c) / 3.0
        depth = 0
        while (m >> (depth + 1)) >= leaf_size and (1 << (depth + 1)) <= m:
            depth += 1
        # Implicit balanced binary tree: level l splits the BVH order into 2**l contiguous
        # segments with bounds floor(j*m/2**l) (never empty since 2**depth <= m). Each level
        # sorts every segment along its longest centroid extent, i.e. a median split.
        perm = np.arange(m)
        for lvl in range(depth):
            bnd = (np.arange((1 << lvl) + 1) * m) >> lvl
            starts = bnd[:-1]
            cp = cen[perm]
            ext = np.maximum.reduceat(cp, starts, axis=0) - np.minimum.reduceat(cp, starts, axis=0)
            axis = np.argmax(ext, axis=1)
            seg = np.repeat(np.arange(1 << lvl), np.diff(bnd))
            keyv = cp[np.arange(m), axis[seg]]
            perm = perm[np.lexsort((keyv, seg))]
        self._perm = perm
        self._depth = depth
        a, b, c = a[perm], b[perm], c[perm]
        self._a, self._b, self._c = a, b, c
        self._T = _triangle_table(a, b, c)
        self._degenerate = np.zeros(m, dtype=bool)  # per ORIGINAL triangle index
        self._degenerate[perm] = self._T[_T_KIND] == _KIND_DEGENERATE
        tmin = np.minimum(np.minimum(a, b), c)
        tmax = np.maximum(np.maximum(a, b), c)
        area_vec = np.cross(b - a, c - a)
        leaf_bounds = (np.arange((1 << depth) + 1) * m) >> depth
        self._leaf_start = leaf_bounds[:-1]
        self._leaf_count = np.diff(leaf_bounds)
        lo = [None] * (depth + 1)
        hi = [None] * (depth + 1)
        nsum = [None] * (depth + 1)
        lo[depth] = np.minimum.reduceat(tmin, self._leaf_start, axis=0)
        hi[depth] = np.maximum.reduceat(tmax, self._leaf_start, axis=0)
        nsum[depth] = np.add.reduceat(area_vec, self._leaf_start, axis=0)
        for lvl in range(depth - 1, -1, -1):
            lo[lvl] = np.minimum(lo[lvl + 1][0::2], lo[lvl + 1][1::2])
            hi[lvl] = np.maximum(hi[lvl + 1][0::2], hi[lvl + 1][1::2])
            nsum[lvl] = nsum[lvl + 1][0::2] + nsum[lvl + 1][1::2]
        # Two rigorous lower bounds per node: its axis-aligned box, and a cylinder whose axis is
        # the node's mean normal through the box centre, with radius = max lateral distance and
        # height range of the node's vertices. Both contain the node's triangles (convex hulls
        # of its vertices); the cylinder is much tighter for the nearly flat patches of the lower
        # levels. Packed per level as rows (18, 2**l): lo, hi, centre, normal, radius, hmin, hmax,
        # then a representative surface point (upper bound).
        self._nodes = []
        for lvl in range(depth + 1):
            bnd = (np.arange((1 << lvl) + 1) * m) >> lvl
            seg = np.repeat(np.arange(1 << lvl), np.diff(bnd))
            ctr = 0.5 * (lo[lvl] + hi[lvl])
            nrm = _unit_rows(nsum[lvl])
            nrm[~np.any(nrm != 0.0, axis=1)] = (0.0, 0.0, 1.0)
            hmin = np.full(1 << lvl, np.inf)
            hmax = np.full(1 << lvl, -np.inf)
            rad = np.zeros(1 << lvl)
            cs, ns = ctr[seg], nrm[seg]
            for vert in (a, b, c):
                rel = vert - cs
                h = _dot(rel, ns)
                lat = rel - h[:, None] * ns
                hmin = np.minimum(hmin, np.minimum.reduceat(h, bnd[:-1]))
                hmax = np.maximum(hmax, np.maximum.reduceat(h, bnd[:-1]))
                rad = np.maximum(rad, np.maximum.reduceat(np.sqrt(_dot(lat, lat)), bnd[:-1]))
            # A surface point of the node (centroid of its middle triangle): an upper bound.
            rep = cen[perm][(bnd[:-1] + bnd[1:]) // 2]
            self._nodes.append(np.ascontiguousarray(
                np.vstack([lo[lvl].T, hi[lvl].T, ctr.T, nrm.T, rad, hmin, hmax, rep.T])
            ))
        self._build_sample_tree(a, b, c)

    def _build_sample_tree(self, a, b, c):
        """Surface samples for the near-point fast path: a KD-tree over points of the triangles
        (BVH order) such that every point of every triangle lies within ``self._sample_radius``
        of a sample of the same triangle.

        A triangle whose circumradius about its centroid (largest centroid-vertex distance, r)
        is at most the cover radius R is sampled at its centroid; a larger one is cut into n^2
        similar sub-triangles (n = ceil(r / R), a barycentric grid) sampled at their centroids
        (each sub-triangle has radius r / n <= R). R is the smallest radius (from the triangles'
        own radii) for which there are at most ``SAMPLES_PER_TRIANGLE`` samples per triangle.
        """
        from scipy.spatial import cKDTree

        cen = (a + b + c) / 3.0
        r = np.sqrt(np.max(np.stack([_dot(v - cen, v - cen) for v in (a, b, c)]), axis=0))
        m = len(a)
        cand = unique(r[r > 0])
        if cand.size == 0:  # every triangle is a point: nothing to cover
            R = 0.0
        else:
            lo_i, hi_i = 0, cand.size - 1  # the largest radius always fits (one sample each)
            while lo_i < hi_i:
                mid = (lo_i + hi_i) // 2
                need = np.ceil(r / cand[mid]) ** 2
                if np.maximum(need, 1).sum() <= SAMPLES_PER_TRIANGLE * m:
                    hi_i = mid
                else:
                    lo_i = mid + 1
            R = float(cand[lo_i])
        n_sub = np.ones(m, dtype=np.int64) if R == 0.0 else np.maximum(1, np.ceil(r / R).astype(np.int64))
        one = np.flatnonzero(n_sub == 1)
        pts, owner = [cen[one]], [one]
        for n in unique(n_sub[n_sub > 1]):
            tri = np.flatnonzero(n_sub == n)
            # centroids of the n^2 sub-triangles, in barycentric coordinates (sum 1)
            i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
            up = (i + j) <= n - 1
            bu = np.stack([i[up] + 1 / 3, j[up] + 1 / 3], axis=1) / n
            dn = (i + j) <= n - 2
            bd = np.stack([i[dn] + 2 / 3, j[dn] + 2 / 3], axis=1) / n
            bary = np.vstack([bu, bd])  # weights of b and c
            ab, ac = b[tri] - a[tri], c[tri] - a[tri]
            s = a[tri][:, None, :] + bary[None, :, 0:1] * ab[:, None, :] + bary[None, :, 1:2] * ac[:, None, :]
            pts.append(s.reshape(-1, 3))
            owner.append(np.repeat(tri, len(bary)))
        self._sample_owner = np.concatenate(owner)  # BVH position of each sample's triangle
        self._sample_radius = R
        self._sample_tree = cKDTree(np.vstack(pts), balanced_tree=False, compact_nodes=False)

    # ------------------------------------------------------------------ queries
    def _node_bounds2(self, x, y, z, lvl, node):
        """Squared (lower, upper) bounds of the distance from points (x, y, z) to the nearest
        triangle of the paired nodes (arrays (k,)): the lower bound holds for every triangle of
        the node (max of the box and cylinder distances), the upper bound is the distance to one
        surface point of the node. In-place arithmetic keeps the temporaries few."""
        (lx, ly, lz, hx, hy, hz, cx, cy, cz, nx, ny, nz, rad, hmin, hmax, px, py, pz) = np.take(
            self._nodes[lvl], node, axis=1
        )
        mx = np.maximum
        t1 = np.subtract(lx, x)
        t2 = np.subtract(x, hx)
        mx(t1, 0.0, out=t1)
        mx(t2, 0.0, out=t2)
        t1 += t2
        box2 = t1 * t1
        for lo_, hi_, q in ((ly, hy, y), (lz, hz, z)):
            np.subtract(lo_, q, out=t1)
            np.subtract(q, hi_, out=t2)
            mx(t1, 0.0, out=t1)
            mx(t2, 0.0, out=t2)
            t1 += t2
            t1 *= t1
            box2 += t1
        rx = np.subtract(x, cx)
        ry = np.subtract(y, cy)
        rz = np.subtract(z, cz)
        h = rx * nx
        np.multiply(ry, ny, out=t1)
        h += t1
        np.multiply(rz, nz, out=t1)
        h += t1
        for r, nq in ((rx, nx), (ry, ny), (rz, nz)):  # lateral component r - h n
            np.multiply(h, nq, out=t1)
            r -= t1
            r *= r
        rx += ry
        rx += rz
        np.sqrt(rx, out=rx)
        rx -= rad
        mx(rx, 0.0, out=rx)
        rx *= rx
        np.subtract(hmin, h, out=t1)
        h -= hmax
        mx(t1, h, out=t1)
        mx(t1, 0.0, out=t1)
        t1 *= t1
        rx += t1
        mx(rx, box2, out=rx)
        np.subtract(x, px, out=t1)
        t1 *= t1
        np.subtract(y, py, out=t2)
        t2 *= t2
        t1 += t2
        np.subtract(z, pz, out=t2)
        t2 *= t2
        t1 += t2
        return rx, t1

    def _update_from_pairs(self, PT, pp, pos, best2, best_pos):
        """Evaluate pairs (points pp sorted non-decreasing, triangles pos), keep per-point min."""
        x, y, z = np.take(PT, pp, axis=1)
        t = np.take(self._T, pos, axis=1)
        d2 = _kernel(x, y, z, t)
        # Zero-area triangles lose (near-)ties: their edge pseudo-normals see only one side.
        d2 = np.where(t[_T_KIND] == _KIND_DEGENERATE, d2 * (1.0 + 1e-12) + self._tiny, d2)
        starts = _run_starts(pp)
        gmin = np.minimum.reduceat(d2, starts)
        sizes = np.diff(starts, append=len(pp))
        is_min = np.flatnonzero(d2 == np.repeat(gmin, sizes))
        gid = np.repeat(np.arange(len(starts)), sizes)[is_min]
        first = is_min[_run_starts(gid)]
        gpt = pp[starts]
        better = gmin < best2[gpt]
        best2[gpt[better]] = gmin[better]
        best_pos[gpt[better]] = pos[first][better]

    def _bvh_search(self, PT):
        """Certified nearest triangle (BVH position) and its squared distance for every point.

        Breadth-first traversal of the implicit BVH. Each point keeps an upper bound ``ub2``
        (distance to a surface point of a visited node, then to evaluated triangles); a node is
        dropped only if its rigorous lower bound exceeds ``ub2`` (up to a rounding margin), so
        the node holding the closest triangle is never dropped and every leaf triangle that
        could be closer is evaluated exactly. A batch whose front outgrows PAIR_BUDGET is halved.
        """
        n = PT.shape[1]
        depth = self._depth
        slack = 1.0 + 1e-12  # the bounds are rigorous up to rounding: keep a margin
        tiny = self._tiny
        best2 = np.full(n, np.inf)
        best_pos = np.zeros(n, dtype=np.int64)
        ub2 = np.full(n, np.inf)
        stack = [np.arange(n)]
        while stack:
            sub = stack.pop()
            fp = sub
            fn = np.zeros(len(sub), dtype=np.int64)
            overflow = False
            for lvl in range(1, depth + 1):
                if 2 * len(fp) > PAIR_BUDGET and len(sub) > 1:
                    overflow = True
                    break
                fp = np.repeat(fp, 2)
                fn = np.repeat(2 * fn, 2)
                fn[1::2] += 1
                x, y, z = np.take(PT, fp, axis=1)
                lb2, u2 = self._node_bounds2(x, y, z, lvl, fn)
                starts = _run_starts(fp)
                gpt = fp[starts]
                ub2[gpt] = np.minimum(ub2[gpt], np.minimum.reduceat(u2, starts))
                keep = lb2 <= slack * ub2[fp] + tiny
                fp, fn = fp[keep], fn[keep]
            if overflow:
                half = len(sub) // 2
                stack.append(sub[half:])
                stack.append(sub[:half])
                continue
            if len(fp) == 0:
                continue
            counts = self._leaf_count[fn]
            cum = np.cumsum(counts)
            # Evaluate the leaf triangles in pieces of about EVAL_BUDGET pairs.
            cuts = np.searchsorted(cum, np.arange(EVAL_BUDGET, cum[-1], EVAL_BUDGET), side="left")
            edges = unique(np.r_[0, cuts + 1, len(fp)].clip(0, len(fp)))
            for s, e in zip(edges[:-1], edges[1:]):
                cnt = counts[s:e]
                pp = np.repeat(fp[s:e], cnt)
                base = np.repeat(self._leaf_start[fn[s:e]] - (np.cumsum(cnt) - cnt), cnt)
                pos = base + np.arange(len(pp))
                self._update_from_pairs(PT, pp, pos, best2, best_pos)
        return best2, best_pos

    def _near_search(self, PT):
        """The BVH search's answer for the points near the surface, from the sample tree.

        Each point's ``NEAR_SAMPLES`` nearest samples name candidate triangles, evaluated
        exactly. A triangle with no sample among them is at least ``s_k - R`` away (``s_k``: the
        farthest of those samples, ``R``: the cover radius of :meth:`_build_sample_tree`), so a
        point whose best candidate is closer than that (with a relative margin of 1e-9) has its
        certified answer; candidates are evaluated in BVH order with the BVH's tie rule (the
        lowest BVH position among equal squared distances), so the answer is the BVH search's,
        bit for bit. Returns ``(best2, best_pos, certified)``; uncertified entries are garbage.
        """
        n = PT.shape[1]
        best2 = np.full(n, np.inf)
        best_pos = np.zeros(n, dtype=np.int64)
        certified = np.zeros(n, dtype=bool)
        k = min(NEAR_SAMPLES, self._sample_owner.size)
        reach = np.inf if k == self._sample_owner.size else NEAR_REACH * self._sample_radius
        pts, b2, pos, ok = self._from_samples(PT, np.arange(n), k, reach)
        best2[pts], best_pos[pts], certified[pts] = b2, pos, ok
        # A second chance with 3x the samples for the points closer than SECOND_REACH cover
        # radii (on unevenly split surfaces the first k samples may all lie within R).
        second = np.flatnonzero(~certified & (best2 <= (SECOND_REACH * self._sample_radius) ** 2))
        if second.size and 3 * k <= self._sample_owner.size:
            pts, b2, pos, ok = self._from_samples(PT, second, 3 * k, reach)
            done = pts[ok]
            best2[done], best_pos[done], certified[done] = b2[ok], pos[ok], True
        return best2, best_pos, certified

    def _from_samples(self, PT, which, k, reach):
        """The best of the triangles of the ``k`` nearest samples, for the points ``which``
        whose ``k`` nearest samples all lie within ``reach``, and whether it is certified (see
        :meth:`_near_search`). Returns ``(points, best2, best_pos, certified)`` for those points.
        """
        sub = PT[:, which]
        s, idx = self._sample_tree.query(sub.T, k=k, distance_upper_bound=reach)
        s, idx = s.reshape(-1, k), idx.reshape(-1, k)
        full = np.isfinite(s[:, -1])
        which, sub, s, idx = which[full], sub[:, full], s[full], idx[full]
        m = which.size
        best2 = np.full(m, np.inf)
        best_pos = np.zeros(m, dtype=np.int64)
        if m:
            pos = np.sort(self._sample_owner[idx], axis=1).reshape(-1)  # BVH order: the tie rule
            self._update_from_pairs(np.ascontiguousarray(sub), np.repeat(np.arange(m), k), pos, best2, best_pos)
        if k == self._sample_owner.size:  # every triangle was a candidate
            return which, best2, best_pos, np.ones(m, dtype=bool)
        bound = s[:, -1] - self._sample_radius
        certified = bound > np.sqrt(best2) * (1.0 + 1e-9) + 1e-12 * self._scale
        return which, best2, best_pos, certified

    def _search(self, PT, near=True):
        """Certified nearest triangle (BVH position) and its squared distance for every point:
        with ``near``, the sample tree for the points it certifies, the BVH traversal for the
        rest (the same answer either way, see :meth:`_near_search`)."""
        if not near:
            return self._bvh_search(PT)
        best2, best_pos, certified = self._near_search(PT)
        rest = np.flatnonzero(~certified)
        if rest.size:
            best2[rest], best_pos[rest] = self._bvh_search(np.ascontiguousarray(PT[:, rest]))
        return best2, best_pos

    def _closest_chunk(self, P, near=True):
        PT = np.ascontiguousarray(P.T)
        _, best_pos = self._search(PT, near)
        t = np.take(self._T, best_pos, axis=1)
        d2, srel, feat = _kernel(PT[0], PT[1], PT[2], t, want_feature=True)
        s = _closest_from_rel(t, srel, feat, self._b[best_pos], self._c[best_pos])
        return np.sqrt(d2), s, best_pos, feat

    def _as_points(self, points):
        p = np.ascontiguousarray(np.asarray(points, dtype=np.float64))
        if p.ndim == 1 and p.shape == (3,):
            p = p[None, :]
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points must have shape (n, 3), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("points must be finite")
        return p

    def closest_points(self, points, near=True):
        """Exact closest surface points.

        ``points`` (n, 3) float, model units. ``near`` (default): try the sample tree first (the
        same answer, faster for points within a triangle size or so of the surface, about 10%
        slower for far ones: pass False for query points spread through space). Returns
        ``(distance (n,) float64 >= 0, closest (n, 3) float64, triangle (n,) int64 index into
        ``triangles``, feature (n,) int8)`` where ``feature`` locates the closest point on that triangle (``FEATURE_*`` codes).
        On ties any minimiser may be returned.
        """
        p = self._as_points(points)
        n = len(p)
        dist = np.empty(n)
        closest = np.empty((n, 3))
        tri = np.empty(n, dtype=np.int64)
        feat = np.empty(n, dtype=np.int8)

        def run(sl):
            d, q, pos, f = self._closest_chunk(p[sl], near)
            dist[sl], closest[sl], tri[sl], feat[sl] = d, q, self._perm[pos], f

        # numpy releases the GIL inside its loops: chunks run in parallel threads
        map_blocks(run, n, self.chunk_size, threads=self.workers)
        return dist, closest, tri, feat

    def pseudo_normals(self, triangle, feature):
        """Unit pseudo-normals (k, 3) of the features ``feature`` of triangles ``triangle``.

        Face normal for 0, edge pseudo-normal for 1-3, angle-weighted vertex pseudo-normal for
        4-6 (all pointing out of the material); zero where undefined (zero-area geometry).
        """
        tri = np.asarray(triangle, dtype=np.int64).reshape(-1)
        f = np.asarray(feature).reshape(-1)
        out = self.face_normals[tri].copy()
        e = (f >= 1) & (f <= 3)
        if np.any(e):
            out[e] = self.edge_normals[tri[e], f[e].astype(np.int64) - 1]
        vv = f >= 4
        if np.any(vv):
            out[vv] = self.vertex_normals[self.triangles[tri[vv], f[vv].astype(np.int64) - 4]]
        return out

    def signed_distance(self, points, return_closest=False, near=False):
        """Exact signed distance, POSITIVE INSIDE the material, negative outside (model units).

        Returns (n,) float64; with ``return_closest`` returns
        ``(signed (n,), closest (n, 3), triangle (n,), feature (n,))``. ``near``: as in
        :meth:`closest_points` (off by default: signed distances are mostly asked of grids).
        """
        p = self._as_points(points)
        dist, closest, tri, feat = self.closest_points(p, near)
        normal = self.pseudo_normals(tri, feat)
        dot = _dot(p - closest, normal)
        signed = np.where(dot < 0.0, dist, -dist)
        # Undecidable pseudo-normal test off the surface: rounding-level dot, zero normal, or a
        # closest point found on a zero-area triangle (whose pseudo-normals are one-sided).
        unsure = ((np.abs(dot) <= 1e-9 * dist) | self._degenerate[tri]) & (
            dist > 1e-12 * self._scale
        )
        if np.any(unsure):
            k = np.flatnonzero(unsure)
            inside = self.winding_number(p[k]) > 0.5
            signed[k] = np.where(inside, dist[k], -dist[k])
        signed[dist == 0.0] = 0.0
        if return_closest:
            return signed, closest, tri, feat
        return signed

    def winding_number(self, points):
        """Generalised winding number at ``points`` (see module function :func:`winding_number`)."""
        p = self._as_points(points)
        return _solid_angles_sum(p, self._a, self._b, self._c) / (4.0 * np.pi)

    def inside(self, points):
        """Bool (n,): strictly inside the material (signed distance > 0)."""
        return self.signed_distance(points) > 0.0


SignedDistance = TriangleSurfaceDistance
