"""Target cell sizes near the surface, from one density control and scale-free rules.

* The *surface cell size* ``h`` comes from the density control (``Settings.resolution``:
  ``h = longest bbox side / resolution``, or ``Settings.cell_size``).
* Per triangle, the target is
  ``min(h, (h / h_ref) * curvature_angle / kappa, thickness / thickness_cells)`` clamped to
  ``h / 2**max_refinement``, where ``h_ref = longest side / DEFAULT_RESOLUTION``: at the
  default density a cell is refined while its side times the surface curvature exceeds a fixed
  angle, and the whole curvature-driven size field scales with the density control, so one
  control changes the hex count monotonically. A cell is also refined while the wall thickness
  or gap is below ``thickness_cells`` cells: that rule stays absolute, because a thin wall
  needs cells across it at any density. Both rules are scale-free, so no threshold depends on
  the model.

Sizes are in input units.
"""

from __future__ import annotations

import numpy as np

from .settings import DEFAULT_RESOLUTION, Settings


def surface_cell_size(surface, settings: Settings) -> float:
    """Surface cell side ``h`` in input units."""
    if settings.cell_size is not None:
        return float(settings.cell_size)
    extent = float(np.max(surface.bbox[1] - surface.bbox[0]))
    return extent / float(settings.resolution)


class SurfaceSizeFields:
    """The surface's curvature and thickness for :func:`triangle_target_sizes`, computed once
    and reused across cell sizes (the density search evaluates up to six).

    The curvature does not depend on the cell size. The thickness does only through its
    search range ``max_distance`` (``thickness_cells * h``): values up to the range are exact
    and the rest are ``inf``, so the thickness for a range ``r`` follows exactly from one
    computed for any range ``R >= r`` (``where(t <= r, t, inf)``; checked bit for bit in the
    tests). A range beyond the stored one is computed at ``reach`` times the request, so a
    search that moves to coarser cells within that factor casts its rays once; ``reach``
    2 costs up to a third more than one cast at the requested range on the shared models (glass2
    1.37 -> 1.39 s, rocker 1.57 -> 2.06 s, teaport 0.73 -> 0.71 s); each later cell size within
    it then costs nothing. Distances in input units.
    """

    def __init__(self, surface, reach: float = 1.0):
        if not reach >= 1.0:
            raise ValueError(f"reach must be at least 1, not {reach!r}")
        self.surface = surface
        self.reach = float(reach)
        self._curvature = None
        self._thickness_range = -np.inf
        self._thickness = None

    def curvature(self) -> np.ndarray:
        """(m,) curvature per triangle, 1 / input units (:func:`.curvature.triangle_curvature`)."""
        if self._curvature is None:
            from .curvature import triangle_curvature

            s = self.surface
            self._curvature = np.asarray(triangle_curvature(s.vertices, s.triangles), dtype=np.float64)
        return self._curvature

    def thickness(self, max_distance: float) -> np.ndarray:
        """(m,) symmetric thickness (:func:`.thickness.triangle_thickness`) within
        ``max_distance``, ``inf`` where none is found that close."""
        r = float(max_distance)
        if r > self._thickness_range:
            from .thickness import triangle_thickness

            s = self.surface
            self._thickness_range = r * self.reach
            thick = triangle_thickness(s.vertices, s.triangles, max_distance=self._thickness_range)
            self._thickness = np.asarray(thick, dtype=np.float64)
        if r == self._thickness_range:
            return self._thickness
        return np.where(self._thickness <= r, self._thickness, np.inf)


def triangle_target_sizes(surface, h: float, settings: Settings, fields: SurfaceSizeFields | None = None) -> np.ndarray:
    """(m,) largest acceptable cell side near each triangle, input units; ``fields`` reuses
    the curvature and thickness of earlier calls on the same surface."""
    t = surface.triangles
    target = np.full(t.shape[0], float(h))
    finest = h / 2.0**settings.max_refinement
    if settings.max_refinement == 0:
        return target
    fields = fields or SurfaceSizeFields(surface)
    kappa = fields.curvature()
    h_ref = float(np.max(surface.bbox[1] - surface.bbox[0])) / DEFAULT_RESOLUTION
    with np.errstate(divide="ignore"):
        target = np.minimum(target, (h / h_ref) * settings.curvature_angle / np.maximum(kappa, 1e-300))
    thick = fields.thickness(settings.thickness_cells * h)
    target = np.minimum(target, np.where(np.isfinite(thick), thick / settings.thickness_cells, np.inf))
    return np.maximum(target, finest * 0.999)
