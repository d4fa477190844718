"""Benchmark: run the pipeline on every shared surface and print a table.

Usage: ``python bench/run.py [--stage dual|final] [--models bunny,bone] [--match-reference]
[--set target_hexes=N] [--json out.json]``; ``--from-json out.json`` prints the table of an
earlier run again. Each model runs in its own subprocess so the peak RSS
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
SHARED = Path(os.environ.get("HEXMESH_SHARED", REPO.parent / "shared"))
AUTHORS_SECONDS = {"bunny": 358.0, "bottle1": 218.0, "lion_recon": 2046.0, "david": 10450.0}


def reference():
    with open(SHARED / "bench" / "reference.csv", newline="") as f:
        return {row["model"]: row for row in csv.DictReader(f)}


def run_one(model: str, stage: str, extra: list[str]) -> dict:
    code = (
        "import json,sys; sys.path.insert(0, %r)\n"
        "from core.exchange import read_surface\nfrom core.pipeline import generate\nfrom core.settings import Settings\n"
        "kw = json.loads(sys.argv[2])\n"
        "s = read_surface(sys.argv[1])\n"
        "r = generate(s, Settings(stage=%r, **kw))\n"
        "if r.stage == 'final':\n"
        "    from core.hausdorff import hausdorff\n"
        "    r.report['hausdorff'] = hausdorff(r.points, r.hexes, s.vertices, s.triangles)\n"
        "print(json.dumps(r.report))\n" % (str(REPO), stage)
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


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--stage", default="final", choices=("octree", "dual", "final"))
    ap.add_argument("--models", help="comma-separated subset")
    ap.add_argument("--match-reference", action="store_true", help="target the authors' hex count per model")
    ap.add_argument("--set", action="append", default=[], help="extra setting, e.g. resolution=48")
    ap.add_argument("--json", help="also write all reports here")
    ap.add_argument("--from-json", help="print the table of the reports saved by an earlier --json, run nothing")
    args = ap.parse_args(argv)
    ref = reference()
    print(HEADER)
    if args.from_json:
        for rep in json.loads(Path(args.from_json).read_text()):
            print(table_row(rep, ref[rep["model"]]))
        return
    models = args.models.split(",") if args.models else sorted(ref)
    rows = []
    for model in models:
        extra = list(args.set)
        if args.match_reference:
            extra.append(f"target_hexes={ref[model]['ref_hexes']}")
        rep = run_one(model, args.stage, extra)
        rows.append(rep)
        print(table_row(rep, ref[model]), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
