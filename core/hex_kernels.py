"""Component-major kernels of the mesh optimiser (:mod:`.optimize`): frame vectors, scaled
Jacobians and their gradients, the global sweeps' energy, per-node frame gradients and the
max-min (min-norm) direction.

Conventions: hexes are VTK_HEXAHEDRON node lists, frames as in :mod:`.quality` (frame 0 the
centre, 1 + n corner n); kernel arrays are component-major, ``P (3, 8, m)`` the node
coordinates of m hexes (input units), frame vectors ``(3, 9, m)``, per-hex values ``(9, m)`` or
``(m,)``. The energy is dimensionless (see :mod:`.optimize` for its terms). The kernels use
element-wise numpy only: BLAS calls (matmul, dot) leave OpenBLAS worker threads spinning,
which made everything else several times slower on the shared 2-core machine. The quality
kernels they call are charged to the work clock (:mod:`.workclock`) as ``"hexes"``, the
per-node gradients as ``"energy"``.
"""

from __future__ import annotations

import math

import numpy as np

from . import quality as _quality
from . import workclock as _wc

#: the quality module with its kernels charged to the work clock (:mod:`.workclock`)
metered_quality = _wc.Metered(_quality, ("scaled_jacobian", "frame_scaled_jacobians", "frame_jacobians",
                                          "edge_lengths", "edge_ratio"))
_q = metered_quality

#: Hexes per block in the kernels (bounds temporaries to ~20 MB).
BLOCK = 4096
#: Normalisation of the raw frame Jacobians: the centre frame's axes are sums of 4 edges.
FRAME_SCALE = np.array([64.0] + [1.0] * 8)
#: ``(8, 9, 3)``: weight of node n in vector k of frame f (chain rule of the gradients).
NODE_FRAME_WEIGHTS = np.ascontiguousarray(_q.FRAME_WEIGHTS.transpose(2, 0, 1))
#: ``(8, 9)``: node n enters frame f.
INVOLVES = np.ascontiguousarray(np.any(_q.FRAME_WEIGHTS != 0, axis=1).T)
#: exponent of the SJ deficit term and weight of the untangling term of the energy
_Q_POWER = 4
_UNTANGLE_WEIGHT = 1.0
#: iterations of the min-norm point's projected gradient
_MINNORM_ITERS = 40


def local_hexes(m):
    """``(m, 8)`` node lists of m hexes whose coordinates are an ``(m, 8, 3)`` array flattened
    to ``(8 m, 3)``: hex i has nodes 8 i .. 8 i + 7."""
    return np.arange(8 * m, dtype=np.int64).reshape(m, 8)


def element_sj(C, hexes=None):
    """Exact element SJ ``(m,)`` (core.quality) of hexes given by coordinates ``C (m, 8, 3)``,
    or by points ``C (k, 3)`` and node lists ``hexes (m, 8)`` (the same values, without the
    ``(m, 8, 3)`` gather)."""
    if hexes is None:
        return _q.scaled_jacobian(C.reshape(-1, 3), local_hexes(len(C)))
    return _q.scaled_jacobian(C, hexes)


def edge_stats(C, hexes=None):
    """Edge ratio ``(m,)`` (inf if degenerate) and mean edge length ``(m,)`` of hexes given as
    for :func:`element_sj`."""
    if hexes is None:
        C, hexes = C.reshape(-1, 3), local_hexes(len(C))
    length = _q.edge_lengths(C, hexes)
    lo, hi = length.min(axis=1), length.max(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        er = hi / lo
    er[~(lo * lo > _q.DEGENERATE_REL_TOL_SQ * hi * hi) | ~np.isfinite(er)] = np.inf
    return er, length.mean(axis=1)


def unit_rows(x):
    """Rows of ``x`` (n, 3) normalised; zero (or non-finite) rows give 0."""
    ln = np.linalg.norm(x, axis=1)
    ok = (ln > 0) & np.isfinite(ln)
    out = np.zeros_like(x)
    out[ok] = x[ok] / ln[ok, None]
    return out


# Kernels work component-major: ``P (3, 8, m)`` node coordinates of m hexes, frame vectors
# ``(3, 9, m)``, per-hex values ``(9, m)`` / ``(m,)``. They use only element-wise numpy (no BLAS
# call, whose spinning worker threads slow everything down on a shared 2-core machine).
_CF = _q.CORNER_FRAME_NODES  # (8, 4): origin, a-end, b-end, c-end of the corner frames
_CW = _q.CENTRE_FRAME_WEIGHTS  # (3, 8)
_CENTRE_PLUS = [np.flatnonzero(_CW[k] > 0) for k in range(3)]
_CENTRE_MINUS = [np.flatnonzero(_CW[k] < 0) for k in range(3)]
# the 12 edges in 3 groups of 4 whose start nodes and end nodes are distinct within a group
_EDGE_GROUPS = [np.arange(0, 4), np.arange(4, 8), np.arange(8, 12)]
#: inverse permutations of the columns of _CF: node n is the origin of corner frame
#: _CF_INV[n, 0], the a-end of corner frame _CF_INV[n, 1], ...
_CF_INV = np.argsort(_CF, axis=0)


def component_major(C):
    """``(m, 8, 3)`` -> contiguous component-major ``(3, 8, m)``."""
    return np.ascontiguousarray(C.transpose(2, 1, 0))


def _cross_cm(u, v):
    """Cross product of component-major arrays ``(3, ...)``."""
    return np.stack([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]])


def _frame_vectors_cm(P):
    """Frame vectors ``a, b, c`` ``(3, 9, m)`` (frame 0 = centre, 1 + n = corner n)."""
    m = P.shape[2]
    vec = []
    for k in range(3):
        out = np.empty((3, 9, m))
        plus, minus = np.take(P, _CENTRE_PLUS[k], axis=1), np.take(P, _CENTRE_MINUS[k], axis=1)
        out[:, 0] = plus.sum(axis=1) - minus.sum(axis=1)
        np.subtract(np.take(P, _CF[:, 1 + k], axis=1), np.take(P, _CF[:, 0], axis=1), out=out[:, 1:])
        vec.append(out)
    return vec


def _frame_vector_gradients_to_nodes(Ga, Gb, Gc):
    """Chain rule: gradients w.r.t. the frame vectors ``(3, 9, m)`` -> nodes ``(3, 8, m)``."""
    g = np.zeros((3, 8, Ga.shape[2]))
    for k, G in enumerate((Ga, Gb, Gc)):
        g += _CW[k][None, :, None] * G[:, 0:1]
        # each column of _CF is a permutation: g[:, _CF[j, c]] += G[:, 1 + j] is a gather by
        # the inverse permutation (the same additions, no scatter)
        g += np.take(G, 1 + _CF_INV[:, 1 + k], axis=1)
        g -= np.take(G, 1 + _CF_INV[:, 0], axis=1)
    return g


def _sj_and_grad_cm(a, b, c, edge_sq_max, want_grad=True):
    """Frame J, SJ ``(9, m)`` (-1 where degenerate), degenerate mask, dJ/dv and dSJ/dv.

    dJ/da = b x c (cyclic), dSJ/da = (b x c)/(|a||b||c|) - SJ a/|a|^2 (docs/formulas.md);
    degenerate as in :mod:`core.quality` (a vector of squared length <= DEGENERATE_REL_TOL_SQ
    times the hex's largest squared edge): SJ = -1, zero SJ gradient. Returns
    ``(J, SJ, bad, (dJa, dJb, dJc), (inv, la, lb, lc))`` with ``inv = 1/(|a||b||c|)``.
    """
    bxc = _cross_cm(b, c)
    jac = (a * bxc).sum(axis=0)
    la, lb, lc = (a * a).sum(axis=0), (b * b).sum(axis=0), (c * c).sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = 1.0 / np.sqrt(la * lb * lc)
        sj = jac * inv
    bad = (np.minimum(np.minimum(la, lb), lc) <= _q.DEGENERATE_REL_TOL_SQ * edge_sq_max) | ~np.isfinite(sj)
    sj[bad] = -1.0
    dj = (bxc, _cross_cm(c, a), _cross_cm(a, b)) if want_grad else None
    return jac, sj, bad, dj, (inv, la, lb, lc)


def _edges_cm(P):
    """Edge vectors ``(3, 12, m)`` (VTK edge order) and squared lengths ``(12, m)``."""
    ev = np.take(P, _q.HEX_EDGES[:, 1], axis=1) - np.take(P, _q.HEX_EDGES[:, 0], axis=1)
    return ev, (ev * ev).sum(axis=0)


def slot_frame_gradients(C, slot):
    """:func:`_slot_frame_gradient_terms`, charged to the work clock (as an energy kernel)."""
    with _wc.timed("energy", len(C)):
        return _slot_frame_gradient_terms(C, slot)


def _slot_frame_gradient_terms(C, slot):
    """Per-frame gradients w.r.t. one node per hex: ``dSJ (m, 9, 3)`` and ``dJ (m, 9, 3)``.

    ``C`` (m, 8, 3) hex coordinates, ``slot`` (m,) the local index (0..7) of the node. Chain
    rule through :data:`core.quality.FRAME_WEIGHTS`; frames without the node get zero. J is
    the raw frame Jacobian (centre frame not divided by 64).
    """
    P = component_major(C)
    a, b, c = _frame_vectors_cm(P)
    _, le2 = _edges_cm(P)
    jac, sj, bad, dj, (inv, la, lb, lc) = _sj_and_grad_cm(a, b, c, le2.max(axis=0))
    wl = NODE_FRAME_WEIGHTS[slot].transpose(2, 1, 0)  # (3 vectors, 9, m)
    gsj = np.zeros((3, 9, len(C)))
    gj = np.zeros((3, 9, len(C)))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k, (v, lv) in enumerate(((a, la), (b, lb), (c, lc))):
            dsj = inv * dj[k] - (sj / lv) * v
            gsj += wl[k] * dsj
            gj += wl[k] * dj[k]
    gsj[:, bad] = 0.0
    gsj[~np.isfinite(gsj)] = 0.0
    return gsj.transpose(2, 1, 0), gj.transpose(2, 1, 0)


def energy_terms(P, href, t_obj, eps_j, log_spread, edge_weight, want_grad):
    """Per-hex global energy ``(m,)`` and its node gradient ``(m, 8, 3)`` (or None).

    ``P`` (3, 8, m) component-major hex coordinates (see :func:`component_major`), ``href`` (m,) fixed
    reference edge length of each hex (input units; normalises the Jacobian term). Terms (all
    dimensionless): SJ deficit^4 over the 9 frames, untangling term ``max(0, eps_j -
    J/(href^3 scale))^2`` and the edge-length term (see the module docstring).
    """
    a, b, c = _frame_vectors_cm(P)
    ev, le2 = _edges_cm(P)
    jac, sj, bad, dj, (inv, la, lb, lc) = _sj_and_grad_cm(a, b, c, le2.max(axis=0), want_grad)
    dq = np.maximum(0.0, t_obj - sj)
    norm = FRAME_SCALE[:, None] * href[None, :] ** 3
    du = np.maximum(0.0, eps_j - jac / norm)
    le = np.sqrt(le2)
    lbar = le.mean(axis=0)
    lsafe = np.maximum(le, 1e-12 * lbar)
    r = np.log(lsafe / lbar)
    ex = np.maximum(0.0, np.abs(r) - log_spread)
    dq2 = dq * dq
    e = (dq2 * dq2).sum(axis=0) + _UNTANGLE_WEIGHT * (du * du).sum(axis=0) \
        + edge_weight * (ex * ex).sum(axis=0)
    if not want_grad:
        return e, None
    wq = np.where(bad, 0.0, -_Q_POWER * dq2 * dq)
    wu = -2.0 * _UNTANGLE_WEIGHT * du / norm
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        coef = np.where(bad, wu, wq * inv + wu)
        wsj = np.where(bad, 0.0, wq * sj)
        G = [coef * dj[k] - (wsj / lv) * v for k, (v, lv) in enumerate(((a, la), (b, lb), (c, lc)))]
    for Gk in G:
        Gk[~np.isfinite(Gk)] = 0.0
    g = _frame_vector_gradients_to_nodes(*G)
    dr = 2.0 * edge_weight * ex * np.sign(r)
    dl = dr / lsafe - dr.sum(axis=0) / (12.0 * lbar)
    ge = (dl / lsafe) * ev  # (3, 12, m)
    ge[~np.isfinite(ge)] = 0.0
    for grp in _EDGE_GROUPS:
        g[:, _q.HEX_EDGES[grp, 1]] += ge[:, grp]
        g[:, _q.HEX_EDGES[grp, 0]] -= ge[:, grp]
    return e, g.transpose(2, 1, 0)


def _simplex_projection(z):
    """Euclidean projection of each row of ``z`` (n, K) onto the probability simplex."""
    k = z.shape[1]
    u = -np.sort(-z, axis=1)
    css = np.cumsum(u, axis=1) - 1.0
    cond = u - css / np.arange(1, k + 1) > 0
    rho = np.maximum(cond.sum(axis=1), 1)
    theta = css[np.arange(len(z)), rho - 1] / rho
    return np.maximum(z - theta[:, None], 0.0)


def min_norm_point(G, valid, iters=_MINNORM_ITERS):
    """Point of minimum norm in the convex hull of the valid rows of each ``G[i]`` (n, K, 3).

    Accelerated projected gradient (FISTA) on the simplex weights, vectorised over i. If the
    point p is non-zero, ``g_k . p >= |p|^2`` for every valid k: ``p/|p|`` is the steepest
    ascent direction of ``min_k g_k . d`` (Freitag & Plassmann's max-min direction).
    """
    scale = np.sqrt(np.einsum("nkd,nkd->nk", G, G)).max(axis=1)
    scale[scale == 0] = 1.0
    Gs = G / scale[:, None, None]
    lips = np.einsum("nkd,nkd->n", Gs, Gs) + 1e-12
    lam = valid / np.maximum(valid.sum(axis=1), 1)[:, None]
    y = lam.copy()
    t = 1.0
    for _ in range(iters):
        p = np.einsum("nk,nkd->nd", y, Gs)
        grad = np.einsum("nkd,nd->nk", Gs, p)
        lam_new = _simplex_projection(np.where(valid, y - grad / lips[:, None], -1e6))
        t_new = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * t * t))
        y = lam_new + ((t - 1.0) / t_new) * (lam_new - lam)
        lam, t = lam_new, t_new
    return np.einsum("nk,nkd->nd", lam, Gs) * scale[:, None]
