"""Benchmark: run the pipeline on every shared surface and print a table.

Usage: ``python bench/run.py [--stage dual|final] [--models bunny,bone] [--match-reference]
[--set target_hexes=N] [--json out.json] [--check]``; ``--from-json out.json`` prints the
tables of an earlier run again. Three tables: quality, counts and totals per model, wall
seconds per stage (:func:`stage_row`), then the verdicts on the must-show items and the
speed and memory targets (:mod:`checks`; ``--check``: exit status 1 when one fails). Each model runs in its own subprocess so the peak RSS
column is per model. Reads ../shared/bench (or $HEXMESH_SHARED/bench); never copies it.
Targets (issue core-1/core-2) live here, not in tests.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # core, for the checks' defaults

from checks import print_verdicts  # noqa: E402 (bench/ is this script's own folder)

SHARED = Path(os.environ.get("HEXMESH_SHARED", REPO.parent / "shared"))
AUTHORS_SECONDS = {"bunny": 358.0, "bottle1": 218.0, "lion_recon": 2046.0, "david": 10450.0}


def reference():
    with open(SHARED / "bench" / "reference.csv", newline="") as f:
        return {row["model"]: row for row in csv.DictReader(f)}


def run_one(model: str, stage: str, extra: list[str]) -> dict:
    code = (
        "import json,sys; sys.path[:0] = [%r, %r]\n"
        "from core.exchange import read_surface\nfrom core.pipeline import generate\nfrom core.settings import Settings\n"
        "kw = json.loads(sys.argv[2])\n"
        "s = read_surface(sys.argv[1])\n"
        "r = generate(s, Settings(stage=%r, **kw))\n"
        "if r.stage == 'final':\n"
        "    from core.hausdorff import hausdorff\n"
        "    r.report['hausdorff'] = hausdorff(r.points, r.hexes, s.vertices, s.triangles)\n"
        "    from core.repair import repaired_surface\n"
        "    from checks import topology_summary\n"
        "    r.report['topology'] = topology_summary(r.hexes, repaired_surface(s.vertices, s.triangles)[0].triangles)\n"
        "print(json.dumps(r.report))\n" % (str(REPO), str(REPO / "bench"), stage)
    )
    kw = {}
    for item in extra:
        k, v = item.split("=")
        kw[k] = float(v) if "." in v else int(v)
    path = SHARED / "bench" / "surfaces" / f"{model}_tri.raw"
    out = subprocess.run([sys.executable, "-c", code, str(path), json.dumps(kw)], capture_output=True, text=True)
    if out.returncode != 0:
        return {"model": model, "error": (out.stderr.strip().splitlines() or ["?"])[-1]}
    rep = json.loads(out.stdout.strip().splitlines()[-1])
    rep["model"] = model
    return rep


HEADER = (
    f"{'model':14s} {'leaves':>8s} {'hexes':>8s} {'ref_hex':>8s} {'minSJ':>6s} {'refSJ':>6s} {'meanSJ':>6s} "
    f"{'refMSJ':>6s} {'maxER':>6s} {'p99ER':>6s} {'Hmax%':>6s} {'Hmean%':>6s} {'refH%':>6s} {'t_size':>6s} "
    f"{'t_oct':>6s} {'t_dual':>6s} {'t_fin':>6s} {'total':>7s} {'RSS MB':>7s} {'vs authors':>10s}"
)


def _ref_number(text, scale=1.0):
    return scale * float(text) if text else float("nan")


def table_row(rep: dict, ref: dict) -> str:
    """One line of the table for a model's report ``rep`` and its ``reference.csv`` row."""
    model = rep["model"]
    if "error" in rep:
        return f"{model:14s} ERROR {rep['error']}"
    s = rep.get("seconds", {})
    fin = sum(v for k, v in s.items() if k not in ("sizing", "octree", "dual"))
    ratio = AUTHORS_SECONDS.get(model)
    ratio_txt = f"{ratio / rep['seconds_total']:9.0f}x" if ratio else ""
    return (
        f"{model:14s} {rep['n_leaves']:8d} {rep['n_hexes']:8d} {int(ref['ref_hexes']):8d} "
        f"{rep['min_sj']:6.3f} {float(ref['ref_min_sj']):6.2f} {rep['mean_sj']:6.3f} "
        f"{_ref_number(ref['ref_mean_sj']):6.3f} "
        f"{rep['max_edge_ratio']:6.2f} {rep['p99_edge_ratio']:6.2f} "
        f"{100 * rep.get('hausdorff', {}).get('max_rel', float('nan')):6.2f} "
        f"{100 * rep.get('hausdorff', {}).get('mean_rel', float('nan')):6.3f} "
        f"{_ref_number(ref['ref_hausdorff_rel'], 100):6.2f} {s.get('sizing', 0):6.2f} {s.get('octree', 0):6.2f} "
        f"{s.get('dual', 0):6.2f} {fin:6.2f} {rep['seconds_total']:7.2f} {rep['peak_rss_mb'] or 0:7.0f} {ratio_txt:>10s}"
    )


#: the per-stage table: column -> the report's stages (``report["seconds"]``) it adds up
STAGE_COLUMNS = {
    "oct+dual": ("sizing", "octree", "dual"),
    "density": ("density_search",),
    "distance": ("distance_index", "signed_distance"),
    "core": ("clearing", "components", "restriction", "buffer_layer"),
    "relax": ("relax",),
    "untangle": ("untangle",),
    "optimise": ("optimise",),
    "fit": ("fit",),
    "refine": ("refine",),
    "recut": ("recut",),
    "resume": ("resume",),
    "restart": ("restart",),
    "deviation": ("deviation",),
}
STAGE_HEADER = f"{'model':14s} " + " ".join(f"{c:>9s}" for c in STAGE_COLUMNS) + f" {'other':>9s} {'total':>9s}"


def stage_row(rep: dict) -> str:
    """Wall seconds per stage of a model's report (the density search includes its octrees,
    duals and distances; the attempts after the first optimisation (fit, refine, recut,
    resume) include their rebuilds); ``other``: reading, repair and reporting, the rest of the
    total."""
    if "error" in rep:
        return f"{rep['model']:14s} ERROR"
    s = rep.get("seconds", {})
    cols = [sum(s.get(k, 0.0) for k in keys) for keys in STAGE_COLUMNS.values()]
    other = rep["seconds_total"] - sum(s.values())
    return f"{rep['model']:14s} " + " ".join(f"{c:9.2f}" for c in cols) + f" {other:9.2f} {rep['seconds_total']:9.2f}"


def print_stage_table(rows):
    print("\nseconds per stage")
    print(STAGE_HEADER)
    for rep in rows:
        print(stage_row(rep))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--stage", default="final", choices=("octree", "dual", "final"))
    ap.add_argument("--models", help="comma-separated subset")
    ap.add_argument("--match-reference", action="store_true", help="target the authors' hex count per model")
    ap.add_argument("--set", action="append", default=[], help="extra setting, e.g. resolution=48")
    ap.add_argument("--json", help="also write all reports here")
    ap.add_argument("--from-json", help="print the table of the reports saved by an earlier --json, run nothing")
    ap.add_argument("--check", action="store_true", help="exit with status 1 when a must-show item or target fails")
    args = ap.parse_args(argv)
    ref = reference()
    print(HEADER)
    if args.from_json:
        rows = json.loads(Path(args.from_json).read_text())
        for rep in rows:
            print(table_row(rep, ref[rep["model"]]))
        print_stage_table(rows)
        return _verdicts(rows, ref, args.check)
    models = args.models.split(",") if args.models else sorted(ref)
    rows = []
    for model in models:
        extra = list(args.set)
        if args.match_reference:
            extra.append(f"target_hexes={ref[model]['ref_hexes']}")
        rep = run_one(model, args.stage, extra)
        rows.append(rep)
        print(table_row(rep, ref[model]), flush=True)
    print_stage_table(rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return _verdicts(rows, ref, args.check)


def _verdicts(rows, ref, check) -> int:
    """Print the must-show items and targets (:mod:`checks`); the exit status for ``--check``."""
    ok = print_verdicts(rows, ref)
    return 1 if check and not ok else 0


if __name__ == "__main__":
    sys.exit(main())
