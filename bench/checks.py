"""The must-show items of the final mesh and the speed/memory targets, judged per benchmark row.

Issue [core-2] lists what every final mesh must show against the authors' published numbers
(``reference.csv``) and the run times it aims at; :func:`row_verdicts` and
:func:`speed_verdicts` turn a benchmark report (``bench/run.py --json``) into pass/fail lines,
so a table run says by itself which items hold instead of being checked by hand.

Items per row (a :class:`Verdict` each; ``None`` for ``ok`` when the report cannot tell):

* ``valid``: every hex has a positive scaled Jacobian (Verdict, min over 9 frames);
* ``min SJ``: the mesh's min SJ at least the authors' ``ref_min_sj``, judged on the runs the
  issue compares (:func:`run_kind`: default settings, or the authors' count), n/a on others;
* ``max ER`` / ``p99 ER``: max edge ratio at most 10, its 99th percentile at most 4;
* ``Hausdorff``: the two-sided distance (``report["hausdorff"]["max_rel"]``, a fraction of
  the input's bounding-box diagonal) at most 0.5%, or the authors' ``ref_hausdorff_rel``
  where theirs is larger;
* ``count``: with ``target_hexes`` set, the final count within 15% of it;
* ``topology``: the boundary is a conforming closed 2-manifold quad surface (every edge in two
  quads, every vertex with one fan of quads) with one
  component per input shell and the same Euler characteristics (so the same genus), and the
  hexes form one connected volume per solid (``report["topology"]``, written by
  :func:`topology_summary` in the benchmark's worker);
* ``no guard``: the optimiser's wall-clock guard did not stop the run (its path, and so the
  mesh, would then depend on the machine).

Speed and memory targets (:data:`SPEED_TARGETS`): the bunny at default settings in 10 s,
bumpy_torus at the authors' count in 90 s, a mesh of about 1M hexes (850k or more) in 300 s
within 8 GB peak RSS. Seconds are the report's ``seconds_total`` (reading the surface to the
finished report, in the worker process, without the interpreter's start-up), RSS in MB as
``peak_rss_mb``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MAX_EDGE_RATIO = 10.0
P99_EDGE_RATIO = 4.0
HAUSDORFF_REL = 0.005
COUNT_WINDOW = 0.15
#: the items of :func:`row_verdicts`, in its order
ITEMS = ("valid", "min SJ", "max ER", "p99 ER", "Hausdorff", "count", "topology", "no guard")


@dataclass(frozen=True)
class Verdict:
    """One item of one row: ``ok`` True / False, or None when the report lacks what it needs."""

    item: str
    ok: bool | None
    measured: str

    @property
    def mark(self) -> str:
        return "n/a" if self.ok is None else ("ok" if self.ok else "FAIL")


def _float(text) -> float:
    return float(text) if text not in (None, "") else math.nan


def row_verdicts(rep: dict, ref: dict) -> list[Verdict]:
    """The must-show items of one report ``rep`` (``stage`` final) against its ``reference.csv``
    row ``ref``, in the order of :data:`ITEMS`; a report with ``error`` (the run failed) gives
    one failing verdict, ``run``."""
    if "error" in rep:
        return [Verdict("run", False, rep["error"])]
    out = []
    min_sj = float(rep["min_sj"])
    out.append(Verdict("valid", rep["n_sj_below_0"] == 0 and min_sj > 0, f"{rep['n_sj_below_0']} hexes SJ<=0"))
    ref_sj = _float(ref.get("ref_min_sj"))
    if math.isnan(ref_sj) or run_kind(rep, ref) is None:
        out.append(Verdict("min SJ", None, f"{min_sj:.4f} (the authors' {ref_sj:g} is for their count or our defaults)"))
    else:
        out.append(Verdict("min SJ", min_sj >= ref_sj, f"{min_sj:.4f} (authors {ref_sj:g})"))
    er, p99 = float(rep["max_edge_ratio"]), float(rep["p99_edge_ratio"])
    out.append(Verdict("max ER", er <= MAX_EDGE_RATIO, f"{er:.2f}"))
    out.append(Verdict("p99 ER", p99 <= P99_EDGE_RATIO, f"{p99:.4f}"))
    h = rep.get("hausdorff")
    if h is None:
        out.append(Verdict("Hausdorff", None, "not measured"))
    else:
        ref_h = _float(ref.get("ref_hausdorff_rel"))
        bound = HAUSDORFF_REL if math.isnan(ref_h) else max(HAUSDORFF_REL, ref_h)
        out.append(Verdict("Hausdorff", h["max_rel"] <= bound, f"{100 * h['max_rel']:.3f}% (bound {100 * bound:.2f}%)"))
    target = (rep.get("settings") or {}).get("target_hexes")
    if target:
        miss = rep["n_hexes"] / float(target) - 1.0
        out.append(Verdict("count", abs(miss) <= COUNT_WINDOW, f"{rep['n_hexes']} for {target} ({100 * miss:+.1f}%)"))
    else:
        out.append(Verdict("count", None, "no target"))
    out.append(_topology_verdict(rep))
    guard = ((rep.get("final") or {}).get("optimisation") or {}).get("wall_guard")
    out.append(Verdict("no guard", None if guard is None else not guard, "wall guard" if guard else "-"))
    return out


def _topology_verdict(rep: dict) -> Verdict:
    t = rep.get("topology")
    if t is None:
        return Verdict("topology", None, "not measured")
    solids = (rep.get("repair") or {}).get("n_solids")
    ok = (
        t["conforming"]
        and t.get("n_non_manifold_vertices", 0) == 0
        and sorted(t["boundary_euler"]) == sorted(t["shell_euler"])
        and (solids is None or t["n_volumes"] == solids)
    )
    return Verdict("topology", ok, f"{len(t['boundary_euler'])} surfaces, {t['n_volumes']} volumes")


def topology_summary(hexes, surface_triangles) -> dict:
    """What ``topology`` judges, as plain numbers: ``conforming`` (no quad in more than two
    hexes, shared quads opposite, every boundary edge in exactly two boundary quads),
    ``n_non_manifold_vertices`` (boundary vertices whose quads form more than one fan),
    ``boundary_euler`` (V - E + F of each connected component of the boundary quads),
    ``shell_euler`` (the same for each shell (connected component) of the input triangles) and
    ``n_volumes`` (face-connected components of the hexes)."""
    from core.restriction import non_manifold_vertices
    from core.topology import boundary_quads, conformity, euler_characteristic, hex_components, quad_surface_components

    hexes = np.asarray(hexes, dtype=np.int64)
    quads, _ = boundary_quads(hexes)
    labels = quad_surface_components(quads)
    boundary = [euler_characteristic(quads[labels == c]) for c in range(int(labels.max()) + 1)] if labels.size else []
    return {
        "conforming": bool(conformity(hexes).ok),
        "n_non_manifold_vertices": int(non_manifold_vertices(quads, int(hexes.max()) + 1 if hexes.size else 0).sum()),
        "boundary_euler": boundary,
        "shell_euler": shell_euler_characteristics(surface_triangles),
        "n_volumes": int(hex_components(hexes).max()) + 1 if hexes.shape[0] else 0,
    }


def shell_euler_characteristics(triangles) -> list[int]:
    """V - E + F of each connected component of a triangle surface (2 for a sphere-like
    shell, 0 for a torus-like one)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from core.topology import euler_characteristic
    from core.unique import unique

    t = np.asarray(triangles, dtype=np.int64)
    if t.shape[0] == 0:
        return []
    n_v = int(t.max()) + 1
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]]])
    _, vertex_label = connected_components(coo_matrix((np.ones(len(edges)), edges.T), shape=(n_v, n_v)), directed=False)
    tri_label = vertex_label[t[:, 0]]
    return [euler_characteristic(t[tri_label == c]) for c in unique(tri_label).tolist()]


@dataclass(frozen=True)
class SpeedTarget:
    name: str
    model: str | None  # None: any model
    at: str  # "default", "authors' count" or "1M"
    seconds: float
    rss_mb: float | None = None


SPEED_TARGETS = (
    SpeedTarget("bunny, default settings", "bunny", "default", 10.0),
    SpeedTarget("bumpy_torus, authors' count", "bumpy_torus", "authors' count", 90.0),
    SpeedTarget("about 1M hexes", None, "1M", 300.0, 8192.0),
)


def run_kind(rep: dict, ref: dict | None) -> str | None:
    """``"default"`` (every setting at its default), ``"authors' count"`` (``target_hexes`` the
    authors' count, the other settings at their defaults), or None: the two kinds of run the
    issue compares with the authors' numbers."""
    settings = dict(rep.get("settings") or {})
    wanted = settings.pop("target_hexes", None)
    if not _default_settings(settings):
        return None
    if wanted is None:
        return "default"
    if ref is not None and ref.get("ref_hexes") and int(wanted) == int(ref["ref_hexes"]):
        return "authors' count"
    return None


def _default_settings(settings: dict) -> bool:
    """Every setting the report lists at its default (``cell_size`` is derived, ``stage`` is
    the benchmark's)."""
    from core.settings import Settings

    defaults = Settings()
    return all(getattr(defaults, k) == v for k, v in settings.items()
               if k not in ("cell_size", "stage") and hasattr(defaults, k))


def _applies(target: SpeedTarget, rep: dict, ref: dict | None) -> bool:
    if "error" in rep or (target.model is not None and rep["model"] != target.model):
        return False
    if target.at == "1M":
        return rep["n_hexes"] >= 850_000
    return run_kind(rep, ref) == target.at


def _optimiser_pace(rep: dict) -> str:
    """``"; optimiser W work s in X s"`` where the report has both (``""`` otherwise): the budget
    is counted in work seconds (:mod:`core.workclock`), so this says how fast the machine did
    the same work; a run ended by its budget takes about the same work seconds everywhere."""
    fin = rep.get("final") or {}
    work, wall = fin.get("work_seconds"), fin.get("optimiser_wall_seconds")
    if work is None or wall is None:
        return ""
    return f"; optimiser {float(work):.1f} work s in {float(wall):.1f} s"


def speed_verdicts(rows: list[dict], refs: dict) -> list[Verdict]:
    """One verdict per (target, row it applies to); targets no row applies to are left out."""
    out = []
    for target in SPEED_TARGETS:
        for rep in rows:
            if not _applies(target, rep, refs.get(rep["model"])):
                continue
            secs, rss = float(rep["seconds_total"]), rep.get("peak_rss_mb")
            ok = secs <= target.seconds
            text = f"{rep['model']} {rep['n_hexes']} hexes: {secs:.1f} s (target {target.seconds:g} s)"
            if target.rss_mb is not None:
                ok = ok and rss is not None and rss <= target.rss_mb
                text += f", {rss or 0:.0f} MB (target {target.rss_mb:g} MB)"
            text += _optimiser_pace(rep)
            out.append(Verdict(target.name, ok, text))
    return out


def print_verdicts(rows: list[dict], refs: dict) -> bool:
    """Print the must-show table (one line a row, one column an item) with the failing items'
    numbers under their row, then the speed lines; True when nothing failed (n/a does not)."""
    all_ok = True
    final = [r for r in rows if "error" in r or r.get("stage") == "final"]
    if final:
        print("\nmust-show items (issue core-2)")
        print(f"{'model':14s} " + " ".join(f"{i:>9s}" for i in ITEMS))
    for rep in final:
        verdicts = row_verdicts(rep, refs.get(rep["model"], {}))
        all_ok &= all(v.ok is not False for v in verdicts)
        if "error" in rep:
            print(f"{rep['model']:14s} ERROR {rep['error']}")
            continue
        print(f"{rep['model']:14s} " + " ".join(f"{v.mark:>9s}" for v in verdicts))
        for v in verdicts:
            if v.ok is False:
                print(f"  {v.item}: {v.measured}")
    speed = speed_verdicts(rows, refs)
    if speed:
        print("\nspeed and memory targets")
    for v in speed:
        all_ok &= v.ok is not False
        print(f"{v.mark:>5s}  {v.item}: {v.measured}")
    return all_ok
