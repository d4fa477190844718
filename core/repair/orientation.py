"""Consistent triangle orientation per component, then every shell outward by its nesting.

Convention: the right-hand-rule normal points out of the material (outer shells positive
volume, cavities negative).
"""

from __future__ import annotations

import numpy as np

from ..unique import unique
from .edges import components, edge_halfedges, edge_table
from .messages import SAMPLES, fmt, plural, spread
from .state import REL_TOL


def face_adjacency(state):
    """``(f, g, same_direction, edge_counts, edge_of_halfedge)``: the triangle pairs across
    every manifold edge and whether their half-edges run the same way (inconsistent)."""
    t = state.t
    hfrom, hto, inv, counts, keys = edge_table(t, len(state.v))
    order, starts = edge_halfedges(inv, counts)
    e2 = np.flatnonzero(counts == 2)
    h1, h2 = order[starts[e2]], order[starts[e2] + 1]
    same_dir = hfrom[h1] == hfrom[h2]
    return h1 // 3, h2 // 3, same_dir, counts, inv


def orient(state, final=True):
    """Make the orientation consistent per component (of triangles joined by manifold edges).

    Parity propagation with scipy.sparse.csgraph: on the doubled graph (node f = triangle f
    as is, node f + m = flipped) a consistent pair joins (f, g) and (f+m, g+m), an
    inconsistent one (f, g+m) and (f+m, g); the component of f's root gives every triangle
    its flip bit, and f and f+m in one component means non-orientable. The minority of each
    component is flipped (which side is outward is decided per shell later). Run once before
    splitting non-manifold edges (``final=False``, so that their pairing sees consistent
    triangles) and once after; the net flips are reported.
    """
    m = len(state.t)
    f, g, same, counts, inv = face_adjacency(state)
    ncomp, comp = components(m, f, g)
    flip = np.zeros(m, dtype=bool)
    if same.any():
        a = np.concatenate([f, f + m])
        b = np.concatenate([np.where(same, g + m, g), np.where(same, g, g + m)])
        _, lab = components(2 * m, a, b)
        nonorientable = np.zeros(ncomp, dtype=bool)
        np.logical_or.at(nonorientable, comp, lab[:m] == lab[m:])
        root = np.full(ncomp, m, dtype=np.int64)
        np.minimum.at(root, comp, np.arange(m))
        flip = lab[:m] != lab[root[comp]]
        nflip = np.bincount(comp, weights=flip, minlength=ncomp)
        size = np.bincount(comp, minlength=ncomp)
        flip ^= (nflip > size / 2.0)[comp]
        flip &= ~nonorientable[comp]
        if final and nonorientable.any():
            bad = np.flatnonzero(nonorientable)
            tri = np.array([np.flatnonzero(comp == c)[0] for c in bad[:SAMPLES]])
            pts = state.tri_point(tri)
            state.refuse(
                "nonorientable", bad.size,
                f"surface is not orientable: {plural(bad.size, 'component')} (Moebius-like, "
                f"{int(size[bad].sum())} triangles) cannot be oriented consistently, e.g. near {fmt(pts[0])}",
                locations=pts, indices=state.tri_src[tri], index_kind="triangle",
            )
    if flip.any():
        state.flip_rows(flip)
    if not final:
        state.preflip = flip
        return
    net = flip ^ state.preflip if getattr(state, "preflip", None) is not None else flip
    fl = np.flatnonzero(net)
    if fl.size:
        pts = state.tri_point(fl[spread(fl.size)])
        ncf = int(unique(comp[fl]).size)
        state.add(
            "inconsistent_orientation", "flipped", fl.size,
            f"flipped {plural(fl.size, 'triangle')} whose orientation disagreed with their neighbours "
            f"(in {plural(ncf, 'component')}), e.g. {state.tri_label(fl[0])} at {fmt(state.tri_point(fl[:1])[0])}",
            locations=pts, indices=state.tri_src[fl], index_kind="triangle",
        )


def orient_shells(state):
    """Every closed shell faces the right way by its nesting depth (winding number of a probe
    point w.r.t. the others): even depth outward, odd (a cavity) inward; zero-volume shells
    are refused. Sets ``n_shells``, ``n_solids`` and ``n_cavities``."""
    from ..distance import winding_number

    t, x = state.t, state.x
    m = len(t)
    f, g, same, counts, inv = face_adjacency(state)
    ns, shell = components(m, f, g)
    open_tri = (counts[inv] == 1).reshape(-1, 3).any(axis=1)
    is_open = np.zeros(ns, dtype=bool)
    np.logical_or.at(is_open, shell, open_tri)
    p = x[t]
    six = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2]))
    vol = np.bincount(shell, weights=six, minlength=ns) / 6.0
    lo = np.full((ns, 3), np.inf)
    hi = np.full((ns, 3), -np.inf)
    pmin, pmax = p.min(axis=1), p.max(axis=1)
    for j in range(3):
        np.minimum.at(lo[:, j], shell, pmin[:, j])
        np.maximum.at(hi[:, j], shell, pmax[:, j])
    sdiag = np.linalg.norm(hi - lo, axis=1)
    closed = ~is_open
    flat = closed & (np.abs(vol) <= REL_TOL * sdiag**3)
    if flat.any():
        bad = np.flatnonzero(flat)
        pts = state.to_model(0.5 * (lo[bad] + hi[bad]))
        state.refuse(
            "zero_volume_shells", bad.size,
            f"{plural(bad.size, 'closed shell')} enclosing no volume (flat or self-cancelling), "
            f"e.g. around {fmt(pts[0])}",
            locations=pts[:SAMPLES],
        )
    good = np.flatnonzero(closed & ~flat)
    # probe point of each shell: centroid of its largest triangle
    area2 = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    # (the first triangle within 1e-6 of the largest area: independent of rounding)
    amax = np.zeros(ns)
    np.maximum.at(amax, shell, area2)
    cand = np.flatnonzero(area2 >= amax[shell] * (1 - 1e-6))
    best = np.full(ns, m, dtype=np.int64)
    np.minimum.at(best, shell[cand], cand)
    probe = p[best].mean(axis=1)
    depth = np.zeros(ns, dtype=np.int64)
    if good.size > 1:
        for j in good:
            cand = good[(good != j) & np.all((probe[good] >= lo[j]) & (probe[good] <= hi[j]), axis=1)]
            if cand.size == 0:
                continue
            w = winding_number(x, t[shell == j], probe[cand])
            depth[cand] += np.abs(w) > 0.5
    want = np.where(depth % 2 == 0, 1.0, -1.0)
    wrong = good[np.sign(vol[good]) != want[good]]
    state.n_shells = int(good.size)
    state.n_cavities = int(np.count_nonzero(depth[good] % 2))
    state.n_solids = state.n_shells - state.n_cavities
    if wrong.size:
        flip = np.isin(shell, wrong)
        nt = int(flip.sum())
        pts = state.to_model(probe[wrong])
        if ns == 1:
            msg = (
                f"surface was inverted (signed volume {vol[0] * state.scale**3:.6g} < 0, triangles facing inward): "
                f"flipped all {nt} triangles"
            )
        else:
            inward = int(np.count_nonzero(want[wrong] < 0))
            msg = (
                f"flipped {plural(wrong.size, 'shell')} of {ns} ({nt} triangles) whose orientation contradicted "
                f"their nesting ({inward} made to face into a cavity, {wrong.size - inward} made to face outward), "
                f"e.g. the shell through {fmt(pts[0])}"
            )
        state.add("inverted_shells", "flipped", wrong.size, msg, locations=pts[:SAMPLES])
        state.flip_rows(flip)
    if good.size > 1:
        pts = state.to_model(probe[good])
        state.add(
            "shells", "noted", good.size,
            f"{plural(good.size, 'closed shell')}: {plural(state.n_solids, 'solid')} and "
            f"{plural(state.n_cavities, 'cavity', 'cavities')}, e.g. a shell through {fmt(pts[0])}",
            locations=pts[:SAMPLES],
        )
