"""Exact signed distance: point-triangle kernel, certified search, pseudo-normal sign."""

import numpy as np
import pytest

from core import distance, samples
from core.distance import (
    FEATURE_FACE,
    SignedDistance,
    TriangleSurfaceDistance,
    point_triangle_distance,
    winding_number,
)
from core.errors import SurfaceError

RNG = np.random.default_rng(20240611)


# ----------------------------------------------------------------------------- references
def reference_point_triangle(p, a, b, c):
    """Independent closest point: plane projection if inside, else the best of the 3 edges."""
    best_d2 = np.full(len(p), np.inf)
    best_s = np.zeros_like(p)
    for x, y in ((a, b), (b, c), (c, a)):
        e = y - x
        ee = np.einsum("ij,ij->i", e, e)
        t = np.where(ee > 0, np.einsum("ij,ij->i", p - x, e) / np.where(ee > 0, ee, 1), 0.0)
        s = x + np.clip(t, 0, 1)[:, None] * e
        d2 = np.einsum("ij,ij->i", p - s, p - s)
        better = d2 < best_d2
        best_d2[better], best_s[better] = d2[better], s[better]
    n = np.cross(b - a, c - a)
    nn = np.einsum("ij,ij->i", n, n)
    ok = nn > 1e-30 * np.einsum("ij,ij->i", b - a, b - a) * np.einsum("ij,ij->i", c - a, c - a)
    q = p - (np.einsum("ij,ij->i", p - a, n) / np.where(ok, nn, 1.0))[:, None] * n
    # barycentric coordinates of q by signed sub-areas
    lam = [np.einsum("ij,ij->i", np.cross(y - q, z - q), n) for y, z in ((b, c), (c, a), (a, b))]
    inside = ok & (lam[0] >= 0) & (lam[1] >= 0) & (lam[2] >= 0)
    d2 = np.einsum("ij,ij->i", p - q, p - q)
    use = inside & (d2 < best_d2)
    best_d2[use], best_s[use] = d2[use], q[use]
    return best_s, best_d2


def brute_force_distance(v, f, p):
    """O(n*m) exact unsigned distance: the kernel on every (point, triangle) pair, then min.

    This checks the certified search (pruning, chunking) with the same per-pair kernel that
    test_point_triangle_* checks against an independent reference.
    """
    t = distance._triangle_table(v[f[:, 0]], v[f[:, 1]], v[f[:, 2]])
    return np.sqrt([distance._kernel(x, y, z, t).min() for x, y, z in p])


def load_raw(path):
    with open(path) as fh:
        n, m = (int(x) for x in fh.readline().split())
        data = np.loadtxt(fh)
    return data[:n].astype(np.float64), data[n:n + m].astype(np.int64)


def sagitta(v, f, center, radius):
    """Max gap between an inscribed sphere tessellation and its sphere (a Hausdorff bound)."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return float(radius - np.abs(np.einsum("ij,ij->i", a - center, n)).min())


def random_triangles(k):
    a = RNG.normal(size=(k, 3))
    b = a + RNG.normal(size=(k, 3))
    c = a + RNG.normal(size=(k, 3))
    # degenerate ones: collinear, two coincident, all coincident, needle
    q = k // 10
    c[:q] = a[:q] + 0.3 * (b[:q] - a[:q])
    b[q:2 * q] = a[q:2 * q]
    b[2 * q:3 * q] = a[2 * q:3 * q]
    c[2 * q:3 * q] = a[2 * q:3 * q]
    c[3 * q:4 * q] = b[3 * q:4 * q] + 1e-9 * RNG.normal(size=(q, 3))
    return a, b, c


# ----------------------------------------------------------------------------- kernel
def test_point_triangle_matches_independent_reference():
    k = 20000
    a, b, c = random_triangles(k)
    p = RNG.normal(size=(k, 3)) * RNG.choice([0.01, 1.0, 10.0, 1000.0], size=(k, 1))
    s, d2, feat = point_triangle_distance(p, a, b, c, return_feature=True)
    rs, rd2 = reference_point_triangle(p, a, b, c)
    scale = 1.0 + np.linalg.norm(p, axis=1)
    assert np.allclose(np.sqrt(d2), np.sqrt(rd2), rtol=1e-12, atol=1e-12 * scale.max())
    assert np.all(np.abs(np.sqrt(d2) - np.linalg.norm(p - s, axis=1)) <= 1e-12 * scale)
    # the closest point is unique for a triangle: compare it (non-degenerate ones)
    good = slice(4 * (k // 10), k)
    assert np.allclose(s[good], rs[good], atol=1e-9 * scale.max())
    assert set(np.unique(feat)) <= set(range(7))


def test_point_triangle_slivers_against_extended_precision():
    """Needle and cap slivers (height / length down to 1e-13) against a long-double reference."""
    if np.finfo(np.longdouble).eps > 1e-18:
        pytest.skip("no extended precision long double on this platform")
    k = 6000
    a = RNG.normal(size=(k, 3))
    u = RNG.normal(size=(k, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    w = np.cross(u, RNG.normal(size=(k, 3)))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    height = 10.0 ** RNG.uniform(-13, -2, size=(k, 1))
    b = a + u
    along = RNG.uniform(-0.5, 1.5, size=(k, 1))  # cap (inside [0, 1]) or needle (outside)
    c = a + along * u + height * w
    p = a + RNG.normal(size=(k, 3)) * RNG.choice([1e-6, 1e-2, 1.0, 100.0], size=(k, 1))
    _, d2 = point_triangle_distance(p, a, b, c)
    L = np.longdouble
    _, rd2 = reference_point_triangle(p.astype(L), a.astype(L), b.astype(L), c.astype(L))
    err = np.abs(np.sqrt(d2) - np.sqrt(rd2).astype(np.float64))
    assert np.all(err <= 1e-12 * (1.0 + np.linalg.norm(p - a, axis=1)))


def test_point_triangle_regions_and_exact_vertices():
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    p = np.array(
        [
            [0.2, 0.2, 1.0],  # face
            [0.5, -1.0, 0.3],  # edge ab
            [1.0, 1.0, -2.0],  # edge bc
            [-1.0, 0.5, 0.0],  # edge ca
            [-1.0, -1.0, 0.5],  # vertex a
            [2.0, -0.5, 0.0],  # vertex b
            [-0.1, 3.0, 1.0],  # vertex c
        ]
    )
    s, d2, feat = point_triangle_distance(p, a, b, c, return_feature=True)
    assert feat.tolist() == [0, 1, 2, 3, 4, 5, 6]
    assert np.array_equal(s[4], a) and np.array_equal(s[5], b) and np.array_equal(s[6], c)
    assert np.allclose(s[:4], [[0.2, 0.2, 0], [0.5, 0, 0], [0.5, 0.5, 0], [0, 0.5, 0]])
    assert np.allclose(d2, np.sum((p - s) ** 2, axis=1))
    # broadcasting one triangle against many points
    s2, d22 = point_triangle_distance(p, a[None], b[None], c[None])
    assert np.array_equal(s2, s) and np.array_equal(d22, d2)


# ----------------------------------------------------------------------------- exact search
SMALL = {
    "icosphere": samples.icosphere(1.0, 2),
    "torus": samples.uv_torus(1.0, 0.35, 16, 8),
    "box": samples.box(),
    "box_sub": samples.box((1, 2, 0.5), subdivisions=(3, 2, 1)),
    "nested": samples.nested_spheres(1.0, 0.5, 1),
    "two_spheres": samples.two_spheres(0.5, 1.2, 1),
    "blob": samples.blob(1.0, 0.25, 2),
    "peanut": samples.peanut(1.0, 0.35, 2),
}


@pytest.mark.parametrize("name", sorted(SMALL))
def test_closest_points_equal_brute_force(name):
    v, f = SMALL[name]
    sd = TriangleSurfaceDistance(v, f)
    lo, hi = v.min(0), v.max(0)
    p = np.concatenate(
        [
            RNG.uniform(lo - 0.5, hi + 0.5, size=(600, 3)),
            v[RNG.integers(0, len(v), 50)] + 1e-7 * RNG.normal(size=(50, 3)),
            RNG.normal(size=(50, 3)) * 50.0,
        ]
    )
    dist, closest, tri, feat = sd.closest_points(p)
    ref = brute_force_distance(v, f, p)
    assert np.allclose(dist, ref, rtol=1e-12, atol=1e-12)
    # the returned closest point lies on the returned triangle, at the returned distance
    s, d2, fe = point_triangle_distance(p, v[f[tri, 0]], v[f[tri, 1]], v[f[tri, 2]], True)
    assert np.array_equal(s, closest) and np.array_equal(fe, feat)
    assert np.allclose(np.sqrt(d2), dist, rtol=1e-14, atol=1e-15)
    assert tri.dtype == np.int64 and feat.dtype == np.int8 and dist.dtype == np.float64


def test_chunking_threads_and_front_splitting_do_not_change_results(monkeypatch):
    v, f = samples.blob(1.0, 0.25, 3)
    p = RNG.uniform(-1.5, 1.5, size=(3000, 3))
    ref = TriangleSurfaceDistance(v, f, workers=1).signed_distance(p)
    for kwargs in ({"workers": 2, "chunk_size": 257}, {"leaf_size": 1}, {"leaf_size": 16}):
        assert np.allclose(TriangleSurfaceDistance(v, f, **kwargs).signed_distance(p), ref,
                           rtol=1e-13, atol=1e-14)
    monkeypatch.setattr(distance, "PAIR_BUDGET", 64)
    monkeypatch.setattr(distance, "EVAL_BUDGET", 7)
    small = TriangleSurfaceDistance(v, f, workers=1).signed_distance(p[:300])
    assert np.allclose(small, ref[:300], rtol=1e-13, atol=1e-14)


def test_far_points_exact_and_outside():
    v, f = samples.icosphere(1.0, 3)
    sd = TriangleSurfaceDistance(v, f)
    d = RNG.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = d * RNG.uniform(1e2, 2e3, size=(500, 1))  # up to 1000x the diameter
    s = sd.signed_distance(p)
    assert np.all(s < 0)
    assert np.allclose(-s, brute_force_distance(v, f, p), rtol=1e-12, atol=1e-12)
    tol = sagitta(v, f, np.zeros(3), 1.0)
    assert np.all(np.abs(-s - (np.linalg.norm(p, axis=1) - 1.0)) <= tol + 1e-9)
    # along the normal of a flat face far away: many near-ties, still exact
    vb, fb = samples.box((1, 1, 1), subdivisions=20)
    q = np.c_[RNG.uniform(-0.5, 0.5, (200, 2)), np.full(200, 1000.0)]
    s = TriangleSurfaceDistance(vb, fb).signed_distance(q)
    assert np.allclose(s, -999.5, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- signed distance
def test_box_is_exact():
    v, f = samples.box((1.0, 2.0, 3.0), (0.1, 0.2, 0.3), subdivisions=(2, 1, 3))
    sd = TriangleSurfaceDistance(v, f)
    h = np.array([0.5, 1.0, 1.5])
    p = RNG.uniform(-3, 3, size=(4000, 3))
    q = np.abs(p - (0.1, 0.2, 0.3)) - h
    exact = -(np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0))
    assert np.allclose(sd.signed_distance(p), exact, rtol=0, atol=1e-13)


def test_icosphere_against_analytic_sphere():
    c, radius = np.array([0.3, -0.2, 0.1]), 1.5
    v, f = samples.icosphere(radius, 3, c)
    sd = TriangleSurfaceDistance(v, f)
    p = c + RNG.uniform(-2.5, 2.5, size=(5000, 3))
    analytic = radius - np.linalg.norm(p - c, axis=1)
    s = sd.signed_distance(p)
    tol = sagitta(v, f, c, radius)
    assert np.all(np.abs(s - analytic) <= tol + 1e-12)
    away = np.abs(analytic) > tol
    assert np.array_equal(np.sign(s[away]), np.sign(analytic[away]))


def test_torus_against_analytic():
    R, r = 1.0, 0.35
    v, f = samples.uv_torus(R, r, 64, 32)
    sd = TriangleSurfaceDistance(v, f)
    p = RNG.uniform([-1.6, -1.6, -0.6], [1.6, 1.6, 0.6], size=(5000, 3))
    analytic = r - np.hypot(np.hypot(p[:, 0], p[:, 1]) - R, p[:, 2])
    tol = 1.5 * (r * (1 - np.cos(np.pi / 32)) + (R + r) * (1 - np.cos(np.pi / 64)))
    s = sd.signed_distance(p)
    assert np.all(np.abs(s - analytic) <= tol)
    away = np.abs(analytic) > tol
    assert np.array_equal(np.sign(s[away]), np.sign(analytic[away]))


def test_nested_spheres_cavity_is_outside():
    ro, ri = 1.0, 0.5
    v, f = samples.nested_spheres(ro, ri, 3)
    sd = TriangleSurfaceDistance(v, f)
    d = RNG.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rad = RNG.uniform(0, 2.0, size=3000)
    p = d * rad[:, None]
    s = sd.signed_distance(p)
    tol = sagitta(v, f, np.zeros(3), ro)
    cavity = rad < ri - tol
    shell = (rad > ri + tol) & (rad < ro - tol)
    outside = rad > ro + tol
    assert np.all(s[cavity] < 0), "the cavity is empty space: negative"
    assert np.all(s[shell] > 0), "between the shells is material: positive"
    assert np.all(s[outside] < 0)
    analytic = np.minimum(rad - ri, ro - rad)
    assert np.all(np.abs(s - analytic) <= tol + 1e-12)
    assert sd.signed_distance(np.zeros((1, 3)))[0] == pytest.approx(-ri, abs=tol)


def test_points_on_vertices_edges_and_faces():
    v, f = samples.blob(1.0, 0.25, 2)
    sd = TriangleSurfaceDistance(v, f)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    on_vertex = v
    on_edge = 0.5 * (a + b)
    on_face = (a + b + c) / 3
    d, s, _, _ = sd.closest_points(on_vertex)
    assert np.all(d == 0) and np.array_equal(s, on_vertex)
    assert np.all(sd.signed_distance(on_vertex) == 0)
    for q in (on_edge, on_face):
        assert np.all(sd.closest_points(q)[0] <= 1e-15)
        assert np.all(np.abs(sd.signed_distance(q)) <= 1e-15)


@pytest.mark.parametrize("eps", [1e-9, 1e-5, 1e-2])
def test_sign_next_to_sharp_box_corners_and_edges(eps):
    v, f = samples.box()
    sd = TriangleSurfaceDistance(v, f)
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    mids = np.concatenate([corners * np.array(m) for m in ((0, 1, 1), (1, 0, 1), (1, 1, 0))])
    pts = np.concatenate([corners, mids])
    dirs = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    out = sd.signed_distance(pts + eps * dirs)
    inside = sd.signed_distance(pts - eps * dirs)
    assert np.all(out < 0) and np.all(inside > 0)
    assert np.allclose(-out, eps, rtol=1e-6)
    # skewed directions, still strictly outside the closest feature's wedge / cone
    rnd = np.abs(RNG.normal(size=pts.shape)) * np.sign(pts)
    rnd[pts == 0] = 0
    assert np.all(sd.signed_distance(pts + eps * rnd) < 0)


def test_sign_in_concave_regions():
    """The peanut waist and the torus hole are concave: points just outside must be negative."""
    v, f = samples.peanut(1.0, 0.35, 4)
    sd = TriangleSurfaceDistance(v, f)
    k = np.flatnonzero(np.abs(v[:, 0]) < 0.1)  # waist vertices
    n = sd.vertex_normals[k]
    for eps in (1e-8, 1e-4, 1e-2):
        assert np.all(sd.signed_distance(v[k] + eps * n) < 0)
        assert np.all(sd.signed_distance(v[k] - eps * n) > 0)
    vt, ft = samples.uv_torus(1.0, 0.35, 32, 16)
    st = TriangleSurfaceDistance(vt, ft)
    inner = np.flatnonzero(np.hypot(vt[:, 0], vt[:, 1]) < 0.66)
    n = st.vertex_normals[inner]
    assert np.all(st.signed_distance(vt[inner] + 1e-6 * n) < 0)
    assert np.all(st.signed_distance(vt[inner] - 1e-6 * n) > 0)


@pytest.mark.parametrize("name", sorted(SMALL))
def test_sign_agrees_with_winding_number(name):
    v, f = SMALL[name]
    sd = TriangleSurfaceDistance(v, f)
    lo, hi = v.min(0), v.max(0)
    p = RNG.uniform(lo - 0.3, hi + 0.3, size=(1500, 3))
    s = sd.signed_distance(p)
    w = sd.winding_number(p)
    assert np.allclose(w, winding_number(v, f, p))
    away = np.abs(s) > 1e-6
    assert np.all(np.abs(w[away] - np.round(w[away])) < 1e-6)
    assert set(np.unique(np.round(w[away]))) <= {0.0, 1.0}
    assert np.array_equal(s[away] > 0, w[away] > 0.5)


def test_mesh_with_zero_area_triangle():
    """A closed mesh containing a zero-area triangle (an edge split on one side only)."""
    v, f = samples.box()
    # triangle 0 = (a, b, c): split edge (b, c) at its midpoint m on this side only
    a, b, c = f[0]
    v = np.concatenate([v, 0.5 * (v[b] + v[c])[None]])
    mi = len(v) - 1
    f = np.concatenate([f[1:], [[a, b, mi], [a, mi, c], [c, mi, b]]])
    sd = TriangleSurfaceDistance(v, f)
    assert sd.closed
    assert sd._degenerate.sum() == 1
    mid = v[mi]
    # points around the split edge, in all directions, at several distances
    d = RNG.normal(size=(400, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = mid + d * RNG.choice([1e-6, 1e-3, 0.1], size=(400, 1))
    p = np.concatenate([p, RNG.uniform(-1, 1, size=(1000, 3))])
    s = sd.signed_distance(p)
    q = np.abs(p) - 0.5
    exact = -(np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0))
    assert np.allclose(s, exact, rtol=0, atol=1e-13)


def test_alias_single_point_and_errors():
    v, f = samples.icosphere(1.0, 1)
    sd = SignedDistance(v, f)
    assert sd.signed_distance([0.0, 0.0, 0.0]).shape == (1,)
    assert sd.signed_distance(np.zeros((0, 3))).shape == (0,)
    assert sd.inside(np.array([[0, 0, 0], [2, 0, 0]])).tolist() == [True, False]
    s, closest, tri, feat = sd.signed_distance([[0.0, 0.0, 3.0]], return_closest=True)
    assert s[0] < 0 and closest.shape == (1, 3)
    n = sd.pseudo_normals(tri, feat)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    assert sd.closed
    with pytest.raises(ValueError):
        sd.signed_distance(np.zeros((3, 2)))
    with pytest.raises(ValueError):
        sd.signed_distance([[np.nan, 0, 0]])
    with pytest.raises(SurfaceError):
        TriangleSurfaceDistance(v, np.zeros((0, 3), dtype=int))
    with pytest.raises(SurfaceError):
        TriangleSurfaceDistance(v, f + len(v))
    with pytest.raises(SurfaceError):
        TriangleSurfaceDistance(v[:, :2], f)
    open_mesh = TriangleSurfaceDistance(v, f[1:])
    assert not open_mesh.closed
    # a single triangle (depth-0 hierarchy) still gives exact closest points
    one = TriangleSurfaceDistance(v, f[:1])
    p = RNG.normal(size=(50, 3))
    s_ref, d2_ref = point_triangle_distance(p, v[f[0, 0]], v[f[0, 1]], v[f[0, 2]])
    d, s_one, tri, _ = one.closest_points(p)
    assert np.array_equal(s_one, s_ref) and np.all(tri == 0)
    assert np.allclose(d, np.sqrt(d2_ref))


def test_pseudo_normals_are_angle_weighted():
    v, f = samples.box()
    sd = TriangleSurfaceDistance(v, f)
    # every box corner sees three right angles: the pseudo-normal is the diagonal
    assert np.allclose(sd.vertex_normals, v / np.linalg.norm(v, axis=1, keepdims=True))
    # a face-interior closest point uses the face normal
    _, _, tri, feat = sd.closest_points([[0.1, 0.05, 3.0]])
    assert feat[0] == FEATURE_FACE
    assert np.allclose(sd.pseudo_normals(tri, feat), [[0, 0, 1]])


# ----------------------------------------------------------------------------- shared surface
@pytest.fixture(scope="module")
def bunny(surfaces_dir):
    v, f = load_raw(surfaces_dir / "bunny_tri.raw")  # vertex 0 is an unused duplicate
    return v, f, TriangleSurfaceDistance(v, f)


def test_bunny_sign_agrees_with_winding_number(bunny):
    v, f, sd = bunny
    assert sd.closed
    lo, hi = sd.bounds
    p = RNG.uniform(lo, hi, size=(1000, 3))
    s = sd.signed_distance(p)
    w = sd.winding_number(p)
    away = np.abs(s) > 1e-4 * np.max(hi - lo)
    assert away.sum() > 950
    assert np.all(np.abs(w[away] - np.round(w[away])) < 1e-6)
    assert np.array_equal(s[away] > 0, w[away] > 0.5)
    assert 0.05 < np.mean(s > 0) < 0.95


def test_bunny_magnitude_equals_brute_force(bunny):
    v, f, sd = bunny
    lo, hi = sd.bounds
    pad = 0.2 * (hi - lo)
    p = np.concatenate(
        [
            RNG.uniform(lo - pad, hi + pad, size=(250, 3)),
            v[RNG.integers(1, len(v), 50)] + 1e-5 * RNG.normal(size=(50, 3)),
        ]
    )
    dist = sd.closest_points(p)[0]
    assert np.allclose(dist, brute_force_distance(v, f, p), rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------- sample-tree path
def _uneven_surface():
    """A closed box with one finely split face, long slivers and a zero-area triangle."""
    v, f = samples.box((4.0, 1.0, 1.0), subdivisions=(12, 1, 1))
    a, b, c = f[0]
    v = np.concatenate([v, 0.5 * (v[b] + v[c])[None]])
    mi = len(v) - 1
    f = np.concatenate([f[1:], [[a, b, mi], [a, mi, c], [c, mi, b]]])
    return v, f


def _near_and_far_points(v, f, n):
    tri = f[RNG.integers(0, len(f), n)]
    w = RNG.dirichlet([1.0, 1.0, 1.0], n)
    on = (v[tri] * w[:, :, None]).sum(axis=1)
    size = np.linalg.norm(v.max(0) - v.min(0))
    return on + RNG.normal(size=on.shape) * size * RNG.choice([0.0, 1e-5, 1e-3, 1e-2, 0.1, 1.0], size=(n, 1))


@pytest.mark.parametrize("shape", ["uneven", "blob", "bunny"])
def test_sample_tree_gives_the_bvh_answer_bit_for_bit(shape, surfaces_dir):
    if shape == "uneven":
        v, f = _uneven_surface()
    elif shape == "blob":
        v, f = samples.blob(1.0, 0.25, 3)
    else:
        v, f = load_raw(surfaces_dir / "bunny_tri.raw")
    sd = TriangleSurfaceDistance(v, f)
    PT = np.ascontiguousarray(_near_and_far_points(v, f, 6000).T)
    best2, best_pos, certified = sd._near_search(PT)
    ref2, ref_pos = sd._bvh_search(PT)
    assert certified.mean() > 0.4  # the fast path answers most near points
    assert np.array_equal(best2[certified], ref2[certified])
    assert np.array_equal(best_pos[certified], ref_pos[certified])
    got2, got_pos = sd._search(PT)
    assert np.array_equal(sd.signed_distance(PT.T), sd.signed_distance(PT.T, near=True))
    assert np.array_equal(got2, ref2) and np.array_equal(got_pos, ref_pos)


def test_sample_tree_covers_every_triangle():
    """Every point of every triangle lies within the cover radius of a sample of its own
    triangle (the bound the fast path's certificate rests on), large triangles included."""
    v, f = _uneven_surface()
    sd = TriangleSurfaceDistance(v, f)
    assert np.unique(sd._sample_owner).size == len(f)
    assert sd._sample_owner.size <= distance.SAMPLES_PER_TRIANGLE * len(f)
    assert sd._sample_owner.size > len(f)  # the long triangles were split
    pos = np.repeat(np.arange(len(f)), 200)
    w = RNG.dirichlet([1.0, 1.0, 1.0], pos.size)
    corners = np.stack([sd._a[pos], sd._b[pos], sd._c[pos]], axis=1)
    w[::7] = np.eye(3)[RNG.integers(0, 3, w[::7].shape[0])]  # the corners themselves
    p = (corners * w[:, :, None]).sum(axis=1)
    data = sd._sample_tree.data
    gap = np.full(pos.size, np.inf)
    for t in range(len(f)):
        mine = data[sd._sample_owner == t]
        rows = pos == t
        gap[rows] = np.linalg.norm(p[rows][:, None, :] - mine[None], axis=2).min(axis=1)
    assert gap.max() <= sd._sample_radius * (1 + 1e-12)
