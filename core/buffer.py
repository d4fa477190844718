"""Buffer layer: one new hex per core boundary quad, reaching out to the surface.

Every core boundary vertex ``b`` gets one duplicate ``b'`` on the surface (shared by all
boundary quads around ``b``). For an outward-oriented boundary quad ``(q0, q1, q2, q3)``
(:func:`.topology.boundary_quads`) the buffer hex is ``(q0, q1, q2, q3, q0', q1', q2', q3')``
in VTK order: its bottom face is the core quad, whose right-hand normal points into the buffer
hex, and its top face lies on the surface.

Placement of ``b'``: its closest surface point when that point lies in front of the core
boundary (within ``FRONT_ANGLE`` of the vertex's smoothed outward normal ``n_b``); otherwise
the first surface hit of the ray ``b + t n_b``. The globally closest point can lie *behind*
the core boundary (across a thin part, or inside a concave fold), which would start the
buffer hex inverted; the ray keeps it on the correct side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .restriction import corner_normals
from .topology import boundary_quads
from .unique import unique, unique_rows

FRONT_ANGLE_COS = 0.5  # 60 degrees
NORMAL_SMOOTHING_STEPS = 3


@dataclass
class BufferLayer:
    points: np.ndarray  # (V + S, 3) core points followed by the S surface duplicates
    hexes: np.ndarray  # (H + B, 8) core hexes followed by the B buffer hexes
    surface_nodes: np.ndarray  # (V + S,) bool, True for the duplicates
    core_boundary_nodes: np.ndarray  # (V + S,) bool, True for the duplicated core vertices
    buffer_hexes: np.ndarray  # (H + B,) bool
    partner: np.ndarray  # (S,) core vertex of each duplicate
    n_ray_placed: int = 0
    quad_owner: np.ndarray | None = None  # (B,) core hex of each buffer hex's core quad


def smoothed_vertex_normals(points, quads, vertices, steps=NORMAL_SMOOTHING_STEPS):
    """(len(vertices),3) unit outward normals of the boundary vertices (quad-surface averaged)."""
    from scipy.sparse import csr_matrix

    v, n, _, _ = corner_normals(points, quads)
    local = np.searchsorted(vertices, v)
    normal = np.zeros((vertices.size, 3))
    np.add.at(normal, local, n)
    e = np.sort(np.stack([quads, np.roll(quads, -1, axis=1)], axis=-1).reshape(-1, 2), axis=1)
    e = unique_rows(e)
    a, b = np.searchsorted(vertices, e[:, 0]), np.searchsorted(vertices, e[:, 1])
    adj = csr_matrix((np.ones(2 * a.size), (np.r_[a, b], np.r_[b, a])), shape=(vertices.size,) * 2)
    for _ in range(steps):
        normal = normal + adj @ normal
        normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
    return normal / np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]


def place_on_surface(points, quads, boundary, closest, cast):
    """Surface positions for the boundary vertices; returns ``(positions, n_ray_placed)``.

    ``closest(p) -> (n,3)`` closest surface points; ``cast(origins, directions, t_max) -> (n,)``
    first hit distances along the rays (inf where none).
    """
    b = points[boundary]
    c = closest(b)
    n = smoothed_vertex_normals(points, quads, boundary)
    gap = c - b
    dist = np.linalg.norm(gap, axis=1)
    front = np.einsum("ij,ij->i", gap, n) >= FRONT_ANGLE_COS * dist
    back = np.flatnonzero(~front)
    if back.size and cast is not None:
        t = cast(b[back], n[back], 4.0 * dist[back] + 1e-12)
        hit = np.isfinite(t)
        c[back[hit]] = b[back[hit]] + t[hit, None] * n[back[hit]]
        return c, int(hit.sum())
    return c, 0


def add_buffer_layer(points: np.ndarray, hexes: np.ndarray, closest, cast=None) -> BufferLayer:
    """Append the buffer layer (see module docstring for the placement)."""
    quads, owner = boundary_quads(hexes)
    boundary = unique(quads)
    n = points.shape[0]
    dup = np.full(n, -1, dtype=np.int64)
    dup[boundary] = n + np.arange(boundary.size)
    placed, n_ray = place_on_surface(points, quads, boundary, closest, cast)
    new_points = np.concatenate([points, placed])
    buffer = np.concatenate([quads, dup[quads]], axis=1)
    all_hexes = np.concatenate([hexes, buffer])
    surface_nodes = np.zeros(new_points.shape[0], dtype=bool)
    surface_nodes[n:] = True
    core_boundary = np.zeros(new_points.shape[0], dtype=bool)
    core_boundary[boundary] = True
    is_buffer = np.zeros(all_hexes.shape[0], dtype=bool)
    is_buffer[hexes.shape[0]:] = True
    return BufferLayer(new_points, all_hexes, surface_nodes, core_boundary, is_buffer, boundary, n_ray, owner)
