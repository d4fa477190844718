"""Hexahedral element quality metrics: (scaled) Jacobians, their gradients, edge ratio, summary.

Used by the optimiser, the CLI report, the Blender add-on and the benchmark. Pure numpy, fully
vectorised over hexes (long inputs are processed in fixed-size blocks of hexes to stay
cache-friendly; there is never a Python loop over individual hexes).

Conventions
-----------
* ``points`` is a ``(V, 3)`` array of coordinates, ``hexes`` a ``(H, 8)`` integer array of
  indices into ``points``. Everything is computed in float64 (other float inputs are upcast).
  As in Verdict, ``|a|^2 |b|^2 |c|^2`` is formed directly, so edge lengths must stay within
  about 1e-50 .. 1e50 (far beyond any real mesh) to avoid under/overflow.
* Node order is VTK_HEXAHEDRON (cell type 12): nodes 0-3 are the bottom quad
  (0,0,0), (1,0,0), (1,1,0), (0,1,0) of the reference cube, nodes 4-7 the same at z = 1.
  A correctly oriented (positive volume) hex has its bottom quad counter-clockwise seen from
  the top, i.e. from inside the element the nodes 0-1-2-3 turn towards 4-7.
* The 12 edges, in VTK order (see :data:`HEX_EDGES`): 0-1, 1-2, 2-3, 3-0, 4-5, 5-6, 6-7, 7-4,
  0-4, 1-5, 2-6, 3-7; edge vector ``k`` is ``p[end] - p[start]``.

The 9 Verdict frames
--------------------
A *frame* is a triple of vectors (a, b, c); its Jacobian is ``J = a . (b x c)`` and its scaled
Jacobian ``SJ = J / (|a| |b| |c|)``, in [-1, 1] (up to ~1e-16 of rounding, never clipped).

* Frame 0, the centre frame (principal axes, *not* divided by 4):
  ``X = (p1+p2+p5+p6) - (p0+p3+p4+p7)``, ``Y = (p2+p3+p6+p7) - (p0+p1+p4+p5)``,
  ``Z = (p4+p5+p6+p7) - (p0+p1+p2+p3)``; (a, b, c) = (X, Y, Z). See
  :data:`CENTRE_FRAME_WEIGHTS`.
* Frames 1..8, the corner frames of nodes 0..7: the three edges leaving the corner, each as
  ``p[end] - p[origin]``, in the order of :data:`CORNER_FRAME_NODES` (columns: origin, a-end,
  b-end, c-end):

  ====== ======= ======= =======
  corner    a       b       c
  ====== ======= ======= =======
  0      p1-p0   p3-p0   p4-p0
  1      p2-p1   p0-p1   p5-p1
  2      p3-p2   p1-p2   p6-p2
  3      p0-p3   p2-p3   p7-p3
  4      p7-p4   p5-p4   p0-p4
  5      p4-p5   p6-p5   p1-p5
  6      p5-p6   p7-p6   p2-p6
  7      p6-p7   p4-p7   p3-p7
  ====== ======= ======= =======

:data:`FRAME_WEIGHTS` ``(9, 3, 8)`` describes all 9 frames uniformly as linear maps of the 8
nodes: ``frame_vector[f, k] = sum_n FRAME_WEIGHTS[f, k, n] * p[n]``.

Relation to Verdict / VTK
-------------------------
Checked against Verdict's ``hex_scaled_jacobian`` and ``hex_jacobian`` (V_HexMetric.cpp, the
code behind ``vtkMeshQuality`` HexScaledJacobian / HexJacobian) and numerically against VTK
9.7 (``tests/test_quality.py``):

* Verdict's hex scaled Jacobian is exactly the minimum of the 9 frame SJs above, with the
  centre frame built from the un-normalised sums X, Y, Z (the factor 4 cancels in SJ). There is
  no other normalisation. On valid (non-degenerate) hexes :func:`scaled_jacobian` agrees with
  VTK to ~1e-15, also for inverted and strongly distorted hexes.
* Verdict's hex Jacobian is the minimum of the 8 corner Jacobians and the centre Jacobian
  divided by 64 (``X/4 . (Y/4 x Z/4)``, so that it is comparable with the corner values).
  :func:`jacobian` does the same; :func:`frame_jacobians` returns the *raw* ``a.(b x c)`` of
  each frame (centre not divided by 64), consistently with :func:`frame_vectors` and the
  gradient functions.
* **Degenerate elements differ on purpose.** Verdict returns ``VERDICT_DBL_MAX`` (1e30, i.e. a
  "perfect" huge value) as soon as one frame vector has squared length ``<= 1e-30`` (an absolute
  threshold). Here a frame is *degenerate* when one of its three vectors has squared length
  ``<= DEGENERATE_REL_TOL_SQ * (max squared edge length of that hex)`` (1e-24, i.e. a length
  ratio of 1e-12; scale-invariant), or when the hex has non-finite coordinates; a degenerate
  frame has SJ = -1.0 (a failure, never +inf) and zero SJ gradient, so a hex with a collapsed
  edge or a collapsed principal axis gets SJ = -1. Because the test is relative, tiny but
  well-shaped hexes (edges < 1e-15) are evaluated normally here where Verdict reports 1e30, and
  hexes with an edge ratio beyond 1e12 are degenerate here where Verdict still computes a value.
"""

import numpy as np

from .parallel import block_slices

__all__ = [
    "HEX_EDGES",
    "CORNER_FRAME_NODES",
    "CENTRE_FRAME_WEIGHTS",
    "FRAME_WEIGHTS",
    "N_FRAMES",
    "CENTRE_FRAME",
    "DEGENERATE_REL_TOL_SQ",
    "SUMMARY_KEYS",
    "frame_vectors",
    "frame_jacobians",
    "frame_scaled_jacobians",
    "scaled_jacobian",
    "jacobian",
    "worst_frames",
    "frame_jacobian_gradients",
    "frame_scaled_jacobian_gradients",
    "selected_frame_jacobian_gradients",
    "selected_frame_scaled_jacobian_gradients",
    "accumulate_to_nodes",
    "edge_lengths",
    "edge_ratio",
    "quality_summary",
]

# --------------------------------------------------------------------------------------------
# Topology tables
# --------------------------------------------------------------------------------------------

#: ``(12, 2)`` start/end node of each hex edge, VTK order; edge vector = p[end] - p[start].
HEX_EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4],
     [0, 4], [1, 5], [2, 6], [3, 7]],
    dtype=np.intp,
)
HEX_EDGES.setflags(write=False)

#: ``(8, 4)`` corner frames 1..8 (corners 0..7): origin node, then the end nodes of a, b, c.
CORNER_FRAME_NODES = np.array(
    [[0, 1, 3, 4], [1, 2, 0, 5], [2, 3, 1, 6], [3, 0, 2, 7],
     [4, 7, 5, 0], [5, 4, 6, 1], [6, 5, 7, 2], [7, 6, 4, 3]],
    dtype=np.intp,
)
CORNER_FRAME_NODES.setflags(write=False)

#: ``(3, 8)`` +-1 weights of the centre frame: rows X, Y, Z; ``X = sum_n W[0, n] p[n]`` etc.
CENTRE_FRAME_WEIGHTS = np.array(
    [[-1, 1, 1, -1, -1, 1, 1, -1],
     [-1, -1, 1, 1, -1, -1, 1, 1],
     [-1, -1, -1, -1, 1, 1, 1, 1]],
    dtype=np.float64,
)
CENTRE_FRAME_WEIGHTS.setflags(write=False)

#: Number of frames per hex, and the index of the centre frame (corners are 1 + node).
N_FRAMES = 9
CENTRE_FRAME = 0


def _build_frame_weights():
    w = np.zeros((N_FRAMES, 3, 8), dtype=np.float64)
    w[CENTRE_FRAME] = CENTRE_FRAME_WEIGHTS
    for corner, (origin, *ends) in enumerate(CORNER_FRAME_NODES):
        for k, end in enumerate(ends):
            w[1 + corner, k, end] = 1.0
            w[1 + corner, k, origin] = -1.0
    w.setflags(write=False)
    return w


#: ``(9, 3, 8)`` all frames as linear maps of the nodes: vector k of frame f is
#: ``sum_n FRAME_WEIGHTS[f, k, n] * p[n]``. Also the chain-rule matrix of the gradients:
#: ``dQ/dp[n] = sum_k FRAME_WEIGHTS[f, k, n] * dQ/dv_k``.
FRAME_WEIGHTS = _build_frame_weights()


def _build_corner_edge_tables():
    """Each corner-frame vector as a signed hex edge: (edge index (8,3), sign product (8,))."""
    lookup = {}
    for k, (s, e) in enumerate(HEX_EDGES):
        lookup[(int(s), int(e))] = (k, 1.0)
        lookup[(int(e), int(s))] = (k, -1.0)
    idx = np.zeros((8, 3), dtype=np.intp)
    sign = np.ones(8, dtype=np.float64)
    for corner, (origin, *ends) in enumerate(CORNER_FRAME_NODES):
        for k, end in enumerate(ends):
            edge, sg = lookup[(int(origin), int(end))]
            idx[corner, k] = edge
            sign[corner] *= sg
    return idx, sign


# Corner frame vectors expressed as +-edges; the Jacobian only needs the product of the signs.
_CORNER_EDGE, _CORNER_SIGN = _build_corner_edge_tables()
# Centre axes as sums of the 4 parallel edges: X = E0-E2+E4-E6, Y = E1-E3+E5-E7, Z = E8+..+E11
# (equal to the CENTRE_FRAME_WEIGHTS definition; checked in the tests).

#: Relative degeneracy threshold on squared lengths (see the module docstring).
DEGENERATE_REL_TOL_SQ = 1e-24

#: Hexes per block in the blocked kernels (bounded temporaries, cache-friendly).
_BLOCK = 2048

#: Keys of :func:`quality_summary`, in order.
SUMMARY_KEYS = (
    "n_hexes",
    "min_sj",
    "mean_sj",
    "median_sj",
    "n_sj_below_0",
    "n_sj_below_0_3",
    "n_sj_below_0_5",
    "n_degenerate",
    "max_edge_ratio",
    "p99_edge_ratio",
    "mean_edge_ratio",
    "n_zero_length_edge",
)


# --------------------------------------------------------------------------------------------
# Input handling
# --------------------------------------------------------------------------------------------

def _as_points(points):
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (V, 3), got {pts.shape}")
    return pts


def _as_hexes(hexes, n_points=None):
    hx = np.asarray(hexes)
    if hx.size == 0:
        return np.zeros((0, 8), dtype=np.intp)
    if hx.ndim != 2 or hx.shape[1] != 8:
        raise ValueError(f"hexes must have shape (H, 8), got {hx.shape}")
    if not np.issubdtype(hx.dtype, np.integer):
        raise ValueError(f"hexes must be an integer array, got dtype {hx.dtype}")
    if n_points is not None:
        lo, hi = int(hx.min()), int(hx.max())
        if lo < 0 or hi >= n_points:
            raise ValueError(f"hex node indices must lie in [0, {n_points}), got [{lo}, {hi}]")
    return hx


def _inputs(points, hexes):
    pts = _as_points(points)
    hx = _as_hexes(hexes, len(pts))
    return pts, hx


def _node_coords(points, hexes):
    """(H, 8, 3) node coordinates of each hex."""
    return points[hexes]


# --------------------------------------------------------------------------------------------
# Blocked kernel (component-major layout: every array is (..., C) contiguous per block)
# --------------------------------------------------------------------------------------------

def _block_edges(pts_t, hx_block):
    """Edge vectors ``(3, 12, C)`` and squared edge lengths ``(12, C)`` of a block of hexes."""
    # np.take gathers the same values as fancy indexing, about 1.5x faster on these shapes
    p = np.take(pts_t, hx_block.T, axis=1)  # (3, 8, C)
    e = np.take(p, HEX_EDGES[:, 1], axis=1) - np.take(p, HEX_EDGES[:, 0], axis=1)  # (3, 12, C)
    l2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    return e, l2


def _triple(a, b, c):
    """a . (b x c) for component-major arrays (3, ...)."""
    return (a[0] * (b[1] * c[2] - b[2] * c[1])
            + a[1] * (b[2] * c[0] - b[0] * c[2])
            + a[2] * (b[0] * c[1] - b[1] * c[0]))


def _block_frames(pts_t, hx_block):
    """Per block: raw frame Jacobians J, products of squared lengths D, degenerate flags.

    Returns ``J (9, C)``, ``D (9, C)`` (``|a|^2 |b|^2 |c|^2``), ``degen (9, C)`` bool and the
    squared edge lengths ``(12, C)``.
    """
    e, l2 = _block_edges(pts_t, hx_block)
    c = e.shape[2]
    tol = DEGENERATE_REL_TOL_SQ * l2.max(axis=0)  # (C,)

    jac = np.empty((N_FRAMES, c))
    den = np.empty((N_FRAMES, c))
    degen = np.empty((N_FRAMES, c), dtype=bool)

    # centre frame from the parallel edges
    x = e[:, 0] - e[:, 2] + e[:, 4] - e[:, 6]
    y = e[:, 1] - e[:, 3] + e[:, 5] - e[:, 7]
    z = e[:, 8] + e[:, 9] + e[:, 10] + e[:, 11]
    jac[0] = _triple(x, y, z)
    lx = x[0] * x[0] + x[1] * x[1] + x[2] * x[2]
    ly = y[0] * y[0] + y[1] * y[1] + y[2] * y[2]
    lz = z[0] * z[0] + z[1] * z[1] + z[2] * z[2]
    den[0] = lx * ly * lz
    degen[0] = np.minimum(np.minimum(lx, ly), lz) <= tol

    # corner frames: signed edges
    ia, ib, ic = _CORNER_EDGE[:, 0], _CORNER_EDGE[:, 1], _CORNER_EDGE[:, 2]
    jac[1:] = _triple(e[:, ia], e[:, ib], e[:, ic]) * _CORNER_SIGN[:, None]
    la, lb, lc = l2[ia], l2[ib], l2[ic]
    den[1:] = la * lb * lc
    degen[1:] = np.minimum(np.minimum(la, lb), lc) <= tol
    return jac, den, degen, l2


def _frame_sj_from(jac, den, degen):
    with np.errstate(divide="ignore", invalid="ignore"):
        sj = jac / np.sqrt(den)
    bad = degen | ~np.isfinite(sj)
    sj[bad] = -1.0
    return sj


# --------------------------------------------------------------------------------------------
# Values
# --------------------------------------------------------------------------------------------

def frame_vectors(points, hexes):
    """The 9 frames of every hex as three arrays ``(a, b, c)``, each ``(H, 9, 3)``.

    Frame 0 is the centre frame (X, Y, Z), frames 1..8 the corner frames of nodes 0..7 (see the
    module docstring). Built from :data:`FRAME_WEIGHTS`.
    """
    pts, hx = _inputs(points, hexes)
    p = _node_coords(pts, hx)  # (H, 8, 3)
    v = np.matmul(FRAME_WEIGHTS.reshape(N_FRAMES * 3, 8), p)  # (H, 27, 3)
    v = v.reshape(len(hx), N_FRAMES, 3, 3)
    return v[:, :, 0], v[:, :, 1], v[:, :, 2]


def frame_jacobians(points, hexes):
    """Raw Jacobians ``a . (b x c)`` of the 9 frames, ``(H, 9)``, in length units cubed.

    The centre frame (column 0) is *not* divided by 64 (it is 64 times the trilinear map's
    Jacobian at the centre); see :func:`jacobian` for Verdict's element value.
    """
    pts, hx = _inputs(points, hexes)
    out = np.empty((len(hx), N_FRAMES))
    pts_t = np.ascontiguousarray(pts.T)
    for sl in block_slices(len(hx), _BLOCK):
        out[sl] = _block_frames(pts_t, hx[sl])[0].T
    return out


def frame_scaled_jacobians(points, hexes):
    """Scaled Jacobians ``J / (|a||b||c|)`` of the 9 frames, ``(H, 9)``; -1.0 where degenerate."""
    pts, hx = _inputs(points, hexes)
    out = np.empty((len(hx), N_FRAMES))
    pts_t = np.ascontiguousarray(pts.T)
    for sl in block_slices(len(hx), _BLOCK):
        jac, den, degen, _ = _block_frames(pts_t, hx[sl])
        out[sl] = _frame_sj_from(jac, den, degen).T
    return out


def scaled_jacobian(points, hexes):
    """Element scaled Jacobian ``(H,)``: the minimum over the 9 frames (Verdict/VTK definition).

    1.0 for a rectangular box, -1.0 for its mirror image, -1.0 for a degenerate hex (collapsed
    edge or principal axis, non-finite coordinates: see the module docstring). No ``(H, 9, ...)``
    temporaries: hexes are processed in blocks of a few thousand.
    """
    pts, hx = _inputs(points, hexes)
    return _element_sj(pts, hx)[0]


def _element_sj(pts, hx):
    """One blocked pass: element SJ ``(H,)``, bool ``(H,)`` "has a degenerate or non-finite
    frame", and the min / max squared edge lengths ``(H,)`` of each hex."""
    out = np.empty(len(hx))
    bad = np.empty(len(hx), dtype=bool)
    lmin = np.empty(len(hx))
    lmax = np.empty(len(hx))
    pts_t = np.ascontiguousarray(pts.T)
    for sl in block_slices(len(hx), _BLOCK):
        jac, den, degen, l2 = _block_frames(pts_t, hx[sl])
        with np.errstate(divide="ignore", invalid="ignore"):
            sj = jac / np.sqrt(den)
        fail = degen | ~np.isfinite(sj)
        sj[fail] = -1.0
        out[sl] = sj.min(axis=0)
        bad[sl] = fail.any(axis=0)
        lmin[sl] = l2.min(axis=0)
        lmax[sl] = l2.max(axis=0)
    return out, bad, lmin, lmax


def _edge_sq_minmax(pts, hx):
    """Min and max squared edge length of each hex, ``(H,)`` each (blocked)."""
    lmin = np.empty(len(hx))
    lmax = np.empty(len(hx))
    pts_t = np.ascontiguousarray(pts.T)
    for sl in block_slices(len(hx), _BLOCK):
        l2 = _block_edges(pts_t, hx[sl])[1]
        lmin[sl] = l2.min(axis=0)
        lmax[sl] = l2.max(axis=0)
    return lmin, lmax


def _ratio_from_sq(lmin, lmax):
    """Edge ratio from squared min/max lengths; +inf where degenerate, NaN if non-finite."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.sqrt(lmax / lmin)
    ratio[lmin <= DEGENERATE_REL_TOL_SQ * lmax] = np.inf
    ratio[~(np.isfinite(lmin) & np.isfinite(lmax))] = np.nan
    return ratio


def jacobian(points, hexes):
    """Element Jacobian ``(H,)`` as Verdict's ``hex_jacobian``, in length units cubed.

    ``min(J_centre / 64, J_corner_0, ..., J_corner_7)``: the centre frame is divided by 64 so
    that all nine are comparable (a unit cube gives 1). No degeneracy handling: a collapsed
    frame simply gives 0 (NaN coordinates give NaN).
    """
    pts, hx = _inputs(points, hexes)
    out = np.empty(len(hx))
    pts_t = np.ascontiguousarray(pts.T)
    for sl in block_slices(len(hx), _BLOCK):
        jac = _block_frames(pts_t, hx[sl])[0]
        jac[0] *= 1.0 / 64.0
        out[sl] = jac.min(axis=0)
    return out


def worst_frames(points, hexes):
    """Index of the frame with the smallest scaled Jacobian ``(H,)`` int, and that value ``(H,)``.

    Ties go to the lowest frame index (a degenerate hex returns its first degenerate frame,
    whose gradient is zero). The value equals :func:`scaled_jacobian`.
    """
    fsj = frame_scaled_jacobians(points, hexes)
    idx = np.argmin(fsj, axis=1) if len(fsj) else np.zeros(0, dtype=np.intp)
    return idx, fsj[np.arange(len(fsj)), idx]


# --------------------------------------------------------------------------------------------
# Gradients
# --------------------------------------------------------------------------------------------

def _cross(u, v):
    """Cross product over the last axis (faster than np.cross for small trailing dims)."""
    out = np.empty(np.broadcast_shapes(u.shape, v.shape))
    out[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    out[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    out[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return out


def _dot(u, v):
    return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1] + u[..., 2] * v[..., 2]


def _vector_gradients(v, scaled, max_edge_sq):
    """Gradients w.r.t. the three frame vectors.

    ``v`` is ``(..., 3, 3)`` (rows a, b, c); returns (value ``(...)``, d/dv ``(..., 3, 3)``).
    For J: dJ/da = b x c, dJ/db = c x a, dJ/dc = a x b. For SJ = J/(|a||b||c|):
    dSJ/da = (b x c)/(|a||b||c|) - SJ a/|a|^2, cyclic. Degenerate frames (see module
    docstring) get SJ = -1 and a zero gradient. ``max_edge_sq`` broadcasts against ``(...)``.
    """
    a, b, c = v[..., 0, :], v[..., 1, :], v[..., 2, :]
    g = np.empty(v.shape)
    g[..., 0, :] = _cross(b, c)
    g[..., 1, :] = _cross(c, a)
    g[..., 2, :] = _cross(a, b)
    jac = _dot(a, g[..., 0, :])
    if not scaled:
        return jac, g
    l2 = v[..., 0] ** 2 + v[..., 1] ** 2 + v[..., 2] ** 2  # (..., 3)
    degen = (l2.min(axis=-1) <= DEGENERATE_REL_TOL_SQ * max_edge_sq)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_len = 1.0 / np.sqrt(l2.prod(axis=-1))
        sj = jac * inv_len
        g = g * inv_len[..., None, None] - sj[..., None, None] * v / l2[..., None]
    bad = degen | ~np.isfinite(sj)
    sj[bad] = -1.0
    g[bad] = 0.0
    g[~np.isfinite(g)] = 0.0
    return sj, g


def _max_edge_sq(pts, hx):
    """(H,) max squared edge length of each hex."""
    return _edge_sq_minmax(pts, hx)[1]


def _frame_list(frames):
    if frames is None:
        return np.arange(N_FRAMES)
    f = np.atleast_1d(np.asarray(frames, dtype=np.intp))
    if f.ndim != 1 or (f.size and (f.min() < 0 or f.max() >= N_FRAMES)):
        raise ValueError(f"frames must be a sequence of frame indices in [0, {N_FRAMES})")
    return f


def _all_frame_gradients(points, hexes, frames, scaled):
    pts, hx = _inputs(points, hexes)
    f = _frame_list(frames)
    p = _node_coords(pts, hx)  # (H, 8, 3)
    w = FRAME_WEIGHTS[f]  # (F, 3, 8)
    v = np.matmul(w.reshape(-1, 8), p).reshape(len(hx), len(f), 3, 3)
    _, dv = _vector_gradients(v, scaled, _max_edge_sq(pts, hx)[:, None])
    return np.matmul(w.transpose(0, 2, 1), dv)  # (H, F, 8, 3)


def frame_jacobian_gradients(points, hexes, frames=None):
    """d(raw frame Jacobian)/d(node coordinates): ``(H, F, 8, 3)``, F = 9 or ``len(frames)``.

    ``frames``: optional sequence of frame indices (default all 9, centre first). Chain rule
    with :data:`FRAME_WEIGHTS`: for a corner frame, d/d(edge-end node) = d/d(vector) and
    d/d(origin) = -(sum of the three); for the centre frame d/dp_n = sum_k sigma_k(n) d/dv_k.
    The centre frame is the raw ``X . (Y x Z)`` (not divided by 64), as in
    :func:`frame_jacobians`.
    """
    return _all_frame_gradients(points, hexes, frames, scaled=False)


def frame_scaled_jacobian_gradients(points, hexes, frames=None):
    """d(frame scaled Jacobian)/d(node coordinates): ``(H, F, 8, 3)``; zero on degenerate frames.

    See :func:`frame_jacobian_gradients` for ``frames``. Memory is ``H * F * 192`` bytes; for
    large meshes prefer :func:`selected_frame_scaled_jacobian_gradients`.
    """
    return _all_frame_gradients(points, hexes, frames, scaled=True)


def _selected_gradients(points, hexes, frame_index, scaled):
    pts, hx = _inputs(points, hexes)
    fi = np.asarray(frame_index, dtype=np.intp)
    if fi.shape != (len(hx),):
        raise ValueError(f"frame_index must have shape ({len(hx)},), got {fi.shape}")
    if fi.size and (fi.min() < 0 or fi.max() >= N_FRAMES):
        raise ValueError(f"frame indices must lie in [0, {N_FRAMES})")
    p = _node_coords(pts, hx)  # (H, 8, 3)
    w = FRAME_WEIGHTS[fi]  # (H, 3, 8)
    v = np.matmul(w, p)  # (H, 3, 3)
    val, dv = _vector_gradients(v, scaled, _max_edge_sq(pts, hx))
    return val, np.matmul(w.transpose(0, 2, 1), dv)  # (H,), (H, 8, 3)


def selected_frame_jacobian_gradients(points, hexes, frame_index, return_values=False):
    """Gradient of one raw frame Jacobian per hex: ``(H, 8, 3)``.

    ``frame_index`` ``(H,)`` selects the frame of each hex (0 = centre, 1 + n = corner n), e.g.
    the first output of :func:`worst_frames`. With ``return_values`` also returns the frame
    Jacobians ``(H,)`` first: ``(values, gradients)``.
    """
    val, g = _selected_gradients(points, hexes, frame_index, scaled=False)
    return (val, g) if return_values else g


def selected_frame_scaled_jacobian_gradients(points, hexes, frame_index, return_values=False):
    """Gradient of one frame scaled Jacobian per hex: ``(H, 8, 3)`` (zero where degenerate).

    Memory-light variant for the optimiser (ascent on each hex's worst frame, see
    :func:`worst_frames`). With ``return_values`` returns ``(values (H,), gradients)``, the
    values being the selected frames' SJ (-1 where degenerate).
    """
    val, g = _selected_gradients(points, hexes, frame_index, scaled=True)
    return (val, g) if return_values else g


def accumulate_to_nodes(hexes, per_hex_node_values, n_points):
    """Sum per-(hex, local node) values onto the mesh nodes.

    ``per_hex_node_values`` is ``(H, 8)`` or ``(H, 8, K)`` (e.g. gradients ``(H, 8, 3)``);
    returns ``(n_points,)`` or ``(n_points, K)`` float64, zero for nodes used by no hex.
    """
    hx = _as_hexes(hexes, n_points)
    vals = np.asarray(per_hex_node_values, dtype=np.float64)
    if vals.shape[:2] != (len(hx), 8) and not (len(hx) == 0 and vals.size == 0):
        raise ValueError(f"values must have shape ({len(hx)}, 8, ...), got {vals.shape}")
    tail = vals.shape[2:] if vals.ndim >= 2 else ()
    idx = hx.ravel()
    flat = vals.reshape(len(idx), int(np.prod(tail, dtype=np.intp)))
    out = np.empty((n_points, flat.shape[1]))
    for k in range(flat.shape[1]):
        out[:, k] = np.bincount(idx, weights=flat[:, k], minlength=n_points)
    return out.reshape((n_points,) + tuple(tail))


# --------------------------------------------------------------------------------------------
# Edge metrics and summary
# --------------------------------------------------------------------------------------------

def edge_lengths(points, hexes):
    """Lengths of the 12 hex edges ``(H, 12)``, VTK edge order (:data:`HEX_EDGES`)."""
    pts, hx = _inputs(points, hexes)
    out = np.empty((len(hx), 12))
    pts_t = np.ascontiguousarray(pts.T)
    for sl in block_slices(len(hx), _BLOCK):
        out[sl] = np.sqrt(_block_edges(pts_t, hx[sl])[1]).T
    return out


def edge_ratio(points, hexes):
    """Longest over shortest edge ``(H,)``, >= 1.

    ``+inf`` when the shortest edge is degenerate (squared length ``<= DEGENERATE_REL_TOL_SQ``
    times the longest squared edge, which includes all-zero hexes) and NaN for non-finite
    coordinates; :func:`quality_summary` keeps its report JSON-safe by excluding and counting
    those hexes.
    """
    pts, hx = _inputs(points, hexes)
    return _ratio_from_sq(*_edge_sq_minmax(pts, hx))


def quality_summary(points, hexes):
    """Plain-Python (JSON-safe) quality report of a hex mesh.

    Keys (:data:`SUMMARY_KEYS`): ``n_hexes``; ``min_sj``, ``mean_sj``, ``median_sj`` of the
    element scaled Jacobian (degenerate hexes count as -1); ``n_sj_below_0``,
    ``n_sj_below_0_3``, ``n_sj_below_0_5`` (strictly below 0, 0.3, 0.5); ``n_degenerate``
    (hexes with a degenerate frame); ``max_edge_ratio``, ``p99_edge_ratio`` (99th percentile,
    linear interpolation), ``mean_edge_ratio`` over the hexes whose edge ratio is finite, and
    ``n_zero_length_edge``, the number of hexes excluded from those (infinite/NaN ratio).

    Counts are ints; statistics are floats, or ``None`` when undefined (empty mesh, or no
    finite edge ratio). Never returns inf or NaN.
    """
    pts, hx = _inputs(points, hexes)
    n = len(hx)
    out = dict.fromkeys(SUMMARY_KEYS)
    out["n_hexes"] = int(n)
    sj, degenerate, lmin, lmax = _element_sj(pts, hx)
    er = _ratio_from_sq(lmin, lmax)
    for key, thr in (("n_sj_below_0", 0.0), ("n_sj_below_0_3", 0.3), ("n_sj_below_0_5", 0.5)):
        out[key] = int(np.count_nonzero(sj < thr))
    out["n_degenerate"] = int(np.count_nonzero(degenerate))
    if n:
        out["min_sj"] = float(sj.min())
        out["mean_sj"] = float(sj.mean())
        out["median_sj"] = float(np.median(sj))
    finite = er[np.isfinite(er)]
    out["n_zero_length_edge"] = int(n - len(finite))
    if len(finite):
        out["max_edge_ratio"] = float(finite.max())
        out["p99_edge_ratio"] = float(np.percentile(finite, 99))
        out["mean_edge_ratio"] = float(finite.mean())
    return out

