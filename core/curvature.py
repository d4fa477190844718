"""Surface curvature measures that drive curvature-based octree refinement.

All functions take ``vertices`` (n, 3) float64 and ``triangles`` (m, 3) int64 of a closed,
outward-oriented, edge-manifold triangle surface. Lengths are in the input's length units
(whatever the coordinates are in); curvatures are in 1/length, angles in radians.

Two families are provided.

* :func:`bending_angle_sum` is the authors' measure (algorithm.md section 1.3): at each
  vertex, the sum over incident edges of the squared bending angle (pi - theta)^2, in rad^2.
  Kept for comparison only. It is *not* scale-free and *not* a curvature: on a smooth
  surface of curvature k tessellated with edge length l it is about valence * (k*l)^2, so it
  drops ~4x every time the input is subdivided (unit icosphere, max over vertices: 0.200 /
  0.052 / 0.014 / 0.003 rad^2 at 2 / 3 / 4 / 5 subdivisions), and a fixed threshold
  refines a model differently depending on how finely it happened to be triangulated.

* Scale-free curvatures in 1/length, independent of the tessellation density:

  - :func:`edge_normal_curvature`: per edge, the dihedral angle between the two face normals
    divided by the length of the *dual* edge (the distance between the two circumcentres
    measured across the edge, ``|e| (cot a + cot b) / 2``), each half clamped below by the
    centroid's distance to the edge so obtuse faces cannot make it vanish. The dual length
    is where the normal turns both on a sphere with equilateral faces and on a cylinder
    strip of right triangles (the plain centroid distance is 1.5x off on the latter).
  - :func:`vertex_curvatures`: a per-vertex second fundamental form estimated as in
    Rusinkiewicz (2004): per face, a least-squares 2x2 tensor from the differences of the
    angle-weighted vertex normals along its three edges; the face tensors are rotated into
    each vertex's tangent plane and averaged with barycentric area weights (1/3 of each
    incident face). Gives both principal curvatures k1 >= k2 (positive where convex, for
    outward normals). :func:`mean_gaussian_curvature` gives the classical discrete H and K.
  - :func:`triangle_curvature`: **what the octree uses**. Per triangle, in 1/length.

Choice for :func:`triangle_curvature` and why (numbers measured with the test surfaces of
tests/test_curvature.py, true value 1 on the unit sphere):

* Per vertex ``kappa_v = max(|k1|, |k2|)`` from the tensor fit. It needs no assumption on
  the triangle shapes: icosphere 2 / 3 / 4 / 5 subdivisions: all values in 1.007 / 1.000-
  1.015 / 0.998-1.013 / 0.999-1.013; UV sphere 64x32 with pole needles: 1.000-1.013; a
  torus with minor radius r: 0.993-1.006 / r (48x16) and 0.998-1.002 / r (96x32); an
  icosphere with vertices jittered along the sphere by 0.15 edge lengths (min angle 4.8
  degrees): 1.007-1.121. The edge measure only sees curvature *across* an edge, so it
  reads 0.71 at edges next to the icosahedron's valence-5 vertices, 0 on the (planar) quad
  diagonals of a UV sphere, and up to 5.6 on the jittered sphere (slivers).
* Robustness to slivers: a face tensor is weighted by the face area, and area x curvature
  of a sliver is bounded by its long edge times the change of normal, so a sliver cannot
  dominate. A flat box face with a 0.16-1.6 degree sliver whose apex is lifted by 0.1-1 %
  of the edge length l reads kappa * l = 0.01-0.09 (edge measure 0.2-1.6); with a folded
  (inverted) sliver 0.26 (edge measure 6.0). As a last guard kappa_v is capped at
  pi / (mean length of the edges at v), a half-turn of the normal within one ring; it never
  binds on the 14 shared surfaces.
* Robustness to noise: kappa_v is averaged once over the 1-ring (vertex and neighbours,
  equal weights). Unit icosphere (5 subdivisions) with radial noise of 1 % / 3 % of l:
  p99 = 1.26 / 1.78 (1.48 / 2.42 without smoothing; edge measure 3.4 / 8.7). Noise is real
  curvature (amplitude / l^2), so it cannot be removed entirely without a scale parameter.
* Per triangle: the max of the smoothed vertex values at its three corners. A cell of size
  h overlapping the triangle is refined while ``h * kappa > alpha`` (alpha a global angle
  per cell, ~0.3-0.6 rad); the same alpha works for every model because kappa is in
  1/length and does not change under subdivision of the input.

Sharp features (CAD edges) have no finite curvature; there the estimate is about
(turning angle) / (local edge length): kappa * l = 0.60 at the 90 degree edges of a box
after smoothing. Refinement therefore stops near the input's own edge length (h ~ 0.75 l
for alpha = 0.45) or at the octree's deepest level, whichever is coarser: like the
reference, whose bending angle sum is large at sharp edges, but bounded.

Pure numpy; every step is O(m) or O(m log m) (one sort of the 3m half-edges).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .surface import triangle_arrays

__all__ = [
    "EdgeTopology",
    "edge_topology",
    "face_normals",
    "vertex_normals",
    "bending_angle_sum",
    "edge_dihedral_angles",
    "edge_normal_curvature",
    "vertex_curvatures",
    "vertex_curvature",
    "triangle_curvature",
    "mean_gaussian_curvature",
    "curvature_report",
]


# --------------------------------------------------------------------------------------------
# Topology and basic geometry
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EdgeTopology:
    """Unique undirected edges of a triangle mesh.

    Attributes
    ----------
    edges : (E, 2) int64
        Vertex ids of each edge, sorted so that ``edges[:, 0] < edges[:, 1]``.
    face_edges : (m, 3) int64
        ``face_edges[f, k]`` is the edge opposite corner k of face f, i.e. the edge
        (triangles[f, k+1], triangles[f, k+2]).
    edge_faces : (E, 2) int64
        The first two faces incident to each edge (-1 where an edge has only one face).
    edge_corner : (E, 2) int64
        The corner index (0..2) of ``edge_faces`` opposite the edge (-1 where no face).
    edge_count : (E,) int64
        Number of incident faces (2 everywhere on a closed edge-manifold surface).
    """

    edges: np.ndarray
    face_edges: np.ndarray
    edge_faces: np.ndarray
    edge_corner: np.ndarray
    edge_count: np.ndarray


def edge_topology(triangles) -> EdgeTopology:
    """Unique edges of ``triangles`` (m, 3) with their incident faces (see EdgeTopology)."""
    t = np.ascontiguousarray(triangles, dtype=np.int64)
    m = t.shape[0]
    a = t[:, [1, 2, 0]].reshape(-1)  # half-edge k of face f: corner k+1 -> corner k+2
    b = t[:, [2, 0, 1]].reshape(-1)
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    nv = int(t.max()) + 1 if m else 0
    key = lo * max(nv, 1) + hi
    order = np.argsort(key, kind="stable")
    skey = key[order]
    start = np.ones(skey.shape[0], dtype=bool)
    start[1:] = skey[1:] != skey[:-1]
    edge_of_sorted = np.cumsum(start) - 1
    n_edges = int(edge_of_sorted[-1]) + 1 if skey.size else 0
    inverse = np.empty_like(edge_of_sorted)
    inverse[order] = edge_of_sorted
    first = np.flatnonzero(start)
    edges = np.stack([lo[order[first]], hi[order[first]]], axis=1)
    count = np.diff(np.append(first, skey.shape[0]))
    edge_faces = np.full((n_edges, 2), -1, dtype=np.int64)
    edge_corner = np.full((n_edges, 2), -1, dtype=np.int64)
    he0 = order[first]
    edge_faces[:, 0] = he0 // 3
    edge_corner[:, 0] = he0 % 3
    has2 = count >= 2
    he1 = order[first[has2] + 1]
    edge_faces[has2, 1] = he1 // 3
    edge_corner[has2, 1] = he1 % 3
    return EdgeTopology(
        edges=edges.astype(np.int64),
        face_edges=inverse.reshape(m, 3).astype(np.int64),
        edge_faces=edge_faces,
        edge_corner=edge_corner,
        edge_count=count.astype(np.int64),
    )


def face_normals(vertices, triangles):
    """Unit face normals (m, 3) (right-hand rule) and face areas (m,) in length^2.

    Degenerate faces get a zero normal and zero area.
    """
    v, t = triangle_arrays(vertices, triangles)
    c = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    two_area = np.linalg.norm(c, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.where(two_area[:, None] > 0, c / two_area[:, None], 0.0)
    return n, 0.5 * two_area


def _corner_angles(v, t):
    """Interior angles (m, 3) in radians at the three corners of each face."""
    p0, p1, p2 = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    out = np.empty((t.shape[0], 3))
    for k, (a, b, c) in enumerate(((p0, p1, p2), (p1, p2, p0), (p2, p0, p1))):
        u = b - a
        w = c - a
        cr = np.linalg.norm(np.cross(u, w), axis=1)
        out[:, k] = np.arctan2(cr, np.einsum("ij,ij->i", u, w))
    return out


def vertex_normals(vertices, triangles):
    """Angle-weighted unit vertex normals (n, 3) (Thuermer-Wuethrich), dimensionless.

    Angle weights are insensitive to how a smooth surface is triangulated and, unlike area
    or Max weights, are not dominated by slivers. Unused vertices get a zero normal.
    """
    v, t = triangle_arrays(vertices, triangles)
    fn, _ = face_normals(v, t)
    ang = _corner_angles(v, t)
    acc = np.zeros_like(v)
    for k in range(3):
        w = fn * ang[:, k : k + 1]
        for d in range(3):
            acc[:, d] += np.bincount(t[:, k], weights=w[:, d], minlength=v.shape[0])
    nrm = np.linalg.norm(acc, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(nrm[:, None] > 0, acc / nrm[:, None], 0.0)


# --------------------------------------------------------------------------------------------
# The authors' measure
# --------------------------------------------------------------------------------------------


def bending_angle_sum(vertices, triangles):
    """The reference code's per-vertex "curvature" (algorithm.md section 1.3), in rad^2.

    r(v) = sum over edges (p, q) incident to v of (pi - theta)^2, where theta in [0, pi] is
    the angle between c1 = (a - p) x (q - p) and c2 = (b - p) x (q - p), a and b the third
    vertices of the two faces sharing the edge (theta = pi for coplanar faces). Degenerate
    faces contribute 0 (theta := pi), as in the reference. Edges with k > 2 faces contribute
    once per face pair, like the reference's all-pairs loop. Depends on the tessellation:
    kept for comparison only, use :func:`triangle_curvature` for refinement.
    """
    v, t = triangle_arrays(vertices, triangles)
    topo = edge_topology(t)
    n = v.shape[0]
    fa, fb = [], []
    ee = []
    two = topo.edge_count == 2
    idx2 = np.flatnonzero(two)
    fa.append(topo.edge_faces[idx2, 0])
    fb.append(topo.edge_faces[idx2, 1])
    ee.append(idx2)
    many = np.flatnonzero(topo.edge_count > 2)
    if many.size:  # rare: non-manifold edges, enumerate all face pairs explicitly
        he_e = topo.face_edges.reshape(-1)
        sel = np.isin(he_e, many)
        he = np.flatnonzero(sel)
        e_of = he_e[he]
        srt = np.argsort(e_of, kind="stable")
        he, e_of = he[srt], e_of[srt]
        bounds = np.flatnonzero(np.diff(np.append(-1, e_of))).tolist() + [e_of.size]
        for s, q in zip(bounds[:-1], bounds[1:]):
            faces = he[s:q] // 3
            ia, ib = np.triu_indices(faces.size, 1)
            fa.append(faces[ia])
            fb.append(faces[ib])
            ee.append(np.full(ia.size, e_of[s], dtype=np.int64))
    fa = np.concatenate(fa)
    fb = np.concatenate(fb)
    ee = np.concatenate(ee)
    p = v[topo.edges[ee, 0]]
    q = v[topo.edges[ee, 1]]

    def third(f):
        tri = t[f]
        pid = topo.edges[ee, 0][:, None]
        qid = topo.edges[ee, 1][:, None]
        other = (tri != pid) & (tri != qid)
        k = np.argmax(other, axis=1)
        return v[tri[np.arange(tri.shape[0]), k]]

    qp = q - p
    c1 = np.cross(third(fa) - p, qp)
    c2 = np.cross(third(fb) - p, qp)
    denom = np.linalg.norm(c1, axis=1) * np.linalg.norm(c2, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cosang = np.einsum("ij,ij->i", c1, c2) / denom
    cosang = np.where(np.isfinite(cosang), np.clip(cosang, -1.0, 1.0), -1.0)
    dev2 = (np.pi - np.arccos(cosang)) ** 2
    r = np.bincount(topo.edges[ee, 0], weights=dev2, minlength=n)
    r += np.bincount(topo.edges[ee, 1], weights=dev2, minlength=n)
    return r


# --------------------------------------------------------------------------------------------
# Edge-based curvature
# --------------------------------------------------------------------------------------------


def edge_dihedral_angles(vertices, triangles, *, signed: bool = False, topology=None):
    """Angle between the two face normals at each edge, (E,) in radians.

    0 for coplanar faces. With ``signed=True`` the angle is positive at convex edges and
    negative at concave ones (for outward normals). Edges with fewer than two faces get 0.
    """
    v, t = triangle_arrays(vertices, triangles)
    topo = edge_topology(t) if topology is None else topology
    fn, _ = face_normals(v, t)
    fa, fb = topo.edge_faces[:, 0], topo.edge_faces[:, 1]
    ok = fb >= 0
    na = fn[fa]
    nb = fn[np.where(ok, fb, fa)]
    cr = np.linalg.norm(np.cross(na, nb), axis=1)
    ang = np.arctan2(cr, np.einsum("ij,ij->i", na, nb))
    if signed:
        # convex if face b's opposite vertex lies below face a's plane
        tb = t[np.where(ok, fb, fa), np.where(ok, topo.edge_corner[:, 1], 0)]
        below = np.einsum("ij,ij->i", v[tb] - v[topo.edges[:, 0]], na)
        ang = np.where(below > 0, -ang, ang)
    return np.where(ok, ang, 0.0)


def edge_normal_curvature(vertices, triangles, *, topology=None):
    """Normal curvature across each edge, (E,) in 1/length (unsigned).

    kappa_e = dihedral angle / dual length, where the dual length is the distance between
    the two faces' circumcentres measured across the edge, ``sum |e| cot(alpha) / 2`` over
    the two faces (alpha the angle opposite the edge), each half clamped below by the
    distance from the face centroid to the edge (a third of the face's height) so that
    obtuse faces cannot make it zero or negative. Exact on spheres with equilateral faces
    and on cylinder strips of right triangles. Edges with fewer than two faces get 0.
    The value only sees curvature *across* the edge: an edge running along the direction
    of maximum curvature reports less. See :func:`triangle_curvature` for the measure used
    for refinement.
    """
    v, t = triangle_arrays(vertices, triangles)
    topo = edge_topology(t) if topology is None else topology
    theta = edge_dihedral_angles(v, t, topology=topo)
    _, area = face_normals(v, t)
    ang = _corner_angles(v, t)
    elen = np.linalg.norm(v[topo.edges[:, 1]] - v[topo.edges[:, 0]], axis=1)
    dual = np.zeros(topo.edges.shape[0])
    for s in range(2):
        f = topo.edge_faces[:, s]
        ok = f >= 0
        fs = np.where(ok, f, 0)
        k = np.where(ok, topo.edge_corner[:, s], 0)
        alpha = ang[fs, k]
        with np.errstate(invalid="ignore", divide="ignore"):
            half = 0.5 * elen / np.tan(alpha)  # distance from edge midpoint to circumcentre
            h3 = (2.0 * area[fs] / elen) / 3.0  # centroid distance to the edge
        half = np.where(np.isfinite(half), half, 0.0)
        h3 = np.where(np.isfinite(h3), h3, 0.0)
        dual += np.where(ok, np.maximum(half, h3), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        kap = theta / dual
    return np.where((dual > 0) & np.isfinite(kap), kap, 0.0)


# --------------------------------------------------------------------------------------------
# Tensor (second fundamental form) curvature
# --------------------------------------------------------------------------------------------


def _face_frames(v, t, fn):
    u = v[t[:, 1]] - v[t[:, 0]]
    un = np.linalg.norm(u, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(un[:, None] > 0, u / un[:, None], 0.0)
    w = np.cross(fn, u)
    return u, w


def _face_tensors(v, t, vn, fn):
    """Least-squares second fundamental form per face in its (u, w) frame: (m, 3) = a, b, c.

    Solves II [e.u, e.w] = [dn.u, dn.w] for the three edges e and vertex-normal differences
    dn (6 equations, 3 unknowns) with a tiny Tikhonov term for degenerate faces.
    """
    u, w = _face_frames(v, t, fn)
    m = t.shape[0]
    ata = np.zeros((m, 3, 3))
    atb = np.zeros((m, 3))
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        e = v[t[:, j]] - v[t[:, i]]
        dn = vn[t[:, j]] - vn[t[:, i]]
        eu = np.einsum("ij,ij->i", e, u)
        ew = np.einsum("ij,ij->i", e, w)
        du = np.einsum("ij,ij->i", dn, u)
        dw = np.einsum("ij,ij->i", dn, w)
        # row 1: [eu, ew, 0] . (a, b, c) = du ; row 2: [0, eu, ew] . (a, b, c) = dw
        ata[:, 0, 0] += eu * eu
        ata[:, 0, 1] += eu * ew
        ata[:, 1, 1] += ew * ew + eu * eu
        ata[:, 1, 2] += eu * ew
        ata[:, 2, 2] += ew * ew
        atb[:, 0] += eu * du
        atb[:, 1] += ew * du + eu * dw
        atb[:, 2] += ew * dw
    ata[:, 1, 0] = ata[:, 0, 1]
    ata[:, 2, 1] = ata[:, 1, 2]
    tr = np.trace(ata, axis1=1, axis2=2)
    reg = 1e-9 * tr + 1e-300
    ata[:, 0, 0] += reg
    ata[:, 1, 1] += reg
    ata[:, 2, 2] += reg
    sol = np.linalg.solve(ata, atb[..., None])[..., 0]
    return sol, u, w


def _vertex_tensors(v, t, vn, fn, area):
    """Area-weighted per-vertex 2x2 tensors (n, 3) = a, b, c in a vertex frame (pu, pw)."""
    n = v.shape[0]
    sol, fu, fw = _face_tensors(v, t, vn, fn)
    a, b, c = sol[:, 0], sol[:, 1], sol[:, 2]
    # vertex frame
    ref = np.where(np.abs(vn[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    pu = np.cross(vn, ref)
    pun = np.linalg.norm(pu, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        pu = np.where(pun[:, None] > 0, pu / pun[:, None], 0.0)
    pw = np.cross(vn, pu)
    acc = np.zeros((n, 3))
    wsum = np.zeros(n)
    wf = area / 3.0
    for k in range(3):
        vid = t[:, k]
        nv = vn[vid]
        # rotate the vertex frame into the face plane (Rodrigues: vertex normal -> face normal)
        axis = np.cross(nv, fn)
        cosr = np.einsum("ij,ij->i", nv, fn)
        ux, wx = pu[vid], pw[vid]

        def rot(x):
            kx = np.cross(axis, x)
            kkx = np.cross(axis, kx)
            with np.errstate(invalid="ignore", divide="ignore"):
                s = np.where(cosr > -0.999999, 1.0 / (1.0 + cosr), 0.0)
            return x + kx + kkx * s[:, None]

        ur, wr = rot(ux), rot(wx)
        # express the rotated vertex axes in the face frame and transform the tensor
        u1, u2 = np.einsum("ij,ij->i", ur, fu), np.einsum("ij,ij->i", ur, fw)
        w1, w2 = np.einsum("ij,ij->i", wr, fu), np.einsum("ij,ij->i", wr, fw)
        ta = a * u1 * u1 + 2 * b * u1 * u2 + c * u2 * u2
        tb = a * u1 * w1 + b * (u1 * w2 + u2 * w1) + c * u2 * w2
        tc = a * w1 * w1 + 2 * b * w1 * w2 + c * w2 * w2
        for d, val in enumerate((ta, tb, tc)):
            acc[:, d] += np.bincount(vid, weights=wf * val, minlength=n)
        wsum += np.bincount(vid, weights=wf, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        acc = np.where(wsum[:, None] > 0, acc / wsum[:, None], 0.0)
    return acc


def vertex_curvatures(vertices, triangles):
    """Principal curvatures per vertex, ``(k1, k2)`` each (n,) in 1/length, k1 >= k2.

    Positive where the surface is convex (for outward normals), e.g. 1/R and 1/R on a
    sphere of radius R. Method: Rusinkiewicz (2004) tensor fit, see the module docstring.
    Unused vertices get 0.
    """
    v, t = triangle_arrays(vertices, triangles)
    fn, area = face_normals(v, t)
    vn = vertex_normals(v, t)
    # dn/ds of the outward normal is +II for convex surfaces with this sign convention
    ten = _vertex_tensors(v, t, vn, fn, area)
    a, b, c = ten[:, 0], ten[:, 1], ten[:, 2]
    mid = 0.5 * (a + c)
    rad = np.sqrt(0.25 * (a - c) ** 2 + b * b)
    return mid + rad, mid - rad


def mean_gaussian_curvature(vertices, triangles):
    """Discrete mean and Gaussian curvature per vertex, ``(H, K)`` (n,) each, for reports.

    H = sum over incident edges of theta_e |e| / (4 A_v)  [1/length], theta_e the signed
    dihedral angle (positive convex), A_v one third of the incident face areas; this is
    (k1 + k2) / 2, i.e. 1/R on a sphere. K = (2 pi - sum of incident corner angles) / A_v
    [1/length^2] (angle defect), 1/R^2 on a sphere.
    """
    v, t = triangle_arrays(vertices, triangles)
    n = v.shape[0]
    topo = edge_topology(t)
    theta = edge_dihedral_angles(v, t, signed=True, topology=topo)
    elen = np.linalg.norm(v[topo.edges[:, 1]] - v[topo.edges[:, 0]], axis=1)
    _, area = face_normals(v, t)
    av = np.zeros(n)
    for k in range(3):
        av += np.bincount(t[:, k], weights=area / 3.0, minlength=n)
    s = theta * elen
    hsum = np.bincount(topo.edges[:, 0], weights=s, minlength=n)
    hsum += np.bincount(topo.edges[:, 1], weights=s, minlength=n)
    ang = _corner_angles(v, t)
    asum = np.zeros(n)
    for k in range(3):
        asum += np.bincount(t[:, k], weights=ang[:, k], minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        H = np.where(av > 0, hsum / (4.0 * av), 0.0)
        K = np.where(av > 0, (2.0 * np.pi - asum) / av, 0.0)
    return H, K


def _ring_mean(values, edges, n):
    """Average of a vertex value over the vertex and its 1-ring neighbours (equal weights)."""
    s = values.copy()
    s += np.bincount(edges[:, 0], weights=values[edges[:, 1]], minlength=n)
    s += np.bincount(edges[:, 1], weights=values[edges[:, 0]], minlength=n)
    cnt = 1.0 + np.bincount(edges[:, 0], minlength=n) + np.bincount(edges[:, 1], minlength=n)
    return s / cnt


def vertex_curvature(vertices, triangles, *, smooth: int = 1, cap: bool = True):
    """Robust max absolute principal curvature per vertex, (n,) in 1/length.

    ``max(|k1|, |k2|)`` from :func:`vertex_curvatures`, capped at pi / (mean length of the
    edges at the vertex) when ``cap`` (a half-turn of the normal within one ring; guards
    against slivers and folds), then averaged ``smooth`` times over the 1-ring (vertex and
    neighbours, equal weights; guards against isolated noise spikes).
    """
    v, t = triangle_arrays(vertices, triangles)
    n = v.shape[0]
    k1, k2 = vertex_curvatures(v, t)
    kap = np.maximum(np.abs(k1), np.abs(k2))
    topo = edge_topology(t)
    if cap or smooth:
        elen = np.linalg.norm(v[topo.edges[:, 1]] - v[topo.edges[:, 0]], axis=1)
    if cap:
        lsum = np.bincount(topo.edges[:, 0], weights=elen, minlength=n)
        lsum += np.bincount(topo.edges[:, 1], weights=elen, minlength=n)
        deg = np.bincount(topo.edges[:, 0], minlength=n)
        deg += np.bincount(topo.edges[:, 1], minlength=n)
        with np.errstate(invalid="ignore", divide="ignore"):
            lmean = np.where(deg > 0, lsum / np.maximum(deg, 1), 0.0)
            lim = np.where(lmean > 0, np.pi / lmean, np.inf)
        kap = np.minimum(kap, lim)
    kap = np.where(np.isfinite(kap), kap, 0.0)
    for _ in range(int(smooth)):
        kap = _ring_mean(kap, topo.edges, n)
    return kap


def triangle_curvature(vertices, triangles, *, smooth: int = 1, cap: bool = True):
    """Per-triangle curvature for octree refinement, (m,) in 1/length.

    The max over the triangle's three corners of :func:`vertex_curvature`. Scale-free:
    refine a surface cell of size h while ``h * kappa > alpha`` with one global alpha
    (radians of normal turn per cell). Finite and non-negative for any input.
    """
    v, t = triangle_arrays(vertices, triangles)
    kv = vertex_curvature(v, t, smooth=smooth, cap=cap)
    return kv[t].max(axis=1)


def curvature_report(vertices, triangles) -> dict:
    """Summary statistics (floats) of the curvature measures, for logs and reports.

    Keys: ``kappa_p50``, ``kappa_p95``, ``kappa_max`` (triangle_curvature, 1/length),
    ``kappa_diag_p95`` (kappa * bbox diagonal, dimensionless), ``mean_abs_H_p50``
    (1/length), ``gauss_total`` (sum of angle defects / 2 pi = Euler characteristic),
    ``bending_max`` (rad^2).
    """
    v, t = triangle_arrays(vertices, triangles)
    kt = triangle_curvature(v, t)
    H, K = mean_gaussian_curvature(v, t)
    used = np.zeros(v.shape[0], dtype=bool)
    used[t.reshape(-1)] = True
    _, area = face_normals(v, t)
    av = np.zeros(v.shape[0])
    for k in range(3):
        av += np.bincount(t[:, k], weights=area / 3.0, minlength=v.shape[0])
    diag = float(np.linalg.norm(v[used].max(axis=0) - v[used].min(axis=0))) if used.any() else 0.0
    return {
        "kappa_p50": float(np.percentile(kt, 50)),
        "kappa_p95": float(np.percentile(kt, 95)),
        "kappa_max": float(kt.max()),
        "kappa_diag_p95": float(np.percentile(kt, 95) * diag),
        "mean_abs_H_p50": float(np.percentile(np.abs(H[used]), 50)),
        "gauss_total": float(np.sum(K[used] * av[used]) / (2 * np.pi)),
        "bending_max": float(bending_angle_sum(v, t).max()),
    }
