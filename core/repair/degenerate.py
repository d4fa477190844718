"""Zero-area triangles (caps flipped away, others dropped) and duplicated triangles.
"""

from __future__ import annotations

import numpy as np

from ..unique import unique, unique_rows
from .edges import edge_halfedges, edge_table
from .messages import fmt, plural, spread


def degenerate_info(state):
    """``(degenerate (m,) bool, apex (m,) int)``: triangles with a repeated index or an area
    below ``state.tol`` times their longest edge, and the corner opposite each longest edge."""
    x, t = state.x, state.t
    p = x[t]  # (m, 3, 3)
    e = np.stack([p[:, 2] - p[:, 1], p[:, 0] - p[:, 2], p[:, 1] - p[:, 0]], axis=1)  # e[k] opposite corner k
    l2 = (e * e).sum(axis=2)
    apex = l2.argmax(axis=1)
    lmax = np.sqrt(l2.max(axis=1))
    cr = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    rep = (t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 2] == t[:, 0])
    deg = rep | (cr <= state.tol * lmax) | (lmax == 0)
    return deg, apex


def drop_degenerate(state):
    """Zero-area triangles: caps (a vertex on the opposite edge) fixed by flipping that edge
    into the neighbour (the surface is unchanged), the others dropped; repeated up to 16 passes."""
    fixed_src, fixed_pts = [], []
    for _ in range(16):
        deg, apex = degenerate_info(state)
        if not deg.any():
            break
        t = state.t
        n = len(state.v)
        hfrom, hto, inv, counts, keys = edge_table(t, n)
        order, starts = edge_halfedges(inv, counts)
        D = np.flatnonzero(deg & ~((t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 2] == t[:, 0])))
        if D.size == 0:
            break
        k = apex[D]
        h = 3 * D + (k + 1) % 3  # the longest edge: from corner k+1 to corner k+2
        e = inv[h]
        ok = counts[e] == 2
        a0 = order[starts[e]]
        a1 = order[np.minimum(starts[e] + 1, len(order) - 1)]
        other = np.where(a0 == h, a1, a0)
        N = other // 3
        ok &= ~deg[N] & (N != D)
        c = t[D, k]
        u, w = hfrom[other], hto[other]
        p = t[N, (other % 3 + 2) % 3]
        ok &= p != c
        newkey = np.minimum(c, p) * max(n, 1) + np.maximum(c, p)
        ok &= ~np.isin(newkey, keys)
        sel = np.flatnonzero(ok)
        if sel.size == 0:
            break
        # no triangle touched twice, no new edge created twice in one round
        _, first_n = unique(N[sel], return_index=True)
        sel = sel[np.sort(first_n)]
        _, first_k = unique(newkey[sel], return_index=True)
        sel = sel[np.sort(first_k)]
        busy = np.isin(N[sel], D[sel])
        sel = sel[~busy]
        if sel.size == 0:
            break
        fixed_src.append(state.tri_src[D[sel]])
        fixed_pts.append(state.tri_point(D[sel]))
        new_t = t.copy()
        new_t[D[sel]] = np.stack([c[sel], w[sel], p[sel]], axis=1)
        new_t[N[sel]] = np.stack([c[sel], p[sel], u[sel]], axis=1)
        state.t = new_t
        cs = state.corner_src.copy()
        Ds, Ns, os_ = D[sel], N[sel], other[sel] % 3
        src_c = cs[Ds, k[sel]]
        src_u, src_w, src_p = cs[Ns, os_], cs[Ns, (os_ + 1) % 3], cs[Ns, (os_ + 2) % 3]
        cs[Ds] = np.stack([src_c, src_w, src_p], axis=1)
        cs[Ns] = np.stack([src_c, src_p, src_u], axis=1)
        state.corner_src = cs
    if fixed_src:
        src = np.concatenate(fixed_src)
        pts = np.concatenate(fixed_pts)
        state.add(
            "degenerate_caps", "fixed", src.size,
            f"fixed {plural(src.size, 'zero-area triangle')} with a vertex on its longest edge by flipping that "
            f"edge into the neighbour (shape unchanged), e.g. triangle {int(src[0])} at {fmt(pts[0])}",
            locations=pts[spread(len(pts))], indices=src, index_kind="triangle",
        )
    deg, _ = degenerate_info(state)
    D = np.flatnonzero(deg)
    if D.size:
        pts = state.tri_point(D)
        src = state.tri_src[D]
        ncol = int(np.isin(src, state.tri_src[state.collapsed]).sum()) if state.collapsed.size else 0
        extra = f"; {ncol} collapsed by merging vertices" if ncol else ""
        state.add(
            "degenerate_triangles", "dropped", D.size,
            f"dropped {plural(D.size, 'zero-area triangle')} (height below {state.tol_model:.3g}, {state.tol_note}{extra}), "
            f"e.g. {state.tri_label(D[0])} at {fmt(pts[0])}",
            locations=pts[spread(len(pts))], indices=src, index_kind="triangle",
        )
        state.keep_triangles(~deg)


def drop_duplicates(state):
    """Triangles with the same vertex set: per set, opposite-orientation pairs cancel (fins,
    internal walls) and of the remaining same-orientation copies one is kept. A set that
    cancels completely keeps one triangle if dropping all would leave an edge of it with an
    odd number of triangles (an extra reversed copy of a face, not a fin)."""
    t = state.t
    m = len(t)
    if m < 2:
        return
    _, group, gcount = unique_rows(np.sort(t, axis=1), return_inverse=True, return_counts=True)
    group = group.reshape(-1)
    if gcount.max() <= 1:
        return
    r = np.argmin(t, axis=1)
    plus = t[np.arange(m), (r + 1) % 3] < t[np.arange(m), (r + 2) % 3]  # even permutation of sorted
    ng = len(gcount)
    npos = np.bincount(group, weights=plus, minlength=ng).astype(np.int64)
    nneg = gcount - npos
    major_plus = npos >= nneg
    # rank of each triangle among the triangles of its set with the same orientation
    order = np.lexsort((np.arange(m), plus, group))
    key = (group * 2 + plus)[order]
    start = np.r_[True, key[1:] != key[:-1]]
    runstart = np.maximum.accumulate(np.where(start, np.arange(m), 0))
    rank = np.empty(m, dtype=np.int64)
    rank[order] = np.arange(m) - runstart
    first_major = (plus == major_plus[group]) & (rank == 0)
    has_major = npos != nneg
    keep = (gcount[group] == 1) | (has_major[group] & first_major)
    cancel = (gcount > 1) & ~has_major  # pure fin sets
    reopen = np.zeros(ng, dtype=bool)
    if cancel[group].any():
        _, _, inv, counts, _ = edge_table(t, len(state.v))
        left = np.bincount(inv, weights=np.repeat(keep, 3), minlength=len(counts))
        odd = (left % 2 == 1)[inv].reshape(-1, 3).any(axis=1)
        sel = cancel[group]
        np.logical_or.at(reopen, group[sel], odd[sel])
        lowest = np.full(ng, m, dtype=np.int64)
        np.minimum.at(lowest, group, np.arange(m))
        keep |= reopen[group] & (np.arange(m) == lowest[group])
    dropped = ~keep
    pairs = np.minimum(npos, nneg)
    fin_set = (pairs > 0) & ~reopen
    n_fin = int(2 * pairs[fin_set].sum())
    n_dup = int(dropped.sum()) - n_fin
    for kind, k, sel, text in (
        ("duplicate_triangles", n_dup, dropped & ~fin_set[group],
         "duplicated triangle|duplicated triangles|(same vertices as another, which is kept)"),
        ("fin_triangles", n_fin, dropped & fin_set[group],
         "triangle|triangles|in opposite-orientation duplicate pairs (zero-volume fins or internal walls)"),
    ):
        if not k:
            continue
        ids = np.flatnonzero(sel)
        if ids.size == 0:
            ids = np.flatnonzero(dropped)
        one, many, note = text.split("|")
        pts = state.tri_point(ids[spread(ids.size)])
        state.add(
            kind, "dropped", k,
            f"dropped {plural(k, one, many)} {note}, e.g. {state.tri_label(ids[0])} at "
            f"{fmt(state.tri_point(ids[:1])[0])}",
            locations=pts, indices=state.tri_src[ids], index_kind="triangle",
        )
    state.keep_triangles(keep)
