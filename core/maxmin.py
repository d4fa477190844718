"""Max-min polish of a hex mesh: raise the minimum scaled Jacobian by sequential linear programs.

After the optimiser (:mod:`.optimize`) has stalled, many hexes sit at the same floor value:
raising the minimum needs many nodes to move together, which per-vertex moves cannot do and a
smooth energy only approximates. Each iteration here solves the first-order model of the
max-min problem exactly, over every node of the hexes near the minimum at once::

    maximise  t
    subject to  SJ_f(x) + grad SJ_f(x) . dx  >=  t     for every frame f (of the 9 of each
                                                        affected hex) with SJ_f < min + delta_c
                |dx_i| <= r h_i  (per component)        trust region, h_i = local edge length

(HiGHS interior point, solved as ``scipy.optimize.linprog`` solves it: :mod:`.lp`; a big LP
as up to ``LP_GROUPS`` separate ones in parallel threads, see below). The variables are the
displacements of the nodes of the hexes with SJ < min + ``delta``: three per interior node,
two (tangent-plane coordinates, then projected back onto the surface) per surface node.

The low hexes usually sit in several separate spots. The nodes are split into *clusters*
(two nodes are in one cluster when some hex holds both), so clusters share no hex. Each cluster
gets its own ``t_k`` (the LP maximises ``sum_k t_k``, which is block-separable: every cluster
reaches its own first-order optimum, so groups of clusters are solved as separate LPs, a group
whose LP has no solution counting as one failure that shrinks its clusters' radii), its own
trust radius (kept per node, a cluster uses the smallest of its nodes') and its own decision:
a cluster's step is kept only if, evaluated exactly, the minimum SJ of its hexes rises and
none of its hexes' edge ratios exceeds ``max(old ratio, edge_ratio_cap)``. A cluster that rejects the full step tries 1/2 and then
1/4 of it in the same iteration (``STEP_FRACTIONS``: a few SJ evaluations of its hexes instead
of another LP); its radius grows by 1.5 after a full step, becomes the fraction that worked
after a shortened one, and drops to 1/8 when none worked; clusters whose radius falls below
``min_radius`` leave the LP. Measured on the first polish of three runs (same input, same
wall time): bumpy_torus at the authors' count (211k hexes, budget-bound) 0.5056 -> 0.5617 in
40 s with whole steps only (210 of 658 cluster steps rejected, each costing an LP), 0.5650
with the fractions; the bunny at default density converged in 1.9 s instead of 3.1 s
(0.5384 / 0.5388), at the authors' count in 6.0 s / 6.3 s (both 0.5676). On the two
benchmark tables the final minima were the same on average (README, Status). One spot stuck
at a local max-min point no longer blocks (or shrinks the steps of) all the others, as a single ``t``
did: at 60 s, glass2 0.600 -> 0.603 and 0.564 -> 0.570 at the authors' count, bunny's polish
converging in 4 s instead of 6 s. A cluster's hexes never get worse than its old minimum,
so the global minimum SJ never decreases; the number of hexes above ``edge_ratio_soft`` may
not pass its limit (clusters that add to it are taken worst first while it lasts).

Units and conventions: points in input units; the LP variables are displacements divided by
the local edge length (dimensionless, so the LP is scale-free); hexes in VTK_HEXAHEDRON order;
SJ is the 9-frame Verdict scaled Jacobian (:mod:`.quality`). The run is deterministic (HiGHS
on identical input gives identical output) and polls ``cancel`` and ``deadline`` every
iteration.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.sparse import bmat, csr_matrix
from scipy.sparse.csgraph import connected_components

from . import quality as _quality
from . import workclock as _wc
from .errors import CancelledError
from .lp import solve_ipm_blocks
from .topology import csr_pairs, gather_rows
from .unique import unique

#: the quality module with its kernels charged to the work clock (:mod:`.workclock`)
_q = _wc.Metered(_quality, ("scaled_jacobian", "frame_scaled_jacobians", "edge_ratio",
                            "selected_frame_scaled_jacobian_gradients"))

GROW, SHRINK = 1.5, 0.5
#: fractions of an LP step tried in turn until a cluster accepts one (see :func:`polish_min_sj`)
STEP_FRACTIONS = (1.0, 0.5, 0.25)
#: The LP's edge-ratio rows use the limits times this (their linearisation error stays inside).
LP_EDGE_MARGIN = 0.98
#: Interior-point iterations per LP solve (they usually take 20-40); a solve that hits the limit
#: counts as a failed step (the radius shrinks). An iteration limit, not a time limit, so the
#: outcome does not depend on the machine's speed (see :mod:`.workclock`).
LP_MAX_ITERATIONS = 200
#: Wall seconds per LP solve: only a guard against a pathological solve on a very slow machine.
LP_TIME_LIMIT = 60.0
#: SJ rows per LP: beyond them only the worst clusters enter (HiGHS' interior point takes about
#: 0.4 s for 9,000 rows, 5 s per LP for the 147 clusters of bumpy_torus at 211k hexes).
MAX_ROWS = 6000
#: The clusters of one LP are solved as up to ``LP_GROUPS`` separate LPs (groups of clusters
#: with about equal SJ rows, at least ``LP_GROUP_ROWS`` each), in parallel threads
#: (:func:`.lp.solve_ipm_blocks`; the LP is block-separable by cluster, so each group reaches
#: the same first-order optimum as in the joint LP). The grouping depends on the LP only,
#: never on the thread count. Measured on 30 recorded LPs of bumpy_torus at the authors'
#: count (about 7,000 rows each), one after the other: one LP 12.6 s, two groups 11.1 s, four
#: 10.5 s, eight 10.7 s (fewer interior-point iterations per group); the same objectives to
#: 2e-11. On 60 of the bunny (600-15,000 rows): 4.4 s joint, 4.1 s in four groups.
LP_GROUPS = 4
LP_GROUP_ROWS = 1500


def _tangent_bases(normals):
    """(k, 3, 2) orthonormal tangent-plane bases for unit normals (k, 3)."""
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(normals, helper)
    t1 /= np.maximum(np.linalg.norm(t1, axis=1), 1e-300)[:, None]
    t2 = np.cross(normals, t1)
    return np.stack([t1, t2], axis=2)


def _mean_edge(points, hexes):
    c = points[hexes]
    e = c[:, _q.HEX_EDGES[:, 1]] - c[:, _q.HEX_EDGES[:, 0]]
    return np.sqrt((e * e).sum(axis=2)).mean(axis=1)


def _lp_entries(node_local, vecs, basis, h, n_var, offset):
    """COO ``(rows, cols, values)`` of the LP rows ``sum_k vecs[r, k] . dx(node_local[r, k])``.

    ``node_local`` (r, k) local node index or -1 (not a variable); ``vecs`` (r, k, 3) the
    coefficient vectors in model units; node j's displacement is ``h[j] * basis[j] @ y_j``
    with ``n_var[j]`` dimensionless variables starting at column ``offset[j]``.
    """
    r_idx, k_idx = np.nonzero(node_local >= 0)
    li = node_local[r_idx, k_idx]
    coef = np.einsum("rc,rcd->rd", vecs[r_idx, k_idx], basis[li]) * h[li, None]
    use = np.arange(3)[None, :] < n_var[li, None]
    rows = np.broadcast_to(r_idx[:, None], use.shape)[use]
    cols = (offset[li][:, None] + np.arange(3)[None, :])[use]
    return rows, cols, coef[use]


def _edge_ratio_rows(P, HA, er_old, lower, soft, loc, basis, h, n_var, offset, near=0.8):
    """Linearised ``l_i <= soft * l_j`` rows keeping hexes with ratios in ``(lower, soft]`` there.

    For every hex of ``HA`` with ``max(lower, near * soft) < edge ratio <= soft`` and every edge
    pair ``(i, j)`` with ``l_i > near * soft * l_j``: ``(grad l_i - soft grad l_j) . dx / l_j <=
    soft - l_i / l_j`` in the LP's variables (see :func:`polish_min_sj`). Returns COO
    ``(rows, cols, values, rhs)``.
    """
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
    sel = np.flatnonzero((er_old > max(lower, near * soft)) & (er_old <= soft))
    if len(sel) == 0:
        return empty
    C = P[HA[sel]]
    ev = C[:, _q.HEX_EDGES[:, 1]] - C[:, _q.HEX_EDGES[:, 0]]  # (s, 12, 3)
    ln = np.sqrt((ev * ev).sum(axis=2))
    u = ev / np.maximum(ln, 1e-300)[..., None]
    hs, i, j = np.nonzero(ln[:, :, None] > near * soft * ln[:, None, :])
    if len(hs) == 0:
        return empty
    lj = ln[hs, j]
    rhs = soft - ln[hs, i] / lj
    # node vectors: edge i (a_i -> b_i) gives -u_i at a_i, +u_i at b_i; edge j the opposite, times soft
    ends = np.stack([_q.HEX_EDGES[i, 0], _q.HEX_EDGES[i, 1], _q.HEX_EDGES[j, 0], _q.HEX_EDGES[j, 1]], axis=1)
    vecs = np.stack([-u[hs, i], u[hs, i], soft * u[hs, j], -soft * u[hs, j]], axis=1) / lj[:, None, None]
    rows, cols, vals = _lp_entries(loc[HA[sel][hs[:, None], ends]], vecs, basis, h, n_var, offset)
    return rows, cols, vals, rhs


def _active_clusters(H, nodes, ptr, hex_of, node_radius, min_radius):
    """Split the LP's nodes into independent clusters; drop the converged ones.

    Two nodes are in one cluster when some hex holds both (so clusters share no hex and can be
    accepted or rejected independently). A cluster's trust radius is the smallest of its nodes';
    clusters below ``min_radius`` are dropped. Returns ``(nodes, affected hexes, cluster of each
    node, cluster of each affected hex, radius of each cluster)`` with clusters numbered 0..K-1.
    """
    pair_node, pair_hex, _ = gather_rows(ptr, hex_of, nodes)
    affected, pair_hex_local = unique(pair_hex, return_inverse=True)
    n, a = len(nodes), len(affected)
    incidence = csr_matrix((np.ones(len(pair_node)), (pair_node, pair_hex_local)), shape=(n, a))
    graph = bmat([[None, incidence], [incidence.T, None]], format="csr")
    _, label = connected_components(graph, directed=False)
    clusters, node_cl = unique(label[:n], return_inverse=True)
    hex_cl = np.searchsorted(clusters, label[n:])
    r_cl = np.full(len(clusters), np.inf)
    np.minimum.at(r_cl, node_cl, node_radius[nodes])
    live = r_cl >= min_radius
    if live.all():
        return nodes, affected, node_cl, hex_cl, r_cl
    return _keep_clusters(live, nodes, affected, node_cl, hex_cl, r_cl)


def _keep_clusters(live, nodes, affected, node_cl, hex_cl, r_cl, *per_hex):
    """Restrict the cluster arrays (and any ``per_hex`` arrays aligned with ``affected``) to
    the clusters with ``live`` true, renumbered 0..K-1 in their old order."""
    renumber = np.cumsum(live) - 1
    keep_node, keep_hex = live[node_cl], live[hex_cl]
    return (nodes[keep_node], affected[keep_hex], renumber[node_cl[keep_node]],
            renumber[hex_cl[keep_hex]], r_cl[live], *(a[keep_hex] for a in per_hex))


def _worst_clusters(sj, nodes, affected, node_cl, hex_cl, r_cl, frame_sj, row_limit, max_rows):
    """Keep the worst clusters (lowest min SJ first) while their LP rows fit in ``max_rows``.

    The first cluster is always kept; the others wait until they are among the worst (the
    global minimum only depends on those). Rows are the frames below ``row_limit``. Returns
    the arguments restricted to the kept clusters, renumbered 0..K-1 in their old order.
    """
    n_cl = len(r_cl)
    rows = np.bincount(hex_cl, np.count_nonzero(frame_sj < row_limit, axis=1), minlength=n_cl)
    if max_rows is None or rows.sum() <= max_rows:
        return nodes, affected, node_cl, hex_cl, r_cl, frame_sj
    cl_min = np.full(n_cl, np.inf)
    np.minimum.at(cl_min, hex_cl, sj[affected])
    order = np.argsort(cl_min, kind="stable")
    fits = np.cumsum(rows[order]) <= max_rows
    fits[0] = True
    live = np.zeros(n_cl, dtype=bool)
    live[order[fits]] = True
    return _keep_clusters(live, nodes, affected, node_cl, hex_cl, r_cl, frame_sj)


def lp_groups(rows_per_cluster, n_groups):
    """``(k,)`` group of each cluster: clusters by decreasing row count dealt to ``n_groups``
    groups back and forth (0, 1, .., n-1, n-1, .., 0, 0, ..), so the groups' rows are about equal;
    ties in the order of the clusters."""
    order = np.argsort(-np.asarray(rows_per_cluster), kind="stable")
    turn = np.arange(len(order)) % (2 * n_groups)
    group = np.empty(len(order), dtype=np.int64)
    group[order] = np.where(turn < n_groups, turn, 2 * n_groups - 1 - turn)
    return group


def lp_group_count(n_rows, n_clusters):
    """Groups an LP of ``n_rows`` SJ rows over ``n_clusters`` clusters is solved in."""
    return int(max(1, min(LP_GROUPS, n_rows // LP_GROUP_ROWS, n_clusters)))


def next_radius(radius, fraction, kept, over_soft, max_radius):
    """Trust radius per cluster after an iteration (all arrays per cluster).

    ``fraction``: the longest fraction of the LP step the cluster accepted (0: none, see
    :func:`_shortened_steps`); ``kept``: the step was kept; ``over_soft``: accepted but turned
    away by the soft edge-ratio limit. A kept full step grows the radius by ``GROW`` (at most
    ``max_radius``), a kept shortened one sets it to the fraction that worked; a cluster
    turned away by the soft limit (its step was good) halves it; one that accepted no
    fraction shrinks it below the shortest fraction tried (``STEP_FRACTIONS[-1] * SHRINK``).
    """
    return np.where(over_soft, radius * SHRINK, np.where(
        ~kept, radius * STEP_FRACTIONS[-1] * SHRINK,
        np.where(fraction >= 1.0, np.minimum(radius * GROW, max_radius), radius * fraction)))


def _shortened_steps(P, nodes, start, dx, on_surface, project, HA, hex_cl, node_cl, min_old, sj_old, er_old,
                     edge_ratio_cap):
    """The longest of the LP step's fractions ``STEP_FRACTIONS`` that each cluster accepts.

    ``P`` (V, 3) points (the rows ``nodes`` are overwritten while trying), ``start`` the
    current positions of ``nodes``, ``dx`` (n, 3) their LP displacement (surface nodes' moves
    are projected); ``HA`` the affected hexes with their cluster ``hex_cl`` (``node_cl``: the
    nodes' clusters; ``min_old`` the clusters' minimum SJ now), ``sj_old``/``er_old`` the
    hexes' SJ and edge ratio now. A fraction is accepted for a
    cluster when, evaluated exactly, the minimum SJ of its hexes rises and none of them passes
    ``max(old edge ratio, edge_ratio_cap)`` (clusters share no hex: the decisions are exact and
    independent); shorter fractions are tried only for the clusters that have not accepted
    one yet. Returns ``(points of
    nodes (n, 3), SJ (a,), edge ratio (a,) of HA at the accepted fractions (old values where
    none), fraction per cluster (0: none), cluster hit the edge-ratio cap at some fraction)``.
    """
    n_cl = len(min_old)
    out = start.copy()
    sj_keep, er_keep = sj_old.copy(), er_old.copy()
    fraction = np.zeros(n_cl)
    cap_hit = np.zeros(n_cl, dtype=bool)
    for f in STEP_FRACTIONS:
        open_cl = fraction == 0
        if not open_cl.any():
            break
        moving = open_cl[node_cl]
        P[nodes[moving]] = start[moving] + f * dx[moving]
        surf = moving & on_surface
        if surf.any():
            with _wc.timed("project", int(surf.sum())):
                P[nodes[surf]] = np.asarray(project(P[nodes[surf]]), dtype=np.float64)
        hx = np.flatnonzero(open_cl[hex_cl])
        sj_new = _q.scaled_jacobian(P, HA[hx])
        er_new = _q.edge_ratio(P, HA[hx])
        cl = hex_cl[hx]
        min_new = np.full(n_cl, np.inf)
        np.minimum.at(min_new, cl, sj_new)
        over_cap = np.bincount(cl, er_new > np.maximum(er_old[hx], edge_ratio_cap), minlength=n_cl) > 0
        cap_hit |= open_cl & over_cap
        good = open_cl & (min_new > min_old) & ~over_cap
        fraction[good] = f
        on_good = good[cl]
        sj_keep[hx[on_good]], er_keep[hx[on_good]] = sj_new[on_good], er_new[on_good]
        out[good[node_cl]] = P[nodes[good[node_cl]]]
    return out, sj_keep, er_keep, fraction, cap_hit


def polish_min_sj(points, hexes, movable, surface, project, normals, *, edge_ratio_cap=6.0,
                  edge_ratio_soft=4.0, soft_fraction=0.008, delta=0.03, delta_c=0.15, radius=0.05,
                  max_radius=0.3, min_radius=1e-4, max_rows=MAX_ROWS,
                  max_iterations=2000, deadline=None, cancel=None):
    """Raise the min SJ of ``hexes`` by sequential LPs; returns ``(points, report)``.

    ``points`` (V, 3) input units (not modified); ``movable`` (V,) bool nodes that may move;
    ``surface`` (V,) bool nodes kept on the surface by ``project((k,3)) -> (k,3)`` closest
    points; ``normals(points, verts) -> (k,3)`` unit surface normals at the surface nodes
    ``verts`` of the mesh at ``points`` (their tangent planes). ``deadline() -> bool`` is true
    once time is up; ``cancel() -> bool`` true raises :class:`~core.errors.CancelledError`.

    Stops when every cluster's trust radius is below ``min_radius`` (first-order max-min points), after
    ``max_iterations``, at the deadline, or when some hex is inverted (the polish needs a valid
    mesh). The report has ``min_sj_before``/``after``, ``iterations``, ``accepted``,
    ``accepted_shortened`` (of them, at a fraction of the LP step), ``rejected_min`` (the exact
    min did not rise at any fraction), ``rejected_edge_ratio``, ``lp_failures``,
    ``max_clusters`` (active clusters), ``max_lp_clusters`` (clusters in one LP, see
    ``max_rows``), ``seconds`` and ``stop_reason``; ``accepted`` and the rejections count
    cluster steps.

    Each LP takes the clusters in order of their minimum SJ while their SJ rows fit in
    ``max_rows`` (at least one; ``None``: all): on big meshes with many low spots the LP then
    stays small, and the global minimum, set by the worst clusters, rises as fast.

    Edge ratios: no hex may exceed ``max(its ratio, edge_ratio_cap)``, and the number of hexes
    above ``edge_ratio_soft`` may not grow beyond ``max(its initial value, soft_fraction *
    n_hexes)`` (so a 99th percentile below ``edge_ratio_soft`` stays below it).
    """
    t0 = time.perf_counter()
    P = np.array(points, dtype=np.float64, copy=True)
    H = np.asarray(hexes, dtype=np.int64)
    movable = np.asarray(movable, dtype=bool)
    surface = np.asarray(surface, dtype=bool)
    report = {"iterations": 0, "accepted": 0, "accepted_shortened": 0, "rejected_min": 0, "rejected_edge_ratio": 0,
              "lp_failures": 0, "max_clusters": 0, "max_lp_clusters": 0}
    if len(H) == 0:
        report.update(min_sj_before=1.0, min_sj_after=1.0, seconds=0.0, stop_reason="empty mesh")
        return P, report
    sj = _q.scaled_jacobian(P, H)
    er = _q.edge_ratio(P, H)
    report["min_sj_before"] = float(sj.min())
    n_soft = int(np.count_nonzero(er > edge_ratio_soft))
    soft_limit = max(n_soft, int(soft_fraction * len(H)))
    # vertex -> hexes (hexes have 8 distinct nodes, so no pair repeats)
    ptr, hex_of = csr_pairs(H.ravel(), np.repeat(np.arange(len(H)), 8), len(P))
    node_radius = np.full(len(P), float(radius))  # trust radius per node, in local edge lengths
    stop = "iteration limit"
    if sj.min() <= 0:
        stop = "inverted hexes"
        max_iterations = 0
    for it in range(max_iterations):
        if cancel is not None and cancel():
            raise CancelledError("mesh optimisation cancelled")
        if deadline is not None and deadline():
            stop = "time budget"
            break
        t_lp = time.perf_counter()  # the LP's charge covers its assembly too
        m = float(sj.min())
        low = np.flatnonzero(sj < m + delta)
        nodes = unique(H[low].ravel())
        nodes = nodes[movable[nodes]]
        if len(nodes) == 0:
            stop = "no movable node"
            break
        nodes, affected, node_cl, hex_cl, r_cl = _active_clusters(H, nodes, ptr, hex_of, node_radius, min_radius)
        if len(nodes) == 0:
            stop = "converged"
            break
        report["iterations"] = it + 1
        report["max_clusters"] = max(report["max_clusters"], len(r_cl))
        frame_sj = _q.frame_scaled_jacobians(P, H[affected])  # (a, 9)
        nodes, affected, node_cl, hex_cl, r_cl, frame_sj = _worst_clusters(
            sj, nodes, affected, node_cl, hex_cl, r_cl, frame_sj, m + delta_c, max_rows)
        n_cl = len(r_cl)
        report["max_lp_clusters"] = max(report["max_lp_clusters"], n_cl)
        HA = H[affected]
        rows_hex, rows_frame = np.nonzero(frame_sj < m + delta_c)
        grads = _q.selected_frame_scaled_jacobian_gradients(P, HA[rows_hex], rows_frame)  # (r, 8, 3)
        loc = np.full(len(P), -1, dtype=np.int64)
        loc[nodes] = np.arange(len(nodes))
        # local edge length per node: the largest mean edge of its low hexes
        h = np.zeros(len(nodes))
        lh = loc[H[low]]
        np.maximum.at(h, lh[lh >= 0], np.repeat(_mean_edge(P, H[low]), 8)[(lh >= 0).ravel()])
        on_s = surface[nodes]
        # displacement basis per node (3 x k): identity for interior nodes, tangent plane on the surface
        basis = np.broadcast_to(np.eye(3), (len(nodes), 3, 3)).copy()
        if on_s.any():
            basis[on_s, :, :2] = _tangent_bases(np.asarray(normals(P, nodes[on_s]), dtype=np.float64))
            basis[on_s, :, 2] = 0.0
        n_var = np.where(on_s, 2, 3)
        offset = np.concatenate([[0], np.cumsum(n_var)])
        n_x = int(offset[-1])
        n_cols = n_x + n_cl  # displacements, then one t per cluster
        # SJ rows: -grad SJ_f . dx + t_(cluster of the hex) <= SJ_f
        rows, cols, vals = _lp_entries(loc[HA[rows_hex]], grads, basis, h, n_var, offset)
        n_rows = len(rows_hex)
        # edge-ratio rows (slightly tighter than the acceptance test: the rows are linearised)
        e_parts = [_edge_ratio_rows(P, HA, er[affected], lo, hi * LP_EDGE_MARGIN, loc, basis, h,
                                    n_var, offset)
                   for lo, hi in ((0.0, edge_ratio_soft), (edge_ratio_soft, edge_ratio_cap))]
        e_rows = np.concatenate([e_parts[0][0], e_parts[1][0] + len(e_parts[0][3])])
        e_cols, e_vals, e_rhs = (np.concatenate([e_parts[0][k], e_parts[1][k]]) for k in (1, 2, 3))
        A = csr_matrix(
            (np.concatenate([-vals, np.ones(n_rows), e_vals]),
             (np.concatenate([rows, np.arange(n_rows), n_rows + e_rows]),
              np.concatenate([cols, n_x + hex_cl[rows_hex], e_cols]))),
            shape=(n_rows + len(e_rhs), n_cols),
        )
        b = np.concatenate([frame_sj[rows_hex, rows_frame], e_rhs])
        col_radius = np.repeat(r_cl[node_cl], n_var)
        bounds = np.concatenate([np.stack([-col_radius, col_radius], axis=1), np.tile([-1.0, 1.0], (n_cl, 1))])
        c = np.zeros(n_cols)
        c[n_x:] = -1.0
        # interior point: HiGHS' dual simplex was seen cycling on these degenerate LPs
        n_groups = lp_group_count(n_rows, n_cl)
        cl_group = lp_groups(np.bincount(hex_cl[rows_hex], minlength=n_cl), n_groups)
        col_cl = np.concatenate([np.repeat(node_cl, n_var), np.arange(n_cl)])
        x, solved, work = solve_ipm_blocks(c, A, b, bounds, cl_group[col_cl], n_groups,
                                           LP_MAX_ITERATIONS, LP_TIME_LIMIT)
        _wc.charged("lp", work, time.perf_counter() - t_lp)
        report["lp_failures"] += int(np.count_nonzero(~solved))
        failed = ~solved[cl_group]  # per cluster: its group's LP has no solution (its step is 0)
        if failed.all():
            node_radius[nodes] *= SHRINK
            continue
        y = x[:n_x]
        dx = np.zeros((len(nodes), 3))
        for d in range(3):
            has = n_var > d
            dx[has] += (y[offset[:-1][has] + d] * h[has])[:, None] * basis[has, :, d]
        before = P[nodes].copy()
        min_old = np.full(n_cl, np.inf)
        np.minimum.at(min_old, hex_cl, sj[affected])
        P[nodes], sj_keep, er_keep, fraction, cap_hit = _shortened_steps(
            P, nodes, before, dx, on_s, project, HA, hex_cl, node_cl, min_old, sj[affected], er[affected],
            edge_ratio_cap)
        ok = (fraction > 0) & ~failed
        soft_change = (np.bincount(hex_cl, er_keep > edge_ratio_soft, minlength=n_cl)
                       - np.bincount(hex_cl, er[affected] > edge_ratio_soft, minlength=n_cl)).astype(np.int64)
        # the count above the soft ratio may not pass its limit: clusters that add to it go
        # worst first while it lasts
        adds = ok & (soft_change > 0)
        room = soft_limit - n_soft - int(soft_change[ok & (soft_change <= 0)].sum())
        order = np.flatnonzero(adds)[np.argsort(min_old[adds], kind="stable")]
        fits = np.cumsum(soft_change[order]) <= room
        ok[order[~fits]] = False
        over_soft = adds & ~ok
        report["accepted"] += int(ok.sum())
        report["accepted_shortened"] += int((ok & (fraction < 1.0)).sum())
        report["rejected_edge_ratio"] += int(((over_soft | (cap_hit & ~ok)) & ~failed).sum())
        report["rejected_min"] += int((~ok & ~cap_hit & ~over_soft & ~failed).sum())
        keep_node = ok[node_cl]
        keep_hex = ok[hex_cl]
        P[nodes[~keep_node]] = before[~keep_node]  # rejected clusters go back
        sj[affected[keep_hex]] = sj_keep[keep_hex]
        er[affected[keep_hex]] = er_keep[keep_hex]
        n_soft += int(soft_change[ok].sum())
        node_radius[nodes] = np.where(failed, r_cl * SHRINK,
                                      next_radius(r_cl, fraction, ok, over_soft, max_radius))[node_cl]
    report.update(min_sj_after=float(sj.min()), seconds=round(time.perf_counter() - t0, 4), stop_reason=stop)
    return P, report
