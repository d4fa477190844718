"""Re-cut of the core at the worst near-surface spot of a finished mesh.

After the optimiser has stalled, the minimum scaled Jacobian often sits in ONE spot of buffer
hexes standing on a jagged piece of the core boundary (a notch of the octree staircase: the
core quads are tilted against the surface and the buffer hexes there are sheared). The
optimiser cannot change that topology. Adding the cleared dual hexes that share a face with
the core hexes under the buffer hexes of the worst spot (the hexes within ``SPOT_BAND`` of the
minimum connected to the minimum's hex) fills the notch; the final stage then runs again
from the clearing result and the better mesh is kept (see :mod:`.final`).

Measured (default density, first re-cut, whole final stage re-run): bunny 0.543 -> 0.573,
fertility 0.574 -> 0.606, glass2 0.603 -> 0.582 (the first mesh is kept). Deleting those core hexes instead (a carve) was
worse in both cases tried: an untangling failure on the bunny, glass2 0.603 -> 0.424; so only
additions are made.

Conventions: hex node order VTK_HEXAHEDRON; the finished mesh lists the ``n_core`` core hexes
first, then the buffer hex of every core boundary quad in the order of
:func:`.topology.boundary_quads` of the core hexes.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from .topology import HEX_FACES, group_rows
from .unique import unique

#: hexes within this of the minimum SJ form the worst spot
SPOT_BAND = 0.005


def low_spots(sj, hexes, band=SPOT_BAND):
    """``(low, label)``: the hexes with SJ below ``min + band`` and the spot (connected
    component through shared nodes, within that set) of each."""
    sj = np.asarray(sj, dtype=np.float64)
    hexes = np.asarray(hexes, dtype=np.int64)
    if sj.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    low = np.flatnonzero(sj < sj.min() + band)
    nodes, local = unique(hexes[low].ravel(), return_inverse=True)
    n = len(low)
    incidence = csr_matrix((np.ones(8 * n), (np.repeat(np.arange(n), 8), local)), shape=(n, len(nodes)))
    _, label = connected_components(incidence @ incidence.T, directed=False)
    return low, label


def worst_spot(sj, hexes, band=SPOT_BAND):
    """The hexes of the worst spot: those within ``band`` of the minimum SJ that are connected
    (through shared nodes, within that set) to the hex of the minimum. Sorted indices."""
    low, label = low_spots(sj, hexes, band)
    if low.size == 0:
        return low
    first = int(np.argmin(np.asarray(sj)[low]))
    return low[label == label[first]]


def worst_buffer_owners(sj, hexes, n_core, quad_owner, band=SPOT_BAND):
    """Core hexes (indices < ``n_core``) under the buffer hexes of the worst spot.

    ``sj`` (n_core + B,) per-hex scaled Jacobian of the finished mesh ``hexes``; ``quad_owner``
    (B,) the core hex of each buffer hex's boundary quad. Empty when the worst spot has no
    buffer hex.
    """
    spot = worst_spot(sj, hexes, band)
    buffer = spot[spot >= n_core] - n_core
    return unique(np.asarray(quad_owner, dtype=np.int64)[buffer])


def face_neighbours_outside(dual_hexes, kept, hexes_of_interest):
    """Dual hexes not in ``kept`` that share a face with one of ``hexes_of_interest``.

    ``dual_hexes`` (N, 8) int64; ``kept`` (N,) bool; ``hexes_of_interest`` indices into
    ``dual_hexes``. Returns sorted unique indices.
    """
    dual_hexes = np.asarray(dual_hexes, dtype=np.int64)
    kept = np.asarray(kept, dtype=bool)
    interest = unique(np.asarray(hexes_of_interest, dtype=np.int64))
    outside = np.flatnonzero(~kept)
    if interest.size == 0 or outside.size == 0:
        return np.zeros(0, dtype=np.int64)
    faces_in = np.sort(dual_hexes[interest][:, HEX_FACES].reshape(-1, 4), axis=1)
    faces_out = np.sort(dual_hexes[outside][:, HEX_FACES].reshape(-1, 4), axis=1)
    group, _ = group_rows(np.concatenate([faces_in, faces_out]))
    wanted = np.zeros(group.max() + 1, dtype=bool)
    wanted[group[: len(faces_in)]] = True
    hit = wanted[group[len(faces_in):]].reshape(-1, 6).any(axis=1)
    return outside[hit]


def recut_additions(sj, hexes, n_core, quad_owner, core_dual_index, dual_hexes, kept, band=SPOT_BAND):
    """Dual hexes to add to the core so that the worst near-surface spot is re-cut.

    ``core_dual_index`` (n_core,) the dual hex of every core hex; ``kept`` (N,) bool the dual
    hexes of the core. Returns sorted dual hex indices (empty: nothing to re-cut, e.g. the worst
    spot lies inside the core).
    """
    owners = worst_buffer_owners(sj, hexes, n_core, quad_owner, band)
    if owners.size == 0:
        return np.zeros(0, dtype=np.int64)
    return face_neighbours_outside(dual_hexes, kept, np.asarray(core_dual_index, dtype=np.int64)[owners])


__all__ = ["SPOT_BAND", "low_spots", "worst_spot", "worst_buffer_owners", "face_neighbours_outside", "recut_additions"]
