"""Holes (boundary loops): refused, or closed up to ``max_hole_edges`` edges when asked.
"""

from __future__ import annotations

import numpy as np

from ..surface import count_boundary_loops
from ..unique import unique
from .edges import components, edge_table
from .messages import SAMPLES, fmt, plural, spread


#: Default largest hole (boundary edges) that ``close_holes=True`` closes.
MAX_HOLE_EDGES = 64


def treat_holes(state):
    """Boundary loops: refused, or (``state.close_holes``) closed when at most
    ``state.max_hole_edges`` edges long (one triangle for 3 edges, else a fan from the loop
    centroid); a loop passing twice through one point stays open (refused)."""
    t = state.t
    n = len(state.v)
    hfrom, hto, inv, counts, keys = edge_table(t, n)
    bh = np.flatnonzero(counts[inv] == 1)  # boundary half-edges
    if bh.size == 0:
        return
    out_count = np.bincount(hfrom[bh], minlength=n)
    in_count = np.bincount(hto[bh], minlength=n)
    if out_count.max() > 1 or np.any(out_count != in_count):
        # boundary loops cannot be followed (non-manifold or inconsistent left-overs)
        be = unique(inv[bh])
        edges = np.stack([keys[be] // max(n, 1), keys[be] % max(n, 1)], axis=1)
        nh = count_boundary_loops(edges, n)
        mids = 0.5 * (state.v[edges[:, 0]] + state.v[edges[:, 1]])
        state.refuse(
            "holes", nh,
            f"surface is open: {plural(be.size, 'boundary edge')} in {plural(nh, 'hole')} (boundary not a "
            f"simple loop), e.g. at {fmt(mids[0])}",
            locations=mids[spread(len(mids))],
        )
        return
    out_he = np.full(n, -1, dtype=np.int64)
    out_he[hfrom[bh]] = np.arange(bh.size)
    succ = out_he[hto[bh]]
    nl, loop = components(bh.size, np.arange(bh.size), succ)
    size = np.bincount(loop, minlength=nl)
    # loop centroid: edge midpoints weighted by length (normalised coordinates)
    xa, xb = state.x[hfrom[bh]], state.x[hto[bh]]
    ln = np.linalg.norm(xb - xa, axis=1)
    wsum = np.bincount(loop, weights=ln, minlength=nl)
    mid = 0.5 * (xa + xb)
    cen = np.stack([np.bincount(loop, weights=mid[:, j] * ln, minlength=nl) for j in range(3)], axis=1)
    cen /= np.maximum(wsum, 1e-300)[:, None]
    centres_model = state.to_model(cen)
    closable = (size <= state.max_hole_edges) & (size >= 3) if state.close_holes else np.zeros(nl, dtype=bool)
    # a loop through the same point twice (copies of a split vertex) is pinched: a fan
    # would leave two coincident edges there; such holes are left open
    g = state.geo[hfrom[bh]]
    _, ginv, gcnt = unique(loop * (int(state.geo.max()) + 1) + g, return_inverse=True, return_counts=True)
    pinched = np.zeros(nl, dtype=bool)
    pinched[loop[gcnt[ginv.reshape(-1)] > 1]] = True
    npinched = int(np.count_nonzero(closable & pinched))
    closable &= ~pinched
    shut = np.flatnonzero(closable)
    open_ = np.flatnonzero(~closable)
    if open_.size:
        worst = open_[np.argsort(-size[open_], kind="stable")]
        if state.close_holes:
            nbig = int(np.count_nonzero(size[open_] > state.max_hole_edges))
            parts = [f"{nbig} larger than max_hole_edges={state.max_hole_edges}"] if nbig else []
            if npinched:
                parts.append(f"{npinched} whose boundary passes twice through the same point")
            if open_.size - nbig - npinched:
                parts.append(f"{open_.size - nbig - npinched} with fewer than 3 edges")
            why = "not closed: " + ", ".join(parts)
        else:
            why = "use close_holes=True to close holes up to max_hole_edges edges"
        if open_.size == 1:
            what = f"1 hole of {int(size[open_[0]])} boundary edges around {fmt(centres_model[open_[0]])}"
        else:
            sizes = size[worst]
            shown = ", ".join(str(int(c)) for c in sizes[:5]) + (", ..." if sizes.size > 5 else "")
            what = (
                f"{open_.size} holes with {int(sizes.sum())} boundary edges ({shown} edges), the largest around "
                f"{fmt(centres_model[worst[0]])}"
            )
        state.refuse(
            "holes", open_.size, f"surface is open: {what} ({why})",
            locations=centres_model[worst[:SAMPLES]], indices=state.vert_src[hfrom[bh][loop == worst[0]]],
            index_kind="vertex",
        )
    if shut.size:
        tri3 = shut[size[shut] == 3]
        fan = shut[size[shut] > 3]
        new_tris = []
        # 3-edge holes: one triangle (b, a, c) for the loop a -> b -> c
        if tri3.size:
            first = np.full(nl, bh.size, dtype=np.int64)
            np.minimum.at(first, loop, np.arange(bh.size))
            h0 = first[tri3]
            a_, b_ = hfrom[bh[h0]], hto[bh[h0]]
            c_ = hto[bh[succ[h0]]]
            new_tris.append(np.stack([b_, a_, c_], axis=1))
        new_v = 0
        if fan.size:
            cid = np.full(nl, -1, dtype=np.int64)
            cid[fan] = n + np.arange(fan.size)
            sel = np.flatnonzero(np.isin(loop, fan))
            new_tris.append(np.stack([hto[bh[sel]], hfrom[bh[sel]], cid[loop[sel]]], axis=1))
            state.x = np.concatenate([state.x, cen[fan]])
            state.v = np.concatenate([state.v, centres_model[fan]])
            state.vert_src = np.concatenate([state.vert_src, np.full(fan.size, -1, dtype=np.int64)])
            g0 = state.geo.max(initial=-1) + 1
            state.geo = np.concatenate([state.geo, g0 + np.arange(fan.size)])
            p0 = state.pid.max(initial=-1) + 1
            state.pid = np.concatenate([state.pid, p0 + np.arange(fan.size)])
            new_v = fan.size
        nt = np.concatenate(new_tris)
        state.t = np.concatenate([state.t, nt])
        state.tri_src = np.concatenate([state.tri_src, np.full(len(nt), -1, dtype=np.int64)])
        sizes = np.sort(size[shut])[::-1]
        shown = ", ".join(str(int(s)) for s in sizes[:5]) + (", ..." if sizes.size > 5 else "")
        state.add(
            "holes", "fixed", shut.size,
            f"closed {plural(shut.size, 'hole')} ({shown} edges) with {plural(len(nt), 'new triangle')} and "
            f"{plural(new_v, 'new vertex', 'new vertices')} (fan from the hole centroid), "
            f"e.g. a hole of {int(size[shut[0]])} edges around {fmt(centres_model[shut[0]])}",
            locations=centres_model[shut[:SAMPLES]],
        )
