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

Modules (one step or concern each, run in the order of :func:`_steps` on a shared
:class:`.state.RepairState`): ``inputs`` (arrays, indices, normalisation), ``merging``,
``degenerate`` (zero-area and duplicated triangles), ``orientation`` (per component, then
per shell), ``manifold``, ``holes``, ``intersections``, ``thin``; ``report`` (findings and
reports), ``messages`` and ``edges`` (half-edge tables) are shared by the steps.
"""

from __future__ import annotations

import numpy as np

from ..errors import SurfaceError
from ..surface import Surface
from .degenerate import drop_degenerate, drop_duplicates
from .holes import MAX_HOLE_EDGES, treat_holes
from .inputs import check_indices, normalise, read_arrays
from .intersections import MAX_SELF_INTERSECTIONS, check_self_intersections
from .manifold import make_manifold
from .merging import merge_vertices
from .messages import plural
from .orientation import orient, orient_shells
from .report import ACTIONS, Finding, RepairReport, ValidationReport
from .state import REL_TOL, RepairState, Stop
from .thin import note_thin_regions, thin_regions

__all__ = [
    "REL_TOL",
    "Finding",
    "ValidationReport",
    "RepairReport",
    "validate",
    "repair",
    "repaired_surface",
    "thin_regions",
    "MAX_HOLE_EDGES",
    "MAX_SELF_INTERSECTIONS",
    "ACTIONS",
]


def _steps(state):
    """Run the repair steps on ``state`` in order (each may refuse and stop the analysis)."""
    try:
        read_arrays(state)
        check_indices(state)
        normalise(state)
        merge_vertices(state)
        drop_degenerate(state)
        drop_duplicates(state)
        if len(state.t) < 4:
            state.refuse(
                "too_few_triangles", len(state.t),
                f"only {plural(len(state.t), 'triangle')} left after dropping degenerate and duplicated "
                f"triangles; a closed surface needs at least 4",
                stop=True,
            )
        orient(state, final=False)
        make_manifold(state)
        orient(state)
        treat_holes(state)
        orient_shells(state)
        check_self_intersections(state)
        state.compact()
        if state.finest_cell is not None and not any(f.action == "refused" for f in state.findings):
            note_thin_regions(state)
    except Stop:
        pass
    return state


def _run(vertices, triangles, name, close_holes, max_hole_edges, split_nonmanifold, finest_cell):
    return _steps(RepairState(vertices, triangles, name, close_holes, max_hole_edges, split_nonmanifold, finest_cell))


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
