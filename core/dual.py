"""All-hex dual mesh of a balanced, paired octree, with the HybridOctree_Hex transition templates.

Rule: every octree vertex shared by exactly 8 leaves gives one hex whose nodes are the 8 leaf
centres in VTK octant order, unless a transition template *consumes* that vertex. Templates
fill the regions around 2:1 level changes:

* face template t1 (13 hexes) on every 2x2 block of big leaves whose face borders 4x4 small
  leaves, built once per block from its *base cell* (even index along both in-plane axes);
* edge templates on each in-plane side of such a block: strip (only on -I/-J, the neighbour
  block builds the others), concave (or its checkerboard variant) and convex.

Every template is emitted exactly once: edge templates are deduplicated by the integer key of
the octree vertex they consume, so a transition edge seen from two faces yields one template.

Exact arithmetic: all dual-mesh coordinates are multiples of 0.008 grid units, so they are kept
as integers ``Q = 125 * G`` (grid units G, see :mod:`.frame`) and deduplicated with one
``np.unique``. Hex node order is VTK_HEXAHEDRON.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cellkeys import point_keys, unique_points, unpack_point_keys
from .octree import INTERNAL, LEAF, OUTSIDE, Octree
from .templates import KIND_CODES, load_templates
from .unique import unique

Q_PER_GRID = 125
KIND_REGULAR, KIND_PLAIN = 0, 1
KIND_NAMES = {0: "regular", 1: "plain", 2: "face", 3: "strip", 4: "concave", 5: "concave_alt", 6: "convex", 7: "buffer"}

# Leaf corner k (VTK order) -> offset bits; the leaf lies in octant (1-b) seen from the corner.
VTK_CORNER_BITS = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.int64
)
_BITS_TO_VTK = {tuple(b): k for k, b in enumerate(VTK_CORNER_BITS.tolist())}
OCTANT_OF_CORNER = np.array([_BITS_TO_VTK[tuple((1 - VTK_CORNER_BITS[k]).tolist())] for k in range(8)], dtype=np.int64)

# Face j: 0 = z-, 1 = y-, 2 = x-, 3 = x+, 4 = y+, 5 = z+ (authors' numbering).
FACE_OUTWARD = np.array([[0, 0, -1], [0, -1, 0], [-1, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.int64)
FACE_AXES = {0: (0, 1), 5: (0, 1), 1: (0, 2), 4: (0, 2), 2: (1, 2), 3: (1, 2)}
SIDES = ("-I", "-J", "+I", "+J")


@dataclass
class DualMesh:
    """The dual mesh in grid units plus provenance per hex.

    ``points_q``: (V,3) int64, coordinates times 125 in grid units; ``hexes``: (H,8) int64
    VTK order; ``kind``: (H,) int8 code, see ``KIND_NAMES``.
    """

    points_q: np.ndarray
    hexes: np.ndarray
    kind: np.ndarray

    @property
    def points_grid(self) -> np.ndarray:
        return self.points_q.astype(np.float64) / Q_PER_GRID


def _unit(axis: int) -> np.ndarray:
    e = np.zeros(3, dtype=np.int64)
    e[axis] = 1
    return e


def vertex_incidence(octree: Octree):
    """Octree vertices and, for those shared by exactly 8 leaves, the leaves in VTK octant order.

    Returns ``(vertex_q (V8,3) int64, leaves (V8,8) int64)``.
    """
    size = octree.leaf_size()
    mins = octree.leaf_min_corners()
    if mins.size == 0 or (mins.min() >= 0 and (mins + size[:, None]).max() < (1 << 21)):
        # packed keys of the corners (cellkeys.point_keys) built per corner without the
        # (N, 8, 3) corner array: while every coordinate fits its 21 bits the packing is
        # additive, key(min + bits * s) = key(min) + s * key(bits); the same keys, the same
        # sort (bumpy_torus, 1.1M leaves: 1.93 -> 1.19 s; the same duals on the 14 shared models)
        keys = point_keys(mins)[:, None] + size[:, None] * point_keys(VTK_CORNER_BITS)[None, :]
        ukeys, inverse = unique(keys.reshape(-1), return_inverse=True)
        uniq = unpack_point_keys(ukeys)
    else:
        corners = mins[:, None, :] + VTK_CORNER_BITS[None, :, :] * size[:, None, None]
        uniq, inverse = unique_points(corners.reshape(-1, 3))
    counts = np.bincount(inverse, minlength=uniq.shape[0])
    valence8 = counts == 8
    # slot of each (leaf, corner) incidence: the octant in which the leaf lies
    octant = np.tile(OCTANT_OF_CORNER, octree.n_leaves)
    leaf = np.repeat(np.arange(octree.n_leaves, dtype=np.int64), 8)
    sel = valence8[inverse]
    remap = np.cumsum(valence8) - 1
    table = np.full((int(valence8.sum()), 8), -1, dtype=np.int64)
    table[remap[inverse[sel]], octant[sel]] = leaf[sel]
    if (table < 0).any():
        raise AssertionError("valence-8 vertex without a leaf in every octant")
    return uniq[valence8] * Q_PER_GRID, table


def _place(origin_q, half_s, e_i, e_j, n, points250):
    """Map local template points to Q units for a batch of blocks: (B,P,3) int64."""
    local = points250[None, :, 0, None] * e_i + points250[None, :, 1, None] * e_j + points250[None, :, 2, None] * n
    return origin_q[:, None, :] + half_s[:, None, None] * local


def _collect_blocks(octree: Octree):
    """Yield per face direction j the base cells of transition blocks and their frames."""
    levels = octree.leaf_level
    ijk = octree.leaf_ijk
    for j in range(6):
        out = FACE_OUTWARD[j]
        a_i, a_j = FACE_AXES[j]
        state, _ = octree.classify(levels, ijk + out)
        base = (state == INTERNAL) & (ijk[:, a_i] % 2 == 0) & (ijk[:, a_j] % 2 == 0)
        idx = np.flatnonzero(base)
        if idx.size:
            yield j, idx


def build_dual(octree: Octree) -> DualMesh:
    """Dual mesh of ``octree`` (see module docstring)."""
    face_t, edge_t = load_templates()
    centres_q = octree.leaf_centres() * Q_PER_GRID
    point_blocks = [centres_q]
    n_points = centres_q.shape[0]
    hex_blocks, kind_blocks = [], []
    consumed = []
    edge_keys, edge_hexes, edge_kinds = [], [], []

    for j, idx in _collect_blocks(octree):
        a_i, a_j = FACE_AXES[j]
        e_i, e_j = _unit(a_i), _unit(a_j)
        n = -FACE_OUTWARD[j]
        o = 0 if int(np.dot(np.cross(e_i, e_j), n)) > 0 else 1
        lev = octree.leaf_level[idx]
        cell = octree.leaf_ijk[idx]
        big = octree.frame.cell_size(lev)  # big cell size, grid units
        s = big // 2
        # Q = 125*(O + s*local250/250) = 125*O + (s/2)*local250, exact since s >= 2
        half_s_q = s // 2
        centre_q = centres_q[idx]
        origin_q = centre_q - Q_PER_GRID * ((s // 2)[:, None] * (e_i + e_j) + (3 * s // 2)[:, None] * n)

        def emit(template, blocks_mask, key_out=None, kind=None):
            sel = np.flatnonzero(blocks_mask)
            if sel.size == 0:
                return
            pts = _place(origin_q[sel], half_s_q[sel], e_i, e_j, n, template.points250)
            base = n_points_box[0]
            point_blocks.append(pts.reshape(-1, 3))
            n_points_box[0] += pts.shape[0] * pts.shape[1]
            local_hexes = template.hexes[o]
            hexes = base + (np.arange(sel.size) * pts.shape[1])[:, None, None] + local_hexes[None, :, :]
            cons = origin_q[sel] + half_s_q[sel, None] * (
                template.consumed250[0] * e_i + template.consumed250[1] * e_j + template.consumed250[2] * n
            )
            code = KIND_CODES[template.kind]
            if key_out is None:
                hex_blocks.append(hexes.reshape(-1, 8))
                kind_blocks.append(np.full(hexes.shape[0] * hexes.shape[1], code, dtype=np.int8))
                consumed.append(cons)
            else:
                key_out[0].append(cons)
                key_out[1].append(hexes)
                key_out[2].append(np.full(sel.size, code, dtype=np.int8))

        n_points_box = [n_points]
        emit(face_t, np.ones(idx.size, dtype=bool))

        for side in SIDES:
            axis_vec = e_i if side[1] == "I" else e_j
            step = -1 if side[0] == "-" else 2
            d = cell + step * axis_vec
            d_state, _ = octree.classify(lev, d)
            below_state, _ = octree.classify(lev, d + FACE_OUTWARD[j])
            concave = d_state == INTERNAL
            same = (d_state != INTERNAL) & (d_state != OUTSIDE)
            concave_alt = concave & (below_state == LEAF)
            concave_plain = concave & (below_state == INTERNAL)
            strip = same & (below_state == INTERNAL)
            convex = same & (below_state != INTERNAL) & (below_state != OUTSIDE)
            store = (edge_keys, edge_hexes, edge_kinds)
            emit(edge_t[("concave", side)], concave_plain, store)
            emit(edge_t[("concave_alt", side)], concave_alt, store)
            emit(edge_t[("convex", side)], convex, store)
            if side[0] == "-":
                emit(edge_t[("strip", side)], strip)
        n_points = n_points_box[0]

    # edge templates: keep one per consumed octree vertex
    if edge_keys:
        keys = point_keys(np.concatenate(edge_keys))
        flat_hexes, flat_kinds, owners = [], [], []
        offset = 0
        for h, k in zip(edge_hexes, edge_kinds):
            flat_hexes.append(h.reshape(-1, 8))
            flat_kinds.append(np.repeat(k, h.shape[1]))
            owners.append(np.repeat(np.arange(offset, offset + h.shape[0]), h.shape[1]))
            offset += h.shape[0]
        _, first = unique(keys, return_index=True)
        keep_template = np.zeros(keys.size, dtype=bool)
        keep_template[first] = True
        owners = np.concatenate(owners)
        keep = keep_template[owners]
        hex_blocks.append(np.concatenate(flat_hexes)[keep])
        kind_blocks.append(np.concatenate(flat_kinds)[keep])
        consumed.append(np.concatenate(edge_keys)[first])

    # plain hexes at valence-8 octree vertices that no template consumed
    vertex_q, leaves = vertex_incidence(octree)
    if consumed:
        cons_keys = unique(point_keys(np.concatenate(consumed)))
        vkeys = point_keys(vertex_q)
        pos = np.minimum(np.searchsorted(cons_keys, vkeys), cons_keys.size - 1)
        free = cons_keys[pos] != vkeys
    else:
        free = np.ones(vertex_q.shape[0], dtype=bool)
    plain = leaves[free]
    lv = octree.leaf_level[plain]
    plain_kind = np.where((lv == lv[:, :1]).all(axis=1), KIND_REGULAR, KIND_PLAIN).astype(np.int8)
    hex_blocks.insert(0, plain)
    kind_blocks.insert(0, plain_kind)

    all_points = np.concatenate(point_blocks)
    uniq, inverse = unique_points(all_points)
    hexes = inverse[np.concatenate(hex_blocks)]
    kinds = np.concatenate(kind_blocks)
    # drop points no hex uses (template points are all used; leaf centres may not be)
    used = np.zeros(uniq.shape[0], dtype=bool)
    used[hexes.ravel()] = True
    remap = np.cumsum(used) - 1
    return DualMesh(points_q=uniq[used], hexes=remap[hexes], kind=kinds)
