"""Two-sided Hausdorff distance between a hex mesh's boundary and the input surface.

Both directions are sampled densely and measured exactly against the other side:
* mesh -> surface: every boundary vertex, quad centre and edge midpoint, against the surface;
* surface -> mesh: every surface vertex, triangle centroid and edge midpoint, against the
  boundary quads split into two triangles each.
Distances are in input units; ``*_rel`` values are divided by the surface's bbox diagonal.
"""

from __future__ import annotations

import numpy as np

from .distance import TriangleSurfaceDistance
from .topology import boundary_quads
from .unique import unique, unique_rows


def face_samples(points, faces):
    """``(n, 3)`` sample points of a polygon set (triangles or quads, ``faces`` (m, k)): its
    used vertices, face centres and unique edge midpoints, in ``points``' units."""
    centres = points[faces].mean(axis=1)
    e = np.sort(np.stack([faces, np.roll(faces, -1, axis=1)], axis=-1).reshape(-1, 2), axis=1)
    e = unique_rows(e)
    mids = 0.5 * (points[e[:, 0]] + points[e[:, 1]])
    used = points[unique(faces)]
    return np.concatenate([used, centres, mids])


def surface_to_boundary(points, hexes, surface_vertices, surface_triangles, quads=None):
    """``(samples (n, 3), distances (n,))``: the surface samples (vertices, triangle centroids,
    edge midpoints) and their unsigned distance to the mesh boundary (its quads split into two
    triangles each), input units. ``quads``: the boundary quads of ``hexes`` when known."""
    if quads is None:
        quads, _ = boundary_quads(hexes)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    samples = face_samples(surface_vertices, surface_triangles)
    return samples, TriangleSurfaceDistance(points, tris).closest_points(samples)[0]


def two_sided_distances(points, hexes, surface_vertices, surface_triangles, surface_index=None, quads=None):
    """``(samples (n, 3), distances (n,), n_mesh)``, input units: first the mesh boundary's
    samples (:func:`face_samples` of its quads) with their unsigned distance to the surface
    (``surface_index``, a :class:`.distance.TriangleSurfaceDistance` of it, built when None),
    then the surface's samples with their distance to the boundary; ``n_mesh`` is the number of
    boundary samples. ``distances.max()`` is the two-sided Hausdorff distance. ``quads``: the
    boundary quads of ``hexes`` when the caller knows them (any order and orientation; found
    from ``hexes`` when None: 0.4 s of a 3 s measurement at 200k hexes)."""
    if quads is None:
        quads, _ = boundary_quads(hexes)
    surf = surface_index or TriangleSurfaceDistance(surface_vertices, surface_triangles)
    mesh_samples = face_samples(points, quads)
    to_surface = surf.closest_points(mesh_samples)[0]
    surface_samples, to_mesh = surface_to_boundary(points, hexes, surface_vertices, surface_triangles, quads)
    return (np.concatenate([mesh_samples, surface_samples]), np.concatenate([to_surface, to_mesh]),
            mesh_samples.shape[0])


def hausdorff(points, hexes, surface_vertices, surface_triangles, surface_index=None) -> dict:
    """``{"max", "mean", "mesh_to_surface_max", "surface_to_mesh_max", "max_rel", "mean_rel"}``."""
    _, both, n_mesh = two_sided_distances(points, hexes, surface_vertices, surface_triangles, surface_index)
    diag = float(np.linalg.norm(surface_vertices.max(axis=0) - surface_vertices.min(axis=0)))
    out = {
        "max": float(both.max()),
        "mean": float(both.mean()),
        "mesh_to_surface_max": float(both[:n_mesh].max()),
        "surface_to_mesh_max": float(both[n_mesh:].max()),
    }
    out["max_rel"] = out["max"] / diag
    out["mean_rel"] = out["mean"] / diag
    return out


def deviation_summary(distances, diagonal, bound_rel):
    """The ``deviation`` report of a mesh (the final stage's, :func:`core.reoptimize`'s, a
    cage's): ``max`` (input units) of the two-sided ``distances`` (:func:`two_sided_distances`),
    ``max_rel`` and ``mean_rel`` (shares of the surface's bounding-box ``diagonal``) and
    ``bound_rel`` (the ``max_deviation`` it is compared with)."""
    worst = float(distances.max()) if distances.size else 0.0
    return {"max": worst, "max_rel": worst / diagonal,
            "mean_rel": float(distances.mean()) / diagonal if distances.size else 0.0, "bound_rel": bound_rel}
