"""Tests of core.thickness: wall thickness and gap width by centroid-normal ray casting."""


import numpy as np
import pytest

from core.thickness import (
    ThicknessRays,
    cast_rays,
    shape_diameter,
    thickness_rays,
    triangle_thickness,
    triangle_thickness_pairs,
)

from conftest import shared_surface_paths
from shapes import _merge, box, concat, icosphere, read_raw, torus  # noqa: F401

# ------------------------------------------------------------------------------------------
# Small local surface builders (closed, outward oriented)
# ------------------------------------------------------------------------------------------














def centroids_normals(v, t):
    c = v[t].mean(axis=1)
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    return c, n / np.linalg.norm(n, axis=1)[:, None]


def brute_force(v, t, max_distance):
    """All-pairs centroid-line / triangle intersection with the module's documented rules."""
    c, n = centroids_normals(v, t)
    m = len(t)
    diag = np.linalg.norm(v.max(0) - v.min(0))
    inside, outside = np.full(m, np.inf), np.full(m, np.inf)
    e1, e2, v0 = v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]], v[t[:, 0]]
    for i in range(m):
        d = n[i]
        p = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, p)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = c[i] - v0
            u = np.einsum("ij,ij->i", s, p) * inv
            q = np.cross(s, e1)
            w = (q @ d) * inv
            tt = np.einsum("ij,ij->i", e2, q) * inv
        hit = (np.abs(det) > 0) & (u >= -1e-10) & (w >= -1e-10) & (u + w <= 1 + 1e-10)
        hit &= (np.abs(tt) <= max_distance) & (np.abs(tt) >= 1e-9 * diag)
        hit[i] = False
        share = np.isin(t, t[i]).any(axis=1)
        hit &= ~(share & (n @ n[i] >= 0))
        if np.any(hit & (tt > 0)):
            outside[i] = tt[hit & (tt > 0)].min()
        if np.any(hit & (tt < 0)):
            inside[i] = -tt[hit & (tt < 0)].max()
    return inside, outside


# ------------------------------------------------------------------------------------------
# Analytic cases
# ------------------------------------------------------------------------------------------


def test_thin_slab():
    v, t = box([0, 0, 0], [10, 10, 0.2], 10)
    res = thickness_rays(v, t, 1.0)
    assert isinstance(res, ThicknessRays)
    c, n = centroids_normals(v, t)
    big = np.abs(n[:, 2]) > 0.5
    np.testing.assert_allclose(res.inside[big], 0.2, rtol=1e-9)
    assert np.all(np.isinf(res.outside))
    assert np.all(np.isinf(res.inside[~big]))  # side walls: the opposite side is 10 away
    # the hit triangle is on the opposite face
    assert np.all(np.sign(n[res.hit_inside[big], 2]) == -np.sign(n[big, 2]))
    th = triangle_thickness(v, t, 1.0)
    np.testing.assert_allclose(th[big], 0.2, rtol=1e-9)
    assert np.all(np.isinf(th[~big]))
    # beyond max_distance nothing is reported
    assert np.all(np.isinf(triangle_thickness(v, t, 0.19)))


def test_scale_invariance():
    v, t = concat(box([0, 0, 0], [1, 1, 1], 4), box([0, 0, 1.1], [1, 1, 2], 4))
    for s in (1e-3, 1e3):
        a = thickness_rays(v, t, 0.5)
        b = thickness_rays(v * s, t, 0.5 * s)
        np.testing.assert_allclose(b.outside, a.outside * s, rtol=1e-9)
        np.testing.assert_allclose(b.inside, a.inside * s, rtol=1e-9)
        np.testing.assert_array_equal(b.hit_outside, a.hit_outside)


def test_two_boxes_with_gap():
    gap = 0.05
    v, t = concat(box([0, 0, 0], [1, 1, 1], 6), box([0, 0, 1 + gap], [1, 1, 2], 6))
    res = thickness_rays(v, t, 0.5)
    c, _ = centroids_normals(v, t)
    facing = (np.abs(c[:, 2] - 1) < 1e-9) | (np.abs(c[:, 2] - 1 - gap) < 1e-9)
    np.testing.assert_allclose(res.outside[facing], gap, rtol=1e-9)
    assert np.all(np.isinf(res.outside[~facing]))
    assert np.all(np.isinf(res.inside))  # walls are 1 thick > max_distance
    lower = len(t) // 2
    src = np.flatnonzero(facing)
    assert np.all((src < lower) != (res.hit_outside[src] < lower))  # hit the other box
    # the pair list contains exactly the facing triangles, in both roles
    s, j, d, ins = triangle_thickness_pairs(v, t, 0.5)
    assert set(s.tolist()) == set(src.tolist()) and set(j.tolist()) == set(src.tolist())
    np.testing.assert_allclose(d, gap, rtol=1e-9)
    assert not ins.any()


@pytest.mark.parametrize("level", [2, 4])
def test_sphere_diameter(level):
    r = 1.5
    v, t = icosphere(level, r)
    res = thickness_rays(v, t, 4 * r)
    assert np.all(np.isinf(res.outside))
    # the line through a face centroid passes near the centre: chord ~ 2 * inradius ~ 2 r
    assert np.all(np.abs(res.inside / (2 * r) - 1) < 0.02)
    assert np.all(np.isinf(triangle_thickness(v, t, 1.5 * r)))


def test_tetrahedron_neighbour_hits_are_genuine():
    # every face's inward line ends at the opposite vertex, on three edge-neighbours whose
    # normals are 109.5 degrees away: the height is the genuine thickness
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    t = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    _, n = centroids_normals(v, t)
    assert np.all(np.einsum("ij,ij->i", v[t].mean(1), n) > 0)
    th = triangle_thickness(v, t, 10.0)
    np.testing.assert_allclose(th, 4 / np.sqrt(3), rtol=1e-9)  # height of this tetrahedron


def test_knife_edge_wedge():
    # a triangular prism with a 10 degree apex: near the apex the wall is thin, and the two
    # long faces are edge-neighbours; their lines must hit each other
    ang = np.radians(10.0)
    L, W = 2.0, 1.0
    a = np.array([0.0, 0.0])
    b = np.array([L * np.cos(ang / 2), L * np.sin(ang / 2)])
    c = np.array([L * np.cos(ang / 2), -L * np.sin(ang / 2)])
    prof = np.stack([a, b, c])
    v = np.concatenate([np.c_[prof, np.zeros(3)], np.c_[prof, np.full(3, W)]])
    t = np.array([[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4],
                  [2, 0, 3], [2, 3, 5]])[:, ::-1]
    c3, n = centroids_normals(v, t)
    assert np.all(np.einsum("ij,ij->i", c3 - v.mean(0), n) > 0)
    res = thickness_rays(v, t, 5.0)
    long_faces = [2, 3, 6, 7]
    d_apex = np.hypot(c3[long_faces, 0], c3[long_faces, 1])
    # exact: the centroid line hits the other face at x*tan(apex) (x along the face)
    expected = d_apex * np.tan(ang)
    np.testing.assert_allclose(res.inside[long_faces], expected, rtol=1e-9)


def test_torus_matches_brute_force():
    # hole radius 0.5 -> gaps of width 1 across the hole seen by the inner faces
    v, t = torus(1.5, 1.0, 24, 12)
    for md in (0.8, 2.5):
        res = thickness_rays(v, t, md)
        bi, bo = brute_force(v, t, md)
        np.testing.assert_allclose(res.inside, bi, rtol=1e-12)
        np.testing.assert_allclose(res.outside, bo, rtol=1e-12)
    assert np.isfinite(res.outside).any() and np.isfinite(res.inside).all()


def test_nested_spheres_match_brute_force():
    v, t = concat(icosphere(2, 1.0), icosphere(2, 0.7))
    t[len(t) // 2 :] = t[len(t) // 2 :, ::-1]  # inner sphere bounds a cavity: flip it
    res = thickness_rays(v, t, 1.0)
    bi, bo = brute_force(v, t, 1.0)
    np.testing.assert_allclose(res.inside, bi, rtol=1e-12)
    np.testing.assert_allclose(res.outside, bo, rtol=1e-12)
    np.testing.assert_allclose(np.median(res.inside), 0.3, rtol=0.05)  # shell wall


def test_symmetric_flags_both_triangles():
    # a large coarse plate above a finely meshed one: the coarse triangles' own lines may
    # miss, but every triangle hit by a fine triangle's line gets that distance
    v, t = concat(box([0, 0, 0], [1, 1, 0.1], 12), box([0.2, 0.2, 0.13], [0.8, 0.8, 1], 1))
    res = thickness_rays(v, t, 0.2)
    sym = res.symmetric()
    assert np.all(sym <= res.thickness)
    hit = np.unique(res.hit_outside[res.hit_outside >= 0])
    assert np.all(np.isfinite(sym[hit]))
    np.testing.assert_allclose(sym[hit], 0.03, rtol=1e-9)
    np.testing.assert_allclose(triangle_thickness(v, t, 0.2), sym)
    np.testing.assert_allclose(triangle_thickness(v, t, 0.2, symmetric=False), res.thickness)


def test_cast_rays_and_edge_cases():
    v, t = box([0, 0, 0], [1, 1, 1], 2)
    pos, pj, neg, nj = cast_rays(v, t, [[0.5, 0.5, 0.5]], [[0.0, 0.0, 1.0]], -2.0, 2.0)
    np.testing.assert_allclose([pos[0], neg[0]], [0.5, 0.5])
    assert pj[0] >= 0 and nj[0] >= 0
    assert np.all(np.isinf(triangle_thickness(v, t, 0.0)))
    e = triangle_thickness(np.zeros((0, 3)), np.zeros((0, 3), np.int64), 1.0)
    assert e.shape == (0,)
    # degenerate face: no normal, reported as inf, never hit
    vd = np.concatenate([v, [[0.3, 0.3, 1.0]]])
    td = np.concatenate([t, [[len(v), len(v), 0]]])
    th = triangle_thickness(vd, td, 2.0)
    assert np.isinf(th[-1]) and np.all(np.isfinite(th[:-1]))


def test_shape_diameter_slab():
    v, t = box([0, 0, 0], [10, 10, 0.2], 10)
    sdf = shape_diameter(v, t, 1.0)
    _, n = centroids_normals(v, t)
    big = np.abs(n[:, 2]) > 0.5
    assert np.all((sdf[big] >= 0.2 - 1e-9) & (sdf[big] < 0.2 / np.cos(np.radians(30)) + 1e-9))
    # from the 0.2-high side walls the cone sees the top and bottom faces (the line does not):
    # 0.1 / sin(angle) >= 0.2 for rays within 30 degrees of the inward normal
    assert np.all(sdf[~big] >= 0.2 - 1e-9)
    assert np.all(np.isinf(thickness_rays(v, t, 1.0).inside[~big]))


# ------------------------------------------------------------------------------------------
# Shared benchmark surfaces
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", shared_surface_paths(), ids=lambda p: p.name)
def test_shared_surface_thickness(path):
    v, t = read_raw(path)
    used = np.unique(t)
    diag = float(np.linalg.norm(v[used].max(0) - v[used].min(0)))
    md = 0.04 * diag
    res = thickness_rays(v, t, md)
    m = len(t)
    for d, h in ((res.inside, res.hit_inside), (res.outside, res.hit_outside)):
        assert d.shape == (m,) and h.shape == (m,)
        fin = np.isfinite(d)
        assert np.all(np.isinf(d) | ((d > 0) & (d <= md)))
        assert np.all((h >= 0) == fin) and np.all(h < m) and np.all(h != np.arange(m))
    sym = res.symmetric()
    assert np.all(sym <= res.thickness) and np.all(sym > 0)
