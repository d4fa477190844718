"""Hex-mesh file formats: one registry for the solvers and viewers people use.

Every writer takes ``points`` (V, 3) float64 (coordinates written in the units given),
``hexes`` (H, 8) int64 in VTK_HEXAHEDRON node order (nodes 0-3 the bottom quad, counter-clockwise
seen from the top, nodes 4-7 above them: positive Jacobian) and an optional ``cell_data``
``{name: (H,) array}``. Linear hexes use the same node order in VTK, Abaqus C3D8, Gmsh type 5,
Exodus HEX8, Nastran CHEXA, LS-DYNA ``*ELEMENT_SOLID`` and medit ``Hexahedra``, so connectivity is
written as given (1-based where the format counts from 1; node/element ids are ``index + 1``).

Boundary sets (see :func:`boundary_faces`): boundary nodes = the nodes of the quads used by one
hex only; boundary hexes = their owners; the outer surface = ``(owner hex, local face)`` pairs,
the local face being the index in :data:`core.topology.HEX_FACES` (0 z-, 1 z+, 2 y-, 3 x+,
4 y+, 5 x-), converted to each format's face numbering by the writer.

=========  ====================  ==========================================================
format     extensions            what is written
=========  ====================  ==========================================================
vtk        .vtk                  legacy UNSTRUCTURED_GRID, cell data (:mod:`.vtk`)
vtu        .vtu                  VTK XML, cell data (:mod:`.vtu`)
abaqus     .inp                  nodes, C3D8/C3D8R/C3D8I, node/element sets, OUTER surface
                                 (and one per closed surface, :func:`boundary_surfaces`)
gmsh       .msh                  4.1 (ASCII/binary) or 2.2; "volume"/"boundary" groups, data
                                 (4.1: a group per volume and per closed surface too)
nastran    .bdf .nas             GRID*, CHEXA, PSOLID, SET1 of boundary grids/elements
lsdyna     .k .key               *NODE, *ELEMENT_SOLID, *PART, node/solid/segment sets
                                 (a segment set per closed surface too)
medit      .mesh                 Vertices, Hexahedra, boundary Quadrilaterals (ref 1; one
                                 ref per closed surface when there are several)
exodus     .exo .e               HEX8 block, node set, side set, element variables (netCDF4)
                                 (a side set per closed surface too)
=========  ====================  ==========================================================

:func:`write_hex_mesh` dispatches on the extension (or ``format=``), :func:`read_hex_mesh`
reads ``.vtk``, ``.vtu`` and ``.mesh`` back, :func:`hex_format_options` describes the options
of each format for the Blender export panel and the CLI. Writers are atomic (temporary file
next to the target, then ``os.replace``) and check their inputs: ValueError for bad arguments,
:class:`~core.errors.HexMeshError` for a missing optional package.

Numbers in text files are formatted with numpy by :func:`format_rows` (no Python work per
value; 1M hexes take 1-3 s in every format, see ``bench/formats_speed.py``): floats in scientific
notation, either the fewest of 15-17 significant digits that read back to the same double (Gmsh,
medit: exact) or the format's fixed precision (Abaqus 13 digits, Nastran 10, LS-DYNA 9, each
correctly rounded, as C's printf would). Cell data are written by vtk, vtu, gmsh and exodus; the
solver formats carry the input solid of each hex (``cell_data["solid"]``, :data:`SOLID_FIELD`)
as an element set per solid (Abaqus ``SOLID_k``), a property or part per solid (Nastran PSOLID,
LS-DYNA ``*PART``: the given id + the solid's number) or the hexahedra's reference (medit).
"""

from __future__ import annotations

import copy
import importlib
import importlib.util
import re
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..errors import InputFormatError
from ..topology import HEX_FACES

_CHUNK_ROWS = 100_000  # rows formatted per string operation (bounds peak memory)


# ---------------------------------------------------------------------------------------------
# shared helpers of the writers


def prepare_hex_mesh(points, hexes, cell_data=None, max_id=np.iinfo(np.int32).max):
    """Validate the writer inputs; returns ``(points float64 (V, 3), hexes int64 (H, 8), cell_data)``.

    Raises ValueError unless ``points`` is a finite (V, 3) array, ``hexes`` a non-empty (H, 8)
    integer array with indices in ``0..V-1``, V and H at most ``max_id`` (the largest id the
    format can write) and every ``cell_data`` entry a numeric or boolean (H,) array with a
    non-empty name without whitespace. ``cell_data`` comes back as a new dict of numpy arrays.
    """
    from .vtk import check_shapes_and_indices

    p, h = check_shapes_and_indices(points, hexes)
    if len(h) == 0:
        raise ValueError("hexes is empty: there is no hex mesh to write")
    finite = np.isfinite(p).all(axis=1)
    if not finite.all():
        raise ValueError(f"{int(np.count_nonzero(~finite))} points have non-finite coordinates (nan or inf)")
    if max(len(p), len(h)) > max_id:
        raise ValueError(f"{len(p)} points / {len(h)} hexes exceed the largest id this format can write ({max_id})")
    out = {}
    if cell_data is not None and not isinstance(cell_data, dict):
        raise ValueError(f"cell_data must be a dict of (H,) arrays, got {type(cell_data).__name__}")
    for name, values in (cell_data or {}).items():
        if not isinstance(name, str) or not name or any(c.isspace() for c in name):
            raise ValueError(f"cell data name {name!r} must be a non-empty string without whitespace")
        a = np.asarray(values)
        if a.shape != (len(h),):
            raise ValueError(f"cell data {name!r} must have shape ({len(h)},), got {a.shape}")
        if not (a.dtype == bool or np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
            raise ValueError(f"cell data {name!r} must be numeric, got {a.dtype}")
        out[name] = a
    return p, h, out


#: the cell data array that numbers the input solid of each hex (0-based; the final stage's
#: ``cell_data["solid"]``): the solver formats write one set, property or part per solid
SOLID_FIELD = "solid"


def solid_numbers_of(cell_data, limit):
    """``(H,) int64`` 0-based solid number of every hex from ``cell_data[SOLID_FIELD]`` (a dict
    from :func:`prepare_hex_mesh`), or None when it has none. ValueError unless the numbers are
    whole, non-negative and below ``limit`` (the writer's room for ids)."""
    values = cell_data.get(SOLID_FIELD)
    if values is None:
        return None
    if values.dtype == bool or not (np.issubdtype(values.dtype, np.integer)
                                    or np.all(values == np.round(values))):
        raise ValueError(f"cell data {SOLID_FIELD!r} must hold whole solid numbers")
    out = values.astype(np.int64)
    if out.min() < 0 or out.max() >= limit:
        raise ValueError(f"cell data {SOLID_FIELD!r} must lie in 0..{limit - 1}, got {out.min()}..{out.max()}")
    return out


@dataclass(frozen=True)
class BoundaryFaces:
    """The boundary of a hex mesh (quads used by exactly one hex).

    ``quads`` (B, 4) int64: the quad nodes, outward by the right-hand rule; ``owner`` (B,) int64:
    the hex of each quad; ``local`` (B,) int64: its face index 0..5 in ``HEX_FACES``
    (``quads == hexes[owner][:, HEX_FACES[local]]``); ``nodes`` (N,) int64: the sorted unique
    boundary nodes; ``hexes`` (M,) int64: the sorted unique boundary hexes.
    """

    quads: np.ndarray
    owner: np.ndarray
    local: np.ndarray
    nodes: np.ndarray
    hexes: np.ndarray


def boundary_faces(hexes):
    """Boundary quads of ``hexes`` with their owner and local face index (:class:`BoundaryFaces`).

    Same quads in the same order (by hex, then face) as :func:`core.topology.boundary_quads`,
    computed with two int64 keys and a lexsort instead of a row-wise ``np.unique`` (about 15x
    faster at 1M hexes).
    """
    h = np.asarray(hexes, dtype=np.int64)
    quads = h[:, HEX_FACES].reshape(-1, 4)
    # sort the 4 nodes of every quad with a sorting network (vectorised, no row-wise sort)
    a, b, c, d = (quads[:, i] for i in range(4))
    a, b = np.minimum(a, b), np.maximum(a, b)
    c, d = np.minimum(c, d), np.maximum(c, d)
    a, c = np.minimum(a, c), np.maximum(a, c)
    b, d = np.minimum(b, d), np.maximum(b, d)
    b, c = np.minimum(b, c), np.maximum(b, c)
    n = int(h.max()) + 1 if h.size else 1
    if n > 3_000_000_000:  # n * n must fit in int64
        raise ValueError(f"{n} nodes are too many for the boundary computation")
    k1 = a * n + b
    k2 = c * n + d
    order = np.lexsort((k2, k1))
    s1, s2 = k1[order], k2[order]
    same = (s1[1:] == s1[:-1]) & (s2[1:] == s2[:-1])
    single = np.ones(len(order), dtype=bool)
    single[1:] &= ~same
    single[:-1] &= ~same
    face = np.sort(order[single])
    owner = face // 6
    bq = quads[face]
    return BoundaryFaces(
        quads=bq, owner=owner, local=face % 6, nodes=np.unique(bq), hexes=np.unique(owner)
    )


def indices_by_label(label, n):
    """``[sorted indices i with label[i] == k for k in 0..n-1]`` (``label`` (m,) ints in
    ``0..n-1``; one stable sort)."""
    label = np.asarray(label, dtype=np.int64)
    return np.split(np.argsort(label, kind="stable"), np.cumsum(np.bincount(label, minlength=n))[:-1])


@dataclass(frozen=True)
class BoundarySurface:
    """One closed surface of a mesh boundary: ``name`` (``SOLID_k_OUTER`` or
    ``SOLID_k_CAVITY_j``, 1-based), ``faces`` (sorted indices into a :class:`BoundaryFaces`'
    arrays) and ``volume``, the 0-based number of the volume it bounds (k - 1, see
    :func:`hex_volumes`)."""

    name: str
    faces: np.ndarray
    volume: int = 0


def hex_volumes(hexes, solid=None):
    """(H,) int64 0-based volume number of every hex: ``solid`` (e.g. ``cell_data["solid"]``)
    when given, else the face-connected components of ``hexes`` (numbered in the order of their
    lowest hex index)."""
    from ..topology import hex_components

    return hex_components(hexes) if solid is None else np.asarray(solid, dtype=np.int64)


def boundary_surfaces(points, hexes, bf, solid=None):
    """The boundary ``bf`` (:func:`boundary_faces` of ``hexes``) as its closed surfaces (quads
    connected through edges), named after the volume they bound: within each volume the surface
    with the largest bounding box is its outer one (``SOLID_k_OUTER``), the others are its
    cavities (``SOLID_k_CAVITY_1``, ... by decreasing bounding box). A volume is a solid of
    ``solid`` ((H,) 0-based numbers, e.g. ``cell_data["solid"]``; k = number + 1) or, without
    it, a face-connected component of the hexes (k in the order of their lowest hex index;
    :func:`hex_volumes`). Returns a list ordered by k, outer surface first."""
    from ..topology import quad_surface_components

    comp = quad_surface_components(bf.quads)
    n = int(comp.max()) + 1 if comp.size else 0
    if n == 1 and solid is None:  # one closed surface: one volume (no component labelling needed)
        return [BoundarySurface("SOLID_1_OUTER", np.arange(len(comp)))]
    volume = hex_volumes(hexes, solid)
    first = np.full(n, len(comp), dtype=np.int64)
    np.minimum.at(first, comp, np.arange(len(comp)))
    comp_volume = volume[bf.owner[first]]
    corners = np.asarray(points, dtype=np.float64)[bf.quads]  # (B, 4, 3)
    lo = np.full((n, 3), np.inf)
    hi = np.full((n, 3), -np.inf)
    np.minimum.at(lo, comp, corners.min(axis=1))
    np.maximum.at(hi, comp, corners.max(axis=1))
    diagonal = np.linalg.norm(hi - lo, axis=1)
    order = np.lexsort((first, -diagonal, comp_volume))
    faces_of = indices_by_label(comp, n)
    out, cavities = [], {}
    for c in order.tolist():
        v = int(comp_volume[c])
        j = cavities.get(v)
        cavities[v] = 0 if j is None else j + 1
        name = f"SOLID_{v + 1}_OUTER" if j is None else f"SOLID_{v + 1}_CAVITY_{j + 1}"
        out.append(BoundarySurface(name, faces_of[c], v))
    return out


# ---------------------------------------------------------------------------------------------
# vectorised ASCII formatting: numbers become digits with numpy, rows are joined as bytes.
# Every field is built "column-major" as a (characters, rows) uint8 array plus a keep mask, so
# that each character position is one contiguous numpy operation.

_FMT_TOKEN = re.compile(r"%(?:(\d+)d|d|(\d+)\.(\d+)E|\.(\d+)r|r|%)")
_P10_RANGE = 130  # 10**k as double-double for |k| <= _P10_RANGE (enough for |x| < 1e99)
_INT_POW10 = 10 ** np.arange(19, dtype=np.int64)
_SPLIT = 134217729.0  # 2**27 + 1 (Veltkamp split)
_SPACE, _MINUS, _PLUS, _POINT, _ZERO = 32, 45, 43, 46, 48


def _pow10_table():
    hi = np.empty(2 * _P10_RANGE + 1)
    lo = np.empty(2 * _P10_RANGE + 1)
    for i, k in enumerate(range(-_P10_RANGE, _P10_RANGE + 1)):
        exact = Fraction(10) ** k
        hi[i] = float(exact)  # correctly rounded
        lo[i] = float(exact - Fraction(hi[i]))
    return hi, lo


_P10_HI, _P10_LO = _pow10_table()


def _scaled_integer(x, k):
    """Round ``x * 10**k`` (x > 0 float64, k int64 arrays) to the nearest integer without the
    rounding error of a plain product: ``(M int64, residual, 10**k)``, ``x * 10**k = M +
    residual`` to about 1e-30 relative (Dekker's exact product with 10**k as a double-double)."""
    hi = _P10_HI[k + _P10_RANGE]
    lo = _P10_LO[k + _P10_RANGE]
    p = x * hi
    xs = _SPLIT * x
    xh = xs - (xs - x)
    xl = x - xh
    hs = _SPLIT * hi
    hh = hs - (hs - hi)
    hl = hi - hh
    err = ((xh * hh - p) + xh * hl + xl * hh) + xl * hl  # p + err == x * hi exactly
    pi = np.rint(p)
    frac = (p - pi) + (err + x * lo)
    adj = np.rint(frac)
    return pi.astype(np.int64) + adj.astype(np.int64), frac - adj, hi


def _significand(x, sig):
    """Correctly rounded ``sig``-digit significands: ``(M, exponent, residual, 10**k)`` with
    ``x ~= M * 10**(exponent - sig + 1)``, ``10**(sig-1) <= M < 10**sig`` (x > 0, 1e-99 <= x < 1e99)."""
    e10 = np.floor(np.log10(x)).astype(np.int64)
    m, r, scale = _scaled_integer(x, sig - 1 - e10)
    for _ in range(3):  # log10 may be off by one next to powers of ten; rounding may carry
        fix = (m >= _INT_POW10[sig]) | (m < _INT_POW10[sig - 1])
        if not fix.any():
            break
        e10[fix] += np.where(m[fix] >= _INT_POW10[sig], 1, -1)
        m[fix], r[fix], scale[fix] = _scaled_integer(x[fix], sig - 1 - e10[fix])
    return m, e10, r, scale


def _digits(m, count):
    """(count, n) uint8 ASCII digits of the non-negative int64 ``m``, leading zeros included."""
    out = np.empty((count, len(m)), dtype=np.uint8)
    q = np.asarray(m, dtype=np.int64)
    if count > 9 and len(q):  # split into 9-digit halves: int32 arithmetic is faster
        q, low = np.divmod(q, 1_000_000_000)
        out[count - 9 :] = _digits(low, 9)
        count -= 9
    q = q.astype(np.int32) if count <= 9 else q
    for j in range(count - 1, -1, -1):
        q, r = np.divmod(q, 10)
        out[j] = r
    out[: count] += _ZERO
    return out


def _int_field(a, width):
    """Integers right-aligned: ``(chars (w, n), keep (w, n) or None for all)``; with
    ``width=None`` the padding is dropped (``keep``)."""
    a = np.asarray(a, dtype=np.int64)
    neg = a < 0
    mag = np.abs(a)
    nd = np.searchsorted(_INT_POW10, mag, side="right").clip(1) + neg
    w = int(nd.max()) if len(a) else 1
    if width is not None and w > width:
        raise ValueError(f"integer {int(a[np.argmax(nd)])} does not fit in {width} columns")
    w = w if width is None else width
    chars = _digits(mag, w)
    first = w - nd  # first kept row of every column
    lead = np.arange(w)[:, None] < first[None, :]
    if neg.any():
        chars[first[neg], np.flatnonzero(neg)] = _MINUS
    if width is None:
        return chars, None if nd.min() == w else ~lead
    if nd.min() < w:
        chars[lead] = _SPACE
    return chars, None


def _sci_field(x, sig, width=None, shortest=False, upper=False):
    """Floats in scientific notation ``-d.ddde-05``: ``(chars (w, n), keep or None)``.

    ``shortest``: 15, 16 or 17 significant digits, the fewest that read back to the same double,
    trailing zeros dropped (zero is ``0.0``); else ``sig`` correctly rounded digits, trailing
    zeros dropped, or, with ``width``, C's ``%<width>.<sig-1>E`` layout. Magnitudes outside
    [1e-99, 1e99) (3-digit exponents) are formatted by Python, one by one (rare)."""
    x = np.asarray(x, dtype=np.float64)
    n = len(x)
    ndig = 17 if shortest else sig
    mag = np.abs(x)
    fast = (mag >= 1e-99) & (mag < 1e99)
    all_fast = bool(fast.all())
    xs = mag if all_fast else mag[fast]
    m = np.zeros(n, dtype=np.int64)
    e10 = np.zeros(n, dtype=np.int64)
    if len(xs):
        ms, es, rs, scale = _significand(xs, ndig)
        if shortest:
            # fewer digits where they read back to x: |decimal - x| < half an ulp of x
            mant, _ = np.frexp(xs)
            half_ulp = np.where(mant == 0.5, 0.25, 0.5) * np.spacing(xs) * (scale * (1 - 1e-9))
            best_m, best_e = ms, es
            for drop in (1, 2):  # 16, then 15 digits, each rounded from the exact value
                unit = _INT_POW10[drop]
                q, rem = np.divmod(ms, unit)
                v = rem + rs  # what is rounded away, in units of the 17th digit
                up = (v > unit / 2) | ((v == unit / 2) & (q % 2 == 1))
                ok = np.abs(v - up * unit) < half_ulp
                if not ok.any():
                    break
                cand = (q + up) * unit
                carry = cand >= _INT_POW10[17]
                best_m = np.where(ok, np.where(carry, cand // 10, cand), best_m)
                best_e = np.where(ok, es + carry, best_e)
            ms, es = best_m, best_e
        if all_fast:
            m, e10 = ms, es
        else:
            m[fast], e10[fast] = ms, es
    # rows: sign d0 . d1..d(ndig-1) e sign e2 e1 e0
    L = ndig + 7
    chars = np.empty((L, n), dtype=np.uint8)
    neg = np.signbit(x)
    chars[0] = np.where(neg, _MINUS, _SPACE)
    digits = _digits(m, ndig)
    chars[1] = digits[0]
    chars[2] = _POINT
    chars[3 : ndig + 2] = digits[1:]
    chars[ndig + 2] = 69 if upper else 101
    chars[ndig + 3] = np.where(e10 < 0, _MINUS, _PLUS)
    chars[ndig + 4 :] = _digits(np.abs(e10), 3)
    slow = np.flatnonzero(~fast & (mag != 0))
    if width is not None:  # C layout: a blank sign for positive numbers, 2-digit exponent
        body = np.concatenate([chars[: ndig + 4], chars[ndig + 5 :]])
        if len(body) > width:
            raise ValueError(f"{sig} significant digits do not fit in {width} columns")
        out = np.full((width, n), _SPACE, dtype=np.uint8)
        out[width - len(body) :] = body
        for i in slow.tolist():  # |x| < 1e-99 or >= 1e99 (3-digit exponent): let Python do it
            text = f"%{width}.{sig - 1}E" % float(x[i])
            if len(text) > width:
                raise ValueError(f"{float(x[i])!r} does not fit in {width} columns")
            out[:, i] = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
        return out, None
    keep = np.ones((L, n), dtype=bool)
    keep[0] = neg
    keep[ndig + 4] = False  # the hundreds of the exponent: only in the rare path
    frac = digits[1:] != _ZERO  # (ndig - 1, n)
    last = np.where(frac.any(axis=0), ndig - 2 - np.argmax(frac[::-1], axis=0), 0)  # last non-zero
    keep[3 : ndig + 2] = np.arange(ndig - 1)[:, None] <= last[None, :]
    zero = mag == 0
    if zero.any():
        keep[ndig + 2 :, zero] = False  # zero is "0.0"
    for i in slow.tolist():  # |x| < 1e-99 or >= 1e99: let Python do it
        v = float(x[i])
        if shortest:
            text = repr(v)
        else:
            mant, _, ex = (f"%.{sig - 1}e" % v).partition("e")
            mant = mant.rstrip("0")
            text = mant + ("0" if mant.endswith(".") else "") + "e" + ex
        raw = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
        chars[: len(raw), i] = raw
        keep[:, i] = np.arange(L) < len(raw)
    return chars, keep


def _parse_row_format(row_fmt):
    """``row_fmt`` -> list of literal bytes and ``(kind, width, precision)`` conversions."""
    parts, pos = [], 0
    for mt in list(_FMT_TOKEN.finditer(row_fmt)) + [None]:
        literal = row_fmt[pos : mt.start() if mt else len(row_fmt)]
        if "%" in literal:
            raise ValueError(f"unsupported conversion in row format {row_fmt!r}")
        if literal:
            parts.append(literal.encode("ascii"))
        if mt is None:
            break
        token = mt.group(0)
        if token == "%%":
            parts.append(b"%")
        elif token.endswith("d"):
            parts.append(("d", int(mt.group(1)) if mt.group(1) else None, None))
        elif token.endswith("E"):
            parts.append(("E", int(mt.group(2)), int(mt.group(3))))
        else:
            parts.append(("r", None, int(mt.group(4)) if mt.group(4) else None))
        pos = mt.end()
    return parts


def format_rows(row_fmt, columns, chunk=_CHUNK_ROWS):
    """Yield the text of ``row_fmt`` applied to every row, in chunks, formatted with numpy
    (no Python work per value: 3-10x faster than ``%`` on a tuple of Python numbers).

    ``row_fmt`` is one row in printf-like syntax (end it with a newline; ``%%`` is a literal
    ``%``); ``columns`` one 1-D array per conversion, all of the same length. Conversions:

    * ``%d`` integer, no padding; ``%<w>d`` integer right-aligned in ``w`` columns (ValueError
      if it does not fit);
    * ``%r`` the float in scientific notation with 15, 16 or 17 significant digits, the fewest
      that read back to the same double (exact round trip), trailing zeros dropped
      (``1.5e+00``, ``-2.5e-07``, zero as ``0.0``);
    * ``%.<p>r`` the float correctly rounded to ``p`` significant digits, trailing zeros
      dropped (``%.13r`` is at most 20 characters);
    * ``%<w>.<p>E`` the float as C's ``%<w>.<p>E`` (``p + 1`` significant digits, correctly
      rounded, right-aligned in ``w`` columns, e.g. `` -1.23456789E-05`` for ``%16.8E``).

    NaN and infinity are not supported (the writers reject them beforehand).
    """
    parts = _parse_row_format(row_fmt)
    convs = [p for p in parts if not isinstance(p, bytes)]
    if len(convs) != len(columns):
        raise ValueError(f"row format {row_fmt!r} has {len(convs)} conversions for {len(columns)} columns")
    cols = [np.asarray(col) for col in columns]
    n = len(cols[0]) if cols else 0
    for start in range(0, n, chunk):
        stop = min(start + chunk, n)
        m = stop - start
        blocks, keeps, j = [], [], 0
        for part in parts:
            if isinstance(part, bytes):
                lit = np.frombuffer(part, dtype=np.uint8)
                blocks.append(np.broadcast_to(lit[:, None], (len(lit), m)))
                keeps.append(None)
                continue
            kind, width, prec = part
            values = cols[j][start:stop]
            j += 1
            if kind == "d":
                c, k = _int_field(values, width)
            elif kind == "E":
                c, k = _sci_field(values, prec + 1, width=width, upper=True)
            else:
                c, k = _sci_field(values, prec or 17, shortest=prec is None)
            blocks.append(c)
            keeps.append(k)
        table = np.ascontiguousarray(np.concatenate(blocks, axis=0).T)  # (m, row length)
        if all(k is None for k in keeps):
            yield table.tobytes().decode("ascii")
        else:
            keep = np.concatenate([np.ones(b.shape, bool) if k is None else k for b, k in zip(blocks, keeps)], axis=0)
            yield table[np.ascontiguousarray(keep.T)].tobytes().decode("ascii")


def format_id_lines(ids, per_line, item_fmt="%d", sep=", ", prefix=""):
    """Yield ``ids`` as lines of at most ``per_line`` items: ``prefix + sep.join(items) + newline``."""
    ids = np.asarray(ids, dtype=np.int64)
    full = len(ids) // per_line
    if full:
        block = ids[: full * per_line].reshape(full, per_line)
        yield from format_rows(prefix + sep.join([item_fmt] * per_line) + "\n", list(block.T))
    rest = ids[full * per_line :]
    if len(rest):
        yield from format_rows(prefix + sep.join([item_fmt] * len(rest)) + "\n", [r[None] for r in rest])


def clean_title(title, default="HexMesh hexahedral mesh", limit=80):
    """One printable ASCII line of at most ``limit`` characters (ValueError unless a string)."""
    if title is None:
        title = default
    if not isinstance(title, str):
        raise ValueError(f"title must be a string, got {type(title).__name__}")
    text = " ".join("".join(ch if " " <= ch <= "~" else " " for ch in title).split())
    return (text or default)[:limit]


def check_choice(name, value, choices):
    """Return ``value`` if it is one of ``choices`` (case-insensitive for strings), else ValueError."""
    for choice in choices:
        if value == choice or (isinstance(value, str) and isinstance(choice, str) and value.upper() == choice.upper()):
            return choice
    raise ValueError(f"{name} must be one of {', '.join(map(str, choices))}; got {value!r}")


def check_positive_id(name, value, limit=99_999_999):
    """Return ``value`` as an int id in ``1..limit`` (ValueError otherwise)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= int(value) <= limit:
        raise ValueError(f"{name} must be an integer in 1..{limit}, got {value!r}")
    return int(value)


def hex_centre_jacobian(points, hexes):
    """Jacobian determinant of every hex's trilinear map at its centre (8x the volume of a
    parallelepiped): positive for hexes in VTK_HEXAHEDRON order that are not inverted."""
    c = np.asarray(points, dtype=np.float64)[np.asarray(hexes, dtype=np.int64)]  # (H, 8, 3)
    du = (c[:, [1, 2, 5, 6]] - c[:, [0, 3, 4, 7]]).sum(axis=1)
    dv = (c[:, [2, 3, 6, 7]] - c[:, [1, 0, 5, 4]]).sum(axis=1)
    dw = (c[:, [4, 5, 6, 7]] - c[:, [0, 1, 2, 3]]).sum(axis=1)
    return np.einsum("ij,ij->i", du, np.cross(dv, dw)) / 64.0


# ---------------------------------------------------------------------------------------------
# the registry

_FORMATS = {
    "vtk": {
        "label": "VTK legacy",
        "extensions": (".vtk",),
        "writer": ("vtk", "write_vtk"),
        "reader": ("vtk", "read_vtk"),
        "cell_data": True,
        "sets": "none (cell data only)",
        "options": {
            "binary": {"type": "bool", "default": False,
                       "help": "big-endian BINARY instead of ASCII (smaller, faster)"},
            "title": {"type": "str", "default": "HexMesh hexahedral mesh", "help": "header line"},
        },
    },
    "vtu": {
        "label": "VTK XML (.vtu)",
        "extensions": (".vtu",),
        "writer": ("vtu", "write_vtu"),
        "reader": ("vtu", "read_vtu"),
        "cell_data": True,
        "sets": "none (cell data only)",
        "options": {
            "binary": {"type": "bool", "default": True, "help": "inline base64 arrays instead of ASCII"},
        },
    },
    "abaqus": {
        "label": "Abaqus input",
        "extensions": (".inp",),
        "writer": ("abaqus", "write_abaqus"),
        "reader": None,
        "cell_data": False,
        "sets": "NSET BOUNDARY_NODES, ELSET ALL_HEXES / BOUNDARY_HEXES, SURFACE OUTER (S1..S6)",
        "options": {
            "element_type": {"type": "enum", "default": "C3D8", "choices": ("C3D8", "C3D8R", "C3D8I"),
                             "help": "full integration, reduced integration or incompatible modes"},
            "heading": {"type": "str", "default": "HexMesh hexahedral mesh", "help": "*HEADING line"},
        },
    },
    "gmsh": {
        "label": "Gmsh",
        "extensions": (".msh",),
        "writer": ("msh", "write_msh"),
        "reader": None,
        "cell_data": True,
        "sets": 'physical groups "volume" (dim 3, hexes) and "boundary" (dim 2, boundary quads)',
        "options": {
            "version": {"type": "enum", "default": "4.1", "choices": ("4.1", "2.2"), "help": "MSH file format version"},
            "binary": {"type": "bool", "default": False, "help": "binary file (version 4.1 only)"},
        },
    },
    "nastran": {
        "label": "Nastran bulk data",
        "extensions": (".bdf", ".nas"),
        "writer": ("nastran", "write_nastran"),
        "reader": None,
        "cell_data": False,
        "sets": "SET1 1 = boundary grids, SET1 2 = boundary elements (no face set in bulk data)",
        "options": {
            "property_id": {"type": "int", "default": 1, "help": "PSOLID id of every CHEXA"},
            "material_id": {"type": "int", "default": 1,
                            "help": "material id referenced by the PSOLID (define it yourself)"},
            "title": {"type": "str", "default": "HexMesh hexahedral mesh", "help": "comment line at the top"},
        },
    },
    "lsdyna": {
        "label": "LS-DYNA keyword",
        "extensions": (".k", ".key"),
        "writer": ("lsdyna", "write_lsdyna"),
        "reader": None,
        "cell_data": False,
        "sets": "SET_NODE_LIST 1 BOUNDARY_NODES, SET_SOLID 1 BOUNDARY_HEXES, SET_SEGMENT 1 OUTER",
        "options": {
            "part_id": {"type": "int", "default": 1,
                        "help": "*PART id of every solid (section and material ids = the same number)"},
            "title": {"type": "str", "default": "HexMesh hexahedral mesh", "help": "*TITLE and *PART heading"},
        },
    },
    "medit": {
        "label": "medit / MMG / HexaLab",
        "extensions": (".mesh",),
        "writer": ("medit", "write_medit"),
        "reader": ("medit", "read_medit"),
        "cell_data": False,
        "sets": "hex reference number, boundary Quadrilaterals with reference 1",
        "options": {
            "hex_ref": {"type": "int", "default": 1, "help": "reference number of every hexahedron"},
        },
    },
    "exodus": {
        "label": "Exodus II (needs netCDF4)",
        "extensions": (".exo", ".e"),
        "writer": ("exodus", "write_exodus"),
        "reader": None,
        "cell_data": True,
        "requires": "netCDF4",
        "sets": "element block 1, node set 1 BOUNDARY_NODES, side set 1 OUTER",
        "options": {
            "title": {"type": "str", "default": "HexMesh hexahedral mesh", "help": "database title"},
        },
    },
}

_EXT_TO_FORMAT = {ext: name for name, spec in _FORMATS.items() for ext in spec["extensions"]}


def _resolve(module, name):
    return getattr(importlib.import_module(f".{module}", __package__), name)


def _lazy_writer(module, name):
    """A writer that imports its module on first use (keeps netCDF4 & co. out of start-up)."""

    def writer(path, points, hexes, cell_data=None, **options):
        return _resolve(module, name)(path, points, hexes, cell_data=cell_data, **options)

    writer.__name__ = writer.__qualname__ = name
    writer.__doc__ = f"Write a hex mesh with :func:`core.exchange.{module}.{name}` (imported on first use)."
    return writer


#: extension (lower case, with the dot) -> writer ``(path, points, hexes, cell_data=None, **options)``
HEX_FORMATS = {ext: _lazy_writer(*_FORMATS[name]["writer"]) for ext, name in _EXT_TO_FORMAT.items()}

#: extensions :func:`read_hex_mesh` understands
HEX_READ_FORMATS = tuple(ext for name, spec in _FORMATS.items() if spec["reader"] for ext in spec["extensions"])


def hex_format_options(format=None):
    """Describe the hex-mesh formats (for the Blender export panel and the CLI).

    Returns ``{name: {"label", "extensions", "cell_data" (bool: cell data is written),
    "sets" (what boundary sets the format carries), "readable" (bool), "available" (bool: the
    optional package it needs, e.g. netCDF4 for Exodus, is installed), "options": {option:
    {"type": "bool"|"int"|"str"|"enum", "default", "choices" (enum only), "help"}}}}``, or the
    entry of one format when ``format`` is a name (``"abaqus"``) or an extension (``".inp"``).
    A copy: changing it changes nothing here.
    """
    out = {}
    for name, spec in _FORMATS.items():
        out[name] = {
            "label": spec["label"],
            "extensions": spec["extensions"],
            "cell_data": spec["cell_data"],
            "sets": spec["sets"],
            "readable": spec["reader"] is not None,
            "available": spec.get("requires") is None or importlib.util.find_spec(spec["requires"]) is not None,
            "options": copy.deepcopy(spec["options"]),
        }
    if format is None:
        return out
    return out[_format_name(format)]


def _format_name(format):
    if not isinstance(format, str):
        raise ValueError(f"format must be a string, got {type(format).__name__}")
    key = format.strip().lower()
    if key in _FORMATS:
        return key
    ext = key if key.startswith(".") else "." + key
    if ext in _EXT_TO_FORMAT:
        return _EXT_TO_FORMAT[ext]
    raise ValueError(f"unknown hex mesh format {format!r}; known: {', '.join(_FORMATS)}")


def hex_format_for_path(path):
    """The format name for ``path``'s extension; InputFormatError if it is not a hex-mesh format."""
    ext = Path(path).suffix.lower()
    name = _EXT_TO_FORMAT.get(ext)
    if name is None:
        shown = ext if ext else "no extension"
        raise InputFormatError(
            f"{Path(path).name}: unsupported hex mesh format ({shown}); supported: {', '.join(HEX_FORMATS)}"
        )
    return name


def write_hex_mesh(path, points, hexes, cell_data=None, format=None, **options):
    """Write a hex mesh in the format of ``path``'s extension (or ``format``: a name such as
    ``"abaqus"`` or an extension such as ``".inp"``), atomically.

    ``options`` are the format's options (see :func:`hex_format_options`), e.g.
    ``element_type="C3D8R"`` for Abaqus, ``version="2.2"`` or ``binary=True`` for Gmsh,
    ``binary=True`` for VTK. Raises InputFormatError for an unsupported extension, ValueError for
    bad arguments or unknown options, HexMeshError when an optional package is missing (Exodus).
    """
    name = _format_name(format) if format is not None else hex_format_for_path(path)
    spec = _FORMATS[name]
    unknown = sorted(set(options) - set(spec["options"]))
    if unknown:
        valid = ", ".join(spec["options"]) or "none"
        raise ValueError(f"unknown option(s) {', '.join(unknown)} for {name} files; valid: {valid}")
    p, h, cd = prepare_hex_mesh(points, hexes, cell_data)
    writer = _resolve(*spec["writer"])
    return writer(path, p, h, cell_data=cd or None, **options)


def read_hex_mesh(path):
    """Read a hex mesh (``.vtk``, ``.vtu`` or medit ``.mesh``): ``(points (V, 3) float64,
    hexes (H, 8) int64 in VTK_HEXAHEDRON order, cell_data {name: (H,) array})``.

    Raises InputFormatError for an unsupported extension, a missing or malformed file.
    """
    ext = Path(path).suffix.lower()
    name = _EXT_TO_FORMAT.get(ext)
    if name is None or _FORMATS[name]["reader"] is None:
        shown = ext if ext else "no extension"
        raise InputFormatError(
            f"{Path(path).name}: cannot read hex meshes from {shown} files; readable: {', '.join(HEX_READ_FORMATS)}"
        )
    return _resolve(*_FORMATS[name]["reader"])(path)


__all__ = [
    "HEX_FORMATS",
    "HEX_READ_FORMATS",
    "BoundaryFaces",
    "boundary_faces",
    "hex_format_for_path",
    "hex_format_options",
    "read_hex_mesh",
    "write_hex_mesh",
]
