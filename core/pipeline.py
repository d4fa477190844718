"""The meshing pipeline: ``generate(surface, settings, progress=None, cancel=None)``.

Stages, in order: ``sizing`` (curvature/thickness target sizes), ``octree`` (refine + strong
balance + pairing), ``dual`` (all-hex dual mesh with transition templates) and ``final``
(buffer-zone clearing, restriction, buffer layer, optimisation; see :mod:`.final` when it
exists). Every result comes back in the input's units.

``progress(stage, fraction, message)`` is called at stage boundaries and inside long stages;
``cancel()`` is polled at the same points and, when it returns true, the run stops with
:class:`~.errors.CancelledError` and returns nothing (no partial mesh).

``finish()`` ("finish now") is polled by the final stage's optimisation (where its time budget
is: between sweeps, L-BFGS trials, colour classes and polish LPs) and before each improvement
attempt: once it returns true the run stops optimising and returns the best mesh so far,
measured and reported as usual, with ``report["final"]["finished_early"]`` true and a warning
when the quality target was not reached. A request made while the first mesh is still being
built or untangled takes effect when its optimisation's quality phase starts (a run finished
then would give an inverted mesh). Such a mesh depends on when ``finish`` turned true; a run
left alone is deterministic.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .dual import KIND_NAMES, build_dual
from .errors import CancelledError, StageNotAvailableError
from .frame import OctreeFrame
from .octree import build_octree
from .quality import quality_summary, scaled_jacobian
from .resources import peak_rss_mb
from .settings import Settings
from .sizing import SurfaceSizeFields, surface_cell_size, triangle_target_sizes
from .unique import unique


#: the final stage's progress stages that optimise: where a ``finish`` request takes effect
#: (the first optimisation, then the improvement attempts; see the module docstring)
OPTIMISING_STAGES = frozenset({"optimise", "fit", "refine", "recut", "resume", "restart"})


@dataclass
class HexMeshResult:
    """A hex mesh in input units with per-hex data and a JSON-safe report.

    ``points``: (V,3) float64 input units; ``hexes``: (H,8) int64, VTK_HEXAHEDRON order;
    ``cell_data``: per-hex arrays (``scaled_jacobian``; ``kind``, the dual or buffer kind of a
    hex; the final stage's ``solid``, the 0-based number of the input solid the hex fills, see
    :mod:`.solids`; the octree stage's ``level``); ``report``: plain dict.
    """

    points: np.ndarray
    hexes: np.ndarray
    stage: str
    cell_data: dict = field(default_factory=dict)
    report: dict = field(default_factory=dict)
    octree: object = None
    frame: OctreeFrame | None = None


class _Runner:
    def __init__(self, progress, cancel, finish=None):
        self.progress = progress
        self.cancel = cancel
        self.finish = finish
        #: ``finish()`` was true where it ends the optimisation (:meth:`finishing`)
        self.finished_early = False
        self.seconds = {}
        self.extra = {}

    def finishing(self):
        """Whether the run was asked to finish now (``finish()`` true, remembered); the final
        stage asks where it would start or continue an optimisation."""
        if not self.finished_early and self.finish is not None and self.finish():
            self.finished_early = True
        return self.finished_early

    def step(self, stage, fraction, message=""):
        if self.cancel is not None and self.cancel():
            raise CancelledError(f"cancelled during {stage}")
        if self.progress is not None:
            self.progress(stage, float(fraction), message)

    def add_seconds(self, stage, seconds):
        """Add ``seconds`` (wall) to ``stage``'s total (a stage that runs in several pieces)."""
        self.seconds[stage] = round(self.seconds.get(stage, 0.0) + seconds, 4)

    def timed(self, stage, fn, *args, **kwargs):
        self.step(stage, 0.0, f"{stage}...")
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        self.seconds[stage] = round(time.perf_counter() - t0, 4)
        self.step(stage, 1.0, f"{stage} done")
        return out


def build_frame_and_sizes(surface, settings: Settings, fields: SurfaceSizeFields | None = None):
    """Octree frame and per-triangle target sizes (grid units) for ``settings``; ``fields``
    reuses the curvature and thickness of earlier calls on the same surface."""
    h = surface_cell_size(surface, settings)
    frame, surface_level = OctreeFrame.around(surface.bbox, h, settings.margin_cells, settings.max_refinement)
    target = triangle_target_sizes(surface, h, settings, fields) / frame.unit
    return frame, surface_level, target


def octree_for(surface, settings: Settings, runner: _Runner | None = None, fields: SurfaceSizeFields | None = None):
    """Build the octree of ``surface`` (stages ``sizing`` and ``octree``); ``fields`` as in
    :func:`build_frame_and_sizes`."""
    runner = runner or _Runner(None, None)
    frame, surface_level, target = runner.timed("sizing", build_frame_and_sizes, surface, settings, fields)
    tri_grid = frame.to_grid(surface.vertices)[surface.triangles]
    octree = runner.timed("octree", build_octree, tri_grid, target, frame, surface_level)
    return octree


def octree_as_hexes(octree):
    """Leaves as hexes (input units): ``(points, hexes, level)``."""
    from .dual import VTK_CORNER_BITS
    from .cellkeys import unique_points

    size = octree.leaf_size()
    corners = octree.leaf_min_corners()[:, None, :] + VTK_CORNER_BITS[None] * size[:, None, None]
    uniq, inverse = unique_points(corners.reshape(-1, 3))
    return octree.frame.to_input(uniq), inverse.reshape(-1, 8), octree.leaf_level


def thin_feature_warnings(surface, octree, max_regions=5) -> list:
    """Warnings for walls or gaps thinner than two finest cells, where the mesh loses material
    (or bridges a gap); each names the thickness and where it is, in input units."""
    from .repair import thin_regions

    finest = octree.frame.finest_cell
    regions = thin_regions(surface.vertices, surface.triangles, 2.0 * finest)
    out = []
    for (x, y, z), thickness in regions[:max_regions]:
        out.append(
            f"wall or gap of {thickness:.4g} near ({x:.4g}, {y:.4g}, {z:.4g}) is thinner than two finest "
            f"cells ({2 * finest:.4g}): material there may be lost; raise the resolution to keep it"
        )
    if len(regions) > max_regions:
        out.append(f"... and {len(regions) - max_regions} more thin regions")
    return out


def deviation_warnings(final_report: dict, settings: Settings) -> list:
    """A warning when the final mesh stays farther from the surface than
    ``settings.max_deviation``: ``final_report`` is ``report["final"]``; the deviation is
    two-sided, as a share of the surface's bounding-box diagonal. The advice follows what the
    fit refinement did (its attempts in ``final_report["attempts"]``, and ``fit_first``, the
    one before the first optimisation, which counts in the number named): none ran, or fewer than
    allowed were kept, so a larger time budget lets it run (or the resolution); it ran as often
    as allowed, or was tried and not kept (it cost more quality than allowed), so only the
    resolution helps: sharp edges and corners are rounded off at the scale of the cells."""
    from .final import MAX_FIT_REFINEMENTS

    dev = final_report.get("deviation")
    if not dev or dev["max_rel"] <= dev["bound_rel"]:
        return []
    head = (f"the mesh boundary is up to {100 * dev['max_rel']:.2f}% of the bounding-box diagonal "
            f"({dev['max']:.4g} input units) from the surface, more than max_deviation "
            f"({100 * dev['bound_rel']:.2f}%)")
    fits = [a for a in final_report.get("attempts", []) if a.get("kind") == "fit" and "branch" not in a
            and a.get("min_sj") is not None]
    kept = sum(bool(a.get("kept")) for a in fits)
    rejected = [a for a in fits if not a.get("kept")]
    rounded = "sharp edges and corners are rounded off at the scale of the surface cells"
    if rejected and dev["max"] > 0:  # more budget gives the same refinement, not kept again
        fit = min(rejected, key=lambda a: a.get("deviation", np.inf))
        diagonal = dev["max"] / dev["max_rel"]
        reached = (f" to {100 * fit['deviation'] / diagonal:.2f}% (min scaled Jacobian {fit['min_sj']:.3f})"
                   if "deviation" in fit else "")
        return [f"{head}: a fit refinement{reached} was not kept, it cost more quality than it gained; raise "
                f"the resolution ({rounded})"]
    if kept >= MAX_FIT_REFINEMENTS:
        first = bool((final_report.get("fit_first") or {}).get("taken"))  # one more, before optimising
        return [f"{head} after {kept + first} fit refinements (the most a run makes); raise the resolution "
                f"({rounded})"]
    return [f"{head}: raise the time budget (now {settings.time_budget:g} work seconds) so the fit refinement "
            f"can run{' again' if kept else ''}, or the resolution"]


def validity_warnings(summary: dict, settings: Settings) -> list:
    """Warnings for a final mesh a solver would reject: inverted or degenerate hexes.

    ``summary`` is :func:`core.quality.quality_summary`'s dict. Each warning says how many hexes
    are bad, the min scaled Jacobian, and which settings to change.
    """
    out = []
    n_inverted = int(summary.get("n_sj_below_0", 0))
    n_degenerate = int(summary.get("n_degenerate", 0))
    if n_inverted or n_degenerate:
        advice = []
        if settings.clearing != "sdf":
            advice.append(f"use clearing 'sdf' (now {settings.clearing!r})")
        advice.append(f"raise the time budget (now {settings.time_budget:g} work seconds) or the resolution")
        out.append(
            f"{n_inverted} inverted and {n_degenerate} degenerate hexes (min scaled Jacobian "
            f"{summary.get('min_sj', float('nan')):.3f}): the mesh is not valid for a solver; "
            + " or ".join(advice)
        )
    return out


def finished_early_warnings(final_report: dict, summary: dict, settings: Settings) -> list:
    """A warning when the run was finished on request (``finish``) below the quality target:
    what it reached, after how much of the budget, and that such a mesh is not reproducible."""
    if not final_report.get("finished_early") or summary.get("min_sj", 1.0) >= settings.quality_target:
        return []
    return [
        f"finished on request at min scaled Jacobian {summary['min_sj']:.3f} after "
        f"{final_report.get('work_seconds', 0.0):.1f} of {settings.time_budget:g} work seconds, below the "
        f"quality target {settings.quality_target:g}: the best mesh so far; it depends on when the run was "
        "finished (a run left alone gives the same mesh every time)"
    ]


def check_size(octree, settings: Settings, available=None):
    """Refuse, before the expensive stages, a mesh that exceeds ``settings.max_hexes`` or the
    free memory; the message says which setting to change."""
    from .errors import ResourceLimitError
    from .resources import BYTES_PER_DUAL_HEX, DUAL_HEXES_PER_LEAF, available_memory_bytes

    estimate = int(octree.n_leaves * DUAL_HEXES_PER_LEAF)
    need = estimate * BYTES_PER_DUAL_HEX
    density = (
        f"target_hexes (now {settings.target_hexes})" if settings.target_hexes is not None
        else f"cell_size (now {settings.cell_size:g}; larger is coarser)" if settings.cell_size is not None
        else f"resolution (now {settings.resolution:g}; smaller is coarser)"
    )
    if settings.max_hexes is not None and estimate > settings.max_hexes:
        raise ResourceLimitError(
            f"this mesh would have about {estimate:,} dual hexes, more than max_hexes = {settings.max_hexes:,}; "
            f"lower the density with {density} or raise max_hexes"
        )
    available = available if available is not None else available_memory_bytes()
    if available is not None and need > 0.8 * available:
        raise ResourceLimitError(
            f"this mesh would have about {estimate:,} dual hexes and need about {need / 2**30:.1f} GB, "
            f"more than the {available / 2**30:.1f} GB of free memory allows; lower the density with {density}"
        )


def _repaired(surface, settings: Settings):
    """Safe repairs (merge, drop degenerate/duplicate triangles, orientation by nesting, splits);
    raises :class:`~.errors.SurfaceError` naming and locating what cannot be repaired."""
    from .repair import repaired_surface

    fixed, report = repaired_surface(
        surface.vertices, surface.triangles, name=getattr(surface, "name", None), close_holes=settings.close_holes
    )
    summary = report.to_dict()
    return fixed, summary


#: the density search's thickness range, in multiples of the first cell size's (see
#: :class:`.sizing.SurfaceSizeFields`): at the authors' counts the shared models' searches end
#: at 0.42-1.61x their first cell size, so one ray cast serves each of them.
THICKNESS_REACH = 2.0


def _search_density(surface, settings: Settings, runner: _Runner):
    """Find the cell size for ``settings.target_hexes``; returns ``(probe, settings)``."""
    from .density import search_cell_size
    from .distance import TriangleSurfaceDistance

    t0 = time.perf_counter()
    index = TriangleSurfaceDistance(surface.vertices, surface.triangles)
    h0 = surface_cell_size(surface, settings.with_(target_hexes=None))
    fields = SurfaceSizeFields(surface, reach=THICKNESS_REACH)
    best, history = search_cell_size(
        surface, settings, index, lambda s, st: octree_for(s, st, fields=fields), h0,
        step=lambda f, m: runner.step("density", f, m),
    )
    runner.seconds["density_search"] = round(time.perf_counter() - t0, 4)
    runner.extra["density_search"] = history
    runner.extra["_index"] = index
    settings = settings.with_(cell_size=best.cell_size)
    return best, settings


def generate(surface, settings: Settings | None = None, progress=None, cancel=None, finish=None) -> HexMeshResult:
    """Mesh ``surface`` (a :class:`~.surface.Surface`) up to ``settings.stage``; ``progress``,
    ``cancel`` and ``finish`` as in the module docstring."""
    settings = (settings or Settings()).validated()
    if settings.stage == "final":
        try:
            from . import final  # noqa: F401
        except ImportError as exc:  # a broken install (a module or one of its packages missing)
            raise StageNotAvailableError(
                f"the final stage (clearing, buffer layer, optimisation) could not be loaded ({exc}); "
                "reinstall HexMesh, or use stage 'dual' or 'octree'"
            ) from exc
    runner = _Runner(progress, cancel, finish)
    t_start = time.perf_counter()
    runner.step("check", 0.0, "checking and repairing the surface")
    surface, repair_report = _repaired(surface, settings)
    runner.extra["repair"] = repair_report
    surface.check()
    cached = None
    if settings.target_hexes is not None:
        cached, settings = _search_density(surface, settings, runner)
    octree = cached.octree if cached is not None else octree_for(surface, settings, runner)
    check_size(octree, settings)
    if settings.stage == "final":
        runner.extra["warnings"] = thin_feature_warnings(surface, octree)
    cell_data = {}
    if settings.stage == "octree":
        points, hexes, level = octree_as_hexes(octree)
        cell_data["level"] = level.astype(np.int32)
    else:
        dual = cached.dual if cached is not None else runner.timed("dual", build_dual, octree)
        points = octree.frame.to_input(dual.points_grid)
        hexes = dual.hexes
        cell_data["kind"] = dual.kind.astype(np.int32)
        if settings.stage == "final":
            from .final import finish

            d = cached.distance if cached is not None else None
            points, hexes, cell_data, octree = finish(
                surface, octree, points, hexes, cell_data, settings, runner, distance=d, index=runner.extra.pop("_index", None)
            )
    runner.step("report", 0.0, "measuring quality")
    sj = scaled_jacobian(points, hexes)
    cell_data["scaled_jacobian"] = sj
    report = {
        "stage": settings.stage,
        "n_vertices": int(points.shape[0]),
        "n_hexes": int(hexes.shape[0]),
        "n_leaves": int(octree.n_leaves),
        "surface_level": int(octree.surface_level),
        "max_level": int(octree.frame.max_level),
        "leaf_levels": {str(int(k)): int(v) for k, v in zip(*unique(octree.leaf_level, return_counts=True))},
        "surface_cell_size": float(octree.frame.unit * octree.frame.cell_size(octree.surface_level)),
        "seconds": dict(runner.seconds),
        "seconds_total": round(time.perf_counter() - t_start, 4),
        "peak_rss_mb": peak_rss_mb(),
        "settings": settings.as_dict(),
    }
    report.update(quality_summary(points, hexes))
    if settings.stage == "final":
        runner.extra.setdefault("warnings", []).extend(validity_warnings(report, settings))
        runner.extra["warnings"].extend(deviation_warnings(runner.extra["final"], settings))
        runner.extra["warnings"].extend(finished_early_warnings(runner.extra["final"], report, settings))
    report.update(runner.extra)
    if "kind" in cell_data:
        kinds, counts = unique(cell_data["kind"], return_counts=True)
        report["hex_kinds"] = {KIND_NAMES[int(k)]: int(c) for k, c in zip(kinds, counts)}
    runner.step("report", 1.0, "done")
    return HexMeshResult(points, hexes, settings.stage, cell_data, report, octree, octree.frame)
