"""The state the repair steps share, with its bookkeeping (findings, triangle and vertex maps).

Every tolerance is relative to the bounding-box diagonal D of the vertices used by triangles
(``REL_TOL``), or the resolution of the coordinates if coarser: see :func:`.inputs.normalise`.
"""

from __future__ import annotations

import numpy as np

from .messages import INDICES, SAMPLES
from .report import Finding


#: Relative tolerance (times the bounding-box diagonal) for near-duplicate vertices,
#: zero-area triangles and touching self-intersections.
REL_TOL = 1e-12


class Stop(Exception):
    """Analysis cannot continue (index-level problems)."""


class RepairState:
    """The surface being repaired and what was found so far.

    ``v`` (n, 3) vertices in model units, ``x`` the same normalised (``(v - centre) / scale``),
    ``t`` (m, 3) triangles, ``tri_src`` / ``vert_src`` the input index of every triangle / vertex
    (-1: created by repair), ``findings`` the :class:`.report.Finding` list. The steps
    (:func:`core.repair._steps`) read and replace these arrays in turn.
    """

    def __init__(self, vertices, triangles, name, close_holes, max_hole_edges, split_nonmanifold, finest_cell):
        self.name = name
        self.pre = f"{name}: " if name else ""
        self.close_holes = bool(close_holes)
        self.max_hole_edges = int(max_hole_edges)
        self.split_nonmanifold = bool(split_nonmanifold)
        self.finest_cell = None if finest_cell is None else float(finest_cell)
        self.findings = []
        self.raw_vertices = vertices
        self.raw_triangles = triangles
        self.n_in = 0
        self.m_in = 0
        self.n_shells = self.n_solids = self.n_cavities = 0
        self.corner_src = None  # input vertex of every corner, from merging to splitting

    def add(self, kind, action, count, message, locations=(), indices=(), index_kind=""):
        locs = [np.asarray(p, dtype=np.float64).tolist() for p in locations][:SAMPLES]
        self.findings.append(
            Finding(kind, action, int(count), self.pre + message, locs, [int(i) for i in indices][:INDICES], index_kind)
        )

    def refuse(self, kind, count, message, locations=(), indices=(), index_kind="", stop=False):
        self.add(kind, "refused", count, message, locations, indices, index_kind)
        if stop:
            raise Stop

    def to_model(self, x):
        """Normalised coordinates -> model units."""
        return x * self.scale + self.centre

    def tri_point(self, f):
        """Centroid of current triangles f (model units)."""
        return self.v[self.t[f]].mean(axis=1)

    def tri_label(self, f):
        s = int(self.tri_src[f])
        return f"triangle {s}" if s >= 0 else "a hole-filling triangle"

    def keep_triangles(self, keep):
        self.t = self.t[keep]
        self.tri_src = self.tri_src[keep]
        if self.corner_src is not None:
            self.corner_src = self.corner_src[keep]

    def flip_rows(self, mask):
        """Reverse the orientation of the triangles in ``mask`` (and of their corner data)."""
        t = self.t.copy()
        t[mask] = t[mask][:, ::-1]
        self.t = t
        if self.corner_src is not None:
            cs = self.corner_src.copy()
            cs[mask] = cs[mask][:, ::-1]
            self.corner_src = cs

    def pair_label(self, f, g):
        a, b = int(self.tri_src[f]), int(self.tri_src[g])
        if a >= 0 and b >= 0:
            return f"triangles {a} and {b}"
        if a < 0 and b < 0:
            return "two hole-filling triangles"
        return f"triangle {max(a, b)} and a hole-filling triangle"

    def remap_vertices(self, new_index, nnew):
        """Vertex i becomes new_index[i] (-1: removed); the lowest old index of each new vertex
        represents it (its coordinates and source are kept)."""
        old = np.flatnonzero(new_index >= 0)
        rep = np.full(nnew, len(new_index), dtype=np.int64)
        np.minimum.at(rep, new_index[old], old)
        self.v = self.v[rep]
        self.x = self.x[rep]
        self.vert_src = self.vert_src[rep]
        self.geo = self.geo[rep]
        self.pid = self.pid[rep]
        self.t = new_index[self.t]

    def compact(self):
        used = np.zeros(len(self.v), dtype=bool)
        used[self.t.reshape(-1)] = True
        if used.all():
            return 0
        new_index = np.where(used, np.cumsum(used) - 1, -1)
        self.remap_vertices(new_index, int(used.sum()))
        return int((~used).sum())

    def result_arrays(self):
        return np.ascontiguousarray(self.v, dtype=np.float64), np.ascontiguousarray(self.t, dtype=np.int64)
