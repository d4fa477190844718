"""The template-geometry measurement (``tools/template_family.py``, docs/method-choices.md, "Template geometry").

Its family must reproduce the bundled templates at the authors' parameters, and a re-placement
within it must keep the dual mesh conforming with the same vertices: the numbers there rest
on both.
"""

import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tools"))

import template_family as tf  # noqa: E402
from core import templates  # noqa: E402
from core.dual import build_dual  # noqa: E402
from core.topology import conformity  # noqa: E402
from test_octree import random_octree  # noqa: E402

RE_PLACED = {"delta": 0.0651, "e": -0.0745, "a": 0.0953, "b": 0.0581, "c": 0.3054}


def test_the_family_at_the_authors_parameters_is_the_bundled_data():
    bundled = json.loads(templates.DATA.read_text(encoding="utf-8"))
    assert tf.family(**tf.AUTHORS) == bundled


def test_the_authors_templates_have_the_minimum_the_readme_names():
    sj, er, per = tf.quality(tf.family(**tf.AUTHORS))
    assert round(float(sj.min()), 4) == 0.4331 and per["face"] == 0.4331 and per["t4"] == 0.5074
    assert round(float(er.max()), 1) == 5.1
    sj, _, _ = tf.quality(tf.family(**RE_PLACED))
    assert round(float(sj.min()), 4) == 0.4805


def _dual_with(data, octree):
    with tf.installed(data):
        return build_dual(octree)


#: graded random octrees whose dual meshes hold every template kind between them
SEEDS = range(6)


def test_a_re_placement_in_the_family_keeps_the_dual_mesh_conforming():
    kinds = set()
    for seed in SEEDS:
        octree = random_octree(seed, max_level=6, n_seeds=4 + seed)
        base = _dual_with(tf.family(**tf.AUTHORS), octree)
        moved = _dual_with(tf.family(**RE_PLACED), octree)
        kinds |= set(np.unique(base.kind).tolist())
        assert conformity(moved.hexes).ok, seed
        # the same vertices, merged the same way (numbered in another order: they are sorted by
        # position): one vertex permutation maps the hexes onto each other
        assert moved.points_q.shape == base.points_q.shape, seed
        perm = np.full(base.points_q.shape[0], -1)
        perm[base.hexes.ravel()] = moved.hexes.ravel()
        assert np.array_equal(perm[base.hexes], moved.hexes), seed
        assert np.array_equal(np.sort(perm), np.arange(perm.size)), seed
        assert not np.array_equal(np.sort(moved.points_q, axis=0), np.sort(base.points_q, axis=0))
    assert {2, 3, 4, 5, 6} <= kinds  # face, strip, concave, concave_alt and convex templates


def test_a_ring_height_off_the_family_splits_shared_points():
    grew = []
    for seed in SEEDS:
        octree = random_octree(seed, max_level=6, n_seeds=4 + seed)
        base = _dual_with(tf.family(**tf.AUTHORS), octree)
        off = _dual_with(tf.family(h=1.2, **tf.AUTHORS), octree)
        grew.append(off.points_q.shape[0] - base.points_q.shape[0])
    assert min(grew) >= 0 and max(grew) > 0, grew  # ring points no longer shared somewhere
