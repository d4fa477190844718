"""Exact triangle / axis-aligned cube overlap (separating axis theorem, Akenine-Moeller).

Vectorised over (cube, triangle) candidate pairs. Touching counts as overlap.
"""

from __future__ import annotations

import numpy as np

from .parallel import map_blocks


#: pairs per block (blocks run in parallel threads, :mod:`.parallel`; every pair on its own)
_BLOCK = 32768


def triangles_overlap_cubes(centres, half_sizes, v0, v1, v2) -> np.ndarray:
    """True where the triangle (v0, v1, v2) overlaps the cube ``|x - centre|_inf <= half``.

    ``centres``, ``v0``, ``v1``, ``v2``: (n,3) float64 in one unit system; ``half_sizes``:
    (n,) or scalar. Returns (n,) bool.
    """
    c = np.asarray(centres, dtype=np.float64)
    h = np.broadcast_to(np.asarray(half_sizes, dtype=np.float64), (c.shape[0],))
    v0, v1, v2 = (np.asarray(v, dtype=np.float64) for v in (v0, v1, v2))
    out = np.empty(c.shape[0], dtype=bool)

    def block(sl):
        out[sl] = _overlap(c[sl], h[sl], v0[sl], v1[sl], v2[sl])

    map_blocks(block, c.shape[0], _BLOCK)
    return out


def _overlap(c, h, v0, v1, v2):
    """:func:`triangles_overlap_cubes` of one block of pairs.

    A triangle inside the cube (its bounding box within ``[-h, h]``) overlaps it; the other
    pairs go through the separating axes. The octree's candidate pairs are mostly such
    (glass2: 81% of 1.4M pairs), so the 10 other axes run on a fifth of them. The answer is
    the separating-axis test's (checked on the shared models' octrees: the same cells split).
    """
    a = v0 - c
    b = v1 - c
    d = v2 - c
    # 1) the cube's face normals: bounding-box overlap
    lo = np.minimum(np.minimum(a, b), d)
    hi = np.maximum(np.maximum(a, b), d)
    hc = h[:, None]
    ok = np.all((lo <= hc) & (hi >= -hc), axis=1)
    inside = np.all((lo >= -hc) & (hi <= hc), axis=1)
    rest = np.flatnonzero(ok & ~inside)
    ok[rest] = _other_axes(h[rest], a[rest], b[rest], d[rest])
    return ok


def _other_axes(h, a, b, d):
    """The triangle's normal and the nine edge x cube-axis separating axes: True where none of
    them separates (corners ``a, b, d`` relative to the cube centre, half side ``h``)."""
    edges = (b - a, d - b, a - d)
    # 2) the triangle's normal
    n = np.cross(edges[0], edges[1])
    p = np.einsum("ij,ij->i", n, a)
    r = h * np.abs(n).sum(axis=1)
    ok = np.abs(p) <= r
    # 3) the nine cross products of cube axes with triangle edges
    for e in edges:
        for axis in range(3):
            # axis_vec x e, written out for axis x, y, z
            if axis == 0:
                ax = np.stack([np.zeros_like(e[:, 0]), -e[:, 2], e[:, 1]], axis=1)
            elif axis == 1:
                ax = np.stack([e[:, 2], np.zeros_like(e[:, 0]), -e[:, 0]], axis=1)
            else:
                ax = np.stack([-e[:, 1], e[:, 0], np.zeros_like(e[:, 0])], axis=1)
            pa = np.einsum("ij,ij->i", ax, a)
            pb = np.einsum("ij,ij->i", ax, b)
            pd = np.einsum("ij,ij->i", ax, d)
            rr = h * np.abs(ax).sum(axis=1)
            ok &= ~((np.minimum(np.minimum(pa, pb), pd) > rr) | (np.maximum(np.maximum(pa, pb), pd) < -rr))
    return ok
