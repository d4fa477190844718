"""Solids of a surface: shells (triangle components), cavities and which solid a point is in.

A *shell* is a connected component of the triangle mesh. A shell with positive signed volume
(outward normals) is an outer boundary; one with negative volume is a cavity, assigned to the
smallest outer shell that contains it. A *solid* is an outer shell with its cavities.

Solids are identified by their outer shell's id (:func:`solid_of_shell`) and numbered
``0 .. n_solids - 1`` in the order of those ids (:func:`solid_numbers`): shell ids follow the
first triangle of each shell in the input, so solid 0 is the one whose boundary comes first.
"""

from __future__ import annotations

import numpy as np


def shell_labels(triangles: np.ndarray, n_vertices: int) -> np.ndarray:
    """(m,) shell id of each triangle (components connected through shared vertices)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    t = np.asarray(triangles, dtype=np.int64)
    rows = np.repeat(np.arange(t.shape[0]), 3)
    inc = coo_matrix((np.ones(rows.size), (rows, t.ravel())), shape=(t.shape[0], n_vertices)).tocsr()
    _, labels = connected_components(inc @ inc.T, directed=False)
    return labels


def signed_volumes(vertices, triangles, labels) -> np.ndarray:
    """Signed volume per shell (positive when its normals point outward)."""
    v = vertices[triangles]
    six_vol = np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2]))
    return np.bincount(labels, weights=six_vol, minlength=labels.max() + 1) / 6.0


def solid_volumes(vertices, triangles, tri_shell, shell_solid) -> np.ndarray:
    """(n_solids,) enclosed volume of every solid (its outer shell's minus its cavities'), by
    solid number (:func:`solid_numbers`), input units cubed. Computed about the bounding-box
    centre (no cancellation for a model far from the origin)."""
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    shell = signed_volumes(vertices - centre, triangles, tri_shell)
    numbers = solid_numbers(shell_solid)
    return np.bincount(numbers, weights=shell, minlength=int(numbers.max()) + 1)


def mesh_volumes(points, hexes, solid, n_solids) -> np.ndarray:
    """(n_solids,) volume of every solid's hexes (``solid`` (H,) 0-based numbers), input units
    cubed: the volume inside their boundary quads (outward, each split into two triangles),
    about the points' bounding-box centre."""
    from .topology import boundary_quads

    if hexes.shape[0] == 0:
        return np.zeros(n_solids)
    quads, owner = boundary_quads(hexes)
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    q = points[quads] - centre  # (B, 4, 3)
    six = (np.einsum("ij,ij->i", q[:, 0], np.cross(q[:, 1], q[:, 2]))
           + np.einsum("ij,ij->i", q[:, 0], np.cross(q[:, 2], q[:, 3])))
    return np.bincount(np.asarray(solid)[owner], weights=six, minlength=n_solids) / 6.0


def solid_numbers(shell_solid) -> np.ndarray:
    """(n_shells,) 0-based number of the solid of every shell (``shell_solid`` from
    :func:`solid_of_shell`): solids numbered in the order of their outer shells' ids."""
    shell_solid = np.asarray(shell_solid, dtype=np.int64)
    return np.searchsorted(np.unique(shell_solid), shell_solid)


def component_solids(comp, hexes, depth, positions, dist, shell_solid, tri_shell):
    """``(first, solid)`` per connected component of ``hexes`` (``comp`` (H,) labels
    ``0 .. n - 1``): ``first`` (n,) a hex of each component (the one holding its deepest node),
    ``solid`` (n,) the solid id (:func:`solid_of_shell`) of the surface triangle closest to that
    node. ``depth`` (V,) signed distance per node (positive inside; ``-inf`` where unknown, never
    chosen while a component has a known node), ``positions`` (V, 3) input units, ``dist`` a
    :class:`.distance.TriangleSurfaceDistance` of the surface."""
    hex_depth = depth[hexes].max(axis=1)
    order = np.lexsort((-hex_depth, comp))
    first = order[np.r_[True, comp[order][1:] != comp[order][:-1]]]
    probe = hexes[first, np.argmax(depth[hexes[first]], axis=1)]
    _, _, tri, _ = dist.closest_points(positions[probe])
    return first, shell_solid[tri_shell[tri]]


def solid_of_shell(vertices, triangles) -> tuple[np.ndarray, np.ndarray]:
    """``(triangle_shell (m,), shell_solid (n_shells,))``: solid id of every shell."""
    from .distance import winding_number

    labels = shell_labels(triangles, vertices.shape[0])
    vol = signed_volumes(vertices, triangles, labels)
    n_shells = vol.size
    solid = np.arange(n_shells)
    outer = np.flatnonzero(vol > 0)
    for cav in np.flatnonzero(vol <= 0):
        probe = vertices[triangles[np.flatnonzero(labels == cav)[0], 0]][None, :]
        best, best_vol = cav, np.inf
        for o in outer:
            w = winding_number(vertices, triangles[labels == o], probe)[0]
            if w > 0.5 and vol[o] < best_vol:
                best, best_vol = o, vol[o]
        solid[cav] = best
    return labels, solid
