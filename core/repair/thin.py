"""Regions thinner than the finest cell, where meshing will lose material (a note, not a repair).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..unique import unique
from .messages import SAMPLES, fmt, plural


def thin_regions(vertices, triangles, finest_cell):
    """Regions thinner than ``finest_cell`` (model units), where meshing will lose material.

    Uses :func:`core.thickness.triangle_thickness` (wall thickness or gap width along the
    triangle normals, up to ``finest_cell``) on a valid (closed, outward) surface. Triangles
    thinner than ``finest_cell`` are grouped into regions (connected through shared vertices);
    returns a list of ``(location (x, y, z) tuple, thickness float)``, one per region, thinnest
    first, the location being the centroid of the region's thinnest triangle.
    """
    from ..thickness import triangle_thickness

    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    h = float(finest_cell)
    if not h > 0 or len(t) == 0:
        return []
    th = triangle_thickness(v, t, h)
    thin = np.flatnonzero(th < h)
    if thin.size == 0:
        return []
    tt = t[thin]
    used, local = unique(tt.reshape(-1), return_inverse=True)
    local = local.reshape(-1, 3)
    k = thin.size
    rows = np.repeat(np.arange(k), 3)
    inc = coo_matrix((np.ones(3 * k), (rows, local.reshape(-1))), shape=(k, used.size)).tocsr()
    _, lab = connected_components(inc @ inc.T, directed=False)
    order = np.lexsort((th[thin], lab))
    first = np.r_[True, lab[order][1:] != lab[order][:-1]]
    rep = order[first]  # thinnest triangle of each region
    thick = th[thin[rep]]
    loc = v[t[thin[rep]]].mean(axis=1)
    srt = np.argsort(thick, kind="stable")
    return [(tuple(float(c) for c in loc[i]), float(thick[i])) for i in srt]


def note_thin_regions(state):
    """A ``thin_regions`` note (not a repair) listing where the surface is thinner than
    ``state.finest_cell`` (model units)."""
    regions = thin_regions(state.v, state.t, state.finest_cell)
    if regions:
        locs = [r[0] for r in regions]
        state.add(
            "thin_regions", "noted", len(regions),
            f"{plural(len(regions), 'region')} thinner than the finest cell {state.finest_cell:.6g} will lose "
            f"material, e.g. thickness {regions[0][1]:.3g} at {fmt(regions[0][0])}",
            locations=locs[:SAMPLES],
        )
