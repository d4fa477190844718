"""core.triangle_box: exact triangle / cube overlap (separating axes, a shortcut for triangles inside)."""

import itertools

import numpy as np

from core.triangle_box import triangles_overlap_cubes


def separating_axes_reference(c, h, v0, v1, v2):
    """All 13 separating axes on every pair (Akenine-Moeller), pair by pair."""
    out = []
    for ci, hi, p0, p1, p2 in zip(c, h, v0, v1, v2):
        tri = np.array([p0, p1, p2]) - ci
        edges = [tri[1] - tri[0], tri[2] - tri[1], tri[0] - tri[2]]
        axes = list(np.eye(3)) + [np.cross(edges[0], edges[1])]
        axes += [np.cross(u, e) for u, e in itertools.product(np.eye(3), edges)]
        separated = False
        for ax in axes:
            proj = tri @ ax
            r = hi * np.abs(ax).sum()
            if proj.min() > r or proj.max() < -r:
                separated = True
                break
        out.append(not separated)
    return np.array(out)


def test_random_pairs_agree_with_all_separating_axes():
    rng = np.random.default_rng(11)
    n = 3000
    centres = rng.uniform(-2, 2, (n, 3))
    half = rng.uniform(0.2, 1.5, n)
    scale = rng.choice([0.05, 0.5, 2.0], n)[:, None]  # inside, straddling, large triangles
    tri = [centres + rng.uniform(-2, 2, (n, 3)) + scale * rng.normal(size=(n, 3)) for _ in range(3)]
    got = triangles_overlap_cubes(centres, half, *tri)
    ref = separating_axes_reference(centres, half, *tri)
    assert np.array_equal(got, ref)
    assert 0.2 < got.mean() < 0.8


def test_inside_touching_and_separated_triangles():
    c = np.zeros((1, 3))
    h = 1.0

    def overlaps(*tri):
        return bool(triangles_overlap_cubes(c, h, *[np.array([v], dtype=float) for v in tri])[0])

    assert overlaps((0.1, 0.1, 0.1), (0.2, 0.1, 0.1), (0.1, 0.3, 0.2))  # inside
    assert overlaps((-1, -1, -1), (1, -1, -1), (1, 1, 1))  # corners on the cube's corners (inside, touching)
    assert overlaps((1, 0, 0), (3, 0, 0), (3, 1, 0))  # touches a face
    assert overlaps((-3, 0, 0), (3, 0.1, 0), (0, 3, 0.2))  # crosses the cube, no corner inside
    assert not overlaps((1.01, 0, 0), (3, 0, 0), (3, 1, 0))  # beside a face
    # bounding boxes overlap, separated by the triangle's plane (x + y + z = 3.2)
    assert not overlaps((3.2, 0, 0), (0, 3.2, 0), (0, 0, 3.2))
    # bounding boxes overlap and the plane cuts the cube, separated by an edge x axis
    assert not overlaps((2.5, 0.0, -1.0), (0.0, 2.5, -1.0), (0.0, 2.5, 1.0))
