"""Measure re-placed transition-template points (docs/method-choices.md, "Template geometry").

The templates' points (``core/data/templates.json``, local frame of :mod:`core.templates`) are
moved within a five-parameter family:

* ``delta``: the ring points' offset from the first row of small-cell centres (0.072). Their
  height is ``1 + delta`` (1.072); the same points of neighbouring blocks, as the edge
  templates hold them, are mirrored accordingly (-1.072, 4.072, -0.072);
* ``e``: the ring points' spread along the block edge (1 -> 1 - e, 2 -> 2 + e);
* ``a``, ``b``, ``c``: the four inner points (0.888 = 1 - a, 1.056 = 1 + b, w = c = 0.3).

The family searched is the one with height ``1 + delta``. A free height (``--free-height``
here adds it as a sixth parameter, on the face template only) breaks conformity.

For each case the script prints the minimum scaled Jacobian and max edge ratio of every
template's own hexes in its local frame. With ``--dual MODEL`` it also builds that shared
model's dual mesh with the new points and prints its conformity, vertex count and minimum.

Usage::

    python tools/template_family.py                # search delta, e, a, b, c (a minute)
    python tools/template_family.py --dual bunny   # also check the result on bunny's dual mesh
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import sys
import warnings
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import core.templates as templates  # noqa: E402
from core.quality import edge_ratio, scaled_jacobian  # noqa: E402

AUTHORS = {"delta": 0.072, "e": 0.0, "a": 0.112, "b": 0.056, "c": 0.3}


def _close(x, v):
    return abs(x - v) < 1e-9


def _along(x, e):
    if _close(x, 1.0):
        return 1.0 - e
    if _close(x, 2.0):
        return 2.0 + e
    raise ValueError(f"not an along-edge coordinate: {x}")


def _face_point(p, delta, h, e, a, b, c):
    if _close(p[2], 1.072):  # ring point
        uv = [delta if _close(x, 0.072) else 3.0 - delta if _close(x, 2.928) else _along(x, e) for x in p[:2]]
        return [uv[0], uv[1], h]
    if _close(p[2], 0.3):  # inner point
        u = {0.888: 1.0 - a, 2.112: 2.0 + a}[round(p[0], 3)]
        v = {1.056: 1.0 + b, 1.944: 2.0 - b}[round(p[1], 3)]
        return [u, v, c]
    return list(p)


def _edge_point(p, delta, h, e):
    if all(_close(2 * x, round(2 * x)) for x in p):
        return list(p)
    out = list(p)
    if _close(p[2], 1.072):  # a strip's copy of the neighbouring block's ring point
        for ax in (0, 1):
            x = p[ax]
            out[ax] = -1.0 - delta if _close(x, -1.072) else 4.0 + delta if _close(x, 4.072) else _along(x, e)
        out[2] = h
    elif _close(p[2], -0.072):  # a corner's copy of the perpendicular block's ring point
        for ax in (0, 1):
            x = p[ax]
            out[ax] = -h if _close(x, -1.072) else 3.0 + h if _close(x, 4.072) else _along(x, e)
        out[2] = -delta
    else:
        raise ValueError(f"unexpected template point {p}")
    return out


def family(delta, e, a, b, c, h=None, quantise=True):
    """The templates' JSON data with re-placed points (multiples of 0.004 when ``quantise``)."""
    h = 1.0 + delta if h is None else h
    q = (lambda x: round(x * 250) / 250) if quantise else (lambda x: x)
    data = json.loads(templates.DATA.read_text(encoding="utf-8"))
    out = copy.deepcopy(data)
    out["face_template"]["points"] = [[q(x) for x in _face_point(p, delta, h, e, a, b, c)]
                                      for p in data["face_template"]["points"]]
    for et in out["edge_templates"]:
        et["new_points"] = [[q(x) for x in _edge_point(p, delta, h, e)] for p in et["new_points"]]
    return out


def template_hexes(data, face_only=False):
    """``[(name, points (P, 3), hexes (H, 8))]`` of every template in its local frame."""
    fp = np.asarray(data["face_template"]["points"], dtype=float)
    out = [("face", fp, np.asarray(data["face_template"]["hexes"][0]))]
    if not face_only:
        for et in data["edge_templates"]:
            pts = np.concatenate([np.asarray(et["new_points"], dtype=float), fp[et["reused_face_template_points"]]])
            out.append((et["name"], pts, np.asarray(et["hexes"][0])))
    return out


def quality(data, face_only=False):
    """``(per-hex SJ, per-hex edge ratio, per-template min SJ)`` of the templates' own hexes."""
    sj, er, per = [], [], {}
    for name, pts, hexes in template_hexes(data, face_only):
        s = scaled_jacobian(pts, hexes)
        sj.append(s)
        er.append(edge_ratio(pts, hexes))
        per[name] = round(float(s.min()), 4)
    return np.concatenate(sj), np.concatenate(er), per


def search(edge_ratio_cap, free_height=False):
    """Maximise a soft minimum of the SJ (edge ratios above the cap count against it)."""
    names = list(AUTHORS) + (["h"] if free_height else [])
    x0 = np.array([AUTHORS[n] for n in AUTHORS] + ([1.0 + AUTHORS["delta"]] if free_height else []))

    def soft_min(x, k):
        kw = dict(zip(names, x))
        sj, er, _ = quality(family(quantise=False, **kw), face_only=free_height)
        s = np.minimum(sj, sj - np.maximum(er - edge_ratio_cap, 0.0))
        with np.errstate(over="ignore", divide="ignore"):
            return np.log(np.exp(-k * s).sum()) / k

    best = x0
    for k in (20, 60, 200, 600, 2000):
        with warnings.catch_warnings():  # the simplex's convergence test on infinite values
            warnings.simplefilter("ignore", RuntimeWarning)
            best = minimize(lambda x: soft_min(x, k), best, method="Nelder-Mead",
                            options={"maxiter": 8000, "maxfev": 8000, "xatol": 1e-7, "fatol": 1e-10}).x
    return dict(zip(names, (float(v) for v in best)))


@contextlib.contextmanager
def installed(data):
    """Within the block, :func:`core.templates.load_templates` (and so the dual mesh) reads the
    templates ``data`` instead of the bundled file; the bundled ones come back afterwards."""
    text = json.dumps(data)

    class _Data:
        def read_text(self, encoding=None):
            return text

    saved = templates.DATA
    templates.DATA = _Data()
    templates.load_templates.cache_clear()
    try:
        yield
    finally:
        templates.DATA = saved
        templates.load_templates.cache_clear()


def dual_check(model, params):
    """Conformity, vertex count and min SJ of ``model``'s dual mesh with the re-placed points."""
    import core
    from core.settings import Settings
    from core.topology import conformity

    shared = Path(os.environ.get("HEXMESH_SHARED", ROOT.parent / "shared"))
    surface = core.read_surface(shared / "bench" / "surfaces" / f"{model}_tri.raw")
    with installed(family(**params)):
        res = core.generate(surface, Settings(stage="dual"))
    return conformity(res.hexes).ok, len(res.points), float(scaled_jacobian(res.points, res.hexes).min())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dual", metavar="MODEL", help="check the result on this shared model's dual mesh")
    ap.add_argument("--free-height", action="store_true", help="the face template alone, its ring height free")
    args = ap.parse_args(argv)
    sj, er, per = quality(family(**AUTHORS), face_only=args.free_height)
    print(f"authors' points: min SJ {sj.min():.4f}, max edge ratio {er.max():.2f}; {per}")
    cases = [("authors", AUTHORS)]
    for cap in (5.1, 6.0):
        params = search(cap, args.free_height)
        sj, er, per = quality(family(**params), face_only=args.free_height)
        print(f"edge ratio cap {cap}: {({k: round(v, 4) for k, v in params.items()})}")
        print(f"  min SJ {sj.min():.4f}, max edge ratio {er.max():.2f}; {per}")
        cases.append((f"cap {cap}", params))
    if args.dual:
        for name, params in cases:
            ok, n_vertices, min_sj = dual_check(args.dual, params)
            print(f"{args.dual} dual mesh, {name}: conforming {ok}, {n_vertices} vertices, min SJ {min_sj:.4f}")


if __name__ == "__main__":
    main()
