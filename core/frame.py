"""The octree frame: how input coordinates map to the integer grid of the octree.

Conventions
-----------
* *Input units*: the coordinates of the surface as read (any length unit). Every result the
  core returns is in input units.
* *Grid units ("G")*: the octree root is the cube ``[0, 2**(max_level + 1)]**3`` in G, so a cell
  of the finest level ``max_level`` has size 2 G and every cell centre has integer G
  coordinates. A cell of level ``l`` has size ``2**(max_level + 1 - l)`` G.
* ``x_input = origin + unit * x_G``: ``unit`` is the input length of one G unit.

Unlike the authors' code, the root cube is larger than the model: the surface's bounding box
sits in the middle of the root with a margin of a few surface cells, so the dual mesh covers
the whole model (the authors' surface touches the root boundary where no dual hex can exist).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OctreeFrame:
    """Affine map between input units and octree grid units (see module docstring)."""

    origin: np.ndarray  # (3,) input units: position of the root cube's minimum corner
    unit: float  # input length of one grid unit
    max_level: int  # deepest level a leaf may have

    @property
    def root_size(self) -> int:
        """Side of the root cube in grid units."""
        return 2 ** (self.max_level + 1)

    def cell_size(self, level) -> np.ndarray:
        """Cell side at ``level`` in grid units (integer array or int)."""
        return np.left_shift(1, self.max_level + 1 - np.asarray(level, dtype=np.int64))

    @property
    def finest_cell(self) -> float:
        """Side of the finest cells a leaf may have (level ``max_level``), in input units."""
        return float(self.unit * self.cell_size(self.max_level))

    def to_grid(self, points: np.ndarray) -> np.ndarray:
        """Input units -> grid units (float64)."""
        return (np.asarray(points, dtype=np.float64) - self.origin) / self.unit

    def to_input(self, grid_points: np.ndarray) -> np.ndarray:
        """Grid units -> input units (float64)."""
        return np.asarray(grid_points, dtype=np.float64) * self.unit + self.origin

    @classmethod
    def around(cls, bbox: np.ndarray, surface_cell: float, margin_cells: float, extra_levels: int):
        """Frame whose root holds ``bbox`` plus ``margin_cells`` surface cells on every side.

        ``surface_cell`` (input units) becomes exactly the cell size of the *surface level*
        ``Ls = max_level - extra_levels``; the root side is ``surface_cell * 2**Ls``.
        Returns ``(frame, surface_level)``.
        """
        bbox = np.asarray(bbox, dtype=np.float64)
        extent = float(np.max(bbox[1] - bbox[0]))
        if not np.isfinite(extent) or surface_cell <= 0:
            raise ValueError("invalid bounding box or cell size")
        cells_across = extent / surface_cell + 2.0 * margin_cells
        surface_level = max(1, int(np.ceil(np.log2(max(cells_across, 2.0)))))
        max_level = surface_level + int(extra_levels)
        root = surface_cell * 2.0**surface_level
        centre = 0.5 * (bbox[0] + bbox[1])
        origin = centre - 0.5 * root
        unit = root / 2.0 ** (max_level + 1)
        return cls(origin=origin, unit=unit, max_level=max_level), surface_level
