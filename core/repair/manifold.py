"""Non-manifold edges and vertices split into manifold sheets, or refused.

Split vertices are exact duplicates: build the surface with ``Surface(vertices, triangles)``,
not ``Surface.from_arrays``, which would merge them back.
"""

from __future__ import annotations

import numpy as np

from ..unique import unique_rows
from .edges import components, corner_pairs, edge_halfedges, edge_table
from .merging import report_merges_and_splits
from .messages import INDICES, fmt, plural, spread


def make_manifold(state):
    """Split non-manifold edges (by sheets) and vertices (by fans) on the corner graph.

    Corners (3m nodes) of the same vertex are joined across every manifold edge and across
    the paired triangles of a splittable non-manifold edge; the components are the fans,
    and each fan becomes its own vertex. Unsplittable edges join all their triangles (their
    vertices stay shared) and are refused.
    """
    t, x = state.t, state.x
    n = len(state.v)
    nn = max(n, 1)
    m = len(t)
    hfrom, hto, inv, counts, keys = edge_table(t, n)
    order, starts = edge_halfedges(inv, counts)
    e2 = np.flatnonzero(counts == 2)
    a, b = corner_pairs(order[starts[e2]], order[starts[e2] + 1], hfrom)
    pa, pb = [a], [b]
    nm = np.flatnonzero(counts > 2)
    split_edges = np.zeros(0, dtype=np.int64)
    edge_ends = np.zeros((0, 2), dtype=np.int64)
    state.edge_counts_nm = np.zeros(0, dtype=np.int64)
    if nm.size:
        cnt = counts[nm]
        gi = np.repeat(np.arange(nm.size), cnt)
        gstart = np.cumsum(cnt) - cnt
        k = np.arange(cnt.sum()) - gstart[gi]
        inc_h = order[starts[nm[gi]] + k]
        lo, hi = keys[nm[gi]] // nn, keys[nm[gi]] % nn
        opp = t[inc_h // 3, (inc_h % 3 + 2) % 3]
        d = np.where(hfrom[inc_h] == lo, 1, -1)  # +1: the triangle runs lo -> hi
        ev = x[hi] - x[lo]
        ev /= np.linalg.norm(ev, axis=1, keepdims=True)
        u = x[opp] - x[lo]
        u -= np.einsum("ij,ij->i", u, ev)[:, None] * ev
        ref = np.zeros_like(ev)
        ref[np.arange(len(ev)), np.argmin(np.abs(ev), axis=1)] = 1.0
        bx = np.cross(ev, ref)
        bx /= np.linalg.norm(bx, axis=1, keepdims=True)
        by = np.cross(ev, bx)
        theta = np.arctan2(np.einsum("ij,ij->i", u, by), np.einsum("ij,ij->i", u, bx))
        srt = np.lexsort((theta, gi))  # counter-clockwise about lo -> hi, per edge
        inc_h, d, theta = inc_h[srt], d[srt], theta[srt]
        nxt = gstart[gi] + (k + 1) % cnt[gi]
        ok_inc = (d != d[nxt]) & ((theta[nxt] - theta) % (2 * np.pi) > 1e-9)
        good = (cnt % 2 == 0) & (np.bincount(gi, weights=~ok_inc, minlength=nm.size) == 0)
        # A triangle running lo -> hi has its normal towards increasing angle, so the wedge
        # from incidence k to k + 1 is material iff k runs hi -> lo and k + 1 lo -> hi.
        option = (d[gstart] == 1).astype(np.int64)  # 0: pairs (0,1),(2,3)..; 1: (1,2),..,(c-1,0)
        # the corner of each incidence at the edge's lo and hi vertex
        at_from = hfrom[inc_h] == lo
        c_from = 3 * (inc_h // 3) + inc_h % 3
        c_to = 3 * (inc_h // 3) + (inc_h % 3 + 1) % 3
        c_lo, c_hi = np.where(at_from, c_from, c_to), np.where(at_from, c_to, c_from)
        base_a, base_b = pa, pb
        inseparable = np.zeros(nm.size, dtype=bool)
        for attempt in range(3):
            sheet = ((k + option[gi]) // 2) % np.maximum(cnt[gi] // 2, 1)
            inc_good = good[gi]
            pa, pb = list(base_a), list(base_b)
            first = np.zeros(0, dtype=np.int64)
            if inc_good.any():
                s_key = gi * (int(cnt.max()) + 1) + sheet
                idx = np.flatnonzero(inc_good)
                idx = idx[np.argsort(s_key[idx], kind="stable")]
                head = np.r_[True, s_key[idx][1:] != s_key[idx][:-1]]
                first = idx[head]
                second = idx[np.flatnonzero(head) + 1]
                a, b = corner_pairs(inc_h[first], inc_h[second], hfrom)
                pa.append(a)
                pb.append(b)
            bad_inc = np.flatnonzero(~inc_good)
            if bad_inc.size:  # chain all triangles of an unsplittable edge
                nxt_same = np.flatnonzero(gi[bad_inc][1:] == gi[bad_inc][:-1])
                a, b = corner_pairs(inc_h[bad_inc[nxt_same]], inc_h[bad_inc[nxt_same + 1]], hfrom)
                pa.append(a)
                pb.append(b)
            nc, label = components(3 * m, np.concatenate(pa), np.concatenate(pb))
            if attempt == 2 or first.size == 0:
                break
            # The split separates the edge iff its sheets end up with distinct (fan at lo, fan
            # at hi) pairs. The material pairing assumes outward triangles; for an inverted
            # part the other pairing is the one that separates (orientation is fixed later).
            key = unique_rows(np.stack([gi[first], label[c_lo[first]], label[c_hi[first]]], axis=1))
            ncopies = np.bincount(key[:, 0], minlength=nm.size)
            stuck = good & (ncopies < cnt // 2)
            if not stuck.any():
                break
            if attempt == 0:
                option[stuck] ^= 1
            else:
                inseparable |= stuck
                good &= ~stuck
        split_edges = nm[good]
        edge_ends = np.stack([keys[split_edges] // nn, keys[split_edges] % nn], axis=1)
        state.edge_counts_nm = counts[split_edges]
        bad_edges = nm[~good]
        if bad_edges.size:
            ends = np.stack([keys[bad_edges] // nn, keys[bad_edges] % nn], axis=1)
            mids = 0.5 * (state.v[ends[:, 0]] + state.v[ends[:, 1]])
            c0 = int(counts[bad_edges[0]])
            if c0 % 2:
                why = "an odd number of triangles cannot pair into sheets"
            elif inseparable[~good][0]:
                why = "no pairing of its triangles separates the sheets"
            else:
                why = "the triangles around it do not alternate in orientation, or coincide"
            src = state.vert_src[ends]
            state.refuse(
                "nonmanifold_edges", bad_edges.size,
                f"surface is not edge-manifold: {plural(bad_edges.size, 'edge')} shared by more than 2 triangles "
                f"(up to {int(counts[bad_edges].max())}) that cannot be split unambiguously ({why}), e.g. edge "
                f"({int(src[0, 0])}, {int(src[0, 1])}) with {c0} triangles at {fmt(mids[0])}",
                locations=mids[spread(len(mids))], indices=src[: INDICES // 2].reshape(-1), index_kind="vertex",
            )
    else:
        nc, label = components(3 * m, np.concatenate(pa), np.concatenate(pb))
    # fans: components of the corner graph; the first fan of a vertex keeps its number
    lab_vertex = np.empty(nc, dtype=np.int64)
    lab_vertex[label] = t.reshape(-1)
    lab_min = np.full(nc, 3 * m, dtype=np.int64)
    np.minimum.at(lab_min, label, np.arange(3 * m))
    lo_order = np.lexsort((lab_min, lab_vertex))
    firstfan = np.ones(nc, dtype=bool)
    firstfan[lo_order[1:]] = lab_vertex[lo_order[1:]] != lab_vertex[lo_order[:-1]]
    extra = lo_order[~firstfan[lo_order]]
    new_id = lab_vertex.copy()
    new_id[extra] = n + np.arange(extra.size)
    state.v_post, state.vsrc_post = state.v, state.vert_src
    if extra.size:
        src_v = lab_vertex[extra]
        state.v = np.concatenate([state.v, state.v[src_v]])
        state.x = np.concatenate([state.x, state.x[src_v]])
        state.vert_src = np.concatenate([state.vert_src, state.vert_src[src_v]])
        state.geo = np.concatenate([state.geo, state.geo[src_v]])
        state.pid = np.concatenate([state.pid, state.pid[src_v]])
        state.t = new_id[label].reshape(-1, 3)
    report_merges_and_splits(state, split_edges, edge_ends, state.split_nonmanifold)
