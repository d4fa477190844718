"""Where a finished mesh is too far from the surface: its deviation and the octree leaves to split.

The deviation is the two-sided distance :mod:`.hausdorff` measures (mesh boundary -> surface
at the boundary vertices, quad centres and edge midpoints; surface -> boundary at the surface
vertices, triangle centroids and edge midpoints, against the boundary quads split into two
triangles), unsigned, in input units. Where a sample is farther than a threshold, the leaf of
the octree holding it is split (:func:`core.octree.split_leaves`): a finer buffer layer there
follows the surface more closely. The samples beyond the bound sit where the boundary quads
cut across a fillet or a crease between their nodes (eight at default density: the rounded
rims of its flat faces, 0.60% of the diagonal from quads of 0.03 units on a 0.05 radius).
"""

from __future__ import annotations

import numpy as np

from .hausdorff import two_sided_distances
from .spot_refinement import leaves_containing
from .unique import unique


def surface_diagonal(surface) -> float:
    """Length of the surface's bounding-box diagonal, input units (the unit of ``*_rel``)."""
    v = surface.vertices
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def deviation_samples(points, hexes, surface, surface_index, quads=None):
    """``(samples (n, 3), distances (n,))`` of both directions, input units: the mesh
    boundary's samples with their distance to the surface (``surface_index``, a
    :class:`.distance.TriangleSurfaceDistance` of ``surface``), then the surface's samples with
    their distance to the mesh boundary. ``distances.max()`` is the two-sided Hausdorff
    distance :func:`core.hausdorff.hausdorff` reports. ``quads``: the mesh's boundary quads
    when known (a final-stage mesh's: the outer faces of its buffer hexes)."""
    samples, distances, _ = two_sided_distances(points, hexes, surface.vertices, surface.triangles,
                                                surface_index, quads=quads)
    return samples, distances


def far_leaves(octree, samples, distances, threshold) -> np.ndarray:
    """Sorted unique leaves of ``octree`` holding a sample (input units) farther than
    ``threshold`` (input units); leaves at the deepest level (they cannot split) and samples
    outside the octree are left out."""
    far = np.asarray(samples)[np.asarray(distances) > threshold]
    if far.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    leaves = leaves_containing(octree, octree.frame.to_grid(far))
    leaves = unique(leaves[leaves >= 0])
    return leaves[octree.leaf_level[leaves] < octree.frame.max_level]
