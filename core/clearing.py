"""Buffer-zone clearing: which dual hexes become the core mesh.

Distances follow the material convention: ``d > 0`` inside the material, ``d < 0`` outside,
in input units. Two rules from the method:

* **signed-distance rule** (the authors' code, ``keep_sdf``): keep a hex when at most two
  corners are outside and ``min(0, d_min) + 0.15 * max(0, d_max) >= 0``;
* **vertex clearing rule** (the paper, ``keep_vertex_clearing``): a vertex closer to the
  surface than ``factor * s_max`` (``s_max`` = longest edge of the hexes around it; outside
  vertices count as closer) deletes every hex around it. With ``factor = 0.5`` this leaves a gap
  of at least half the local cell size for the buffer layer, so no buffer hex starts as a
  sliver.

Every corner that passes the vertex rule is inside, so the vertex rule implies the
signed-distance rule: using both is the vertex rule. See docs/method-choices.md, "Clearing", for the
measurements behind the default.
"""

from __future__ import annotations

import numpy as np

from .topology import HEX_EDGES
from .unique import unique

CLEARING_RULES = ("vertex", "sdf", "both")


def hex_max_edge(points: np.ndarray, hexes: np.ndarray) -> np.ndarray:
    """(H,) longest of the 12 edges of each hex, input units."""
    e = points[hexes[:, HEX_EDGES[:, 0]]] - points[hexes[:, HEX_EDGES[:, 1]]]
    return np.sqrt(np.einsum("hek,hek->he", e, e).max(axis=1))


def vertex_max_edge(points: np.ndarray, hexes: np.ndarray) -> np.ndarray:
    """(V,) longest edge over the hexes incident to each vertex (0 for unused vertices)."""
    s = np.zeros(points.shape[0])
    np.maximum.at(s, hexes.ravel(), np.repeat(hex_max_edge(points, hexes), 8))
    return s


def keep_sdf(d: np.ndarray, hexes: np.ndarray, ratio: float = 0.15, max_outside: int = 2) -> np.ndarray:
    """Authors' signed-distance rule, (H,) bool."""
    dc = d[hexes]
    k = (dc < 0).sum(axis=1)
    dneg = np.minimum(dc.min(axis=1), 0.0)
    dpos = np.maximum(dc.max(axis=1), 0.0)
    return (k <= max_outside) & (dneg + ratio * dpos >= 0)


def keep_vertex_clearing(d: np.ndarray, points: np.ndarray, hexes: np.ndarray, factor: float = 0.5) -> np.ndarray:
    """Paper's vertex clearing rule, (H,) bool."""
    too_close = d < factor * vertex_max_edge(points, hexes)
    return ~too_close[hexes].any(axis=1)


def clearing_distances(dist, points, hexes, bbox, rule):
    """``(d, exact)``: signed distances (input units, positive inside) at ``points`` that give
    the clearing rule's exact decision, computed exactly only where it depends on them;
    ``dist`` has ``signed_distance(points)`` (:class:`.distance.TriangleSurfaceDistance`).

    A point strictly outside the surface's bounding box ``bbox`` (2, 3) is outside the material,
    and its distance to the box bounds its distance to the surface: it gets ``-(distance to the
    box)`` (>= the true, more negative value; ``exact`` false) unless it is a corner of a hex
    that the signed-distance rule keeps with those bounds (:func:`exact_where_needed`). The
    vertex rule needs only the sign there. So :func:`keep_mask` gives the same hexes as with
    exact distances everywhere (checked on the 14 shared models at two cell sizes, all three
    rules), and so does every use of the core's distances (they are exact at every corner of a
    kept hex that lies outside the box). 14-84% of the dual points lie outside the box there
    (the octree is a cube around the surface plus a margin; the flat eight 77-84%): their exact
    distances took 0.26-0.69 s per dual mesh (bumpy_torus, teaport, bunny, rocker, glass2).
    """
    lo, hi = np.asarray(bbox[0], dtype=np.float64), np.asarray(bbox[1], dtype=np.float64)
    gap = np.maximum(np.maximum(lo - points, points - hi), 0.0)
    outside = (gap > 0).any(axis=1)
    d = np.empty(len(points))
    d[~outside] = dist.signed_distance(points[~outside])
    d[outside] = -np.sqrt((gap[outside] ** 2).sum(axis=1))
    exact = ~outside
    exact_where_needed(dist, points, hexes, d, exact, rule)
    return d, exact


def exact_where_needed(dist, points, hexes, d, exact, rule) -> None:
    """Make ``d`` exact (in place, ``exact`` updated) at the inexact corners of the hexes that
    ``rule`` keeps with the current values: inexact values are negative upper bounds, so a hex
    that the signed-distance rule rejects with them is rejected with the exact ones too, and the
    vertex rule rejects every hex with a negative corner anyway."""
    if rule not in ("sdf", "both") or exact.all():
        return
    maybe = keep_sdf(d, hexes) & ~exact[hexes].all(axis=1)
    corners = hexes[maybe].ravel()
    need = unique(corners[~exact[corners]])
    if need.size:
        d[need] = dist.signed_distance(points[need])
        exact[need] = True


def keep_mask(rule: str, d, points, hexes, factor: float = 0.5) -> np.ndarray:
    """Core hexes under ``rule`` ("vertex", "sdf" or "both")."""
    if rule == "sdf":
        return keep_sdf(d, hexes)
    if rule == "vertex":
        return keep_vertex_clearing(d, points, hexes, factor)
    if rule == "both":
        return keep_sdf(d, hexes) & keep_vertex_clearing(d, points, hexes, factor)
    raise ValueError(f"clearing rule must be one of {', '.join(CLEARING_RULES)}, not {rule!r}")
