"""Finding the surface cell size that gives a requested final hex count.

The final count is estimated without the expensive stages: octree -> dual -> signed distance
-> clearing, then ``core hexes + core boundary quads`` (one buffer hex per boundary quad).
Restriction and component filtering change it by a few per mille. The count follows roughly
a power law ``N ~ a * h**-p`` in the surface cell size ``h``; a secant search on
``log N`` vs ``log h`` (starting with p = 2.2, the median first slope measured on the 14
shared models; the later slopes ranged 1.6-2.8) stops at an estimate at most ``TOLERANCE_ABOVE``
(5%) above or ``TOLERANCE_BELOW`` (10%) below the target, usually after 2-3 evaluations, and
after ``MAX_EVALUATIONS`` (6) at the latest. The window is lopsided because the final stage's
refinements only add hexes (up to 18% over the searched count on the shared models) and
its attempts are kept only within 15% over the target: an estimate below the target leaves
them room, one above does not. With a symmetric 5%, bone (8,619 wanted) oscillated between
-9% and +10% for all six evaluations (12 s) and kept its first one, and bumpy_torus paid a
third evaluation (6 s) to go from -8% to -4%. The count is a step function of ``h`` and not
even monotone (cells change level in jumps; glass2: 12,605 / 12,779 / 12,828 / 11,708
estimated at h = 0.0615 / 0.0642 / 0.0674 / 0.0710), so the best evaluation (the least
:func:`miss`) is returned (the pipeline does not repeat it). Six evaluations rather than
four: with four, glass2 at the authors' count (11,602) stopped at 12,605 (+8.6%), the refinements
after the first optimisation took it to 13,264 hexes and the next one (min SJ 0.627) was not
kept, its 13,735 hexes being past the 15% window (0.614 in the end; the authors' 0.62); the
fifth evaluation lands at 11,708 and the final mesh at 0.630 with 12,960 hexes. Only searches
that have not converged after four evaluations change (bone oscillates between 7,8xx and
9,47x and keeps its best: two more probes, its six took 6.2 s beside other jobs); every
other shared model converges within four.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .clearing import clearing_distances, keep_mask
from .dual import build_dual
from .topology import boundary_quads

TOLERANCE_ABOVE = 0.05
TOLERANCE_BELOW = 0.10
MAX_EVALUATIONS = 6


@dataclass
class DensityProbe:
    cell_size: float
    estimate: int
    octree: object
    dual: object
    points: np.ndarray  # dual points, input units
    distance: np.ndarray  # signed distance at the dual points (exact where ``exact``)
    exact: np.ndarray | None = None  # (n,) bool; None: every distance is exact

    def complete(self, dist):
        """Make every distance exact (the pipeline reuses the chosen probe's arrays)."""
        if self.exact is not None:
            todo = np.flatnonzero(~self.exact)
            if todo.size:
                self.distance[todo] = dist.signed_distance(self.points[todo])
            self.exact = None


def probe(surface, settings, cell_size, dist, octree_for):
    """Build octree/dual at ``cell_size`` and estimate the final hex count (distances exact
    only where the clearing depends on them: :meth:`DensityProbe.complete` makes them all)."""
    octree = octree_for(surface, settings.with_(cell_size=cell_size, target_hexes=None))
    dual = build_dual(octree)
    points = octree.frame.to_input(dual.points_grid)
    d, exact = clearing_distances(dist, points, dual.hexes, surface.bbox, settings.clearing)
    keep = keep_mask(settings.clearing, d, points, dual.hexes, settings.clearance)
    core = dual.hexes[keep]
    n_quads = boundary_quads(core)[0].shape[0] if core.shape[0] else 0
    return DensityProbe(cell_size, int(core.shape[0] + n_quads), octree, dual, points, d, exact)


def miss(estimate, target) -> float:
    """How far ``estimate`` is from ``target``, in units of the tolerance on its side (at most
    1: accepted)."""
    r = estimate / target - 1.0
    return r / TOLERANCE_ABOVE if r >= 0 else -r / TOLERANCE_BELOW


def search_cell_size(surface, settings, dist, octree_for, initial_cell_size, step=None):
    """Secant search for ``settings.target_hexes``; returns ``(best probe, history)``, the
    best probe's distances all exact."""
    target = float(settings.target_hexes)
    h = float(initial_cell_size)
    p_exp = 2.2
    history = []
    best = None
    prev = None
    for _ in range(MAX_EVALUATIONS):
        if step is not None:
            step(len(history) / MAX_EVALUATIONS, f"density search: cell size {h:.4g}")
        pr = probe(surface, settings, h, dist, octree_for)
        history.append({"cell_size": h, "estimate": pr.estimate})
        if best is None or miss(pr.estimate, target) < miss(best.estimate, target):
            best = pr
        if miss(pr.estimate, target) <= 1.0:
            break
        if prev is not None and prev.estimate > 0 and pr.estimate > 0 and prev.cell_size != h:
            slope = -np.log(pr.estimate / prev.estimate) / np.log(h / prev.cell_size)
            if np.isfinite(slope) and 1.0 <= slope <= 4.0:
                p_exp = slope
        prev = pr
        ratio = max(pr.estimate, 1) / target
        h = h * ratio ** (1.0 / p_exp)
    if best is not None:
        best.complete(dist)
    return best, history
