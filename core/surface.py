"""Indexed closed triangle surfaces and their validity checks.

Conventions
-----------
* ``vertices``: float64 (n, 3), in the model's length unit (whatever the input file used).
* ``triangles``: int64 (m, 3), 0-based vertex indices. A triangle ``(a, b, c)`` has the normal
  ``(b - a) x (c - a)`` (right-hand rule); a valid surface is oriented *outward*, so its signed
  volume is positive.
* Half-edge ``h`` (0 <= h < 3m) belongs to triangle ``h // 3`` and runs from corner ``h % 3``
  to corner ``(h + 1) % 3``.
* Edges are undirected, stored as sorted pairs ``(lo, hi)``, sorted lexicographically.

The checks are small module-level functions (``find_*`` / ``count_*``) so that repair code can
reuse them; :meth:`Surface.problems` runs them in order of importance and :meth:`Surface.check`
raises :class:`~core.errors.SurfaceError` with the result.
"""

from functools import cached_property

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .errors import SurfaceError
from .unique import unique

__all__ = [
    "Surface",
    "merge_identical_vertices",
    "find_nonfinite_vertices",
    "find_out_of_range_triangles",
    "find_repeated_index_triangles",
    "count_boundary_loops",
]


#: the bounding-box diagonals (input units) the mesher computes with: its quality measures take
#: products of three squared edge lengths (the sixth power of a length), which overflow or
#: underflow far outside this range (wrong scaled Jacobians from about 1e50 and 1e-50 on)
MIN_DIAGONAL = 1e-30
MAX_DIAGONAL = 1e30


def _fmt_point(p):
    return "(" + ", ".join(f"{float(c):.6g}" for c in p) + ")"


def _plural(n, word, plural=None):
    return f"{n} {word if n == 1 else (plural or word + 's')}"


# ---------------------------------------------------------------------------------------------
def triangle_arrays(vertices, triangles):
    """``(vertices, triangles)`` as contiguous float64 (n, 3) and int64 (m, 3) arrays (copies only
    when needed); ValueError on other shapes. For functions that take raw arrays."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    t = np.ascontiguousarray(triangles, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError("vertices must have shape (n, 3)")
    if t.ndim != 2 or t.shape[1] != 3:
        raise ValueError("triangles must have shape (m, 3)")
    return v, t


def merge_identical_vertices(points):
    """Merge bitwise-identical rows of a float (N, 3) array (``-0.0`` equals ``0.0``).

    Returns ``(unique, inverse)``: ``unique`` holds the distinct rows in order of first
    appearance and ``unique[inverse] == points``. NaN rows are never merged.
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n == 0:
        return points.reshape(0, 3).copy(), np.zeros(0, dtype=np.int64)
    p = points + 0.0  # turns -0.0 into +0.0
    order = np.lexsort(p.T[::-1])
    s = p[order]
    new_group = np.ones(n, dtype=bool)
    new_group[1:] = np.any(s[1:] != s[:-1], axis=1)
    group_of_sorted = np.cumsum(new_group) - 1
    group = np.empty(n, dtype=np.int64)
    group[order] = group_of_sorted
    ngroups = int(group_of_sorted[-1]) + 1
    # lexsort is stable, so the first sorted member of a group is its first appearance
    first = order[new_group]
    # renumber groups by first appearance
    rank_order = np.argsort(first, kind="stable")
    rank = np.empty(ngroups, dtype=np.int64)
    rank[rank_order] = np.arange(ngroups, dtype=np.int64)
    return points[first[rank_order]].copy(), rank[group]


# ---------------------------------------------------------------------------------------------
# index-level checks (work on raw arrays, before any connectivity is built)


def find_nonfinite_vertices(vertices):
    """Indices of vertices with a NaN or infinite coordinate."""
    return np.flatnonzero(~np.all(np.isfinite(vertices), axis=1))


def find_out_of_range_triangles(triangles, nvertices):
    """Indices of triangles referencing a vertex index outside ``0 .. nvertices - 1``."""
    return np.flatnonzero(np.any((triangles < 0) | (triangles >= nvertices), axis=1))


def find_repeated_index_triangles(triangles):
    """Indices of triangles that use the same vertex index twice (degenerate by construction)."""
    t = triangles
    return np.flatnonzero((t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 2] == t[:, 0]))


def count_boundary_loops(boundary_edges, nvertices):
    """Number of holes: connected components of the graph formed by the boundary edges (E, 2)."""
    if len(boundary_edges) == 0:
        return 0
    used, local = unique(boundary_edges.ravel(), return_inverse=True)
    local = local.reshape(-1, 2)
    k = len(used)
    graph = coo_matrix((np.ones(len(local)), (local[:, 0], local[:, 1])), shape=(k, k))
    ncomp, _ = connected_components(graph, directed=False)
    return int(ncomp)


# ---------------------------------------------------------------------------------------------


class Surface:
    """A triangle surface ``(vertices, triangles)``; see the module docstring for conventions.

    The arrays are made read-only because derived quantities are cached. ``name`` (usually the
    file name) prefixes error messages. ``merged_vertices`` / ``dropped_vertices`` count what
    :meth:`from_arrays` removed and ``vertex_map`` maps each input vertex to its new index
    (-1 for a dropped vertex).
    """

    def __init__(self, vertices, triangles, name=None):
        v = np.array(vertices, dtype=np.float64, copy=True)
        t = np.array(triangles, copy=True)
        if v.size == 0:
            v = v.reshape(0, 3)
        if t.size == 0:
            t = t.reshape(0, 3)
        if v.ndim != 2 or v.shape[1] != 3:
            raise SurfaceError(f"{self._prefix(name)}vertices must be an (n, 3) array, got shape {v.shape}")
        if t.ndim != 2 or t.shape[1] != 3:
            raise SurfaceError(f"{self._prefix(name)}triangles must be an (m, 3) array, got shape {t.shape}")
        if t.size and not np.issubdtype(t.dtype, np.integer):
            if not np.all(np.isfinite(t)) or np.any(t != np.round(t)):
                raise SurfaceError(f"{self._prefix(name)}triangle indices must be integers")
        t = t.astype(np.int64)
        v.flags.writeable = False
        t.flags.writeable = False
        self.vertices = v
        self.triangles = t
        self.name = name
        self.merged_vertices = 0
        self.dropped_vertices = 0
        self.vertex_map = np.arange(len(v), dtype=np.int64)

    @staticmethod
    def _prefix(name):
        return f"{name}: " if name else ""

    def __repr__(self):
        label = f" {self.name!r}" if self.name else ""
        return f"<Surface{label}: {len(self.vertices)} vertices, {len(self.triangles)} triangles>"

    # -----------------------------------------------------------------------------------------
    @classmethod
    def from_arrays(cls, vertices, triangles, merge_duplicates=True, drop_unused=True, name=None):
        """Build a surface, merging bitwise-identical vertices and dropping unreferenced ones.

        Triangles are remapped; the kept vertices stay in their original relative order (a
        merged group is represented by its first occurrence). Raises SurfaceError if a triangle
        index is out of range (remapping would be meaningless).
        """
        s = cls(vertices, triangles, name=name)
        v, t = s.vertices, s.triangles
        n = len(v)
        bad = find_out_of_range_triangles(t, n)
        if bad.size:
            raise SurfaceError(s._out_of_range_message(bad))
        vmap = np.arange(n, dtype=np.int64)
        merged = dropped = 0
        if merge_duplicates and n:
            uniq, inverse = merge_identical_vertices(v)
            merged = n - len(uniq)
            if merged:
                vmap = inverse
                v = uniq
                t = inverse[t]
        if drop_unused and len(v):
            used = np.zeros(len(v), dtype=bool)
            used[t.ravel()] = True
            dropped = int(len(v) - np.count_nonzero(used))
            if dropped:
                new_index = np.cumsum(used) - 1
                new_index[~used] = -1
                v = v[used]
                t = new_index[t]
                vmap = new_index[vmap]
        out = cls(v, t, name=name)
        out.merged_vertices = int(merged)
        out.dropped_vertices = int(dropped)
        out.vertex_map = vmap
        return out

    # -----------------------------------------------------------------------------------------
    # connectivity
    @property
    def nvertices(self):
        return len(self.vertices)

    @property
    def ntriangles(self):
        return len(self.triangles)

    @cached_property
    def halfedges(self):
        """(3m, 2) directed half-edges ``(from, to)``; row ``h`` belongs to triangle ``h // 3``."""
        t = self.triangles
        return np.stack([t, t[:, [1, 2, 0]]], axis=2).reshape(-1, 2)

    @cached_property
    def _edge_table(self):
        h = self.halfedges
        lo = np.minimum(h[:, 0], h[:, 1])
        hi = np.maximum(h[:, 0], h[:, 1])
        n = max(self.nvertices, 1)
        key = lo * n + hi
        ukey, inverse, counts = unique(key, return_inverse=True, return_counts=True)
        edges = np.stack([ukey // n, ukey % n], axis=1)
        return edges, inverse.reshape(-1), counts

    @cached_property
    def edges(self):
        """(E, 2) unique undirected edges, each sorted ``lo < hi``, rows sorted."""
        return self._edge_table[0]

    @cached_property
    def halfedge_edge(self):
        """(3m,) index into :attr:`edges` of every half-edge."""
        return self._edge_table[1]

    @cached_property
    def edge_face_counts(self):
        """(E,) number of triangles using each edge (1 = boundary, 2 = manifold, >2 = non-manifold)."""
        return self._edge_table[2]

    @cached_property
    def edge_halfedges(self):
        """(E, 2) the first two half-edges of each edge (ascending), -1 where the edge has only one."""
        e = self.halfedge_edge
        counts = self.edge_face_counts
        order = np.argsort(e, kind="stable")
        starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
        out = np.full((len(counts), 2), -1, dtype=np.int64)
        out[:, 0] = order[starts]
        two = counts >= 2
        out[two, 1] = order[starts[two] + 1]
        return out

    @cached_property
    def edge_faces(self):
        """(E, 2) triangles on each edge: both for manifold edges, ``(f, -1)`` for boundary edges,
        the first two (lowest half-edge index) for non-manifold edges."""
        he = self.edge_halfedges
        return np.where(he >= 0, he // 3, -1)

    @cached_property
    def face_adjacency(self):
        """(K, 2) pairs ``(f, g)``, f < g, of triangles sharing a manifold edge (2 faces)."""
        ef = self.edge_faces[self.edge_face_counts == 2]
        return np.sort(ef, axis=1)

    @cached_property
    def face_adjacency_edges(self):
        """(K,) the edge index of each row of :attr:`face_adjacency`."""
        return np.flatnonzero(self.edge_face_counts == 2)

    # -----------------------------------------------------------------------------------------
    # geometry
    @cached_property
    def _cross(self):
        v, t = self.vertices, self.triangles
        a = v[t[:, 0]]
        return np.cross(v[t[:, 1]] - a, v[t[:, 2]] - a)

    @cached_property
    def triangle_areas(self):
        """(m,) triangle areas (length unit squared)."""
        return 0.5 * np.linalg.norm(self._cross, axis=1)

    @cached_property
    def triangle_normals(self):
        """(m, 3) unit normals by the right-hand rule; zero for zero-area triangles."""
        c = self._cross
        ln = np.linalg.norm(c, axis=1, keepdims=True)
        return np.divide(c, ln, out=np.zeros_like(c), where=ln > 0)

    @cached_property
    def bbox(self):
        """(2, 3) ``[min, max]`` corner of the axis-aligned bounding box of the referenced vertices."""
        if self.ntriangles == 0:
            return np.zeros((2, 3)) if self.nvertices == 0 else np.stack([self.vertices.min(0), self.vertices.max(0)])
        used = self.vertices[unique(self.triangles)]
        return np.stack([used.min(axis=0), used.max(axis=0)])

    @cached_property
    def diagonal(self):
        """Length of the bounding-box diagonal."""
        return float(np.linalg.norm(self.bbox[1] - self.bbox[0]))

    @cached_property
    def area(self):
        """Total surface area."""
        return float(self.triangle_areas.sum())

    @cached_property
    def centroid(self):
        """(3,) area-weighted centroid of the surface (not of the enclosed solid)."""
        if self.ntriangles == 0:
            return np.zeros(3)
        v, t = self.vertices, self.triangles
        centers = v[t].mean(axis=1)
        w = self.triangle_areas
        if w.sum() == 0:
            return centers.mean(axis=0)
        return (centers * w[:, None]).sum(axis=0) / w.sum()

    @cached_property
    def volume(self):
        """Signed enclosed volume by the divergence theorem (positive for outward orientation).

        Computed about the bounding-box centre to limit cancellation. Meaningful only for a
        closed, consistently oriented surface.
        """
        if self.ntriangles == 0:
            return 0.0
        origin = self.bbox.mean(axis=0)
        p = self.vertices[self.triangles] - origin
        return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)

    # -----------------------------------------------------------------------------------------
    # connectivity checks (need valid indices)
    def find_boundary_edges(self):
        """Indices into :attr:`edges` of edges used by exactly one triangle."""
        return np.flatnonzero(self.edge_face_counts == 1)

    def find_nonmanifold_edges(self):
        """Indices into :attr:`edges` of edges used by more than two triangles."""
        return np.flatnonzero(self.edge_face_counts > 2)

    def find_inconsistent_edges(self):
        """Indices of manifold edges whose two triangles traverse them in the same direction."""
        he = self.edge_halfedges
        manifold = np.flatnonzero(self.edge_face_counts == 2)
        h = self.halfedges
        a = h[he[manifold, 0]]
        b = h[he[manifold, 1]]
        return manifold[a[:, 0] == b[:, 0]]

    def _edge_point(self, edge_index):
        e = self.edges[edge_index]
        return _fmt_point(0.5 * (self.vertices[e[0]] + self.vertices[e[1]]))

    def _out_of_range_message(self, bad):
        i = int(bad[0])
        return (
            f"{self._prefix(self.name)}{_plural(bad.size, 'triangle')} with vertex indices out of range "
            f"0..{self.nvertices - 1}, e.g. triangle {i} = {tuple(int(x) for x in self.triangles[i])}"
        )

    # -----------------------------------------------------------------------------------------
    def problems(self):
        """All problems found, most important first, as one-line strings (empty list = valid).

        Index-level problems (empty, too few triangles, non-finite coordinates, bad indices,
        repeated indices) stop the analysis, because connectivity cannot be trusted. The size
        (bounding-box diagonal within ``MIN_DIAGONAL`` .. ``MAX_DIAGONAL``) and the volume sign are
        only judged on a closed, edge-manifold, consistently oriented surface.
        """
        pre = self._prefix(self.name)
        v, t = self.vertices, self.triangles
        if len(t) == 0:
            return [f"{pre}surface is empty: no triangles"]
        if len(t) < 4:
            return [f"{pre}surface has only {_plural(len(t), 'triangle')}; a closed surface needs at least 4"]
        out = []
        bad = find_nonfinite_vertices(v)
        used_bad = bad[np.isin(bad, t)] if bad.size else bad
        if used_bad.size:
            out.append(
                f"{pre}{_plural(used_bad.size, 'vertex', 'vertices')} with NaN or infinite coordinates, e.g. vertex {int(used_bad[0])}"
            )
        bad = find_out_of_range_triangles(t, len(v))
        if bad.size:
            out.append(self._out_of_range_message(bad))
        if out:
            return out
        bad = find_repeated_index_triangles(t)
        if bad.size:
            i = int(bad[0])
            return [
                f"{pre}{_plural(bad.size, 'triangle')} repeating a vertex index, e.g. triangle {i} = "
                f"{tuple(int(x) for x in t[i])} at {_fmt_point(v[t[i]].mean(axis=0))}"
            ]
        bnd = self.find_boundary_edges()
        if bnd.size:
            holes = count_boundary_loops(self.edges[bnd], len(v))
            out.append(
                f"{pre}surface is open: {_plural(bnd.size, 'boundary edge')} in {_plural(holes, 'hole')}, "
                f"e.g. at {self._edge_point(bnd[0])}"
            )
        nm = self.find_nonmanifold_edges()
        if nm.size:
            out.append(
                f"{pre}surface is not edge-manifold: {_plural(nm.size, 'edge')} shared by more than 2 triangles "
                f"(up to {int(self.edge_face_counts[nm].max())}), e.g. at {self._edge_point(nm[0])}"
            )
        inc = self.find_inconsistent_edges()
        if inc.size:
            out.append(
                f"{pre}surface is inconsistently oriented: {_plural(inc.size, 'edge')} traversed in the same "
                f"direction by both triangles, e.g. at {self._edge_point(inc[0])}"
            )
        if out:
            return out
        diagonal = self.diagonal
        if not MIN_DIAGONAL <= diagonal <= MAX_DIAGONAL:
            return [
                f"{pre}model size out of range: bounding-box diagonal {diagonal:.3g} input units, outside "
                f"{MIN_DIAGONAL:.0e} to {MAX_DIAGONAL:.0e} (lengths to the sixth power in the quality measures "
                "would overflow or underflow); rescale the model, e.g. to millimetres or metres"
            ]
        vol = self.volume
        scale = max(self.diagonal, np.finfo(float).tiny) ** 3
        if abs(vol) <= 1e-12 * scale:
            out.append(f"{pre}surface encloses no volume (signed volume {vol:.6g}); it is flat or self-cancelling")
        elif vol < 0:
            out.append(
                f"{pre}surface is inverted: signed volume {vol:.6g} is negative (triangles face inward; "
                f"reverse the orientation)"
            )
        return out

    def check(self):
        """Raise SurfaceError listing the problems (most important first); return None if valid."""
        found = self.problems()
        if found:
            pre = self._prefix(self.name)
            first, rest = found[0], [p[len(pre):] if pre and p.startswith(pre) else p for p in found[1:]]
            raise SurfaceError("; ".join([first] + rest))

    @property
    def is_valid(self):
        """True when :meth:`problems` finds nothing."""
        return not self.problems()
