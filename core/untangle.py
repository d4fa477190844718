"""Simultaneous untangling and smoothing of the bad region of a hex mesh (global, L-BFGS).

Local vertex moves get stuck on folds that need several vertices to move together (a pillowed
staircase produces many). This module minimises, over the nodes near bad hexes, the sum over
all 8 corner frames of the regularised mean-ratio distortion (Escobar, Rodriguez, Montenegro,
Montero, Gonzalez-Yuste 2003, "Simultaneous untangling and smoothing of tetrahedral meshes")::

    eta(A) = |A|_F^2 / (3 * sigma(det A)^(2/3)),   sigma(d) = (d + sqrt(d^2 + 4 delta^2)) / 2

``A = [a b c]`` holds a corner's three edge vectors (VTK corner frames, see :mod:`.quality`).
``sigma`` is positive even for inverted frames, so the energy is finite and smooth across
``det A = 0``: minimising it untangles; as ``delta -> 0`` it becomes the mean-ratio
smoothing energy (1 for a cube corner). ``delta`` is relative to each hex's size cubed and
decreases over the outer iterations (continuation).

Surface nodes move in the tangent plane of their closest surface triangle (two parameters per
node) and are projected back onto the surface after every outer iteration. Nodes farther than
``rings`` hex-rings from a bad hex stay fixed. Units: input units; energies are scale-free.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csr_matrix

from .parallel import map_blocks
from .quality import CORNER_FRAME_NODES, scaled_jacobian
from .topology import grown_by_hex_rings
from .unique import unique


def _cross3(u, v):
    """Cross product of vectors stored as 3 component arrays (structure of arrays)."""
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


#: hexes per block of :func:`_frame_energy` (blocks of 4096 made it 2x faster than one
#: array: 60k hexes 0.28 -> 0.13 s); from ``_MIN_THREADED_BLOCKS`` blocks on they run in
#: parallel threads (:mod:`.parallel`: on two blocks the threads were slower)
_BLOCK = 4096
_MIN_THREADED_BLOCKS = 4


class FrameNodes:
    """The corner frames' nodes of hexes ``(K, 8)``, gathered once for many energy evaluations:
    ``nodes`` ``(K, 8, 4)`` (origin, a end, b end, c end of each of the 8 corner frames) and
    the same node-major, ``(4, K, 8)`` contiguous, so each frame node's coordinates gather into
    one contiguous ``(K, 8)`` array."""

    def __init__(self, hexes):
        self.nodes = hexes[:, CORNER_FRAME_NODES]
        self.node_major = np.ascontiguousarray(np.moveaxis(self.nodes, 2, 0))

    def __len__(self):
        return self.nodes.shape[0]


def _frame_energy(p, hexes, delta, frames=None):
    """Energy (scalar), the frames' nodes ``(K, 8, 4)`` and node gradient contributions
    ``(K, 8 frames, 4 nodes, 3)`` of the hexes ``(K, 8)`` at points ``p`` (n, 3); ``delta``
    (K,) regularisation per hex; ``frames``: their :class:`FrameNodes` when the caller keeps
    them over many calls (built here when None).

    Works on one contiguous (K, 8) array per coordinate and frame node (structure of arrays):
    about 2x faster than (K, 8, 3) arrays whose last axis is too short for numpy's inner
    loops. Blocks of hexes run in parallel threads, each writing its rows of the gradient;
    the per-frame energies are summed once, over the whole array, so the value does not
    depend on the blocks.
    """
    frames = FrameNodes(hexes) if frames is None else frames
    coords = [np.ascontiguousarray(p[:, k]) for k in range(3)]
    eta = np.empty(frames.nodes.shape[:2])
    g = np.empty(frames.nodes.shape + (3,))

    def block(sl):
        eta[sl] = _frame_terms(coords, frames.node_major[:, sl], delta[sl], g[sl])

    map_blocks(block, len(frames), _BLOCK, min_blocks=_MIN_THREADED_BLOCKS)
    return float(eta.sum()), frames.nodes, g


def _frame_terms(coords, node_major, delta, g):
    """Per-frame energies ``(k, 8)`` of one block (see :func:`_frame_energy`), writing its
    gradients into ``g`` ``(k, 8, 4, 3)``; ``coords`` the three coordinate arrays of all
    points, ``node_major`` the block's frame nodes ``(4, k, 8)``."""
    comp = [np.take(x, node_major) for x in coords]  # 3 x (4, k, 8)
    a = tuple(x[1] - x[0] for x in comp)
    b = tuple(x[2] - x[0] for x in comp)
    c = tuple(x[3] - x[0] for x in comp)
    bxc = _cross3(b, c)
    cxa = _cross3(c, a)
    axb = _cross3(a, b)
    det = a[0] * bxc[0] + a[1] * bxc[1] + a[2] * bxc[2]
    root = np.sqrt(det * det + 4.0 * (delta * delta)[:, None])
    # sigma = (det + root) / 2 cancels to 0 for det << -delta (inverted corners, small delta):
    # use the equal 2 delta^2 / (root - det) there; d sigma / d det = sigma / root either way
    sigma = 0.5 * (det + root)
    neg = det < 0
    sigma[neg] = 2.0 * np.broadcast_to((delta * delta)[:, None], det.shape)[neg] / (root[neg] - det[neg])
    dsigma = sigma / root
    f2 = sum(v[k] * v[k] for v in (a, b, c) for k in range(3))
    s13 = np.cbrt(sigma)
    s23 = s13 * s13
    eta = f2 / (3.0 * s23)
    coef_lin = (2.0 / 3.0) / s23
    coef_det = (-(2.0 / 9.0) * f2 * dsigma) / (s23 * sigma)
    for k in range(3):
        g1 = coef_lin * a[k] + coef_det * bxc[k]
        g2 = coef_lin * b[k] + coef_det * cxa[k]
        g3 = coef_lin * c[k] + coef_det * axb[k]
        g[:, :, 1, k] = g1
        g[:, :, 2, k] = g2
        g[:, :, 3, k] = g3
        g[:, :, 0, k] = -(g1 + g2 + g3)
    return eta


def dot_1d(a, b) -> float:
    """Inner product of two 1-D arrays without BLAS: OpenBLAS's multithreaded ddot leaves
    worker threads spinning, which on a busy 2-core machine (the CI suite, Blender's own
    threads) made the untangling 3x slower (bunny at default density beside two other jobs:
    8.5 s instead of 2.9 s). Also the optimiser's (:mod:`.optimize`)."""
    return float(np.einsum("i,i->", a, b))


def _norm(a) -> float:
    """Euclidean norm of a 1-D array, without BLAS (see :func:`dot_1d`)."""
    return math.sqrt(dot_1d(a, a))


def lbfgs(fun, x0, maxiter=40, memory=8, gtol=1e-9):
    """Minimise ``fun(x) -> (value, gradient)`` with L-BFGS (two-loop recursion) and an Armijo
    backtracking line search. Plain numpy: scipy's L-BFGS-B driver costs ~0.1 s per iteration
    on 10^5 unbounded variables, this one a few milliseconds. Returns the best x found."""
    x = np.asarray(x0, dtype=np.float64).copy()
    f, g = fun(x)
    s_hist, y_hist = [], []
    for _ in range(maxiter):
        if not np.isfinite(f) or _norm(g) <= gtol * max(1.0, abs(f)):
            break
        q = g.copy()
        alphas = []
        for s_k, y_k in zip(reversed(s_hist), reversed(y_hist)):
            rho = 1.0 / dot_1d(y_k, s_k)
            a = rho * dot_1d(s_k, q)
            alphas.append((a, rho, s_k, y_k))
            q -= a * y_k
        if y_hist:
            q *= dot_1d(s_hist[-1], y_hist[-1]) / dot_1d(y_hist[-1], y_hist[-1])
        else:
            q *= 1.0 / max(_norm(g), 1e-300)  # first step: unit length scale is set below
        for a, rho, s_k, y_k in reversed(alphas):
            b = rho * dot_1d(y_k, q)
            q += (a - b) * s_k
        d = -q
        slope = dot_1d(g, d)
        if slope >= 0:  # not a descent direction: restart with steepest descent
            s_hist.clear()
            y_hist.clear()
            d = -g / max(_norm(g), 1e-300)
            slope = dot_1d(g, d)
        step = 1.0
        for _ in range(30):
            x_new = x + step * d
            f_new, g_new = fun(x_new)
            if np.isfinite(f_new) and f_new <= f + 1e-4 * step * slope:
                break
            step *= 0.5
        else:
            break
        s_k, y_k = x_new - x, g_new - g
        if dot_1d(s_k, y_k) > 1e-12 * dot_1d(y_k, y_k):
            s_hist.append(s_k)
            y_hist.append(y_k)
            if len(s_hist) > memory:
                s_hist.pop(0)
                y_hist.pop(0)
        x, f, g = x_new, f_new, g_new
    return x


def _scaled(fun, w, scale):
    e, g = fun(w * scale)
    return e, g * scale


def _hex_size(p, hexes):
    e = p[hexes[:, [1, 3, 4]]] - p[hexes[:, [0, 0, 0]]]
    return np.linalg.norm(e, axis=2).mean(axis=1)


def _tangent_frames(normals):
    """Two unit tangents per normal: (n,3), (n,3)."""
    n = normals / np.maximum(np.linalg.norm(normals, axis=1), 1e-300)[:, None]
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1)[:, None]
    return t1, np.cross(n, t1)


def active_nodes(hexes, bad_hexes, n_points, rings):
    """Nodes within ``rings`` hex-rings of the bad hexes."""
    node = np.zeros(n_points, dtype=bool)
    node[hexes[bad_hexes].ravel()] = True
    return grown_by_hex_rings(node, hexes, rings)


def untangle_rounds(points, hexes, surface_nodes, closest, fixed=None, rounds=4, cancel=None, **options):
    """Repeat :func:`untangle` on the shrinking bad set while the inverted count drops."""
    p = points
    history = []
    for _ in range(rounds):
        p, rep = untangle(p, hexes, surface_nodes, closest, fixed=fixed, cancel=cancel, **options)
        history.append(rep)
        if not rep["accepted"] or rep["n_inverted_after"] == 0:
            break
    first, last = history[0], history[-1]
    return p, {
        "rounds": len(history),
        "n_inverted_before": first["n_inverted_before"],
        "n_inverted_after": last["n_inverted_after"] if last["accepted"] else last["n_inverted_before"],
        "n_bad_before": first["n_bad_before"],
        "n_bad_after": last["n_bad_after"] if last["accepted"] else last["n_bad_before"],
    }


def untangle(
    points,
    hexes,
    surface_nodes,
    closest,
    fixed=None,
    bad_sj=0.05,
    rings=1,
    deltas=(1e-2, 1e-4),
    maxiter=40,
    cancel=None,
):
    """Untangle/smooth around hexes with SJ < ``bad_sj``; returns ``(points, report)``.

    ``closest(p) -> (closest points (n,3), unit normals (n,3))`` on the surface.
    The result is kept only if it has fewer inverted hexes (then fewer below ``bad_sj``).
    """
    p = np.array(points, dtype=np.float64, copy=True)
    sj0 = scaled_jacobian(p, hexes)
    bad = sj0 < bad_sj
    report = {"n_bad_before": int(bad.sum()), "n_inverted_before": int((sj0 <= 0).sum())}
    if not bad.any():
        report.update(n_bad_after=0, n_inverted_after=0, accepted=False, free_nodes=0)
        return p, report
    free = active_nodes(hexes, bad, p.shape[0], rings)
    if fixed is not None:
        free &= ~fixed
    inc_hex = free[hexes].any(axis=1)
    sub = hexes[inc_hex]
    size = _hex_size(p, sub)
    interior = np.flatnonzero(free & ~surface_nodes)
    surf = np.flatnonzero(free & surface_nodes)
    # the energy sees only the nodes of ``sub`` (every free node is one): positions are
    # assembled and gathered over them, not over the whole mesh
    sub_nodes, sub_local = unique(sub.ravel(), return_inverse=True)
    sub_local = sub_local.reshape(sub.shape)
    interior_local = np.searchsorted(sub_nodes, interior)
    surf_local = np.searchsorted(sub_nodes, surf)
    # gradient scatter: rows = free nodes, columns = (hex, frame, frame node) slots
    slot_node = sub[:, CORNER_FRAME_NODES].reshape(-1)
    slot = np.arange(slot_node.size)

    def scatter_for(nodes):
        local = np.full(p.shape[0], -1)
        local[nodes] = np.arange(nodes.size)
        keep = local[slot_node] >= 0
        return csr_matrix(
            (np.ones(int(keep.sum())), (local[slot_node[keep]], slot[keep])), shape=(nodes.size, slot.size)
        )

    frames = FrameNodes(sub_local)  # the energy's frame nodes, gathered once for every evaluation
    scatter_interior = scatter_for(interior)
    scatter_surface = scatter_for(surf)
    for delta_rel in deltas:
        if cancel is not None and cancel():
            from .errors import CancelledError

            raise CancelledError("cancelled during untangling")
        base = p[sub_nodes]
        _, normals = closest(p[surf]) if surf.size else (None, np.zeros((0, 3)))
        t1, t2 = _tangent_frames(normals) if surf.size else (np.zeros((0, 3)), np.zeros((0, 3)))
        delta = delta_rel * size**3
        n_int = interior.size

        def unpack(z):
            """The positions of the nodes of ``sub`` (in ``sub_nodes`` order) for ``z``."""
            q = base.copy()
            q[interior_local] = z[: 3 * n_int].reshape(-1, 3)
            uv = z[3 * n_int:].reshape(-1, 2)
            q[surf_local] = base[surf_local] + uv[:, :1] * t1 + uv[:, 1:] * t2
            return q

        def fun(z):
            q = unpack(z)
            e, _, g = _frame_energy(q, sub_local, delta, frames)
            g = g.reshape(-1, 3)
            gi = scatter_interior @ g
            gs = scatter_surface @ g
            gz = np.concatenate([gi.ravel(), np.stack([(gs * t1).sum(1), (gs * t2).sum(1)], 1).ravel()])
            return e, gz

        z0 = np.concatenate([p[interior].ravel(), np.zeros(2 * surf.size)])
        # the first L-BFGS step has unit length in coordinate units: scale by the local size
        scale = float(np.median(size))
        zs = lbfgs(lambda w: _scaled(fun, w, scale), z0 / scale, maxiter=maxiter)
        p[sub_nodes] = unpack(zs * scale)  # p is this call's own copy
        if surf.size:
            p[surf] = closest(p[surf])[0]
    sj1 = scaled_jacobian(p, hexes)
    better = ((sj1 <= 0).sum(), (sj1 < bad_sj).sum()) < ((sj0 <= 0).sum(), (sj0 < bad_sj).sum())
    report.update(
        n_bad_after=int((sj1 < bad_sj).sum()),
        n_inverted_after=int((sj1 <= 0).sum()),
        accepted=bool(better),
        free_nodes=int(free.sum()),
    )
    return (p if better else np.array(points, dtype=np.float64, copy=True)), report
