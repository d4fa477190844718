"""Laplacian relaxation of the outer layers of a hex mesh (before the optimiser).

Pillowing a staircase core puts buffer hexes on the risers of the steps almost perpendicular
to the surface, so many start flat or inverted. A few plain (Jacobi) Laplacian iterations over
the nodes within ``depth`` edge-layers of the surface spread the deformation inward: interior
nodes move to the mean of their hex-edge neighbours, surface nodes to the mean of their
surface neighbours and back onto the surface (``project``). It is not monotone, which is why
it runs only a few iterations and the optimiser (:mod:`.optimize`) follows with accept-only
moves. Units: input units throughout.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from .topology import HEX_EDGES
from .unique import unique


def edge_graph(edges: np.ndarray, n: int) -> csr_matrix:
    """Symmetric (n, n) adjacency of the node pairs ``edges`` (k, 2), each edge once."""
    e = np.sort(np.asarray(edges, dtype=np.int64), axis=1)
    key = unique(e[:, 0] * n + e[:, 1])  # the rows' lexicographic order
    e = np.stack([key // n, key % n], axis=1)
    data = np.ones(2 * e.shape[0])
    return csr_matrix((data, (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))


def hex_edge_graph(hexes: np.ndarray, n: int) -> csr_matrix:
    """Node adjacency through the 12 hex edges."""
    return edge_graph(hexes[:, HEX_EDGES].reshape(-1, 2), n)


def quad_edge_graph(quads: np.ndarray, n: int) -> csr_matrix:
    """Node adjacency through the edges of a quad surface."""
    return edge_graph(np.stack([quads, np.roll(quads, -1, axis=1)], axis=-1).reshape(-1, 2), n)


def node_depth(graph: csr_matrix, sources: np.ndarray) -> np.ndarray:
    """(n,) edge-count distance from the nearest source node (inf if unreachable)."""
    if sources.size == 0:
        return np.full(graph.shape[0], np.inf)
    unweighted = graph.copy()
    unweighted.data[:] = 1.0
    return dijkstra(unweighted, directed=False, indices=sources, unweighted=True, min_only=True)


def relax_outer_layers(points, hexes, surface_nodes, surface_quads, project, iterations=5, lam=0.5, depth=3):
    """Jacobi Laplacian on nodes within ``depth`` layers of the surface; returns new points."""
    n = points.shape[0]
    graph = hex_edge_graph(hexes, n)
    sgraph = quad_edge_graph(surface_quads, n)
    deg = np.asarray(graph.sum(axis=1)).ravel()
    sdeg = np.asarray(sgraph.sum(axis=1)).ravel()
    d = node_depth(graph, np.flatnonzero(surface_nodes))
    inner = np.flatnonzero((d <= depth) & ~surface_nodes & (deg > 0))
    outer = np.flatnonzero(surface_nodes & (sdeg > 0))
    p = np.array(points, dtype=np.float64, copy=True)
    for _ in range(iterations):
        mean = (graph @ p) / np.maximum(deg, 1)[:, None]
        smean = (sgraph @ p) / np.maximum(sdeg, 1)[:, None]
        new_inner = p[inner] + lam * (mean[inner] - p[inner])
        new_outer = project(p[outer] + lam * (smean[outer] - p[outer]))
        p[inner] = new_inner
        p[outer] = new_outer
    return p
