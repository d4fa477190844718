"""Validation and repair of triangle surfaces before meshing.

:func:`validate` reports what is wrong with ``(vertices, triangles)`` and what :func:`repair`
would do about it; :func:`repair` does it and returns the repaired arrays, or raises
:class:`~core.errors.SurfaceError` for what it refuses to guess. :func:`repaired_surface`
chains repair and :class:`~core.surface.Surface`; :func:`thin_regions` lists the places thinner
than a cell size, where meshing will lose material.

Conventions
-----------
* Inputs as in :mod:`core.surface`: ``vertices`` float (n, 3) in model units, ``triangles``
  int (m, 3) 0-based; a valid surface is closed, edge- and vertex-manifold, consistently
  oriented with the right-hand-rule normal pointing OUT OF THE MATERIAL (outer shells have
  positive volume, cavities negative) and free of self-intersections.
* Every tolerance is relative to the bounding-box diagonal D of the vertices used by
  triangles (``REL_TOL = 1e-12``), or the resolution of the coordinates if coarser
  (``16 * eps * max|coordinate|``, for surfaces far from the origin): the results are the same
  up to scale and translation.
  Geometry is computed in normalised coordinates ``(v - centre) / 2**k`` (power-of-two scale,
  so D about 1) to avoid overflow and cancellation; output vertices are the input values,
  unchanged (new vertices are mapped back to model units).
* Findings carry input indices (triangle or vertex numbers of the arrays given to
  ``validate``/``repair``; -1 for triangles or vertices that repair created) and up to three
  sample locations in model units.

What is repaired and what is refused (in this order)
----------------------------------------------------
=====================================  ================================================
empty, < 4 triangles, bad shapes       refused (analysis stops)
coordinates beyond 1e150 in magnitude  refused (analysis stops; also models below 1e-150)
NaN/inf coordinates used by triangles  refused (analysis stops)
indices out of range                   refused (analysis stops)
unused vertices                        dropped
triangle repeating a vertex index      dropped (degenerate by construction)
identical / near-identical vertices    merged (near: closer than REL_TOL * D) when on a boundary
                                       or joined by an edge; duplicates that triangles already
                                       close around (touching solids) stay separate
zero-area triangles                    "caps" (a vertex on the opposite edge inside a closed
                                       surface): fixed by flipping that edge into the
                                       neighbour (the surface is unchanged); others dropped
duplicated triangles (same vertices)   dropped: same orientation -> one is kept; opposite
                                       orientation ("fin", zero-volume pair) -> both, unless
                                       that would open the surface
inconsistent orientation (1st pass)    fixed per component of triangles joined by manifold
                                       edges, so that the next step sees consistent sheets
non-manifold edges (> 2 triangles)     split when the triangles around the edge alternate
                                       in orientation and pair into material wedges (e.g.
                                       two cubes sharing an edge; if that pairing does not
                                       separate the sheets, e.g. for inverted parts, the
                                       other one); otherwise (odd count, no alternation,
                                       coincident triangles) refused
non-manifold vertices (several fans)   split: one copy of the vertex per fan
inconsistent orientation               fixed: minority side flipped per component (parity
                                       propagation with scipy.sparse.csgraph); a
                                       non-orientable component is refused
holes (boundary loops)                 refused, or closed when ``close_holes`` and at most
                                       ``max_hole_edges`` edges (one triangle for 3 edges,
                                       else a fan from the loop centroid); a loop passing
                                       twice through one point stays open (refused)
inverted shells                        flipped: by nesting depth (winding number of a probe
                                       point of each shell w.r.t. the others), even depth ->
                                       outward, odd depth (cavity) -> inward
zero-volume shells                     refused
self-intersections                     refused, touching included (pairs sharing a vertex
                                       are tested beyond it, pairs sharing an edge for flat
                                       folds, sheets crossing exactly along a shared edge by
                                       angular order; see core.self_intersection)
=====================================  ================================================

With ``finest_cell`` (model units), a ``thin_regions`` note lists where the surface is thinner.
Merges and splits are reported net: a repaired surface given again has no findings (its split
copies are closed fans, which are not merged).

Vertices split at non-manifold edges and vertices are exact duplicates: build the surface
with ``Surface(vertices, triangles)`` (as :func:`repaired_surface` does), NOT with
``Surface.from_arrays``, which would merge them back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .errors import SurfaceError
from .surface import (
    Surface,
    count_boundary_loops,
    find_nonfinite_vertices,
    find_out_of_range_triangles,
    find_repeated_index_triangles,
    merge_identical_vertices,
)
from .unique import unique, unique_rows

#: the self-intersection search stops after this many intersecting pairs (a surface tangled all
#: over would otherwise be searched to the end; the message says "at least")
MAX_SELF_INTERSECTIONS = 10_000


__all__ = [
    "REL_TOL",
    "Finding",
    "ValidationReport",
    "RepairReport",
    "validate",
    "repair",
    "repaired_surface",
    "thin_regions",
]

#: Relative tolerance (times the bounding-box diagonal) for near-duplicate vertices,
#: zero-area triangles and touching self-intersections.
REL_TOL = 1e-12
#: Default largest hole (boundary edges) that ``close_holes=True`` closes.
MAX_HOLE_EDGES = 64
_SAMPLES = 3  # sample locations per finding
_INDICES = 6  # sample indices per finding

ACTIONS = ("merged", "dropped", "flipped", "fixed", "refused", "noted")
_COORD_LIMIT = 1e150  # larger coordinates (or smaller models, 1 / limit) are refused
_BENIGN = frozenset({"unused_vertices"})  # findings that do not stop a surface from being meshed as is


# ---------------------------------------------------------------------------------------------
# reports


def _fmt(p):
    return "(" + ", ".join(f"{float(c):.6g}" for c in p) + ")"


def _plural(n, word, plural=None):
    return f"{n} {word if n == 1 else (plural or word + 's')}"


def _spread(k, n=_SAMPLES):
    """Up to n indices spread over range(k) (first, middle, last...)."""
    if k <= n:
        return np.arange(k)
    return unique(np.linspace(0, k - 1, n).round().astype(np.int64))


@dataclass
class Finding:
    """One problem found in the surface.

    ``kind``: stable identifier (e.g. ``"holes"``); ``action``: what repair does about it, one of
    ``merged, dropped, flipped, fixed, refused, noted``; ``count``: how many elements (vertices,
    triangles, edges, holes, shells or pairs, as the message says); ``message``: one line;
    ``locations``: up to 3 sample points in model units; ``indices``: sample input indices
    (``index_kind`` says of what: ``"vertex"``, ``"triangle"``, or ``""``; -1 = created by repair).
    """

    kind: str
    action: str
    count: int
    message: str
    locations: list = field(default_factory=list)
    indices: list = field(default_factory=list)
    index_kind: str = ""

    def to_dict(self):
        """JSON-safe dict (plain floats, ints and strings)."""
        return {
            "kind": self.kind,
            "action": self.action,
            "count": int(self.count),
            "message": self.message,
            "locations": [[float(c) for c in p] for p in self.locations],
            "indices": [int(i) for i in self.indices],
            "index_kind": self.index_kind,
        }

    def line(self):
        return f"{self.action}: {self.message}"


@dataclass
class _Report:
    findings: list
    n_vertices_in: int
    n_triangles_in: int
    name: str | None = None

    def by_kind(self, kind):
        """The findings of one kind (a list, possibly empty)."""
        return [f for f in self.findings if f.kind == kind]

    @property
    def kinds(self):
        return [f.kind for f in self.findings]

    @property
    def refused(self):
        """The findings repair refuses to fix."""
        return [f for f in self.findings if f.action == "refused"]

    @property
    def repairable(self):
        """True when repair would succeed (nothing refused)."""
        return not self.refused

    def summary(self):
        """One line per finding, ``action: message``; one line saying so when there is none."""
        if not self.findings:
            pre = f"{self.name}: " if self.name else ""
            return f"{pre}no problems found ({self.n_vertices_in} vertices, {self.n_triangles_in} triangles)"
        return "\n".join(f.line() for f in self.findings)

    def _base_dict(self):
        return {
            "name": self.name,
            "n_vertices_in": int(self.n_vertices_in),
            "n_triangles_in": int(self.n_triangles_in),
            "repairable": self.repairable,
            "findings": [f.to_dict() for f in self.findings],
        }


@dataclass
class ValidationReport(_Report):
    """Result of :func:`validate`: the findings and what repair would do (with the same options)."""

    n_shells: int = 0
    n_solids: int = 0
    n_cavities: int = 0

    @property
    def ok(self):
        """True when the surface can be meshed as it is: only ``noted`` findings and unused
        vertices (which meshing ignores)."""
        return all(f.action == "noted" or f.kind in _BENIGN for f in self.findings)

    def to_dict(self):
        d = self._base_dict()
        d.update(ok=self.ok, n_shells=int(self.n_shells), n_solids=int(self.n_solids), n_cavities=int(self.n_cavities))
        return d


@dataclass
class RepairReport(_Report):
    """Result of :func:`repair`: the findings with the action taken and the output sizes.

    ``triangle_source`` (m_out,) / ``vertex_source`` (n_out,): input index of every output
    triangle / vertex, -1 for those created (hole fills); not part of :meth:`to_dict`.
    """

    n_vertices_out: int = 0
    n_triangles_out: int = 0
    n_shells: int = 0
    n_solids: int = 0
    n_cavities: int = 0
    options: dict = field(default_factory=dict)
    triangle_source: np.ndarray = field(default=None, repr=False)
    vertex_source: np.ndarray = field(default=None, repr=False)

    @property
    def changed(self):
        """True when repair modified the surface (anything but notes)."""
        return any(f.action != "noted" for f in self.findings)

    def to_dict(self):
        d = self._base_dict()
        d.update(
            changed=self.changed,
            n_vertices_out=int(self.n_vertices_out),
            n_triangles_out=int(self.n_triangles_out),
            n_shells=int(self.n_shells),
            n_solids=int(self.n_solids),
            n_cavities=int(self.n_cavities),
            options={k: (v if isinstance(v, (bool, int, float, str)) or v is None else repr(v)) for k, v in self.options.items()},
        )
        return d


# ---------------------------------------------------------------------------------------------
# connectivity helpers


def _edge_table(t, n):
    """Half-edge table: ``(hfrom, hto, edge_of_halfedge, edge_counts, edge_keys)``.

    Half-edge h belongs to triangle h // 3 and runs from corner h % 3 to (h + 1) % 3; edges
    are undirected, keyed ``lo * n + hi``.
    """
    hfrom = t.reshape(-1)
    hto = t[:, [1, 2, 0]].reshape(-1)
    n = max(int(n), 1)
    key = np.minimum(hfrom, hto) * n + np.maximum(hfrom, hto)
    keys, inv, counts = unique(key, return_inverse=True, return_counts=True)
    return hfrom, hto, inv.reshape(-1), counts, keys


def _edge_halfedges(inv, counts):
    """``(order, starts)``: half-edges sorted by edge; edge e owns ``order[starts[e]:starts[e] + counts[e]]``."""
    order = np.argsort(inv, kind="stable")
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    return order, starts


def _components(n, a, b):
    """Connected components of an undirected graph on n nodes with edges (a[i], b[i])."""
    if n == 0:
        return 0, np.zeros(0, dtype=np.int64)
    g = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(n, n))
    k, labels = connected_components(g, directed=False)
    return int(k), labels.astype(np.int64)


def _corner_pairs(h1, h2, hfrom):
    """Corner pairs joined by matching half-edges h1, h2 of the same edge (any directions)."""
    f1 = 3 * (h1 // 3) + h1 % 3
    t1 = 3 * (h1 // 3) + (h1 % 3 + 1) % 3
    f2 = 3 * (h2 // 3) + h2 % 3
    t2 = 3 * (h2 // 3) + (h2 % 3 + 1) % 3
    same = hfrom[h1] == hfrom[h2]
    a = np.concatenate([f1, t1])
    b = np.concatenate([np.where(same, f2, t2), np.where(same, t2, f2)])
    return a, b


# ---------------------------------------------------------------------------------------------
# the engine


class _Stop(Exception):
    """Internal: analysis cannot continue (index-level problems)."""


class _Repairer:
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

    # -- bookkeeping -----------------------------------------------------------------------
    def add(self, kind, action, count, message, locations=(), indices=(), index_kind=""):
        locs = [np.asarray(p, dtype=np.float64).tolist() for p in locations][:_SAMPLES]
        self.findings.append(
            Finding(kind, action, int(count), self.pre + message, locs, [int(i) for i in indices][:_INDICES], index_kind)
        )

    def refuse(self, kind, count, message, locations=(), indices=(), index_kind="", stop=False):
        self.add(kind, "refused", count, message, locations, indices, index_kind)
        if stop:
            raise _Stop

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

    # -- steps -------------------------------------------------------------------------------
    def run(self):
        try:
            self._arrays()
            self._index_checks()
            self._normalise()
            self._merge_vertices()
            self._degenerate()
            self._duplicates()
            if len(self.t) < 4:
                self.refuse(
                    "too_few_triangles", len(self.t),
                    f"only {_plural(len(self.t), 'triangle')} left after dropping degenerate and duplicated "
                    f"triangles; a closed surface needs at least 4",
                    stop=True,
                )
            self._orientation(final=False)
            self._manifold()
            self._orientation()
            self._holes()
            self._shells()
            self._self_intersections()
            self.compact()
            if self.finest_cell is not None and not any(f.action == "refused" for f in self.findings):
                self._thin()
        except _Stop:
            pass
        return self

    def _arrays(self):
        try:
            v = np.array(self.raw_vertices, dtype=np.float64, copy=True)
        except (TypeError, ValueError, OverflowError) as exc:
            why = str(exc).split(".")[0][:80]
            self.refuse("bad_arrays", 0, f"vertices are not an (n, 3) array of numbers ({why})", stop=True)
        try:
            t = np.array(self.raw_triangles, copy=True)
            if t.dtype == object:
                t = t.astype(np.float64)
        except (TypeError, ValueError, OverflowError) as exc:
            why = str(exc).split(".")[0][:80]
            self.refuse("bad_arrays", 0, f"triangles are not an (m, 3) array of integers ({why})", stop=True)
        if v.size == 0:
            v = v.reshape(0, 3)
        if t.size == 0:
            t = t.reshape(0, 3)
        if v.ndim != 2 or v.shape[1] != 3:
            self.refuse("bad_arrays", 0, f"vertices must be an (n, 3) array, got shape {v.shape}", stop=True)
        if t.ndim != 2 or t.shape[1] != 3:
            self.refuse("bad_arrays", 0, f"triangles must be an (m, 3) array, got shape {t.shape}", stop=True)
        if t.size and not np.issubdtype(t.dtype, np.integer):
            try:
                tf = t.astype(np.float64)
            except (TypeError, ValueError):
                self.refuse("bad_arrays", 0, "triangle indices must be integers", stop=True)
            ok = np.isfinite(tf) & (tf == np.round(tf)) & (np.abs(tf) < 2.0**62)
            if not ok.all():
                r = int(np.flatnonzero(~ok.all(axis=1))[0])
                self.refuse(
                    "bad_arrays", int((~ok.all(axis=1)).sum()),
                    f"triangle indices must be integers, e.g. triangle {r} = {tuple(t[r].tolist())}",
                    indices=[r], index_kind="triangle", stop=True,
                )
            t = tf
        self.v = v
        self.t = t.astype(np.int64)
        self.n_in, self.m_in = len(v), len(t)
        self.tri_src = np.arange(len(t), dtype=np.int64)
        self.vert_src = np.arange(len(v), dtype=np.int64)
        m = len(t)
        if m == 0:
            self.refuse("empty", 0, "surface is empty: no triangles", stop=True)
        if m < 4:
            self.refuse(
                "too_few_triangles", m,
                f"surface has only {_plural(m, 'triangle')}; a closed surface needs at least 4", stop=True,
            )

    def _index_checks(self):
        v, t = self.v, self.t
        stop = False
        bad = find_out_of_range_triangles(t, len(v))
        if bad.size:
            i = int(bad[0])
            self.refuse(
                "out_of_range_indices", bad.size,
                f"{_plural(bad.size, 'triangle')} with vertex indices out of range 0..{len(v) - 1}, "
                f"e.g. triangle {i} = {tuple(int(c) for c in t[i])}",
                indices=bad, index_kind="triangle",
            )
            stop = True
        nonfinite = find_nonfinite_vertices(v)
        if nonfinite.size:
            used = np.zeros(len(v), dtype=bool)
            ok_t = t[~np.isin(np.arange(len(t)), bad)] if bad.size else t
            used[ok_t.reshape(-1)] = True
            used_bad = nonfinite[used[nonfinite]]
            if used_bad.size:
                users = np.flatnonzero(np.isin(t, used_bad).any(axis=1))
                i = int(used_bad[0])
                self.refuse(
                    "nonfinite_vertices", used_bad.size,
                    f"{_plural(used_bad.size, 'vertex', 'vertices')} with NaN or infinite coordinates used by "
                    f"{_plural(users.size, 'triangle')}, e.g. vertex {i} = {_fmt(v[i])} in triangle {int(users[0])}",
                    indices=used_bad, index_kind="vertex",
                )
                stop = True
        if stop:
            raise _Stop
        used_v = v[unique(t)]
        amax = float(np.abs(used_v).max())
        if amax > _COORD_LIMIT:
            big = np.flatnonzero(np.abs(v).max(axis=1) > _COORD_LIMIT)
            big = big[np.isin(big, t)]
            self.refuse(
                "coordinates_out_of_range", big.size,
                f"coordinates too large: {_plural(big.size, 'vertex', 'vertices')} beyond {_COORD_LIMIT:.0e} in magnitude "
                f"(up to {amax:.3g}; rescale the model), e.g. vertex {int(big[0])} = {_fmt(v[big[0]])}",
                indices=big, index_kind="vertex", stop=True,
            )
        rep = find_repeated_index_triangles(t)
        if rep.size:
            i = int(rep[0])
            self.add(
                "repeated_indices", "dropped", rep.size,
                f"dropped {_plural(rep.size, 'triangle')} repeating a vertex index (degenerate), "
                f"e.g. triangle {i} = {tuple(int(c) for c in t[i])} at {_fmt(v[t[i]].mean(axis=0))}",
                locations=v[t[rep[_spread(rep.size)]]].mean(axis=1), indices=rep, index_kind="triangle",
            )
            keep = np.ones(len(t), dtype=bool)
            keep[rep] = False
            self.keep_triangles(keep)
        used = np.zeros(len(v), dtype=bool)
        used[self.t.reshape(-1)] = True
        unused = np.flatnonzero(~used)
        if unused.size:
            nf = int(np.count_nonzero(~np.all(np.isfinite(v[unused]), axis=1)))
            extra = f", {nf} of them with NaN or infinite coordinates" if nf else ""
            self.add(
                "unused_vertices", "dropped", unused.size,
                f"dropped {_plural(unused.size, 'unused vertex', 'unused vertices')} (not in any triangle{extra}), "
                f"e.g. vertex {int(unused[0])}",
                indices=unused, index_kind="vertex",
            )
        self.v_input = v  # input coordinates by input index
        # placeholders until _normalise
        self.x = self.v
        self.geo = np.arange(len(v), dtype=np.int64)
        self.pid = self.geo.copy()
        if unused.size:
            self.compact()
        if len(self.t) < 4:
            self.refuse(
                "too_few_triangles", len(self.t),
                f"only {_plural(len(self.t), 'triangle')} left after dropping triangles repeating a vertex; "
                f"a closed surface needs at least 4", stop=True,
            )

    def _normalise(self):
        """Normalised coordinates ``x = (v - centre) / scale`` with a power-of-two scale (exact),
        bounding-box diagonal in [0.5, 1). Coordinates beyond +-1e150, or a model smaller than
        1e-150, are refused: volumes and distances would overflow or underflow."""
        v = self.v
        amax = float(np.abs(v).max())
        lo, hi = v.min(axis=0), v.max(axis=0)
        if amax > _COORD_LIMIT:
            self.refuse(
                "coordinates_out_of_range", int(np.count_nonzero(np.abs(v).max(axis=1) > _COORD_LIMIT)),
                f"coordinates too large: up to {amax:.3g} in magnitude (limit {_COORD_LIMIT:.0e}; rescale the model), "
                f"bounding box {_fmt(lo)} to {_fmt(hi)}", stop=True,
            )
        centre = 0.5 * (lo + hi)
        self.diagonal = float(np.linalg.norm(hi - lo))  # model units
        if 0 < self.diagonal < 1.0 / _COORD_LIMIT:
            self.refuse(
                "coordinates_out_of_range", len(v),
                f"model too small: bounding-box diagonal {self.diagonal:.3g} (limit {1.0 / _COORD_LIMIT:.0e}; rescale "
                f"the model), at {_fmt(centre)}", stop=True,
            )
        if self.diagonal > 0:
            _, e = np.frexp(self.diagonal)
            scale = float(np.ldexp(1.0, int(e)))  # D / scale in [0.5, 1)
        else:
            scale = 1.0
        self.centre, self.scale = centre, scale
        self.x = (v - centre) / scale
        # REL_TOL * D, but never below the resolution of the coordinates themselves (far from
        # the origin the spacing of floats exceeds 1e-12 D)
        resolution = 16.0 * np.finfo(float).eps * amax
        self.tol_model = max(REL_TOL * self.diagonal, resolution)
        self.tol_note = f"{REL_TOL:g} x bbox diagonal" if REL_TOL * self.diagonal >= resolution else "coordinate resolution"
        self.tol = self.tol_model / scale  # normalised units

    def _merge_vertices(self):
        """Merge identical, then near-identical vertices (closer than the tolerance).

        Only vertices on a boundary (an edge used by one triangle) are merged with each other,
        plus the two ends of any edge shorter than the tolerance: duplicates whose triangles
        already close around them are separate on purpose (e.g. two solids touching at a point,
        or the copies made by splitting a non-manifold vertex) and stay separate. Reported after
        splitting, net of merges that splitting undoes.
        """
        self.merge_slot = len(self.findings)
        self.corner_src = self.vert_src[self.t]
        n = len(self.v)
        hfrom, hto, inv, counts, keys = _edge_table(self.t, n)
        bnd = counts[inv] == 1
        open_v = np.zeros(n, dtype=bool)
        open_v[hfrom[bnd]] = True
        open_v[hto[bnd]] = True
        elig = np.flatnonzero(open_v)
        pa, pb = [], []
        if elig.size > 1:
            _, inverse = merge_identical_vertices(self.v[elig])
            first = np.full(elig.size, elig.size, dtype=np.int64)
            np.minimum.at(first, inverse, np.arange(elig.size))
            pa.append(elig)
            pb.append(elig[first[inverse]])
            if self.tol > 0:
                near = cKDTree(self.x[elig]).query_pairs(self.tol, output_type="ndarray")
                pa.append(elig[near[:, 0]])
                pb.append(elig[near[:, 1]])
        ends = np.stack([keys // max(n, 1), keys % max(n, 1)], axis=1)
        short = np.linalg.norm(self.x[ends[:, 0]] - self.x[ends[:, 1]], axis=1) <= self.tol
        pa.append(ends[short, 0])
        pb.append(ends[short, 1])
        a = np.concatenate(pa)
        b = np.concatenate(pb)
        if np.any(a != b):
            k, labels = _components(n, a, b)
            if k < n:
                first = np.full(k, n, dtype=np.int64)
                np.minimum.at(first, labels, np.arange(n))
                order = np.argsort(first, kind="stable")
                rank = np.empty(k, dtype=np.int64)
                rank[order] = np.arange(k)
                self.remap_vertices(rank[labels], k)
        self.collapsed = find_repeated_index_triangles(self.t)  # dropped with the zero-area ones
        # geometric identity (same point within the tolerance), for the self-intersection test:
        # triangles meeting at copies of one point touch there legitimately
        n = len(self.v)
        near = cKDTree(self.x).query_pairs(self.tol, output_type="ndarray") if self.tol > 0 else np.zeros((0, 2), int)
        _, same = merge_identical_vertices(self.v)
        first = np.full(n, n, dtype=np.int64)
        np.minimum.at(first, same, np.arange(n))
        _, self.geo = _components(n, np.r_[near[:, 0], np.arange(n)], np.r_[near[:, 1], first[same]])
        self.pid = np.arange(n, dtype=np.int64)  # vertex number after merging, kept by split copies

    def _report_merges_and_splits(self, split_edges, edge_ends, split_ok):
        """Findings for merged vertices and split edges/vertices, counted net: a group of
        duplicates that splitting separated again into the input's own vertices is no change."""
        fv = self.t.reshape(-1)
        cs = self.corner_src.reshape(-1)
        self.corner_src = None
        n = len(self.v)
        nin = len(self.v_input)
        pair = unique(fv * nin + cs)
        pf, ps = pair // nin, pair % nin
        nsrc = np.bincount(pf, minlength=n)
        # output vertices with a single input source keep that vertex's own coordinates
        single = nsrc == 1
        one = np.full(n, -1, dtype=np.int64)
        one[pf] = ps
        fix = np.flatnonzero(single)
        self.vert_src[fix] = one[fix]
        self.v[fix] = self.v_input[one[fix]]
        self.x[fix] = (self.v[fix] - self.centre) / self.scale
        # merges: input vertices sharing an output vertex with a lower-numbered one
        rep = np.full(n, nin, dtype=np.int64)
        np.minimum.at(rep, pf, ps)
        away = ps != rep[pf]
        exact = np.all(self.v_input[ps] == self.v_input[rep[pf]], axis=1)
        found = []
        for kind, sel, what in (
            ("duplicate_vertices", away & exact, "duplicate vertex|duplicate vertices|(identical coordinates)"),
            ("near_duplicate_vertices", away & ~exact, "near-duplicate vertex|near-duplicate vertices|"),
        ):
            k = int(sel.sum())
            if not k:
                continue
            one_w, many_w, note = what.split("|")
            i, j = ps[sel], rep[pf[sel]]
            pick = _spread(k)
            if kind == "duplicate_vertices":
                tail = f"{note}, e.g. vertex {int(i[0])} = vertex {int(j[0])} at {_fmt(self.v_input[j[0]])}"
            else:
                dist = float(np.linalg.norm(self.v_input[i[0]] - self.v_input[j[0]]))
                tail = (
                    f"closer than {self.tol_model:.3g} ({self.tol_note}) to another, e.g. vertex "
                    f"{int(i[0])} -> vertex {int(j[0])} at {_fmt(self.v_input[j[0]])} (distance {dist:.3g})"
                )
            found.append(Finding(
                kind, "merged", k, self.pre + f"merged {_plural(k, one_w, many_w)} {tail}",
                self.v_input[j[pick]].tolist(), i[:_INDICES].tolist(), "vertex",
            ))
        for off, fnd in enumerate(found):
            self.findings.insert(self.merge_slot + off, fnd)
        # splits: an input vertex whose corners went to several output vertices
        spread = np.bincount(ps, minlength=nin) > 1
        real_geo = np.zeros(len(self.v_post), dtype=bool)  # by vertex number after merging
        real_geo[self.pid[pf[spread[ps]]]] = True
        action = "fixed" if split_ok else "refused"
        if split_edges.size:
            real = real_geo[edge_ends[:, 0]] | real_geo[edge_ends[:, 1]]
            e, ends = split_edges[real], edge_ends[real]
            if e.size:
                mids = 0.5 * (self.v_post[ends[:, 0]] + self.v_post[ends[:, 1]])
                c = self.edge_counts_nm[real]
                src = self.vsrc_post[ends]
                if split_ok:
                    msg = (
                        f"split {_plural(e.size, 'non-manifold edge')} ({int(c.sum())} triangles in {int((c // 2).sum())} "
                        f"sheets) by duplicating its vertices per sheet, e.g. edge ({int(src[0, 0])}, {int(src[0, 1])}) "
                        f"with {int(c[0])} triangles at {_fmt(mids[0])}"
                    )
                else:
                    msg = (
                        f"surface is not edge-manifold: {_plural(e.size, 'edge')} shared by more than 2 triangles (up to "
                        f"{int(c.max())}; splittable, but split_nonmanifold=False), e.g. edge ({int(src[0, 0])}, "
                        f"{int(src[0, 1])}) with {int(c[0])} triangles at {_fmt(mids[0])}"
                    )
                self.add("nonmanifold_edges", action, e.size, msg, mids[_spread(len(mids))],
                         src[: _INDICES // 2].reshape(-1), "vertex")
            real_geo[edge_ends.reshape(-1)] = False  # reported with their edge
        lone = np.flatnonzero(real_geo)
        if lone.size:
            fans = np.bincount(self.pid, minlength=len(real_geo))[lone]
            pts = self.v_post[lone]
            src = self.vsrc_post[lone]
            if split_ok:
                msg = (
                    f"split {_plural(lone.size, 'non-manifold vertex', 'non-manifold vertices')} joining separate fans of "
                    f"triangles ({int(fans.sum())} fans) into one copy per fan, e.g. vertex {int(src[0])} with "
                    f"{int(fans[0])} fans at {_fmt(pts[0])}"
                )
            else:
                msg = (
                    f"surface is not vertex-manifold: {_plural(lone.size, 'vertex', 'vertices')} joining separate fans of "
                    f"triangles (split_nonmanifold=False), e.g. vertex {int(src[0])} with {int(fans[0])} fans at "
                    f"{_fmt(pts[0])}"
                )
            self.add("nonmanifold_vertices", action, lone.size, msg, pts[_spread(len(pts))], src, "vertex")

    def _degenerate_info(self):
        x, t = self.x, self.t
        p = x[t]  # (m, 3, 3)
        e = np.stack([p[:, 2] - p[:, 1], p[:, 0] - p[:, 2], p[:, 1] - p[:, 0]], axis=1)  # e[k] opposite corner k
        l2 = (e * e).sum(axis=2)
        apex = l2.argmax(axis=1)
        lmax = np.sqrt(l2.max(axis=1))
        cr = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
        rep = (t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 2] == t[:, 0])
        deg = rep | (cr <= self.tol * lmax) | (lmax == 0)
        return deg, apex

    def _degenerate(self):
        fixed_src, fixed_pts = [], []
        for _ in range(16):
            deg, apex = self._degenerate_info()
            if not deg.any():
                break
            t = self.t
            n = len(self.v)
            hfrom, hto, inv, counts, keys = _edge_table(t, n)
            order, starts = _edge_halfedges(inv, counts)
            D = np.flatnonzero(deg & ~((t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 2] == t[:, 0])))
            if D.size == 0:
                break
            k = apex[D]
            h = 3 * D + (k + 1) % 3  # the longest edge: from corner k+1 to corner k+2
            e = inv[h]
            ok = counts[e] == 2
            a0 = order[starts[e]]
            a1 = order[np.minimum(starts[e] + 1, len(order) - 1)]
            other = np.where(a0 == h, a1, a0)
            N = other // 3
            ok &= ~deg[N] & (N != D)
            c = t[D, k]
            u, w = hfrom[other], hto[other]
            p = t[N, (other % 3 + 2) % 3]
            ok &= p != c
            newkey = np.minimum(c, p) * max(n, 1) + np.maximum(c, p)
            ok &= ~np.isin(newkey, keys)
            sel = np.flatnonzero(ok)
            if sel.size == 0:
                break
            # no triangle touched twice, no new edge created twice in one round
            _, first_n = unique(N[sel], return_index=True)
            sel = sel[np.sort(first_n)]
            _, first_k = unique(newkey[sel], return_index=True)
            sel = sel[np.sort(first_k)]
            busy = np.isin(N[sel], D[sel])
            sel = sel[~busy]
            if sel.size == 0:
                break
            fixed_src.append(self.tri_src[D[sel]])
            fixed_pts.append(self.tri_point(D[sel]))
            new_t = t.copy()
            new_t[D[sel]] = np.stack([c[sel], w[sel], p[sel]], axis=1)
            new_t[N[sel]] = np.stack([c[sel], p[sel], u[sel]], axis=1)
            self.t = new_t
            cs = self.corner_src.copy()
            Ds, Ns, os_ = D[sel], N[sel], other[sel] % 3
            src_c = cs[Ds, k[sel]]
            src_u, src_w, src_p = cs[Ns, os_], cs[Ns, (os_ + 1) % 3], cs[Ns, (os_ + 2) % 3]
            cs[Ds] = np.stack([src_c, src_w, src_p], axis=1)
            cs[Ns] = np.stack([src_c, src_p, src_u], axis=1)
            self.corner_src = cs
        if fixed_src:
            src = np.concatenate(fixed_src)
            pts = np.concatenate(fixed_pts)
            self.add(
                "degenerate_caps", "fixed", src.size,
                f"fixed {_plural(src.size, 'zero-area triangle')} with a vertex on its longest edge by flipping that "
                f"edge into the neighbour (shape unchanged), e.g. triangle {int(src[0])} at {_fmt(pts[0])}",
                locations=pts[_spread(len(pts))], indices=src, index_kind="triangle",
            )
        deg, _ = self._degenerate_info()
        D = np.flatnonzero(deg)
        if D.size:
            pts = self.tri_point(D)
            src = self.tri_src[D]
            ncol = int(np.isin(src, self.tri_src[self.collapsed]).sum()) if self.collapsed.size else 0
            extra = f"; {ncol} collapsed by merging vertices" if ncol else ""
            self.add(
                "degenerate_triangles", "dropped", D.size,
                f"dropped {_plural(D.size, 'zero-area triangle')} (height below {self.tol_model:.3g}, {self.tol_note}{extra}), "
                f"e.g. {self.tri_label(D[0])} at {_fmt(pts[0])}",
                locations=pts[_spread(len(pts))], indices=src, index_kind="triangle",
            )
            self.keep_triangles(~deg)

    def _duplicates(self):
        """Triangles with the same vertex set: per set, opposite-orientation pairs cancel (fins,
        internal walls) and of the remaining same-orientation copies one is kept. A set that
        cancels completely keeps one triangle if dropping all would leave an edge of it with an
        odd number of triangles (an extra reversed copy of a face, not a fin)."""
        t = self.t
        m = len(t)
        if m < 2:
            return
        _, group, gcount = unique_rows(np.sort(t, axis=1), return_inverse=True, return_counts=True)
        group = group.reshape(-1)
        if gcount.max() <= 1:
            return
        r = np.argmin(t, axis=1)
        plus = t[np.arange(m), (r + 1) % 3] < t[np.arange(m), (r + 2) % 3]  # even permutation of sorted
        ng = len(gcount)
        npos = np.bincount(group, weights=plus, minlength=ng).astype(np.int64)
        nneg = gcount - npos
        major_plus = npos >= nneg
        # rank of each triangle among the triangles of its set with the same orientation
        order = np.lexsort((np.arange(m), plus, group))
        key = (group * 2 + plus)[order]
        start = np.r_[True, key[1:] != key[:-1]]
        runstart = np.maximum.accumulate(np.where(start, np.arange(m), 0))
        rank = np.empty(m, dtype=np.int64)
        rank[order] = np.arange(m) - runstart
        first_major = (plus == major_plus[group]) & (rank == 0)
        has_major = npos != nneg
        keep = (gcount[group] == 1) | (has_major[group] & first_major)
        cancel = (gcount > 1) & ~has_major  # pure fin sets
        reopen = np.zeros(ng, dtype=bool)
        if cancel[group].any():
            _, _, inv, counts, _ = _edge_table(t, len(self.v))
            left = np.bincount(inv, weights=np.repeat(keep, 3), minlength=len(counts))
            odd = (left % 2 == 1)[inv].reshape(-1, 3).any(axis=1)
            sel = cancel[group]
            np.logical_or.at(reopen, group[sel], odd[sel])
            lowest = np.full(ng, m, dtype=np.int64)
            np.minimum.at(lowest, group, np.arange(m))
            keep |= reopen[group] & (np.arange(m) == lowest[group])
        dropped = ~keep
        pairs = np.minimum(npos, nneg)
        fin_set = (pairs > 0) & ~reopen
        n_fin = int(2 * pairs[fin_set].sum())
        n_dup = int(dropped.sum()) - n_fin
        for kind, k, sel, text in (
            ("duplicate_triangles", n_dup, dropped & ~fin_set[group],
             "duplicated triangle|duplicated triangles|(same vertices as another, which is kept)"),
            ("fin_triangles", n_fin, dropped & fin_set[group],
             "triangle|triangles|in opposite-orientation duplicate pairs (zero-volume fins or internal walls)"),
        ):
            if not k:
                continue
            ids = np.flatnonzero(sel)
            if ids.size == 0:
                ids = np.flatnonzero(dropped)
            one, many, note = text.split("|")
            pts = self.tri_point(ids[_spread(ids.size)])
            self.add(
                kind, "dropped", k,
                f"dropped {_plural(k, one, many)} {note}, e.g. {self.tri_label(ids[0])} at "
                f"{_fmt(self.tri_point(ids[:1])[0])}",
                locations=pts, indices=self.tri_src[ids], index_kind="triangle",
            )
        self.keep_triangles(keep)

    # -- non-manifold edges and vertices -------------------------------------------------------
    def _manifold(self):
        """Split non-manifold edges (by sheets) and vertices (by fans) on the corner graph.

        Corners (3m nodes) of the same vertex are joined across every manifold edge and across
        the paired triangles of a splittable non-manifold edge; the components are the fans,
        and each fan becomes its own vertex. Unsplittable edges join all their triangles (their
        vertices stay shared) and are refused.
        """
        t, x = self.t, self.x
        n = len(self.v)
        nn = max(n, 1)
        m = len(t)
        hfrom, hto, inv, counts, keys = _edge_table(t, n)
        order, starts = _edge_halfedges(inv, counts)
        e2 = np.flatnonzero(counts == 2)
        a, b = _corner_pairs(order[starts[e2]], order[starts[e2] + 1], hfrom)
        pa, pb = [a], [b]
        nm = np.flatnonzero(counts > 2)
        split_edges = np.zeros(0, dtype=np.int64)
        edge_ends = np.zeros((0, 2), dtype=np.int64)
        self.edge_counts_nm = np.zeros(0, dtype=np.int64)
        if nm.size:
            cnt = counts[nm]
            gi = np.repeat(np.arange(nm.size), cnt)
            gstart = np.cumsum(cnt) - cnt
            k = np.arange(cnt.sum()) - gstart[gi]
            inc_h = order[starts[nm[gi]] + k]
            lo, hi = keys[nm[gi]] // nn, keys[nm[gi]] % nn
            opp = t[inc_h // 3, (inc_h % 3 + 2) % 3]
            d = np.where(hfrom[inc_h] == lo, 1, -1)  # +1: the triangle runs lo -> hi
            ev = x[hi] - x[lo]
            ev /= np.linalg.norm(ev, axis=1, keepdims=True)
            u = x[opp] - x[lo]
            u -= np.einsum("ij,ij->i", u, ev)[:, None] * ev
            ref = np.zeros_like(ev)
            ref[np.arange(len(ev)), np.argmin(np.abs(ev), axis=1)] = 1.0
            bx = np.cross(ev, ref)
            bx /= np.linalg.norm(bx, axis=1, keepdims=True)
            by = np.cross(ev, bx)
            theta = np.arctan2(np.einsum("ij,ij->i", u, by), np.einsum("ij,ij->i", u, bx))
            srt = np.lexsort((theta, gi))  # counter-clockwise about lo -> hi, per edge
            inc_h, d, theta = inc_h[srt], d[srt], theta[srt]
            nxt = gstart[gi] + (k + 1) % cnt[gi]
            ok_inc = (d != d[nxt]) & ((theta[nxt] - theta) % (2 * np.pi) > 1e-9)
            good = (cnt % 2 == 0) & (np.bincount(gi, weights=~ok_inc, minlength=nm.size) == 0)
            # A triangle running lo -> hi has its normal towards increasing angle, so the wedge
            # from incidence k to k + 1 is material iff k runs hi -> lo and k + 1 lo -> hi.
            option = (d[gstart] == 1).astype(np.int64)  # 0: pairs (0,1),(2,3)..; 1: (1,2),..,(c-1,0)
            # the corner of each incidence at the edge's lo and hi vertex
            at_from = hfrom[inc_h] == lo
            c_from = 3 * (inc_h // 3) + inc_h % 3
            c_to = 3 * (inc_h // 3) + (inc_h % 3 + 1) % 3
            c_lo, c_hi = np.where(at_from, c_from, c_to), np.where(at_from, c_to, c_from)
            base_a, base_b = pa, pb
            inseparable = np.zeros(nm.size, dtype=bool)
            for attempt in range(3):
                sheet = ((k + option[gi]) // 2) % np.maximum(cnt[gi] // 2, 1)
                inc_good = good[gi]
                pa, pb = list(base_a), list(base_b)
                first = np.zeros(0, dtype=np.int64)
                if inc_good.any():
                    s_key = gi * (int(cnt.max()) + 1) + sheet
                    idx = np.flatnonzero(inc_good)
                    idx = idx[np.argsort(s_key[idx], kind="stable")]
                    head = np.r_[True, s_key[idx][1:] != s_key[idx][:-1]]
                    first = idx[head]
                    second = idx[np.flatnonzero(head) + 1]
                    a, b = _corner_pairs(inc_h[first], inc_h[second], hfrom)
                    pa.append(a)
                    pb.append(b)
                bad_inc = np.flatnonzero(~inc_good)
                if bad_inc.size:  # chain all triangles of an unsplittable edge
                    nxt_same = np.flatnonzero(gi[bad_inc][1:] == gi[bad_inc][:-1])
                    a, b = _corner_pairs(inc_h[bad_inc[nxt_same]], inc_h[bad_inc[nxt_same + 1]], hfrom)
                    pa.append(a)
                    pb.append(b)
                nc, label = _components(3 * m, np.concatenate(pa), np.concatenate(pb))
                if attempt == 2 or first.size == 0:
                    break
                # The split separates the edge iff its sheets end up with distinct (fan at lo, fan
                # at hi) pairs. The material pairing assumes outward triangles; for an inverted
                # part the other pairing is the one that separates (orientation is fixed later).
                key = unique_rows(np.stack([gi[first], label[c_lo[first]], label[c_hi[first]]], axis=1))
                ncopies = np.bincount(key[:, 0], minlength=nm.size)
                stuck = good & (ncopies < cnt // 2)
                if not stuck.any():
                    break
                if attempt == 0:
                    option[stuck] ^= 1
                else:
                    inseparable |= stuck
                    good &= ~stuck
            split_edges = nm[good]
            edge_ends = np.stack([keys[split_edges] // nn, keys[split_edges] % nn], axis=1)
            self.edge_counts_nm = counts[split_edges]
            bad_edges = nm[~good]
            if bad_edges.size:
                ends = np.stack([keys[bad_edges] // nn, keys[bad_edges] % nn], axis=1)
                mids = 0.5 * (self.v[ends[:, 0]] + self.v[ends[:, 1]])
                c0 = int(counts[bad_edges[0]])
                if c0 % 2:
                    why = "an odd number of triangles cannot pair into sheets"
                elif inseparable[~good][0]:
                    why = "no pairing of its triangles separates the sheets"
                else:
                    why = "the triangles around it do not alternate in orientation, or coincide"
                src = self.vert_src[ends]
                self.refuse(
                    "nonmanifold_edges", bad_edges.size,
                    f"surface is not edge-manifold: {_plural(bad_edges.size, 'edge')} shared by more than 2 triangles "
                    f"(up to {int(counts[bad_edges].max())}) that cannot be split unambiguously ({why}), e.g. edge "
                    f"({int(src[0, 0])}, {int(src[0, 1])}) with {c0} triangles at {_fmt(mids[0])}",
                    locations=mids[_spread(len(mids))], indices=src[: _INDICES // 2].reshape(-1), index_kind="vertex",
                )
        else:
            nc, label = _components(3 * m, np.concatenate(pa), np.concatenate(pb))
        # fans: components of the corner graph; the first fan of a vertex keeps its number
        lab_vertex = np.empty(nc, dtype=np.int64)
        lab_vertex[label] = t.reshape(-1)
        lab_min = np.full(nc, 3 * m, dtype=np.int64)
        np.minimum.at(lab_min, label, np.arange(3 * m))
        lo_order = np.lexsort((lab_min, lab_vertex))
        firstfan = np.ones(nc, dtype=bool)
        firstfan[lo_order[1:]] = lab_vertex[lo_order[1:]] != lab_vertex[lo_order[:-1]]
        extra = lo_order[~firstfan[lo_order]]
        new_id = lab_vertex.copy()
        new_id[extra] = n + np.arange(extra.size)
        self.v_post, self.vsrc_post = self.v, self.vert_src
        if extra.size:
            src_v = lab_vertex[extra]
            self.v = np.concatenate([self.v, self.v[src_v]])
            self.x = np.concatenate([self.x, self.x[src_v]])
            self.vert_src = np.concatenate([self.vert_src, self.vert_src[src_v]])
            self.geo = np.concatenate([self.geo, self.geo[src_v]])
            self.pid = np.concatenate([self.pid, self.pid[src_v]])
            self.t = new_id[label].reshape(-1, 3)
        self._report_merges_and_splits(split_edges, edge_ends, self.split_nonmanifold)

    # -- orientation ---------------------------------------------------------------------------
    def _face_adjacency(self):
        t = self.t
        hfrom, hto, inv, counts, keys = _edge_table(t, len(self.v))
        order, starts = _edge_halfedges(inv, counts)
        e2 = np.flatnonzero(counts == 2)
        h1, h2 = order[starts[e2]], order[starts[e2] + 1]
        same_dir = hfrom[h1] == hfrom[h2]
        return h1 // 3, h2 // 3, same_dir, counts, inv

    def _orientation(self, final=True):
        """Make the orientation consistent per component (of triangles joined by manifold edges).

        Parity propagation with scipy.sparse.csgraph: on the doubled graph (node f = triangle f
        as is, node f + m = flipped) a consistent pair joins (f, g) and (f+m, g+m), an
        inconsistent one (f, g+m) and (f+m, g); the component of f's root gives every triangle
        its flip bit, and f and f+m in one component means non-orientable. The minority of each
        component is flipped (which side is outward is decided per shell later). Run once before
        splitting non-manifold edges (``final=False``, so that their pairing sees consistent
        triangles) and once after; the net flips are reported.
        """
        m = len(self.t)
        f, g, same, counts, inv = self._face_adjacency()
        ncomp, comp = _components(m, f, g)
        flip = np.zeros(m, dtype=bool)
        if same.any():
            a = np.concatenate([f, f + m])
            b = np.concatenate([np.where(same, g + m, g), np.where(same, g, g + m)])
            _, lab = _components(2 * m, a, b)
            nonorientable = np.zeros(ncomp, dtype=bool)
            np.logical_or.at(nonorientable, comp, lab[:m] == lab[m:])
            root = np.full(ncomp, m, dtype=np.int64)
            np.minimum.at(root, comp, np.arange(m))
            flip = lab[:m] != lab[root[comp]]
            nflip = np.bincount(comp, weights=flip, minlength=ncomp)
            size = np.bincount(comp, minlength=ncomp)
            flip ^= (nflip > size / 2.0)[comp]
            flip &= ~nonorientable[comp]
            if final and nonorientable.any():
                bad = np.flatnonzero(nonorientable)
                tri = np.array([np.flatnonzero(comp == c)[0] for c in bad[:_SAMPLES]])
                pts = self.tri_point(tri)
                self.refuse(
                    "nonorientable", bad.size,
                    f"surface is not orientable: {_plural(bad.size, 'component')} (Moebius-like, "
                    f"{int(size[bad].sum())} triangles) cannot be oriented consistently, e.g. near {_fmt(pts[0])}",
                    locations=pts, indices=self.tri_src[tri], index_kind="triangle",
                )
        if flip.any():
            self.flip_rows(flip)
        if not final:
            self.preflip = flip
            return
        net = flip ^ self.preflip if getattr(self, "preflip", None) is not None else flip
        fl = np.flatnonzero(net)
        if fl.size:
            pts = self.tri_point(fl[_spread(fl.size)])
            ncf = int(unique(comp[fl]).size)
            self.add(
                "inconsistent_orientation", "flipped", fl.size,
                f"flipped {_plural(fl.size, 'triangle')} whose orientation disagreed with their neighbours "
                f"(in {_plural(ncf, 'component')}), e.g. {self.tri_label(fl[0])} at {_fmt(self.tri_point(fl[:1])[0])}",
                locations=pts, indices=self.tri_src[fl], index_kind="triangle",
            )

    # -- holes ---------------------------------------------------------------------------------
    def _holes(self):
        t = self.t
        n = len(self.v)
        hfrom, hto, inv, counts, keys = _edge_table(t, n)
        bh = np.flatnonzero(counts[inv] == 1)  # boundary half-edges
        if bh.size == 0:
            return
        out_count = np.bincount(hfrom[bh], minlength=n)
        in_count = np.bincount(hto[bh], minlength=n)
        if out_count.max() > 1 or np.any(out_count != in_count):
            # boundary loops cannot be followed (non-manifold or inconsistent left-overs)
            be = unique(inv[bh])
            edges = np.stack([keys[be] // max(n, 1), keys[be] % max(n, 1)], axis=1)
            nh = count_boundary_loops(edges, n)
            mids = 0.5 * (self.v[edges[:, 0]] + self.v[edges[:, 1]])
            self.refuse(
                "holes", nh,
                f"surface is open: {_plural(be.size, 'boundary edge')} in {_plural(nh, 'hole')} (boundary not a "
                f"simple loop), e.g. at {_fmt(mids[0])}",
                locations=mids[_spread(len(mids))],
            )
            return
        out_he = np.full(n, -1, dtype=np.int64)
        out_he[hfrom[bh]] = np.arange(bh.size)
        succ = out_he[hto[bh]]
        nl, loop = _components(bh.size, np.arange(bh.size), succ)
        size = np.bincount(loop, minlength=nl)
        # loop centroid: edge midpoints weighted by length (normalised coordinates)
        xa, xb = self.x[hfrom[bh]], self.x[hto[bh]]
        ln = np.linalg.norm(xb - xa, axis=1)
        wsum = np.bincount(loop, weights=ln, minlength=nl)
        mid = 0.5 * (xa + xb)
        cen = np.stack([np.bincount(loop, weights=mid[:, j] * ln, minlength=nl) for j in range(3)], axis=1)
        cen /= np.maximum(wsum, 1e-300)[:, None]
        centres_model = self.to_model(cen)
        closable = (size <= self.max_hole_edges) & (size >= 3) if self.close_holes else np.zeros(nl, dtype=bool)
        # a loop through the same point twice (copies of a split vertex) is pinched: a fan
        # would leave two coincident edges there; such holes are left open
        g = self.geo[hfrom[bh]]
        _, ginv, gcnt = unique(loop * (int(self.geo.max()) + 1) + g, return_inverse=True, return_counts=True)
        pinched = np.zeros(nl, dtype=bool)
        pinched[loop[gcnt[ginv.reshape(-1)] > 1]] = True
        npinched = int(np.count_nonzero(closable & pinched))
        closable &= ~pinched
        shut = np.flatnonzero(closable)
        open_ = np.flatnonzero(~closable)
        if open_.size:
            worst = open_[np.argsort(-size[open_], kind="stable")]
            if self.close_holes:
                nbig = int(np.count_nonzero(size[open_] > self.max_hole_edges))
                parts = [f"{nbig} larger than max_hole_edges={self.max_hole_edges}"] if nbig else []
                if npinched:
                    parts.append(f"{npinched} whose boundary passes twice through the same point")
                if open_.size - nbig - npinched:
                    parts.append(f"{open_.size - nbig - npinched} with fewer than 3 edges")
                why = "not closed: " + ", ".join(parts)
            else:
                why = "use close_holes=True to close holes up to max_hole_edges edges"
            if open_.size == 1:
                what = f"1 hole of {int(size[open_[0]])} boundary edges around {_fmt(centres_model[open_[0]])}"
            else:
                sizes = size[worst]
                shown = ", ".join(str(int(c)) for c in sizes[:5]) + (", ..." if sizes.size > 5 else "")
                what = (
                    f"{open_.size} holes with {int(sizes.sum())} boundary edges ({shown} edges), the largest around "
                    f"{_fmt(centres_model[worst[0]])}"
                )
            self.refuse(
                "holes", open_.size, f"surface is open: {what} ({why})",
                locations=centres_model[worst[:_SAMPLES]], indices=self.vert_src[hfrom[bh][loop == worst[0]]],
                index_kind="vertex",
            )
        if shut.size:
            tri3 = shut[size[shut] == 3]
            fan = shut[size[shut] > 3]
            new_tris = []
            # 3-edge holes: one triangle (b, a, c) for the loop a -> b -> c
            if tri3.size:
                first = np.full(nl, bh.size, dtype=np.int64)
                np.minimum.at(first, loop, np.arange(bh.size))
                h0 = first[tri3]
                a_, b_ = hfrom[bh[h0]], hto[bh[h0]]
                c_ = hto[bh[succ[h0]]]
                new_tris.append(np.stack([b_, a_, c_], axis=1))
            new_v = 0
            if fan.size:
                cid = np.full(nl, -1, dtype=np.int64)
                cid[fan] = n + np.arange(fan.size)
                sel = np.flatnonzero(np.isin(loop, fan))
                new_tris.append(np.stack([hto[bh[sel]], hfrom[bh[sel]], cid[loop[sel]]], axis=1))
                self.x = np.concatenate([self.x, cen[fan]])
                self.v = np.concatenate([self.v, centres_model[fan]])
                self.vert_src = np.concatenate([self.vert_src, np.full(fan.size, -1, dtype=np.int64)])
                g0 = self.geo.max(initial=-1) + 1
                self.geo = np.concatenate([self.geo, g0 + np.arange(fan.size)])
                p0 = self.pid.max(initial=-1) + 1
                self.pid = np.concatenate([self.pid, p0 + np.arange(fan.size)])
                new_v = fan.size
            nt = np.concatenate(new_tris)
            self.t = np.concatenate([self.t, nt])
            self.tri_src = np.concatenate([self.tri_src, np.full(len(nt), -1, dtype=np.int64)])
            sizes = np.sort(size[shut])[::-1]
            shown = ", ".join(str(int(s)) for s in sizes[:5]) + (", ..." if sizes.size > 5 else "")
            self.add(
                "holes", "fixed", shut.size,
                f"closed {_plural(shut.size, 'hole')} ({shown} edges) with {_plural(len(nt), 'new triangle')} and "
                f"{_plural(new_v, 'new vertex', 'new vertices')} (fan from the hole centroid), "
                f"e.g. a hole of {int(size[shut[0]])} edges around {_fmt(centres_model[shut[0]])}",
                locations=centres_model[shut[:_SAMPLES]],
            )

    # -- shells --------------------------------------------------------------------------------
    def _shells(self):
        from .distance import winding_number

        t, x = self.t, self.x
        m = len(t)
        f, g, same, counts, inv = self._face_adjacency()
        ns, shell = _components(m, f, g)
        open_tri = (counts[inv] == 1).reshape(-1, 3).any(axis=1)
        is_open = np.zeros(ns, dtype=bool)
        np.logical_or.at(is_open, shell, open_tri)
        p = x[t]
        six = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2]))
        vol = np.bincount(shell, weights=six, minlength=ns) / 6.0
        lo = np.full((ns, 3), np.inf)
        hi = np.full((ns, 3), -np.inf)
        pmin, pmax = p.min(axis=1), p.max(axis=1)
        for j in range(3):
            np.minimum.at(lo[:, j], shell, pmin[:, j])
            np.maximum.at(hi[:, j], shell, pmax[:, j])
        sdiag = np.linalg.norm(hi - lo, axis=1)
        closed = ~is_open
        flat = closed & (np.abs(vol) <= REL_TOL * sdiag**3)
        if flat.any():
            bad = np.flatnonzero(flat)
            pts = self.to_model(0.5 * (lo[bad] + hi[bad]))
            self.refuse(
                "zero_volume_shells", bad.size,
                f"{_plural(bad.size, 'closed shell')} enclosing no volume (flat or self-cancelling), "
                f"e.g. around {_fmt(pts[0])}",
                locations=pts[:_SAMPLES],
            )
        good = np.flatnonzero(closed & ~flat)
        # probe point of each shell: centroid of its largest triangle
        area2 = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
        # (the first triangle within 1e-6 of the largest area: independent of rounding)
        amax = np.zeros(ns)
        np.maximum.at(amax, shell, area2)
        cand = np.flatnonzero(area2 >= amax[shell] * (1 - 1e-6))
        best = np.full(ns, m, dtype=np.int64)
        np.minimum.at(best, shell[cand], cand)
        probe = p[best].mean(axis=1)
        depth = np.zeros(ns, dtype=np.int64)
        if good.size > 1:
            for j in good:
                cand = good[(good != j) & np.all((probe[good] >= lo[j]) & (probe[good] <= hi[j]), axis=1)]
                if cand.size == 0:
                    continue
                w = winding_number(x, t[shell == j], probe[cand])
                depth[cand] += np.abs(w) > 0.5
        want = np.where(depth % 2 == 0, 1.0, -1.0)
        wrong = good[np.sign(vol[good]) != want[good]]
        self.n_shells = int(good.size)
        self.n_cavities = int(np.count_nonzero(depth[good] % 2))
        self.n_solids = self.n_shells - self.n_cavities
        if wrong.size:
            flip = np.isin(shell, wrong)
            nt = int(flip.sum())
            pts = self.to_model(probe[wrong])
            if ns == 1:
                msg = (
                    f"surface was inverted (signed volume {vol[0] * self.scale**3:.6g} < 0, triangles facing inward): "
                    f"flipped all {nt} triangles"
                )
            else:
                inward = int(np.count_nonzero(want[wrong] < 0))
                msg = (
                    f"flipped {_plural(wrong.size, 'shell')} of {ns} ({nt} triangles) whose orientation contradicted "
                    f"their nesting ({inward} made to face into a cavity, {wrong.size - inward} made to face outward), "
                    f"e.g. the shell through {_fmt(pts[0])}"
                )
            self.add("inverted_shells", "flipped", wrong.size, msg, locations=pts[:_SAMPLES])
            self.flip_rows(flip)
        if good.size > 1:
            pts = self.to_model(probe[good])
            self.add(
                "shells", "noted", good.size,
                f"{_plural(good.size, 'closed shell')}: {_plural(self.n_solids, 'solid')} and "
                f"{_plural(self.n_cavities, 'cavity', 'cavities')}, e.g. a shell through {_fmt(pts[0])}",
                locations=pts[:_SAMPLES],
            )

    # -- self-intersections ----------------------------------------------------------------------
    def _self_intersections(self):
        from .self_intersection import find_self_intersections

        res = find_self_intersections(self.x, self.t, vertex_ids=self.geo, tol=self.tol,
                                      max_found=MAX_SELF_INTERSECTIONS)
        if len(res) == 0:
            if not res.complete:  # too many overlapping triangles to examine, none crossing so far
                self.refuse(
                    "self_intersections", 0,
                    f"surface could not be checked for self-intersections: its triangles overlap too much (more "
                    f"than {res.n_candidates:,} pairs of triangles close enough to cross); it looks like a triangle "
                    "soup or a surface tangled all over: clean it up or decimate it",
                )
            return
        pick = _spread(len(res))
        pts = self.to_model(res.points[pick])
        parts = [f"{self.pair_label(res.pairs[i, 0], res.pairs[i, 1])} at {_fmt(p)}" for i, p in zip(pick, pts)]
        count = _plural(len(res), "intersecting triangle pair") if res.complete else (
            f"at least {len(res):,} intersecting triangle pairs (the search stopped there)")
        self.refuse(
            "self_intersections", len(res),
            f"surface self-intersects: {count}, e.g. " + "; ".join(parts),
            locations=pts, indices=self.tri_src[res.pairs[pick]].reshape(-1), index_kind="triangle",
        )

    def _thin(self):
        regions = thin_regions(self.v, self.t, self.finest_cell)
        if regions:
            locs = [r[0] for r in regions]
            self.add(
                "thin_regions", "noted", len(regions),
                f"{_plural(len(regions), 'region')} thinner than the finest cell {self.finest_cell:.6g} will lose "
                f"material, e.g. thickness {regions[0][1]:.3g} at {_fmt(regions[0][0])}",
                locations=locs[:_SAMPLES],
            )

    # -- results -------------------------------------------------------------------------------
    def result_arrays(self):
        return np.ascontiguousarray(self.v, dtype=np.float64), np.ascontiguousarray(self.t, dtype=np.int64)


def _run(vertices, triangles, name, close_holes, max_hole_edges, split_nonmanifold, finest_cell):
    return _Repairer(vertices, triangles, name, close_holes, max_hole_edges, split_nonmanifold, finest_cell).run()


# ---------------------------------------------------------------------------------------------
# public API


def validate(
    vertices, triangles, *, name=None, close_holes=False, max_hole_edges=MAX_HOLE_EDGES, split_nonmanifold=True,
    finest_cell=None,
) -> ValidationReport:
    """Check ``(vertices, triangles)`` and say what :func:`repair` (same options) would do.

    Never raises for bad input: everything is a finding (``report.ok`` is True when the surface
    can be meshed as it is, ``report.repairable`` when repair would succeed). ``finest_cell``
    (model units), if given, adds a ``thin_regions`` note (see :func:`thin_regions`).
    ``name`` prefixes the messages (usually the file name).
    """
    r = _run(vertices, triangles, name, close_holes, max_hole_edges, split_nonmanifold, finest_cell)
    return ValidationReport(r.findings, r.n_in, r.m_in, name, r.n_shells, r.n_solids, r.n_cavities)


def repair(
    vertices, triangles, close_holes=False, max_hole_edges=MAX_HOLE_EDGES, split_nonmanifold=True, *, name=None,
    finest_cell=None,
):
    """Repair what is safe; returns ``(vertices (n', 3) float64, triangles (m', 3) int64, RepairReport)``.

    See the module docstring for what is repaired and what is refused. Raises
    :class:`~core.errors.SurfaceError` when something is refused; its message lists every
    refused problem (``"; "``-separated, with counts and locations) and its ``report``
    attribute holds the :class:`RepairReport` of the attempt. Kept vertices have exactly their
    input coordinates; input indices of the output elements are in
    ``report.triangle_source`` / ``report.vertex_source``.
    """
    r = _run(vertices, triangles, name, close_holes, max_hole_edges, split_nonmanifold, finest_cell)
    options = {
        "close_holes": bool(close_holes),
        "max_hole_edges": int(max_hole_edges),
        "split_nonmanifold": bool(split_nonmanifold),
        "finest_cell": finest_cell,
    }
    stopped = not hasattr(r, "t") or not hasattr(r, "geo")
    v, t = (np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)) if stopped else r.result_arrays()
    report = RepairReport(
        r.findings, r.n_in, r.m_in, name,
        n_vertices_out=len(v), n_triangles_out=len(t),
        n_shells=r.n_shells, n_solids=r.n_solids, n_cavities=r.n_cavities, options=options,
        triangle_source=None if stopped else r.tri_src.copy(), vertex_source=None if stopped else r.vert_src.copy(),
    )
    refused = report.refused
    if refused:
        pre = f"{name}: " if name else ""
        msgs = [refused[0].message] + [f.message[len(pre):] if pre else f.message for f in refused[1:]]
        err = SurfaceError("; ".join(msgs))
        err.report = report
        raise err
    return v, t, report


def repaired_surface(vertices, triangles, name=None, **options):
    """:func:`repair` then ``Surface(vertices, triangles, name)``: returns ``(Surface, RepairReport)``.

    ``options`` are those of :func:`repair`. The surface is built without merging (split
    non-manifold vertices are duplicates on purpose) and passes ``Surface.check()``.
    """
    v, t, report = repair(vertices, triangles, name=name, **options)
    return Surface(v, t, name=name), report


def thin_regions(vertices, triangles, finest_cell):
    """Regions thinner than ``finest_cell`` (model units), where meshing will lose material.

    Uses :func:`core.thickness.triangle_thickness` (wall thickness or gap width along the
    triangle normals, up to ``finest_cell``) on a valid (closed, outward) surface. Triangles
    thinner than ``finest_cell`` are grouped into regions (connected through shared vertices);
    returns a list of ``(location (x, y, z) tuple, thickness float)``, one per region, thinnest
    first, the location being the centroid of the region's thinnest triangle.
    """
    from .thickness import triangle_thickness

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
