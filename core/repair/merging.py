"""Identical and near-identical vertices merged, and the net merges and splits reported.

Near: closer than ``REL_TOL * D``, merged when on a boundary or joined by an edge; duplicates
that triangles already close around (touching solids) stay separate.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..surface import find_repeated_index_triangles, merge_identical_vertices
from ..unique import unique
from .edges import components, edge_table
from .messages import INDICES, fmt, plural, spread
from .report import Finding


def merge_vertices(state):
    """Merge identical, then near-identical vertices (closer than the tolerance).

    Only vertices on a boundary (an edge used by one triangle) are merged with each other,
    plus the two ends of any edge shorter than the tolerance: duplicates whose triangles
    already close around them are separate on purpose (e.g. two solids touching at a point,
    or the copies made by splitting a non-manifold vertex) and stay separate. Reported after
    splitting, net of merges that splitting undoes.
    """
    state.merge_slot = len(state.findings)
    state.corner_src = state.vert_src[state.t]
    n = len(state.v)
    hfrom, hto, inv, counts, keys = edge_table(state.t, n)
    bnd = counts[inv] == 1
    open_v = np.zeros(n, dtype=bool)
    open_v[hfrom[bnd]] = True
    open_v[hto[bnd]] = True
    elig = np.flatnonzero(open_v)
    pa, pb = [], []
    if elig.size > 1:
        _, inverse = merge_identical_vertices(state.v[elig])
        first = np.full(elig.size, elig.size, dtype=np.int64)
        np.minimum.at(first, inverse, np.arange(elig.size))
        pa.append(elig)
        pb.append(elig[first[inverse]])
        if state.tol > 0:
            near = cKDTree(state.x[elig]).query_pairs(state.tol, output_type="ndarray")
            pa.append(elig[near[:, 0]])
            pb.append(elig[near[:, 1]])
    ends = np.stack([keys // max(n, 1), keys % max(n, 1)], axis=1)
    short = np.linalg.norm(state.x[ends[:, 0]] - state.x[ends[:, 1]], axis=1) <= state.tol
    pa.append(ends[short, 0])
    pb.append(ends[short, 1])
    a = np.concatenate(pa)
    b = np.concatenate(pb)
    if np.any(a != b):
        k, labels = components(n, a, b)
        if k < n:
            first = np.full(k, n, dtype=np.int64)
            np.minimum.at(first, labels, np.arange(n))
            order = np.argsort(first, kind="stable")
            rank = np.empty(k, dtype=np.int64)
            rank[order] = np.arange(k)
            state.remap_vertices(rank[labels], k)
    state.collapsed = find_repeated_index_triangles(state.t)  # dropped with the zero-area ones
    # geometric identity (same point within the tolerance), for the self-intersection test:
    # triangles meeting at copies of one point touch there legitimately
    n = len(state.v)
    near = cKDTree(state.x).query_pairs(state.tol, output_type="ndarray") if state.tol > 0 else np.zeros((0, 2), int)
    _, same = merge_identical_vertices(state.v)
    first = np.full(n, n, dtype=np.int64)
    np.minimum.at(first, same, np.arange(n))
    _, state.geo = components(n, np.r_[near[:, 0], np.arange(n)], np.r_[near[:, 1], first[same]])
    state.pid = np.arange(n, dtype=np.int64)  # vertex number after merging, kept by split copies


def report_merges_and_splits(state, split_edges, edge_ends, split_ok):
    """Findings for merged vertices and split edges/vertices, counted net: a group of
    duplicates that splitting separated again into the input's own vertices is no change."""
    fv = state.t.reshape(-1)
    cs = state.corner_src.reshape(-1)
    state.corner_src = None
    n = len(state.v)
    nin = len(state.v_input)
    pair = unique(fv * nin + cs)
    pf, ps = pair // nin, pair % nin
    nsrc = np.bincount(pf, minlength=n)
    # output vertices with a single input source keep that vertex's own coordinates
    single = nsrc == 1
    one = np.full(n, -1, dtype=np.int64)
    one[pf] = ps
    fix = np.flatnonzero(single)
    state.vert_src[fix] = one[fix]
    state.v[fix] = state.v_input[one[fix]]
    state.x[fix] = (state.v[fix] - state.centre) / state.scale
    # merges: input vertices sharing an output vertex with a lower-numbered one
    rep = np.full(n, nin, dtype=np.int64)
    np.minimum.at(rep, pf, ps)
    away = ps != rep[pf]
    exact = np.all(state.v_input[ps] == state.v_input[rep[pf]], axis=1)
    found = []
    for kind, sel, what in (
        ("duplicate_vertices", away & exact, "duplicate vertex|duplicate vertices|(identical coordinates)"),
        ("near_duplicate_vertices", away & ~exact, "near-duplicate vertex|near-duplicate vertices|"),
    ):
        k = int(sel.sum())
        if not k:
            continue
        one_w, many_w, note = what.split("|")
        i, j = ps[sel], rep[pf[sel]]
        pick = spread(k)
        if kind == "duplicate_vertices":
            tail = f"{note}, e.g. vertex {int(i[0])} = vertex {int(j[0])} at {fmt(state.v_input[j[0]])}"
        else:
            dist = float(np.linalg.norm(state.v_input[i[0]] - state.v_input[j[0]]))
            tail = (
                f"closer than {state.tol_model:.3g} ({state.tol_note}) to another, e.g. vertex "
                f"{int(i[0])} -> vertex {int(j[0])} at {fmt(state.v_input[j[0]])} (distance {dist:.3g})"
            )
        found.append(Finding(
            kind, "merged", k, state.pre + f"merged {plural(k, one_w, many_w)} {tail}",
            state.v_input[j[pick]].tolist(), i[:INDICES].tolist(), "vertex",
        ))
    for off, fnd in enumerate(found):
        state.findings.insert(state.merge_slot + off, fnd)
    # splits: an input vertex whose corners went to several output vertices
    split_apart = np.bincount(ps, minlength=nin) > 1
    real_geo = np.zeros(len(state.v_post), dtype=bool)  # by vertex number after merging
    real_geo[state.pid[pf[split_apart[ps]]]] = True
    action = "fixed" if split_ok else "refused"
    if split_edges.size:
        real = real_geo[edge_ends[:, 0]] | real_geo[edge_ends[:, 1]]
        e, ends = split_edges[real], edge_ends[real]
        if e.size:
            mids = 0.5 * (state.v_post[ends[:, 0]] + state.v_post[ends[:, 1]])
            c = state.edge_counts_nm[real]
            src = state.vsrc_post[ends]
            if split_ok:
                msg = (
                    f"split {plural(e.size, 'non-manifold edge')} ({int(c.sum())} triangles in {int((c // 2).sum())} "
                    f"sheets) by duplicating its vertices per sheet, e.g. edge ({int(src[0, 0])}, {int(src[0, 1])}) "
                    f"with {int(c[0])} triangles at {fmt(mids[0])}"
                )
            else:
                msg = (
                    f"surface is not edge-manifold: {plural(e.size, 'edge')} shared by more than 2 triangles (up to "
                    f"{int(c.max())}; splittable, but split_nonmanifold=False), e.g. edge ({int(src[0, 0])}, "
                    f"{int(src[0, 1])}) with {int(c[0])} triangles at {fmt(mids[0])}"
                )
            state.add("nonmanifold_edges", action, e.size, msg, mids[spread(len(mids))],
                     src[: INDICES // 2].reshape(-1), "vertex")
        real_geo[edge_ends.reshape(-1)] = False  # reported with their edge
    lone = np.flatnonzero(real_geo)
    if lone.size:
        fans = np.bincount(state.pid, minlength=len(real_geo))[lone]
        pts = state.v_post[lone]
        src = state.vsrc_post[lone]
        if split_ok:
            msg = (
                f"split {plural(lone.size, 'non-manifold vertex', 'non-manifold vertices')} joining separate fans of "
                f"triangles ({int(fans.sum())} fans) into one copy per fan, e.g. vertex {int(src[0])} with "
                f"{int(fans[0])} fans at {fmt(pts[0])}"
            )
        else:
            msg = (
                f"surface is not vertex-manifold: {plural(lone.size, 'vertex', 'vertices')} joining separate fans of "
                f"triangles (split_nonmanifold=False), e.g. vertex {int(src[0])} with {int(fans[0])} fans at "
                f"{fmt(pts[0])}"
            )
        state.add("nonmanifold_vertices", action, lone.size, msg, pts[spread(len(pts))], src, "vertex")
