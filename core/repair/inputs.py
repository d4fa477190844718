"""The first repair steps: the arrays' shapes and types, indices, finite coordinates, scale.

Geometry is computed in normalised coordinates ``(v - centre) / 2**k`` (power-of-two scale, so
D about 1) to avoid overflow and cancellation; output vertices keep their input values.
"""

from __future__ import annotations

import numpy as np

from ..surface import find_nonfinite_vertices, find_out_of_range_triangles, find_repeated_index_triangles
from ..unique import unique
from .messages import fmt, plural, spread
from .state import REL_TOL, Stop


#: larger coordinates (or smaller models, 1 / limit) are refused
COORD_LIMIT = 1e150


def read_arrays(state):
    """The input arrays as float64 (n, 3) vertices and int64 (m, 3) triangles, or refused
    (shapes, non-integer indices, empty, fewer than 4 triangles); sets the source maps."""
    try:
        v = np.array(state.raw_vertices, dtype=np.float64, copy=True)
    except (TypeError, ValueError, OverflowError) as exc:
        why = str(exc).split(".")[0][:80]
        state.refuse("bad_arrays", 0, f"vertices are not an (n, 3) array of numbers ({why})", stop=True)
    try:
        t = np.array(state.raw_triangles, copy=True)
        if t.dtype == object:
            t = t.astype(np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        why = str(exc).split(".")[0][:80]
        state.refuse("bad_arrays", 0, f"triangles are not an (m, 3) array of integers ({why})", stop=True)
    if v.size == 0:
        v = v.reshape(0, 3)
    if t.size == 0:
        t = t.reshape(0, 3)
    if v.ndim != 2 or v.shape[1] != 3:
        state.refuse("bad_arrays", 0, f"vertices must be an (n, 3) array, got shape {v.shape}", stop=True)
    if t.ndim != 2 or t.shape[1] != 3:
        state.refuse("bad_arrays", 0, f"triangles must be an (m, 3) array, got shape {t.shape}", stop=True)
    if t.size and not np.issubdtype(t.dtype, np.integer):
        try:
            tf = t.astype(np.float64)
        except (TypeError, ValueError):
            state.refuse("bad_arrays", 0, "triangle indices must be integers", stop=True)
        ok = np.isfinite(tf) & (tf == np.round(tf)) & (np.abs(tf) < 2.0**62)
        if not ok.all():
            r = int(np.flatnonzero(~ok.all(axis=1))[0])
            state.refuse(
                "bad_arrays", int((~ok.all(axis=1)).sum()),
                f"triangle indices must be integers, e.g. triangle {r} = {tuple(t[r].tolist())}",
                indices=[r], index_kind="triangle", stop=True,
            )
        t = tf
    state.v = v
    state.t = t.astype(np.int64)
    state.n_in, state.m_in = len(v), len(t)
    state.tri_src = np.arange(len(t), dtype=np.int64)
    state.vert_src = np.arange(len(v), dtype=np.int64)
    m = len(t)
    if m == 0:
        state.refuse("empty", 0, "surface is empty: no triangles", stop=True)
    if m < 4:
        state.refuse(
            "too_few_triangles", m,
            f"surface has only {plural(m, 'triangle')}; a closed surface needs at least 4", stop=True,
        )


def check_indices(state):
    """Indices out of range and non-finite coordinates refused, triangles repeating a
    vertex dropped, unused vertices dropped; keeps the input vertices as ``state.v_input``."""
    v, t = state.v, state.t
    stop = False
    bad = find_out_of_range_triangles(t, len(v))
    if bad.size:
        i = int(bad[0])
        state.refuse(
            "out_of_range_indices", bad.size,
            f"{plural(bad.size, 'triangle')} with vertex indices out of range 0..{len(v) - 1}, "
            f"e.g. triangle {i} = {tuple(int(c) for c in t[i])}",
            indices=bad, index_kind="triangle",
        )
        stop = True
    nonfinite = find_nonfinite_vertices(v)
    if nonfinite.size:
        used = np.zeros(len(v), dtype=bool)
        ok_t = t[~np.isin(np.arange(len(t)), bad)] if bad.size else t
        used[ok_t.reshape(-1)] = True
        used_bad = nonfinite[used[nonfinite]]
        if used_bad.size:
            users = np.flatnonzero(np.isin(t, used_bad).any(axis=1))
            i = int(used_bad[0])
            state.refuse(
                "nonfinite_vertices", used_bad.size,
                f"{plural(used_bad.size, 'vertex', 'vertices')} with NaN or infinite coordinates used by "
                f"{plural(users.size, 'triangle')}, e.g. vertex {i} = {fmt(v[i])} in triangle {int(users[0])}",
                indices=used_bad, index_kind="vertex",
            )
            stop = True
    if stop:
        raise Stop
    used_v = v[unique(t)]
    amax = float(np.abs(used_v).max())
    if amax > COORD_LIMIT:
        big = np.flatnonzero(np.abs(v).max(axis=1) > COORD_LIMIT)
        big = big[np.isin(big, t)]
        state.refuse(
            "coordinates_out_of_range", big.size,
            f"coordinates too large: {plural(big.size, 'vertex', 'vertices')} beyond {COORD_LIMIT:.0e} in magnitude "
            f"(up to {amax:.3g}; rescale the model), e.g. vertex {int(big[0])} = {fmt(v[big[0]])}",
            indices=big, index_kind="vertex", stop=True,
        )
    rep = find_repeated_index_triangles(t)
    if rep.size:
        i = int(rep[0])
        state.add(
            "repeated_indices", "dropped", rep.size,
            f"dropped {plural(rep.size, 'triangle')} repeating a vertex index (degenerate), "
            f"e.g. triangle {i} = {tuple(int(c) for c in t[i])} at {fmt(v[t[i]].mean(axis=0))}",
            locations=v[t[rep[spread(rep.size)]]].mean(axis=1), indices=rep, index_kind="triangle",
        )
        keep = np.ones(len(t), dtype=bool)
        keep[rep] = False
        state.keep_triangles(keep)
    used = np.zeros(len(v), dtype=bool)
    used[state.t.reshape(-1)] = True
    unused = np.flatnonzero(~used)
    if unused.size:
        nf = int(np.count_nonzero(~np.all(np.isfinite(v[unused]), axis=1)))
        extra = f", {nf} of them with NaN or infinite coordinates" if nf else ""
        state.add(
            "unused_vertices", "dropped", unused.size,
            f"dropped {plural(unused.size, 'unused vertex', 'unused vertices')} (not in any triangle{extra}), "
            f"e.g. vertex {int(unused[0])}",
            indices=unused, index_kind="vertex",
        )
    state.v_input = v  # input coordinates by input index
    # placeholders until _normalise
    state.x = state.v
    state.geo = np.arange(len(v), dtype=np.int64)
    state.pid = state.geo.copy()
    if unused.size:
        state.compact()
    if len(state.t) < 4:
        state.refuse(
            "too_few_triangles", len(state.t),
            f"only {plural(len(state.t), 'triangle')} left after dropping triangles repeating a vertex; "
            f"a closed surface needs at least 4", stop=True,
        )


def normalise(state):
    """Normalised coordinates ``x = (v - centre) / scale`` with a power-of-two scale (exact),
    bounding-box diagonal in [0.5, 1). Coordinates beyond +-1e150, or a model smaller than
    1e-150, are refused: volumes and distances would overflow or underflow."""
    v = state.v
    amax = float(np.abs(v).max())
    lo, hi = v.min(axis=0), v.max(axis=0)
    if amax > COORD_LIMIT:
        state.refuse(
            "coordinates_out_of_range", int(np.count_nonzero(np.abs(v).max(axis=1) > COORD_LIMIT)),
            f"coordinates too large: up to {amax:.3g} in magnitude (limit {COORD_LIMIT:.0e}; rescale the model), "
            f"bounding box {fmt(lo)} to {fmt(hi)}", stop=True,
        )
    centre = 0.5 * (lo + hi)
    state.diagonal = float(np.linalg.norm(hi - lo))  # model units
    if 0 < state.diagonal < 1.0 / COORD_LIMIT:
        state.refuse(
            "coordinates_out_of_range", len(v),
            f"model too small: bounding-box diagonal {state.diagonal:.3g} (limit {1.0 / COORD_LIMIT:.0e}; rescale "
            f"the model), at {fmt(centre)}", stop=True,
        )
    if state.diagonal > 0:
        _, e = np.frexp(state.diagonal)
        scale = float(np.ldexp(1.0, int(e)))  # D / scale in [0.5, 1)
    else:
        scale = 1.0
    state.centre, state.scale = centre, scale
    state.x = (v - centre) / scale
    # REL_TOL * D, but never below the resolution of the coordinates themselves (far from
    # the origin the spacing of floats exceeds 1e-12 D)
    resolution = 16.0 * np.finfo(float).eps * amax
    state.tol_model = max(REL_TOL * state.diagonal, resolution)
    state.tol_note = f"{REL_TOL:g} x bbox diagonal" if REL_TOL * state.diagonal >= resolution else "coordinate resolution"
    state.tol = state.tol_model / scale  # normalised units
