"""core.repair: validation and repair of triangle surfaces, one test per case (issue 6)."""

import json
import re
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.errors import HexMeshError, SurfaceError
from core.repair import REL_TOL, repair, repaired_surface, thin_regions, validate
from core.samples import box, icosphere, nested_spheres, two_spheres
from core.self_intersection import find_self_intersections
from core.surface import Surface
from shapes import concat

# box(): 8 vertices, 12 triangles; rows 0, 1 are the face x = -0.5 (vertices 0..3), and the
# edge (6, 7) runs along z at x = y = 0.5.
CUBE_V, CUBE_T = box()


def merged(v, t):
    """Merge identical vertices (as the readers do), so that touching parts share indices."""
    s = Surface.from_arrays(v, t)
    return s.vertices.copy(), s.triangles.copy()


def canonical(v, t):
    """Triangles as corner coordinates, rotated to start at the smallest corner, sorted."""
    rows = []
    for tri in np.asarray(v)[np.asarray(t)]:
        k = [tuple(c) for c in tri.round(12).tolist()]
        r = min(range(3), key=lambda i: k[i])
        rows.append(tuple(k[r:] + k[:r]))
    return sorted(rows)


def assert_valid(v, t, volume=None):
    s = Surface(v, t)
    s.check()
    if volume is not None:
        assert s.volume == pytest.approx(volume, rel=1e-9)
    assert validate(v, t).ok  # repairing again changes nothing
    return s


def refusal(v, t, **kw):
    with pytest.raises(SurfaceError) as info:
        repair(v, t, **kw)
    return info.value


def kinds(report):
    return [(f.kind, f.action) for f in report.findings]


# ---------------------------------------------------------------------------------------------
# valid input


def test_valid_cube_has_no_findings_and_is_unchanged():
    r = validate(CUBE_V, CUBE_T)
    assert r.ok and r.repairable and r.findings == []
    assert r.summary() == "no problems found (8 vertices, 12 triangles)"
    v, t, rep = repair(CUBE_V, CUBE_T)
    assert not rep.changed
    np.testing.assert_array_equal(v, CUBE_V)
    np.testing.assert_array_equal(t, CUBE_T)
    np.testing.assert_array_equal(rep.triangle_source, np.arange(12))


def test_report_is_json_safe_and_summary_has_one_line_per_finding():
    v, t = concat((CUBE_V, CUBE_T[:, ::-1]), box(center=(3, 0, 0)))
    t = np.concatenate([t, t[:2], [[0, 0, 1]]])
    _, _, rep = repair(v, t, name="two.stl")
    d = json.loads(json.dumps(rep.to_dict()))
    assert d["name"] == "two.stl" and d["changed"] and d["n_triangles_out"] == 24
    assert [f["kind"] for f in d["findings"]] == rep.kinds
    lines = rep.summary().splitlines()
    assert len(lines) == len(rep.findings) >= 3
    assert all(line.split(": ", 1)[1].startswith("two.stl: ") for line in lines)
    assert all("\n" not in f.message for f in rep.findings)
    json.dumps(validate(v, t).to_dict())


# ---------------------------------------------------------------------------------------------
# malformed input: refused


def test_empty_input_refused():
    err = refusal(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    assert "empty" in str(err)
    assert validate([], []).refused[0].kind == "empty"


def test_fewer_than_four_triangles_refused():
    err = refusal(CUBE_V, CUBE_T[:3])
    assert "only 3 triangles" in str(err) and "at least 4" in str(err)


def test_bad_shapes_refused():
    assert validate(np.zeros((4, 2)), CUBE_T).refused[0].kind == "bad_arrays"
    assert validate(CUBE_V, np.zeros((4, 4), dtype=int)).refused[0].kind == "bad_arrays"
    assert "integers" in str(refusal(CUBE_V, CUBE_T + 0.5))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_coordinates_refused(bad):
    v = CUBE_V.copy()
    v[3, 1] = bad
    err = refusal(v, CUBE_T)
    msg = str(err)
    assert "1 vertex with NaN or infinite coordinates" in msg and "vertex 3" in msg and "used by 4 triangles" in msg
    assert err.report.refused[0].indices == [3]


def test_nonfinite_unused_vertex_is_dropped():
    v = np.concatenate([CUBE_V, [[np.nan, 0.0, 0.0]]])
    r = validate(v, CUBE_T)
    assert r.ok and kinds(r) == [("unused_vertices", "dropped")]
    assert "1 of them with NaN" in r.findings[0].message
    v2, t2, _ = repair(v, CUBE_T)
    assert len(v2) == 8 and np.isfinite(v2).all()


def test_out_of_range_indices_refused():
    t = np.concatenate([CUBE_T, [[0, 1, 99], [-1, 2, 3]]])
    err = refusal(CUBE_V, t)
    assert "2 triangles with vertex indices out of range 0..7" in str(err)
    assert "triangle 12 = (0, 1, 99)" in str(err)
    assert err.report.refused[0].indices == [12, 13]


def test_repeated_index_triangles_dropped():
    t = np.concatenate([CUBE_T[:6], [[0, 0, 1], [2, 5, 2]], CUBE_T[6:]])
    v2, t2, rep = repair(CUBE_V, t)
    (f,) = rep.findings
    assert (f.kind, f.action, f.count, f.indices) == ("repeated_indices", "dropped", 2, [6, 7])
    assert "triangle 6 = (0, 0, 1)" in f.message
    assert canonical(v2, t2) == canonical(CUBE_V, CUBE_T)


# ---------------------------------------------------------------------------------------------
# duplicates and degenerate triangles


def test_duplicate_vertices_merged():
    # vertex 0 duplicated as 8, used by the two triangles of face y = -0.5 ... (a seam)
    v = np.concatenate([CUBE_V, CUBE_V[:1]])
    t = CUBE_T.copy()
    t[4:6][t[4:6] == 0] = 8
    assert Surface(v, t).problems()  # open along the seam
    v2, t2, rep = repair(v, t)
    (f,) = rep.findings
    assert (f.kind, f.action, f.count, f.indices) == ("duplicate_vertices", "merged", 1, [8])
    assert "vertex 8 = vertex 0 at (-0.5, -0.5, -0.5)" in f.message
    assert_valid(v2, t2, 1.0)


def test_near_duplicate_vertices_merged_within_relative_tolerance():
    diag = np.sqrt(3.0)
    for eps, merges in ((0.3 * REL_TOL * diag, True), (1e3 * REL_TOL * diag, False)):
        v = np.concatenate([CUBE_V, CUBE_V[:1] + [eps, 0, 0]])
        t = CUBE_T.copy()
        t[4:6][t[4:6] == 0] = 8
        r = validate(v, t)
        if merges:
            assert kinds(r) == [("near_duplicate_vertices", "merged")]
            assert_valid(*repair(v, t)[:2], 1.0)
        else:  # a real (tiny) gap: the seam stays open
            assert ("holes", "refused") in kinds(r)


def test_degenerate_triangle_dropped():
    vb, tb = box(subdivisions=2)
    lattice = np.round((vb + 0.5) * 2).astype(int)

    def at(*p):
        return int(np.flatnonzero((lattice == p).all(axis=1))[0])

    extra = [[at(0, 0, 0), at(1, 0, 0), at(2, 0, 0)]]  # three collinear vertices on an edge
    v2, t2, rep = repair(vb, np.concatenate([tb, extra]))
    (f,) = rep.findings
    assert (f.kind, f.action, f.count, f.indices) == ("degenerate_triangles", "dropped", 1, [len(tb)])
    assert canonical(v2, t2) == canonical(vb, tb)


def test_degenerate_cap_inside_closed_surface_fixed_by_edge_flip():
    # tetrahedron whose edge (0, 1) carries an extra vertex 4 on one side only: the zero-area
    # triangle (1, 4, 0) closes the surface; dropping it would open a crack
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, 0, 0]], dtype=float)
    t = np.array([[0, 2, 1], [0, 4, 3], [4, 1, 3], [0, 3, 2], [1, 2, 3], [1, 4, 0]])
    Surface(v, t).check()  # closed and oriented; only the zero-area triangle is wrong
    v2, t2, rep = repair(v, t)
    (f,) = rep.findings
    assert (f.kind, f.action, f.count, f.indices) == ("degenerate_caps", "fixed", 1, [5])
    s = assert_valid(v2, t2, 1.0 / 6.0)
    assert s.triangle_areas.min() > 0.1
    assert len(t2) == 6


def test_duplicated_triangles_dropped():
    t = np.concatenate([CUBE_T, CUBE_T[[3, 7]], CUBE_T[[3]]])
    v2, t2, rep = repair(CUBE_V, t)
    (f,) = rep.findings
    assert (f.kind, f.action, f.count) == ("duplicate_triangles", "dropped", 3)
    assert set(f.indices) == {12, 13, 14}
    assert canonical(v2, t2) == canonical(CUBE_V, CUBE_T)


def test_reversed_extra_copy_of_a_face_keeps_one_copy():
    t = np.concatenate([CUBE_T, CUBE_T[:1, ::-1]])
    v2, t2, rep = repair(CUBE_V, t)
    assert kinds(rep) == [("duplicate_triangles", "dropped")]
    assert rep.findings[0].indices == [12]
    assert canonical(v2, t2) == canonical(CUBE_V, CUBE_T)


def test_fin_pair_dropped():
    # a zero-volume fin: the same triangle in both orientations, away from the cube
    v = np.concatenate([CUBE_V, [[2, 2, 2], [3, 2, 2], [2, 3, 2]]])
    t = np.concatenate([CUBE_T, [[8, 9, 10], [8, 10, 9]]])
    v2, t2, rep = repair(v, t)
    assert kinds(rep) == [("fin_triangles", "dropped")]
    assert rep.findings[0].count == 2 and set(rep.findings[0].indices) == {12, 13}
    assert_valid(v2, t2, 1.0)


def test_cubes_glued_face_to_face_lose_the_internal_wall():
    v, t = merged(*concat((CUBE_V, CUBE_T), box(center=(1, 0, 0))))
    v2, t2, rep = repair(v, t)
    assert kinds(rep) == [("fin_triangles", "dropped")]
    assert rep.findings[0].count == 4
    s = assert_valid(v2, t2, 2.0)
    assert s.ntriangles == 20


# ---------------------------------------------------------------------------------------------
# holes


def test_hole_refused_with_size_and_location():
    err = refusal(CUBE_V, CUBE_T[2:])
    msg = str(err)
    assert "surface is open: 1 hole of 4 boundary edges around (-0.5, 0, 0)" in msg
    assert "close_holes=True" in msg
    (f,) = err.report.refused
    assert (f.kind, f.count) == ("holes", 1)
    np.testing.assert_allclose(f.locations[0], [-0.5, 0, 0], atol=1e-12)
    assert sorted(f.indices) == [0, 1, 2, 3]


def test_hole_closed_on_request():
    v2, t2, rep = repair(CUBE_V, CUBE_T[2:], close_holes=True)
    (f,) = rep.findings
    assert (f.kind, f.action, f.count) == ("holes", "fixed", 1)
    assert "4 new triangles and 1 new vertex" in f.message
    assert_valid(v2, t2, 1.0)
    assert len(v2) == 9 and np.allclose(v2[8], [-0.5, 0, 0])
    assert list(rep.triangle_source[-4:]) == [-1] * 4 and rep.vertex_source[-1] == -1


def test_three_edge_hole_closed_with_one_triangle_and_large_holes_left_open():
    vb, tb = box(subdivisions=2)
    v2, t2, rep = repair(vb, tb[1:], close_holes=True)
    assert "1 new triangle and 0 new vertices" in rep.findings[0].message
    assert canonical(v2, t2) == canonical(vb, tb)
    # a 2x2 face missing: 8 boundary edges
    err = refusal(vb, tb[8:], close_holes=True, max_hole_edges=6)
    assert "1 hole of 8 boundary edges" in str(err) and "not closed: 1 larger than max_hole_edges=6" in str(err)
    assert_valid(*repair(vb, tb[8:], close_holes=True, max_hole_edges=8)[:2], 1.0)


def test_several_holes_counted():
    v, t = concat((CUBE_V, CUBE_T[2:]), (CUBE_V + 3, CUBE_T[[0, 1, 2, 3, 4, 5, 8, 9, 10, 11]]))
    err = refusal(v, t)
    assert "2 holes with 8 boundary edges (4, 4 edges)" in str(err)
    assert err.report.refused[0].count == 2


# ---------------------------------------------------------------------------------------------
# non-manifold edges and vertices


def two_cubes_sharing_an_edge():
    return merged(*concat((CUBE_V, CUBE_T), box(center=(1, 1, 0))))


def test_nonmanifold_edge_split_into_two_cubes():
    v, t = two_cubes_sharing_an_edge()
    assert len(v) == 14 and "not edge-manifold" in Surface(v, t).problems()[0]
    v2, t2, rep = repair(v, t)
    assert kinds(rep) == [("nonmanifold_edges", "fixed"), ("shells", "noted")]
    f = rep.findings[0]
    assert f.count == 1 and "(4 triangles in 2 sheets)" in f.message and "at (0.5, 0.5, 0)" in f.message
    assert (rep.n_solids, rep.n_cavities) == (2, 0)
    s = assert_valid(v2, t2, 2.0)
    assert len(v2) == 16
    # each cube is its own shell of volume 1
    from core.solids import shell_labels, signed_volumes

    lab = shell_labels(s.triangles, s.nvertices)
    np.testing.assert_allclose(signed_volumes(s.vertices, s.triangles, lab), [1.0, 1.0])


def test_inverted_cubes_sharing_an_edge_split_the_same_way():
    # the material pairing of the 4 triangles assumes outward triangles; inverted, the other
    # pairing is the one that separates the sheets, and both cubes are flipped afterwards
    v, t = two_cubes_sharing_an_edge()
    v2, t2, rep = repair(v, t[:, ::-1])
    assert kinds(rep) == [("nonmanifold_edges", "fixed"), ("inverted_shells", "flipped"), ("shells", "noted")]
    v1, t1, _ = repair(v, t)
    assert canonical(v2, t2) == canonical(v1, t1)


def test_nonmanifold_edge_refused_without_splitting():
    v, t = two_cubes_sharing_an_edge()
    err = refusal(v, t, split_nonmanifold=False)
    assert "not edge-manifold: 1 edge" in str(err) and "at (0.5, 0.5, 0)" in str(err)


def test_nonmanifold_edge_with_three_triangles_refused():
    v = np.concatenate([CUBE_V, [[1.5, 1.5, 0.0]]])
    t = np.concatenate([CUBE_T, [[6, 7, 8]]])  # a flap on the edge (6, 7)
    err = refusal(v, t)
    msg = str(err)
    assert "not edge-manifold: 1 edge shared by more than 2 triangles (up to 3)" in msg
    assert "odd number" in msg and "edge (6, 7) with 3 triangles at (0.5, 0.5, 0)" in msg
    assert {f.kind for f in err.report.refused} == {"nonmanifold_edges", "holes"}


def test_nonmanifold_vertex_split():
    v, t = merged(*concat((CUBE_V, CUBE_T), box(center=(1, 1, 1))))
    assert len(v) == 15
    v2, t2, rep = repair(v, t)
    assert kinds(rep) == [("nonmanifold_vertices", "fixed"), ("shells", "noted")]
    assert "vertex 7 with 2 fans at (0.5, 0.5, 0.5)" in rep.findings[0].message
    assert_valid(v2, t2, 2.0)
    assert len(v2) == 16
    err = refusal(v, t, split_nonmanifold=False)
    assert "not vertex-manifold" in str(err)


def test_split_surfaces_stay_valid_when_given_again():
    # the split copies are identical coordinates on purpose: re-validating must not flag them
    for v, t in (two_cubes_sharing_an_edge(), merged(*concat((CUBE_V, CUBE_T), box(center=(1, 1, 1))))):
        v2, t2, _ = repair(v, t)
        r = validate(v2, t2)
        assert r.ok and kinds(r) == [("shells", "noted")]
        v3, t3, _ = repair(v2, t2)
        assert canonical(v3, t3) == canonical(v2, t2)


# ---------------------------------------------------------------------------------------------
# orientation and shells


def test_flipped_triangles_fixed():
    t = CUBE_T.copy()
    t[[0, 5, 9]] = t[[0, 5, 9]][:, ::-1]
    v2, t2, rep = repair(CUBE_V, t)
    (f,) = rep.findings
    assert (f.kind, f.action, f.count, sorted(f.indices)) == ("inconsistent_orientation", "flipped", 3, [0, 5, 9])
    np.testing.assert_array_equal(t2, CUBE_T[:, ::-1][:, ::-1])


def test_inverted_cube_flipped():
    v2, t2, rep = repair(CUBE_V, CUBE_T[:, ::-1])
    (f,) = rep.findings
    assert (f.kind, f.action) == ("inverted_shells", "flipped")
    assert "signed volume -1 < 0" in f.message and "flipped all 12 triangles" in f.message
    np.testing.assert_array_equal(t2, CUBE_T)


def test_many_flipped_triangles_and_inverted_at_once():
    v, t = icosphere(1.0, 2)
    rng = np.random.default_rng(0)
    t = t[:, ::-1].copy()
    flip = rng.choice(len(t), 60, replace=False)
    t[flip] = t[flip][:, ::-1]
    v2, t2, rep = repair(v, t)
    assert kinds(rep) == [("inconsistent_orientation", "flipped"), ("inverted_shells", "flipped")]
    assert rep.findings[0].count == 60
    np.testing.assert_array_equal(t2, icosphere(1.0, 2)[1])


def test_nonorientable_strip_refused():
    # Moebius strip: open and non-orientable
    n = 12
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rows = []
    for w in (-0.3, 0.3):
        rows.append(np.stack([(1 + w * np.cos(a / 2)) * np.cos(a), (1 + w * np.cos(a / 2)) * np.sin(a), w * np.sin(a / 2)], 1))
    v = np.concatenate(rows)
    i = np.arange(n)
    j = (i + 1) % n
    lo, hi = i, i + n
    lo2 = np.where(j == 0, n, j)  # the ends are glued with a half twist
    hi2 = np.where(j == 0, 0, j + n)
    t = np.concatenate([np.stack([lo, lo2, hi2], 1), np.stack([lo, hi2, hi], 1)])
    err = refusal(v, t)
    assert "not orientable" in str(err)


def test_nested_spheres_keep_the_inner_shell_inward():
    v, t = nested_spheres(subdivisions=2)
    r = validate(v, t)
    assert r.ok and kinds(r) == [("shells", "noted")]
    assert (r.n_shells, r.n_solids, r.n_cavities) == (2, 1, 1)
    assert "1 solid and 1 cavity" in r.findings[0].message
    v2, t2, rep = repair(v, t)
    np.testing.assert_array_equal(t2, t)


def test_nested_spheres_inner_shell_given_outward_is_flipped_inward():
    v, t = nested_spheres(subdivisions=2)
    outer = len(icosphere(1.0, 2)[1])
    t_out = t.copy()
    t_out[outer:] = t_out[outer:, ::-1]  # inner shell outward: both shells now "solids"
    v2, t2, rep = repair(v, t_out)
    assert kinds(rep) == [("inverted_shells", "flipped"), ("shells", "noted")]
    assert "1 made to face into a cavity" in rep.findings[0].message
    np.testing.assert_array_equal(t2, t)
    # and everything inverted: both flipped back
    v3, t3, rep = repair(v, t[:, ::-1])
    assert rep.findings[0].count == 2
    np.testing.assert_array_equal(t3, t)


def test_ball_inside_a_cavity_is_a_solid_again():
    # sphere in a hollow shell, every shell given outward: depth 0 and 2 outward, depth 1 inward
    v, t = concat(icosphere(3.0, 1), icosphere(2.0, 1), icosphere(1.0, 1))
    v2, t2, rep = repair(v, t)
    assert (rep.n_shells, rep.n_solids, rep.n_cavities) == (3, 2, 1)
    s = assert_valid(v2, t2)
    m = len(icosphere(1.0, 1)[1])
    np.testing.assert_array_equal(t2[m:2 * m], t[m:2 * m, ::-1])
    np.testing.assert_array_equal(t2[2 * m:], t[2 * m:])
    assert s.volume == pytest.approx(Surface(*icosphere(3.0, 1)).volume - Surface(*icosphere(2.0, 1)).volume
                                     + Surface(*icosphere(1.0, 1)).volume)


def test_disjoint_solids_are_fine():
    v, t = two_spheres(subdivisions=2)
    r = validate(v, t)
    assert r.ok and (r.n_solids, r.n_cavities) == (2, 0)


def test_zero_volume_shell_refused():
    # a closed "pillow" of two coincident triangulations of the same square, different diagonals
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
    t = np.array([[0, 1, 2], [0, 2, 3], [1, 0, 3], [1, 3, 2]])
    r = validate(v, t)
    assert not r.repairable
    assert {"zero_volume_shells", "self_intersections"} <= {f.kind for f in r.refused}


# ---------------------------------------------------------------------------------------------
# self-intersections


def test_overlapping_cubes_refused_with_location():
    v, t = concat((CUBE_V, CUBE_T), box(center=(0.5, 0.5, 0.5)))
    err = refusal(v, t)
    msg = str(err)
    assert "surface self-intersects: 18 intersecting triangle pairs, e.g. triangles 2 and 16 at (0.5, 0, 0)" in msg
    (f,) = err.report.refused
    assert f.kind == "self_intersections" and f.count == 18 and len(f.locations) == 3
    for p in f.locations:  # every sample point lies on both cubes' surfaces
        p = np.asarray(p)
        assert np.isclose(np.abs(p).max(), 0.5) and np.isclose(np.abs(p - 0.5).max(), 0.5)


def test_self_intersection_pair_tests():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.5, 0.5, 0.5], [0.5, 0.5, -0.5], [0.3, 0.3, 0.2], [0.3, 0.3, 0.9]])
    # sharing vertex 0: (0, 3, 4) cuts (0, 1, 2) along x = y; (0, 5, 6) stays above it
    assert find_self_intersections(v, [[0, 1, 2], [0, 3, 4]]).pairs.tolist() == [[0, 1]]
    assert len(find_self_intersections(v, [[0, 1, 2], [0, 5, 6]])) == 0
    # sharing an edge: folded flat onto each other -> hit; at a right angle -> none
    w = np.array([[0, 0, 0], [1, 0, 0], [0.3, 0.5, 0], [0.6, 0.4, 0], [0.5, 0, 1]], dtype=float)
    assert len(find_self_intersections(w, [[0, 1, 2], [1, 0, 3]])) == 1
    assert len(find_self_intersections(w, [[0, 1, 2], [1, 0, 4]])) == 0
    # no shared vertex: coplanar overlap -> hit; a gap of 1e-9 -> none; crossing -> hit
    u = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, 0], [1.2, 0.2, 0], [0.2, 1.2, 0]], dtype=float)
    assert len(find_self_intersections(u, [[0, 1, 2], [3, 4, 5]])) == 1
    u[3:, 2] = 1e-9
    assert len(find_self_intersections(u, [[0, 1, 2], [3, 4, 5]])) == 0
    c = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, -1], [0.2, 0.2, 1], [0.9, 0.9, 0]], dtype=float)
    res = find_self_intersections(c, [[0, 1, 2], [3, 4, 5]])
    assert len(res) == 1 and abs(res.points[0, 2]) < 1e-12
    # vertex ids: two triangles touching at a point with different indices but the same id
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0], [-1, 0, 0], [0, 0, 1]], dtype=float)
    assert len(find_self_intersections(p, [[0, 1, 2], [3, 4, 5]])) == 1
    assert len(find_self_intersections(p, [[0, 1, 2], [3, 4, 5]], vertex_ids=[0, 1, 2, 0, 4, 5])) == 0


def test_pushed_in_vertex_self_intersection_refused():
    v, t = icosphere(1.0, 1)
    v = v.copy()
    v[0] = -1.5 * v[0]  # pushed through the sphere: its fan crosses the far side
    err = refusal(v, t)
    assert "self-intersects" in str(err)


def test_every_refusal_is_listed():
    v, t = concat((CUBE_V, CUBE_T[2:]), box(center=(5.5, 0.5, 0.5)), box(center=(6, 1, 1)))
    err = refusal(v, t)
    assert [f.kind for f in err.report.refused] == ["holes", "self_intersections"]
    assert "surface is open" in str(err) and "; surface self-intersects" in str(err)


# ---------------------------------------------------------------------------------------------
# scale and translation


def _cases():
    vb, tb = box(subdivisions=2)
    vn, tn = nested_spheres(subdivisions=1)
    outer = len(icosphere(1.0, 1)[1])
    tn = tn.copy()
    tn[outer:] = tn[outer:, ::-1]
    dup_v = np.concatenate([CUBE_V, CUBE_V[:1]])
    dup_t = CUBE_T.copy()
    dup_t[4:6][dup_t[4:6] == 0] = 8
    dup_t = np.concatenate([dup_t, dup_t[:2], [[0, 0, 1]]])
    return {
        "hole": (dict(close_holes=True), CUBE_V, CUBE_T[2:]),
        "inverted": ({}, CUBE_V, CUBE_T[:, ::-1]),
        "nested": ({}, vn, tn),
        "edge": ({}, *two_cubes_sharing_an_edge()),
        "duplicates": ({}, dup_v, dup_t),
        "degenerate": ({}, vb, np.concatenate([tb, [[0, 1, 2]], tb[:1, ::-1]])),
        "overlap": ({}, *concat((CUBE_V, CUBE_T), box(center=(0.5, 0.5, 0.5)))),
    }


def _outcome(v, t, **kw):
    try:
        v2, t2, rep = repair(v, t, **kw)
    except SurfaceError as exc:
        v2, t2, rep = None, None, exc.report
    key = [(f.kind, f.action, f.count, f.indices, f.index_kind) for f in rep.findings]
    return key, rep, v2, t2


@pytest.mark.parametrize("case", list(_cases()))
@pytest.mark.parametrize("scale, shift", [(1e-6, 0.0), (1e6, 0.0), (1.0, 1e6), (1e-3, -1e3)])
def test_same_result_up_to_scale_and_translation(case, scale, shift):
    kw, v, t = _cases()[case]
    key0, rep0, v0, t0 = _outcome(v, t, **kw)
    key1, rep1, v1, t1 = _outcome(v * scale + shift, t, **kw)
    assert key1 == key0
    for f0, f1 in zip(rep0.findings, rep1.findings):
        if f0.locations:
            np.testing.assert_allclose(np.asarray(f1.locations), np.asarray(f0.locations) * scale + shift,
                                       rtol=1e-9, atol=1e-9 * scale)
    if t0 is not None:
        np.testing.assert_array_equal(t1, t0)
        np.testing.assert_allclose(v1, v0 * scale + shift, rtol=1e-12, atol=1e-12 * scale)


@pytest.mark.parametrize("scale", [1e-6, 1e6])
def test_near_duplicates_same_up_to_scale(scale):
    v = np.concatenate([CUBE_V, CUBE_V[:1] + [1e-13, 0, 0]])
    t = CUBE_T.copy()
    t[4:6][t[4:6] == 0] = 8
    key0, _, v0, t0 = _outcome(v, t)
    key1, _, v1, t1 = _outcome(v * scale, t)
    assert key0 == key1 and key0[0][0] == "near_duplicate_vertices"
    np.testing.assert_array_equal(t0, t1)
    np.testing.assert_allclose(v1, v0 * scale, rtol=1e-15)


# ---------------------------------------------------------------------------------------------
# thin regions and chaining


def test_thin_regions():
    slab_v, slab_t = box(size=(1.0, 1.0, 0.02), subdivisions=(4, 4, 1))
    regions = thin_regions(slab_v, slab_t, 0.05)
    assert regions and all(th == pytest.approx(0.02) for _, th in regions)
    assert all(len(loc) == 3 for loc, _ in regions)
    assert thin_regions(CUBE_V, CUBE_T, 0.05) == []
    r = validate(slab_v, slab_t, finest_cell=0.05)
    assert r.ok and r.by_kind("thin_regions")[0].action == "noted"
    assert "thinner than the finest cell 0.05" in r.by_kind("thin_regions")[0].message


def test_repaired_surface_chains_into_a_checked_surface():
    v, t = two_cubes_sharing_an_edge()
    s, rep = repaired_surface(v, t, name="cubes.obj")
    assert isinstance(s, Surface) and s.name == "cubes.obj"
    s.check()
    assert rep.findings[0].message.startswith("cubes.obj: split 1 non-manifold edge")
    with pytest.raises(HexMeshError, match="^holes.raw: surface is open"):
        repaired_surface(CUBE_V, CUBE_T[2:], name="holes.raw")
    s, _ = repaired_surface(CUBE_V, CUBE_T[2:], close_holes=True)
    assert s.is_valid


def test_repaired_surface_meshes():
    from core.pipeline import generate
    from core.settings import Settings

    v, t = merged(*concat((CUBE_V, CUBE_T[:, ::-1]), box(center=(1, 1, 1))))
    s, _ = repaired_surface(v, t)
    res = generate(s, Settings(stage="octree", cell_size=0.25))
    assert res.report["n_hexes"] > 0


def test_shared_sphere_in_shell(surfaces_dir):
    from core.exchange import read_surface_arrays

    v, t = read_surface_arrays(surfaces_dir / "sphereInShell_tri.raw")
    r = validate(v, t)
    # the file has three concentric shells, all outward; the middle one bounds the cavity
    assert (r.n_shells, r.n_solids, r.n_cavities) == (3, 2, 1)
    assert r.repairable and [f.kind for f in r.findings if f.action != "noted"] == ["inverted_shells"]
    assert "1 made to face into a cavity" in r.by_kind("inverted_shells")[0].message


# ---------------------------------------------------------------------------------------------
# property: whatever is done to a valid surface, repair refuses cleanly or returns a valid one

_BASES = [
    (CUBE_V, CUBE_T),
    box(subdivisions=2),
    icosphere(1.0, 1),
    nested_spheres(subdivisions=1),
    two_cubes_sharing_an_edge(),
]


def _damage(v, t, ops):
    v, t = v.copy(), t.copy()
    for op, a, b in ops:
        m, n = len(t), len(v)
        i, j = int(a * m) % m, int(b * n) % n
        if op == "delete":
            t = np.delete(t, i, axis=0)
        elif op == "flip":
            t[i] = t[i, ::-1]
        elif op == "duplicate":
            t = np.concatenate([t, t[i:i + 1]])
        elif op == "reverse_copy":
            t = np.concatenate([t, t[i:i + 1, ::-1]])
        elif op == "invert":
            t = t[:, ::-1].copy()
        elif op == "repeat_index":
            t[i, 0] = t[i, 1]
        elif op == "collapse":
            t[t == j] = int(b * 7919) % n
        elif op == "seam":
            v = np.concatenate([v, v[j:j + 1]])
            sel = np.flatnonzero((t == j).any(axis=1))[::2]
            tt = t[sel]
            tt[tt == j] = n
            t[sel] = tt
        elif op == "move":
            v[j] = v[j] + (np.array([1.0, -0.7, 0.3]) * [1e-14, 1e-3, 0.4][int(a * 3) % 3])
        elif op == "overlap":
            v = np.concatenate([v, v + [0.5, 0.25, 0.0]])
            t = np.concatenate([t, t + n])
    return v, t


@settings(max_examples=60, deadline=5000, derandomize=True, database=None)
@given(
    base=st.integers(0, len(_BASES) - 1),
    ops=st.lists(
        st.tuples(
            st.sampled_from(["delete", "flip", "duplicate", "reverse_copy", "invert", "repeat_index", "collapse",
                             "seam", "move", "overlap"]),
            st.floats(0, 1, exclude_max=True),
            st.floats(0, 1, exclude_max=True),
        ),
        min_size=1,
        max_size=4,
    ),
    close=st.booleans(),
    scale=st.sampled_from([1.0, 1e-6, 1e6]),
    shift=st.sampled_from([0.0, 1e6]),
)
def test_damaged_surfaces_are_refused_or_repaired_to_valid(base, ops, close, scale, shift):
    v, t = _damage(*_BASES[base], ops)
    v = v * scale + shift
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            v2, t2, rep = repair(v, t, close_holes=close)
        except SurfaceError as exc:
            assert exc.report.refused and str(exc).startswith(exc.report.refused[0].message)
            return
        again = validate(v2, t2)
    assert again.ok, again.summary()
    Surface(v2, t2).check()


def test_candidate_chunks_are_bounded_and_complete():
    from core.self_intersection import candidate_pair_chunks, candidate_pairs

    v, t = icosphere(1.0, 4)
    whole = candidate_pairs(v, t)
    chunks = list(candidate_pair_chunks(v, t, max_chunk=500))
    assert len(chunks) > 10 and max(len(c) for c in chunks) <= 500 + 200  # cut per query point
    joined = np.concatenate(chunks)
    assert np.all(joined[:, 0] < joined[:, 1])
    assert sorted(map(tuple, joined.tolist())) == sorted(map(tuple, whole.tolist()))
    assert len(np.unique(joined, axis=0)) == len(joined)  # each pair once


def test_a_surface_tangled_all_over_is_searched_in_bounded_time_and_memory():
    # a sphere shaken by a third of its radius: thousands of crossings; the search stops early
    v, t = icosphere(1.0, 4)
    shaken = v + np.random.default_rng(0).normal(scale=0.3, size=v.shape)
    full = find_self_intersections(shaken, t)
    assert full.complete and len(full) > 2000
    early = find_self_intersections(shaken, t, max_found=500)
    assert not early.complete and 500 <= len(early) < len(full) and early.n_candidates < full.n_candidates
    assert set(map(tuple, early.pairs.tolist())) <= set(map(tuple, full.pairs.tolist()))
    capped = find_self_intersections(v, t, max_candidates=1000)
    assert not capped.complete and len(capped) == 0
    from core.repair import MAX_SELF_INTERSECTIONS

    mild = v + np.random.default_rng(1).normal(scale=0.02, size=v.shape)  # a few crossings: counted exactly
    exact = find_self_intersections(mild, t)
    assert exact.complete and 0 < len(exact) < 500
    assert f"{len(exact)} intersecting triangle pair" in validate(mild, t).summary()
    # the tangled one: validation stops past the limit (at the end of a search chunk) and says so
    summary = validate(shaken, t).summary()
    stopped = re.search(r"self-intersects: at least ([\d,]+) intersecting triangle pairs \(the search stopped there\)",
                        summary)
    assert stopped, summary
    assert MAX_SELF_INTERSECTIONS <= int(stopped.group(1).replace(",", "")) < len(full)


def test_too_many_overlapping_triangles_to_check_is_refused(monkeypatch):
    import core.self_intersection as si

    v, t = icosphere(1.0, 3)
    monkeypatch.setattr(si, "MAX_CANDIDATES", 100)
    with pytest.raises(SurfaceError, match="could not be checked for self-intersections: its triangles overlap too"):
        repaired_surface(v, t)
