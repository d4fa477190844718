"""Last resort for a finished mesh that still has inverted hexes: untangle them off the surface.

The optimiser keeps surface nodes on the surface. Where a surface has spikes sharper than the
cells, two surface nodes of a buffer hex can land on the same spike and no position on the
surface makes the hex valid (fuzzing: a 642-vertex sphere with +-30% random radial noise at
resolution 14 kept 1-2 inverted buffer hexes, min SJ -0.31, whatever the budget). A solver
rejects such a mesh outright, so :func:`untangle_off_surface` runs the untangling of
:mod:`.untangle` once more around the inverted hexes with every node free, surface nodes
included (none is projected back): on that input 2 inverted hexes became valid in 0.3 s, the
mesh's min SJ 0.050, with nodes moved by at most 0.05 input units (1.2% of the diagonal).

The mesh is valid afterwards but leaves the surface there; the report says how far (the
largest distance of a moved surface node from the surface, input units) and where, and the
final stage's deviation is measured on the result. Nothing changes on a mesh without inverted
hexes, and the result is kept only when it has fewer of them.
"""

from __future__ import annotations

import numpy as np

from .quality import scaled_jacobian
from .untangle import untangle_rounds

#: hexes below this scaled Jacobian are the untangling's bad set (the inverted ones, and those
#: so flat that rounding decides their sign)
RESCUE_BAD_SJ = 1e-9
#: hex rings around them whose nodes move
RESCUE_RINGS = 1


def untangle_off_surface(points, hexes, surface_nodes, closest_points, fixed=None, cancel=None):
    """``(points, report)``: ``points`` (V, 3) input units with the inverted hexes of ``hexes``
    (VTK order) untangled, every node within ``RESCUE_RINGS`` hex rings of them free to move
    (``surface_nodes`` (V,) bool are not kept on the surface); ``closest_points(p (n, 3)) ->
    (n, 3)`` on the surface measures how far the moved surface nodes end up; ``fixed`` (V,)
    bool nodes never move (None: none); ``cancel()`` is polled as by the untangling.

    ``report`` is None when no hex is inverted; else ``n_inverted_before`` / ``_after``,
    ``accepted`` (fewer inverted hexes: the points returned are the new ones, else the input),
    ``n_moved_nodes``, ``n_moved_surface_nodes``, ``max_surface_offset`` (input units) and
    ``where`` (the moved surface node farthest from the surface).
    """
    points = np.asarray(points, dtype=np.float64)
    sj = scaled_jacobian(points, hexes)
    n_before = int(np.count_nonzero(sj <= 0))
    if n_before == 0:
        return points, None
    free_everywhere = np.zeros(points.shape[0], dtype=bool)  # no node is held on the surface
    p, _ = untangle_rounds(points, hexes, free_everywhere, lambda q: (q, np.zeros_like(q)),
                           fixed=fixed, cancel=cancel, bad_sj=RESCUE_BAD_SJ, rings=RESCUE_RINGS)
    n_after = int(np.count_nonzero(scaled_jacobian(p, hexes) <= 0))
    report = {"n_inverted_before": n_before, "n_inverted_after": n_before, "accepted": False,
              "n_moved_nodes": 0, "n_moved_surface_nodes": 0, "max_surface_offset": 0.0, "where": None}
    if n_after >= n_before:
        return points, report
    moved = np.any(p != points, axis=1)
    moved_surface = np.flatnonzero(moved & np.asarray(surface_nodes, dtype=bool))
    report.update(n_inverted_after=n_after, accepted=True, n_moved_nodes=int(np.count_nonzero(moved)),
                  n_moved_surface_nodes=int(moved_surface.size))
    if moved_surface.size:
        offset = np.linalg.norm(p[moved_surface] - closest_points(p[moved_surface]), axis=1)
        k = int(np.argmax(offset))
        report.update(max_surface_offset=float(offset[k]), where=[float(x) for x in p[moved_surface[k]]])
    return p, report
