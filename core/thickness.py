"""Local thickness of a closed surface by ray casting from the triangle centroids.

All functions take ``vertices`` (n, 3) float64 and ``triangles`` (m, 3) int64 of a closed,
outward-oriented, edge-manifold triangle surface. Every distance (inputs ``max_distance``
and outputs) is in the input's length units.

For each triangle the line through its centroid along its unit normal n is intersected with
the surface, in both directions:

* ``-n`` (into the material): the first hit is the opposite wall, so the distance is the
  **wall thickness** (``inside``);
* ``+n`` (out of the material): the first hit is the next piece of surface across a gap,
  so the distance is the **gap width** (``outside``), e.g. between two fingers.

``thickness = min(inside, outside)``, ``np.inf`` where nothing is hit within
``max_distance``. The octree refines a cell of size h while the thickness of a triangle
overlapping it is below about 2.56 h (H_THRES of the reference, algorithm.md section 2.1).

Differences from the reference (algorithm.md section 2.2), on purpose:

* Euclidean distances; the reference multiplies by max|n_i|, which shrinks distances along
  diagonal normals to as little as 1/sqrt(3).
* Only the *nearest* hit per direction is kept (the reference flags every triangle hit
  within a threshold, including surfaces behind the nearest one, which says nothing about
  the local thickness). Rays are cast from every triangle, not only towards later ones.
* The reference flags both triangles of a thin pair. :func:`triangle_thickness` does the
  same by default (``symmetric=True``): a triangle that is hit at distance d by another
  triangle's ray gets thickness <= d, so a large triangle whose own centroid ray misses a
  thin spot is still refined there. :func:`triangle_thickness_pairs` lists the pairs.
* The triangle itself, hits closer than ``1e-9 * bbox diagonal``, and hits on triangles
  sharing a vertex with the source are excluded, *unless* the two normals are more than
  90 degrees apart. That exception is exactly the genuine case: the centroid line of a
  triangle can only meet an edge-neighbour when the two faces form a wedge sharper than
  90 degrees (a knife edge, a trailing edge, a narrow slot), where the short distance is
  the real local thickness. On a smooth surface neighbour hits are numerical noise.

Algorithm (vectorised, O(m * samples) memory-bounded work):

* Candidates. Every point of triangle j lies within rho_j (its largest centroid-vertex
  distance) of its centroid c_j. Triangles are grouped by rho into size classes (powers of
  2, small classes merged into larger ones); per class a ``cKDTree`` of the centroids. Each
  ray segment is sampled at spacing s and every sample queries the class tree with radius
  rho_max(class) + s/2: this finds every triangle of the class that the segment can meet.
  Samples far from any centroid are dropped first with a cheap voxel-occupancy test.
* A bounding-sphere test (the line must pass within rho_j of c_j) removes 75-90 % of the
  candidates, then exact Moeller-Trumbore line-triangle intersection runs vectorised over
  the rest. Work is chunked so that at most ``_MAX_PAIRS`` kd-tree result slots (samples x
  neighbours) exist at a time (about 100 MB peak whatever the mesh size).

Measured on this 2-core machine (shared with other jobs, so +-40 %), max_distance = 4 % of
the bbox diagonal: 0.15-0.5 s for the 6k-27k-triangle shared surfaces, 0.7-1.1 s for
fertility (52k) and rocker (53k), up to 1.6 s for the mixed-size meshes (pear, glass2,
holes3); with 15 % of the diagonal (about H_THRES[0] = 16 N-units): 0.2-1.5 s. The result
is identical to an all-pairs brute force (checked on sphereInShell and pear at 4 % and 15 %,
and on small meshes in the tests).

:func:`shape_diameter` (a cone of rays into the material, median length) is provided for
comparison: it costs 5-7x more, and on bunny, fertility, wrench, airplane1 and eight it
agrees with ``inside`` within +-10 % on 90 % of the triangles and differs by more than 2x
on at most 0.5 %. Its one advantage is that it also sees a thin plate from the plate's rim
faces, which the centroid line misses; the symmetric flags of the line method already
cover the rim through the adjacent plate faces, so the line method is the default.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scipy.spatial import cKDTree

from .surface import triangle_arrays
from .unique import unique

__all__ = [
    "ThicknessRays",
    "thickness_rays",
    "triangle_thickness",
    "triangle_thickness_pairs",
    "shape_diameter",
    "cast_rays",
]

_MAX_PAIRS = 2_000_000  # kd-tree result slots (samples x k) per chunk, ~100 MB peak


@dataclass(frozen=True)
class ThicknessRays:
    """Result of :func:`thickness_rays`; distances in input length units.

    Attributes
    ----------
    inside : (m,) float64
        Distance from the centroid along -n (into the material) to the nearest other
        triangle: the wall thickness. ``inf`` when nothing within max_distance.
    outside : (m,) float64
        Same along +n (out of the material): the width of a gap to another surface.
    hit_inside, hit_outside : (m,) int64
        The triangle hit in each direction, -1 when none.
    """

    inside: np.ndarray
    outside: np.ndarray
    hit_inside: np.ndarray
    hit_outside: np.ndarray

    @property
    def thickness(self) -> np.ndarray:
        """(m,) ``min(inside, outside)`` of each triangle's own centroid line."""
        return np.minimum(self.inside, self.outside)

    def symmetric(self) -> np.ndarray:
        """(m,) thickness where a triangle also gets every distance at which it was hit.

        ``sym[j] = min(thickness[j], min over triangles i whose line hit j of that
        distance)``: both triangles of a thin pair are flagged, as in the reference.
        """
        sym = self.thickness.copy()
        for d, h in ((self.inside, self.hit_inside), (self.outside, self.hit_outside)):
            ok = h >= 0
            np.minimum.at(sym, h[ok], d[ok])
        return sym


class _TriangleSet:
    """Per-triangle data for ray casting, plus the size-class kd-trees."""

    def __init__(self, v, t):
        self.v, self.t = v, t
        p0, p1, p2 = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
        self.v0 = p0
        self.e1 = p1 - p0
        self.e2 = p2 - p0
        cr = np.cross(self.e1, self.e2)
        two_area = np.linalg.norm(cr, axis=1)
        self.two_area = two_area
        with np.errstate(invalid="ignore", divide="ignore"):
            self.normal = np.where(two_area[:, None] > 0, cr / two_area[:, None], 0.0)
        self.centroid = (p0 + p1 + p2) / 3.0
        self.rho = np.sqrt(
            np.max(
                np.stack([((p - self.centroid) ** 2).sum(axis=1) for p in (p0, p1, p2)], axis=1),
                axis=1,
            )
        )
        used = np.zeros(v.shape[0], dtype=bool)
        used[t.reshape(-1)] = True
        if used.any():
            self.diag = float(np.linalg.norm(v[used].max(axis=0) - v[used].min(axis=0)))
        else:
            self.diag = 0.0
        self._classes = None

    def classes(self):
        """Size classes: list of (triangle ids, rho_max, cKDTree of their centroids)."""
        if self._classes is not None:
            return self._classes
        m = self.t.shape[0]
        ok = self.two_area > 0
        ids_all = np.flatnonzero(ok)
        if ids_all.size == 0:
            self._classes = []
            return self._classes
        rho = self.rho[ids_all]
        rmax = rho.max()
        # class k holds rho in (rmax / 2^(k+1), rmax / 2^k]
        with np.errstate(divide="ignore"):
            k = np.floor(np.log2(rmax / np.maximum(rho, rmax * 1e-12))).astype(np.int64)
        k = np.clip(k, 0, 40)
        order = np.argsort(k, kind="stable")
        ks = k[order]
        bounds = np.flatnonzero(np.diff(ks)) + 1
        groups = np.split(order, bounds)
        min_size = max(256, m // 32)
        merged = []
        pending = np.empty(0, dtype=np.int64)
        # walk from the finest class to the coarsest, merging small classes upward
        for g in groups[::-1]:
            pending = np.concatenate([pending, g])
            if pending.size >= min_size:
                merged.append(pending)
                pending = np.empty(0, dtype=np.int64)
        if pending.size:
            if merged:
                merged[-1] = np.concatenate([merged[-1], pending])
            else:
                merged.append(pending)
        out = []
        for g in merged:
            ids = ids_all[g]
            out.append((ids, float(self.rho[ids].max()), cKDTree(self.centroid[ids])))
        self._classes = out
        return out


def _near_voxels(cvox, dims):
    """Sorted keys of the voxels holding a centroid or adjacent (26-neighbourhood) to one."""
    occ = unique(cvox[:, 0] + dims[0] * (cvox[:, 1] + dims[1] * cvox[:, 2]))
    occ_xyz = np.stack(
        [occ % dims[0], (occ // dims[0]) % dims[1], occ // (dims[0] * dims[1])], axis=1
    )
    off = np.array([[a, b, c] for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)])
    near_xyz = (occ_xyz[:, None, :] + off[None, :, :]).reshape(-1, 3)
    return unique(near_xyz[:, 0] + dims[0] * (near_xyz[:, 1] + dims[1] * near_xyz[:, 2]))


def _query_pairs(tree, ids, P, ray_of, radius, k_nn):
    """All (ray, triangle) pairs with a centroid of ``tree`` within ``radius`` of a sample.

    Uses fixed-k queries (numpy output, no Python lists); rows that come back full are
    queried again with 4x the k until complete.
    """
    n_ids = ids.size
    rows = np.arange(P.shape[0])
    out_r, out_t = [], []
    k = min(k_nn, n_ids)
    while rows.size:
        _, nb = tree.query(P[rows], k=k, distance_upper_bound=radius)
        nb = nb.reshape(rows.size, -1)
        valid = nb < n_ids
        full = valid[:, -1] if k < n_ids else np.zeros(rows.size, dtype=bool)
        done = ~full
        vd = valid[done]
        out_r.append(np.broadcast_to(ray_of[rows[done], None], vd.shape)[vd])
        out_t.append(ids[nb[done][vd]])
        rows = rows[full]
        k = min(4 * k, n_ids)
    return np.concatenate(out_r), np.concatenate(out_t)


def _candidates(ts, cls, org, dirs, t_lo, t_hi, samples_max):
    """Candidate (ray, triangle) pairs whose bounding spheres the ray segments can meet.

    Yields (ray indices, triangle ids) arrays in chunks, for rays ``org + t * dirs`` with
    t in [t_lo, t_hi] (scalars).
    """
    length = t_hi - t_lo
    nr = org.shape[0]
    for ids, rmax, tree in cls:
        s = max(rmax, length / samples_max) if length > 0 else rmax
        ns = max(1, int(np.ceil(length / s))) if length > 0 else 1
        s = length / ns if length > 0 else 0.0
        tsamp = t_lo + s * (np.arange(ns) + 0.5)
        radius = (rmax + 0.5 * s) * (1.0 + 1e-9) + 1e-12 * max(ts.diag, 1.0)
        # voxel occupancy of this class's centroids (cell >= radius): a sample is useful only
        # if its voxel or one of the 26 neighbours holds a centroid
        cell = radius
        cen = ts.centroid[ids]
        lo = cen.min(axis=0) - 2 * cell
        cvox = np.floor((cen - lo) / cell).astype(np.int64)
        dims = cvox.max(axis=0) + 3
        if float(dims[0]) * float(dims[1]) * float(dims[2]) > 2.0**62:  # no prefilter
            near = None
        else:
            near = _near_voxels(cvox, dims)
        k_nn = 24
        chunk = max(1, int(_MAX_PAIRS // (ns * k_nn)))
        for r0 in range(0, nr, chunk):
            r1 = min(nr, r0 + chunk)
            P = org[r0:r1, None, :] + tsamp[None, :, None] * dirs[r0:r1, None, :]
            P = P.reshape(-1, 3)
            ray_of = np.repeat(np.arange(r0, r1), ns)
            if near is not None:
                with np.errstate(invalid="ignore"):
                    pf = np.floor((P - lo) / cell)
                inside_box = np.all((pf >= 0) & (pf < dims), axis=1)
                pv = pf[inside_box].astype(np.int64)
                key = pv[:, 0] + dims[0] * (pv[:, 1] + dims[1] * pv[:, 2])
                keep = np.zeros(P.shape[0], dtype=bool)
                pos = np.minimum(np.searchsorted(near, key), near.size - 1)
                keep[inside_box] = near[pos] == key
                if not keep.any():
                    continue
                P = P[keep]
                ray_of = ray_of[keep]
            rays, tris = _query_pairs(tree, ids, P, ray_of, radius, k_nn)
            yield rays, tris


def _intersect(ts, org, dirs, rays, tris, eps_bary=1e-10):
    """Moeller-Trumbore line-triangle intersection for the pairs (rays[i], tris[i]).

    Returns (hit mask, t) with t the signed line parameter (unit direction => distance).
    """
    d = dirs[rays]
    e1 = ts.e1[tris]
    e2 = ts.e2[tris]
    pvec = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    ok = np.abs(det) > 1e-12 * ts.two_area[tris]
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(ok, 1.0 / det, 0.0)
    tvec = org[rays] - ts.v0[tris]
    u = np.einsum("ij,ij->i", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    w = np.einsum("ij,ij->i", d, qvec) * inv
    t = np.einsum("ij,ij->i", e2, qvec) * inv
    hit = ok & (u >= -eps_bary) & (w >= -eps_bary) & (u + w <= 1.0 + eps_bary)
    return hit, t


def cast_rays(
    vertices,
    triangles,
    origins,
    directions,
    t_min,
    t_max,
    *,
    source=None,
    _tset=None,
):
    """Nearest surface hits of the lines ``origins + t * directions``, t in [t_min, t_max].

    Parameters
    ----------
    origins, directions : (r, 3) float64
        Ray origins (length units) and **unit** directions.
    t_min, t_max : float
        Parameter range (length units); t_min may be negative to cast both ways.
    source : (r,) int64, optional
        The triangle each ray starts from. Hits on it, and on triangles sharing a vertex
        with it whose normal is within 90 degrees of its normal, are ignored.

    Returns
    -------
    (pos_t, pos_tri, neg_t, neg_tri) : the nearest hit with t > 0 (distance, triangle) and
    the nearest with t < 0 (distance |t|, triangle); ``inf`` / -1 where none. Hits with
    |t| < 1e-9 * bbox diagonal are ignored.
    """
    v, t = triangle_arrays(vertices, triangles)
    ts = _TriangleSet(v, t) if _tset is None else _tset
    org = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3)
    dirs = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
    nr = org.shape[0]
    pos_t = np.full(nr, np.inf)
    neg_t = np.full(nr, np.inf)
    pos_j = np.full(nr, -1, dtype=np.int64)
    neg_j = np.full(nr, -1, dtype=np.int64)
    cls = ts.classes()
    if nr == 0 or not cls or not (t_max > t_min):
        return pos_t, pos_j, neg_t, neg_j
    eps_t = 1e-9 * max(ts.diag, 1e-300)
    src = None if source is None else np.asarray(source, dtype=np.int64).reshape(-1)
    for rays, tris in _candidates(ts, cls, org, dirs, float(t_min), float(t_max), 24):
        if src is not None:
            keep = tris != src[rays]
            rays, tris = rays[keep], tris[keep]
        # cheap bounding-sphere test first: the line must pass within rho_j of c_j
        dc = ts.centroid[tris] - org[rays]
        proj = np.einsum("ij,ij->i", dc, dirs[rays])
        rj = ts.rho[tris] * (1.0 + 1e-9) + eps_t
        keep = (np.einsum("ij,ij->i", dc, dc) - proj * proj <= rj * rj) & (
            proj >= t_min - rj) & (proj <= t_max + rj)
        rays, tris = rays[keep], tris[keep]
        # exact test (candidates bounded by _MAX_PAIRS per chunk)
        hit, tt = _intersect(ts, org, dirs, rays, tris)
        hit &= (tt >= t_min) & (tt <= t_max) & (np.abs(tt) >= eps_t)
        if not hit.any():
            continue
        rays, tris, tt = rays[hit], tris[hit], tt[hit]
        if src is not None:
            s_tri = t[src[rays]]
            share = np.zeros(rays.size, dtype=bool)
            for a in range(3):
                for b in range(3):
                    share |= s_tri[:, a] == t[tris, b]
            same_side = np.einsum("ij,ij->i", ts.normal[src[rays]], ts.normal[tris]) >= 0.0
            keep = ~(share & same_side)
            rays, tris, tt = rays[keep], tris[keep], tt[keep]
        for sign, best_t, best_j in ((1.0, pos_t, pos_j), (-1.0, neg_t, neg_j)):
            sel = (tt * sign) > 0
            if not sel.any():
                continue
            r_, j_, d_ = rays[sel], tris[sel], np.abs(tt[sel])
            order = np.lexsort((d_, r_))
            r_, j_, d_ = r_[order], j_[order], d_[order]
            first = np.ones(r_.size, dtype=bool)
            first[1:] = r_[1:] != r_[:-1]
            r_, j_, d_ = r_[first], j_[first], d_[first]
            better = d_ < best_t[r_]
            best_t[r_[better]] = d_[better]
            best_j[r_[better]] = j_[better]
    return pos_t, pos_j, neg_t, neg_j


def thickness_rays(vertices, triangles, max_distance) -> ThicknessRays:
    """Wall thickness and gap width at every triangle centroid (see module docstring).

    Parameters
    ----------
    max_distance : float
        Longest distance of interest, in length units (typically 2.56x the coarsest
        surface cell size); farther hits are reported as ``inf``.
    """
    v, t = triangle_arrays(vertices, triangles)
    ts = _TriangleSet(v, t)
    m = t.shape[0]
    md = float(max_distance)
    ok = ts.two_area > 0  # degenerate faces have no normal: inf
    src = np.flatnonzero(ok)
    pos_t, pos_j, neg_t, neg_j = cast_rays(
        v, t, ts.centroid[src], ts.normal[src], -md, md, source=src, _tset=ts
    )
    inside = np.full(m, np.inf)
    outside = np.full(m, np.inf)
    hit_in = np.full(m, -1, dtype=np.int64)
    hit_out = np.full(m, -1, dtype=np.int64)
    inside[src], hit_in[src] = neg_t, neg_j
    outside[src], hit_out[src] = pos_t, pos_j
    return ThicknessRays(inside=inside, outside=outside, hit_inside=hit_in, hit_outside=hit_out)


def triangle_thickness(vertices, triangles, max_distance, *, symmetric: bool = True):
    """Per-triangle local thickness (m,) in length units; ``inf`` where none within range.

    ``min(wall thickness, gap width)`` measured on the line through the centroid along the
    normal (:func:`thickness_rays`). With ``symmetric`` (default) a triangle also takes the
    distance of every other triangle's line that hit it, so both triangles of a thin pair
    are flagged, as in the reference.
    """
    res = thickness_rays(vertices, triangles, max_distance)
    return res.symmetric() if symmetric else res.thickness


def triangle_thickness_pairs(vertices, triangles, max_distance):
    """The thin pairs: ``(source, target, distance, inside)`` arrays, one row per hit ray.

    ``source`` cast the ray, ``target`` is the nearest triangle it hit, ``distance`` in
    length units, ``inside`` True for the -n (wall) direction, False for +n (gap).
    """
    res = thickness_rays(vertices, triangles, max_distance)
    rows = []
    for d, h, flag in ((res.inside, res.hit_inside, True), (res.outside, res.hit_outside, False)):
        s = np.flatnonzero(h >= 0)
        rows.append((s, h[s], d[s], np.full(s.size, flag)))
    return tuple(np.concatenate([r[k] for r in rows]) for k in range(4))


def _cone_directions(normals, n_rays, half_angle):
    """Unit directions: -normal plus n_rays-1 around it, spread evenly over the cone."""
    m = normals.shape[0]
    axis = -normals
    ref = np.where(np.abs(axis[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    a = np.cross(axis, ref)
    a /= np.linalg.norm(a, axis=1)[:, None]
    b = np.cross(axis, a)
    k = np.arange(n_rays)
    # equal-area points on the spherical cap (Vogel spiral), the first on the axis
    cosmax = np.cos(half_angle)
    cos_t = 1.0 - (1.0 - cosmax) * (k / max(n_rays - 1, 1))
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t**2))
    phi = k * np.pi * (3.0 - np.sqrt(5.0))
    d = (
        cos_t[None, :, None] * axis[:, None, :]
        + (sin_t * np.cos(phi))[None, :, None] * a[:, None, :]
        + (sin_t * np.sin(phi))[None, :, None] * b[:, None, :]
    )
    return d.reshape(m * n_rays, 3), np.broadcast_to(cos_t, (m, n_rays))


def shape_diameter(vertices, triangles, max_distance, *, n_rays: int = 9, cone_deg: float = 60.0):
    """Shape diameter function (Shapira et al. 2008) per triangle, (m,) in length units.

    ``n_rays`` rays from the centroid into the material, spread over a cone of full angle
    ``cone_deg`` around -n (equal-area spiral, the first ray on the axis); the value is the
    median of the hit lengths (a missing hit counts as ``inf``, so the median is ``inf``
    when most rays see nothing within max_distance). Raw lengths, as in the original SDF:
    with the default 60 degree cone a flat wall of thickness T reads about 1.07 T and a
    sphere of radius R about 1.87 R.
    Wall thickness only (no gaps). About n_rays times the cost of :func:`thickness_rays`.
    """
    v, t = triangle_arrays(vertices, triangles)
    ts = _TriangleSet(v, t)
    m = t.shape[0]
    out = np.full(m, np.inf)
    src = np.flatnonzero(ts.two_area > 0)
    if src.size == 0:
        return out
    dirs, _ = _cone_directions(ts.normal[src], int(n_rays), np.radians(cone_deg) / 2.0)
    org = np.repeat(ts.centroid[src], int(n_rays), axis=0)
    s = np.repeat(src, int(n_rays))
    pos_t, _, _, _ = cast_rays(v, t, org, dirs, 0.0, float(max_distance), source=s, _tset=ts)
    d = pos_t.reshape(src.size, int(n_rays))
    out[src] = np.median(d, axis=1)
    return out
