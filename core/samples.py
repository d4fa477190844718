"""Analytic closed triangle surfaces for tests and the demo.

Every function returns ``(vertices, triangles)``: ``vertices`` is a float64 array of shape (n, 3)
in model units, ``triangles`` an int64 array of shape (m, 3) of 0-based vertex indices. The
surfaces are watertight and consistently oriented: every undirected edge is used exactly once in
each direction, no vertex is duplicated, and the right-hand-rule normal ``(b - a) x (c - a)`` of
every triangle ``(a, b, c)`` points OUT OF THE MATERIAL. So the signed enclosed volume
``sum(a . (b x c)) / 6`` is positive and equals the volume of the solid.

Curved samples are inscribed: their vertices lie exactly on the analytic surface and the facets
cut slightly into the material.
"""

import numpy as np

from .unique import unique

__all__ = [
    "icosphere",
    "uv_torus",
    "box",
    "nested_spheres",
    "two_spheres",
    "blob",
    "peanut",
    "blob_radius",
    "peanut_radius",
]


def _as_center(center):
    c = np.asarray(center, dtype=np.float64).reshape(-1)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"center must be 3 finite numbers, got {center!r}")
    return c


def _orient_outward_convex(vertices, triangles, center):
    """Flip the triangles of a convex (star-shaped about ``center``) surface that face inward."""
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    n = np.cross(b - a, c - a)
    inward = np.einsum("ij,ij->i", n, (a + b + c) / 3.0 - center) < 0.0
    out = triangles.copy()
    out[inward] = out[inward][:, ::-1]
    return out


def _icosahedron():
    t = (1.0 + np.sqrt(5.0)) / 2.0
    v = np.array(
        [
            [-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0],
            [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
            [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1],
        ],
        dtype=np.float64,
    )
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    f = np.array(
        [
            [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
            [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
            [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
            [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
        ],
        dtype=np.int64,
    )
    return v, _orient_outward_convex(v, f, np.zeros(3))


def _subdivide(vertices, triangles):
    """One 1-to-4 midpoint subdivision; shared edge midpoints are created once."""
    nv = len(vertices)
    m = len(triangles)
    e0 = triangles[:, [0, 1, 2]].T.reshape(-1)  # edge starts: (a, b, c) for all triangles
    e1 = triangles[:, [1, 2, 0]].T.reshape(-1)  # edge ends
    key = np.minimum(e0, e1) * nv + np.maximum(e0, e1)
    uniq, inv = unique(key, return_inverse=True)
    inv = np.asarray(inv).reshape(-1)
    lo, hi = uniq // nv, uniq % nv
    mid = 0.5 * (vertices[lo] + vertices[hi])
    m01, m12, m20 = (inv.reshape(3, m) + nv)
    a, b, c = triangles.T
    new = np.concatenate(
        [
            np.stack([a, m01, m20], axis=1),
            np.stack([m01, b, m12], axis=1),
            np.stack([m20, m12, c], axis=1),
            np.stack([m01, m12, m20], axis=1),
        ]
    )
    return np.concatenate([vertices, mid]), new


def _unit_icosphere(subdivisions):
    subdivisions = int(subdivisions)
    if subdivisions < 0:
        raise ValueError("subdivisions must be >= 0")
    v, f = _icosahedron()
    for _ in range(subdivisions):
        v, f = _subdivide(v, f)
        v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v, f


def icosphere(radius=1.0, subdivisions=3, center=(0.0, 0.0, 0.0)):
    """Geodesic sphere: an icosahedron subdivided ``subdivisions`` times (20 * 4**s triangles).

    Vertices lie on the sphere of ``radius`` (model units) about ``center``; outward oriented.
    """
    if not radius > 0:
        raise ValueError("radius must be > 0")
    v, f = _unit_icosphere(subdivisions)
    return v * float(radius) + _as_center(center), f


def uv_torus(major=1.0, minor=0.35, n_major=48, n_minor=24, center=(0.0, 0.0, 0.0)):
    """Torus about the z axis: tube radius ``minor`` around the circle of radius ``major``.

    ``n_major`` x ``n_minor`` vertices on the analytic torus, 2 * n_major * n_minor triangles,
    outward oriented (normals point away from the tube's core circle). Needs major > minor > 0.
    """
    major, minor = float(major), float(minor)
    n_major, n_minor = int(n_major), int(n_minor)
    if not (major > minor > 0):
        raise ValueError("need major > minor > 0")
    if n_major < 3 or n_minor < 3:
        raise ValueError("n_major and n_minor must be >= 3")
    u = 2.0 * np.pi * np.arange(n_major) / n_major
    w = 2.0 * np.pi * np.arange(n_minor) / n_minor
    uu, ww = np.meshgrid(u, w, indexing="ij")
    rho = major + minor * np.cos(ww)
    v = np.stack([rho * np.cos(uu), rho * np.sin(uu), minor * np.sin(ww)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    i, j = i.reshape(-1), j.reshape(-1)
    i1, j1 = (i + 1) % n_major, (j + 1) % n_minor
    p00, p10, p11, p01 = i * n_minor + j, i1 * n_minor + j, i1 * n_minor + j1, i * n_minor + j1
    # (d/du x d/dv) points outward, so (u, then v) is counter-clockwise seen from outside.
    f = np.concatenate([np.stack([p00, p10, p11], 1), np.stack([p00, p11, p01], 1)])
    return v + _as_center(center), f.astype(np.int64)


def box(size=(1.0, 1.0, 1.0), center=(0.0, 0.0, 0.0), subdivisions=1):
    """Axis-aligned box of edge lengths ``size`` centred at ``center``.

    ``subdivisions`` (an int or one int per axis) is the number of grid cells along each edge;
    every face is a grid of quads split into 2 triangles, so the default 1 gives the 12-triangle
    box and ``s`` gives 4 * (sx*sy + sy*sz + sz*sx) triangles. Outward oriented.
    """
    size = np.broadcast_to(np.asarray(size, dtype=np.float64), (3,)).copy()
    if not np.all(size > 0):
        raise ValueError("size must be > 0 on every axis")
    n = np.broadcast_to(np.asarray(subdivisions, dtype=np.int64), (3,)).copy()
    if not np.all(n >= 1):
        raise ValueError("subdivisions must be >= 1")
    center = _as_center(center)
    lattice = []  # integer lattice coordinates of face-grid vertices, later merged
    faces = []
    offset = 0
    for axis in range(3):
        ua, va = [k for k in range(3) if k != axis]
        for side in (0, n[axis]):
            ii, jj = np.meshgrid(np.arange(n[ua] + 1), np.arange(n[va] + 1), indexing="ij")
            g = np.empty(ii.shape + (3,), dtype=np.int64)
            g[..., axis] = side
            g[..., ua] = ii
            g[..., va] = jj
            lattice.append(g.reshape(-1, 3))
            nj = n[va] + 1
            qi, qj = np.meshgrid(np.arange(n[ua]), np.arange(n[va]), indexing="ij")
            qi, qj = qi.reshape(-1), qj.reshape(-1)
            p00 = offset + qi * nj + qj
            p10, p11, p01 = p00 + nj, p00 + nj + 1, p00 + 1
            faces.append(np.stack([p00, p10, p11], 1))
            faces.append(np.stack([p00, p11, p01], 1))
            offset += len(g.reshape(-1, 3))
    lattice = np.concatenate(lattice)
    f = np.concatenate(faces)
    key = (lattice[:, 0] * (n[1] + 1) + lattice[:, 1]) * (n[2] + 1) + lattice[:, 2]
    uniq, first, inv = unique(key, return_index=True, return_inverse=True)
    inv = np.asarray(inv).reshape(-1)
    f = inv[f]
    v = (lattice[first] / n - 0.5) * size + center
    return v, _orient_outward_convex(v, f, center)


def nested_spheres(r_outer=1.0, r_inner=0.5, subdivisions=3, center=(0.0, 0.0, 0.0)):
    """Hollow ball (the benchmark's ``sphereInShell``): material between two concentric spheres.

    The outer shell is oriented outward; the inner shell is oriented INWARD (normals point into
    the empty cavity), so both shells' normals point out of the material and the enclosed volume
    is 4/3 pi (r_outer**3 - r_inner**3). Vertices of the outer shell come first.
    """
    if not (r_outer > r_inner > 0):
        raise ValueError("need r_outer > r_inner > 0")
    vo, fo = icosphere(r_outer, subdivisions, center)
    vi, fi = icosphere(r_inner, subdivisions, center)
    return np.concatenate([vo, vi]), np.concatenate([fo, fi[:, ::-1] + len(vo)])


def two_spheres(radius=0.5, separation=1.5, subdivisions=3, center=(0.0, 0.0, 0.0)):
    """Two disjoint solid balls of ``radius`` whose centres are ``separation`` apart along x.

    Needs separation > 2 * radius. Both shells are outward oriented.
    """
    if not radius > 0:
        raise ValueError("radius must be > 0")
    if not separation > 2.0 * radius:
        raise ValueError("separation must exceed 2 * radius (the balls must be disjoint)")
    c = _as_center(center)
    dx = np.array([0.5 * separation, 0.0, 0.0])
    v1, f1 = icosphere(radius, subdivisions, c - dx)
    v2, f2 = icosphere(radius, subdivisions, c + dx)
    return np.concatenate([v1, v2]), np.concatenate([f1, f2 + len(v1)])


def _radial_surface(radius_fn, subdivisions, center):
    """Star-shaped surface: unit icosphere directions d scaled by ``radius_fn(d) > 0``."""
    d, f = _unit_icosphere(subdivisions)
    r = np.asarray(radius_fn(d), dtype=np.float64)
    if not np.all(r > 0):
        raise ValueError("the radial function must stay positive")
    # A radial, positive rescaling is a homeomorphism of the sphere, so orientation is kept.
    return d * r[:, None] + _as_center(center), f


def blob_radius(directions, radius=1.0, amplitude=0.25):
    """Radius of :func:`blob` along unit ``directions`` (k, 3): radius * (1 + amplitude * g)."""
    x, y, z = np.asarray(directions, dtype=np.float64).T
    g = (
        0.45 * np.sin(4.0 * x + 0.5) * np.cos(3.0 * y)
        + 0.35 * np.cos(4.0 * z - 1.5 * x)
        + 0.2 * (2.0 * z * z - 1.0)
    )  # |g| <= 1
    return radius * (1.0 + amplitude * g)


def blob(radius=1.0, amplitude=0.25, subdivisions=4, center=(0.0, 0.0, 0.0)):
    """Smooth non-convex lumpy ball: an icosphere displaced radially by a smooth function.

    The radius along unit direction d is ``blob_radius(d, radius, amplitude)``, between
    radius * (1 - amplitude) and radius * (1 + amplitude); needs 0 <= amplitude < 1.
    """
    if not (0.0 <= amplitude < 1.0):
        raise ValueError("amplitude must be in [0, 1)")
    return _radial_surface(lambda d: blob_radius(d, radius, amplitude), subdivisions, center)


def peanut_radius(directions, radius=1.0, waist=0.35):
    """Radius of :func:`peanut` along unit ``directions`` (k, 3): radius * (1 + waist * cos 2t),

    t being the angle to the x axis (so the lobes lie on x and the waist in the yz plane).
    """
    d = np.asarray(directions, dtype=np.float64)
    return radius * (1.0 + waist * (2.0 * d[:, 0] ** 2 - 1.0))


def peanut(radius=1.0, waist=0.35, subdivisions=4, center=(0.0, 0.0, 0.0)):
    """Peanut: lobes of radius*(1+waist) along x, waist radius*(1-waist) in the yz plane.

    Non-convex for waist > 0.2; needs 0 <= waist < 1. Axially symmetric about x.
    """
    if not (0.0 <= waist < 1.0):
        raise ValueError("waist must be in [0, 1)")
    return _radial_surface(lambda d: peanut_radius(d, radius, waist), subdivisions, center)
