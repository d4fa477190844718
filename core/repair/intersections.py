"""Self-intersections refused, touching included (the search is :mod:`core.self_intersection`).
"""

from __future__ import annotations

from .messages import fmt, plural, spread


#: the self-intersection search stops after this many intersecting pairs (a surface tangled all
#: over would otherwise be searched to the end; the message says "at least")
MAX_SELF_INTERSECTIONS = 10_000


def check_self_intersections(state):
    """Refuse self-intersections (touching included), at most ``MAX_SELF_INTERSECTIONS``
    pairs searched for; a surface whose overlapping triangles are too many to check is refused."""
    from ..self_intersection import find_self_intersections

    res = find_self_intersections(state.x, state.t, vertex_ids=state.geo, tol=state.tol,
                                  max_found=MAX_SELF_INTERSECTIONS)
    if len(res) == 0:
        if not res.complete:  # too many overlapping triangles to examine, none crossing so far
            state.refuse(
                "self_intersections", 0,
                f"surface could not be checked for self-intersections: its triangles overlap too much (more "
                f"than {res.n_candidates:,} pairs of triangles close enough to cross); it looks like a triangle "
                "soup or a surface tangled all over: clean it up or decimate it",
            )
        return
    pick = spread(len(res))
    pts = state.to_model(res.points[pick])
    parts = [f"{state.pair_label(res.pairs[i, 0], res.pairs[i, 1])} at {fmt(p)}" for i, p in zip(pick, pts)]
    count = plural(len(res), "intersecting triangle pair") if res.complete else (
        f"at least {len(res):,} intersecting triangle pairs (the search stopped there)")
    state.refuse(
        "self_intersections", len(res),
        f"surface self-intersects: {count}, e.g. " + "; ".join(parts),
        locations=pts, indices=state.tri_src[res.pairs[pick]].reshape(-1), index_kind="triangle",
    )
