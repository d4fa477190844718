"""Meshing settings: one density control plus method constants that are the same for every model.

Density: exactly one of ``resolution`` (surface cells across the longest side of the bounding
box, the default control), ``cell_size`` (surface cell side in input units) or
``target_hexes`` (final hex count to aim for; the core searches the cell size) is used, in
the order ``target_hexes`` > ``cell_size`` > ``resolution``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

STAGES = ("octree", "dual", "final")
DEFAULT_RESOLUTION = 40.0


@dataclass(frozen=True)
class Settings:
    #: surface cells across the longest bounding-box side (default density control)
    resolution: float = DEFAULT_RESOLUTION
    #: explicit surface cell side in input units (overrides ``resolution``)
    cell_size: float | None = None
    #: aim for this many hexes in the final mesh (overrides both; searched, within ~15%)
    target_hexes: int | None = None
    #: refuse before the expensive stages when the estimated hex count exceeds this (None: only
    #: the free-memory check applies)
    max_hexes: int | None = None
    #: levels of curvature/thickness refinement allowed below the surface level
    max_refinement: int = 3
    #: refine while (cell side) x (surface curvature) exceeds this angle, radians per cell
    curvature_angle: float = 0.6
    #: refine while the local thickness or gap is below this many cell sides
    thickness_cells: float = 2.56
    #: empty margin around the bounding box, in surface cells
    margin_cells: float = 3.0
    #: close small holes (up to 64 boundary edges) instead of refusing an open surface
    close_holes: bool = False
    #: stage to stop after: "octree", "dual" or "final"
    stage: str = "final"
    #: clearing rule of the final stage: "vertex" (paper), "sdf" (authors' code) or "both"
    clearing: str = "sdf"
    #: vertex clearing: minimum clearance to the surface, in longest local edges
    clearance: float = 0.5
    #: min scaled Jacobian at which the final stage ends (its optimisers aim at this or
    #: ``core.final.AIM_SJ_FLOOR`` (0.65), whichever is higher: a lower target ends the same run
    #: sooner, e.g. the bunny at default density at 0.57 after 13 s instead of 39 s for 0.605)
    quality_target: float = 0.65
    #: budget of the optimisation (the first run, its refinements, re-cuts and restart
    #: together), in work seconds: counted work, not wall time (a work second took 0.15-0.5 wall
    #: seconds on the 2-core machines it was measured on), so a run that ends at its budget
    #: gives the same mesh on a busy or slower machine (core.workclock; best mesh so far is
    #: returned)
    time_budget: float = 120.0
    #: the boundary may deviate from the surface (two-sided Hausdorff distance) by at most this
    #: share of the bounding-box diagonal; where the finished mesh deviates more, the octree is
    #: refined there and the mesh rebuilt (final stage; 0 turns this off)
    max_deviation: float = 0.005
    #: seed of every random choice (runs are deterministic)
    seed: int = 0

    def validated(self) -> "Settings":
        """Return self after checking ranges; raises ``ValueError`` with the field name."""
        if self.stage not in STAGES:
            raise ValueError(f"stage must be one of {', '.join(STAGES)}, not {self.stage!r}")
        if not (self.resolution > 1):
            raise ValueError(f"resolution must be > 1 (got {self.resolution})")
        if self.cell_size is not None and not (self.cell_size > 0):
            raise ValueError(f"cell_size must be positive (got {self.cell_size})")
        if self.target_hexes is not None and not (self.target_hexes >= 8):
            raise ValueError(f"target_hexes must be at least 8 (got {self.target_hexes})")
        if self.max_hexes is not None and not (self.max_hexes >= 8):
            raise ValueError(f"max_hexes must be at least 8 (got {self.max_hexes})")
        if not (0 <= self.max_refinement <= 6):
            raise ValueError(f"max_refinement must be in 0..6 (got {self.max_refinement})")
        if not (self.curvature_angle > 0):
            raise ValueError(f"curvature_angle must be positive (got {self.curvature_angle})")
        if not (self.thickness_cells > 0):
            raise ValueError(f"thickness_cells must be positive (got {self.thickness_cells})")
        if not (self.margin_cells >= 2):
            raise ValueError(f"margin_cells must be at least 2 (got {self.margin_cells})")
        if self.clearing not in ("vertex", "sdf", "both"):
            raise ValueError(f"clearing must be 'vertex', 'sdf' or 'both', not {self.clearing!r}")
        if not (0 < self.clearance < 2):
            raise ValueError(f"clearance must be in (0, 2) (got {self.clearance})")
        if not (0 < self.quality_target < 1):
            raise ValueError(f"quality_target must be in (0, 1) (got {self.quality_target})")
        if not (self.time_budget > 0):
            raise ValueError(f"time_budget must be positive (got {self.time_budget})")
        if not (0 <= self.max_deviation < 1):
            raise ValueError(f"max_deviation must be in [0, 1) (got {self.max_deviation})")
        return self

    def with_(self, **changes) -> "Settings":
        return replace(self, **changes)

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def field_names(cls):
        return [f.name for f in fields(cls)]
