"""The benchmark's verdicts on the must-show items and targets (``bench/checks.py``).

Synthetic reports with one number moved past its bound each, the topology summary on meshes
whose answer is known, and ``bench/run.py --from-json --check``'s exit status.
"""

import copy
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import REFERENCE_CSV, REPO
from shapes import concat, icosphere, torus

sys.path.insert(0, str(REPO / "bench"))
import checks  # noqa: E402

REF = {"model": "bunny", "ref_hexes": "21695", "ref_min_sj": "0.57", "ref_hausdorff_rel": "0.0043"}
GOOD = {
    "model": "bunny",
    "stage": "final",
    "n_hexes": 23000,
    "n_leaves": 64000,
    "min_sj": 0.59,
    "mean_sj": 0.79,
    "n_sj_below_0": 0,
    "max_edge_ratio": 8.0,
    "p99_edge_ratio": 3.9,
    "hausdorff": {"max_rel": 0.004, "mean_rel": 0.0002},
    "settings": {"target_hexes": 21695, "cell_size": 0.3, "stage": "final"},
    "repair": {"n_solids": 1},
    "topology": {"conforming": True, "n_non_manifold_vertices": 0, "boundary_euler": [2], "shell_euler": [2],
                 "n_volumes": 1},
    "final": {"optimisation": {"wall_guard": False}},
    "seconds": {"sizing": 0.4, "octree": 0.6, "dual": 0.3, "optimise": 40.0},
    "seconds_total": 50.0,
    "peak_rss_mb": 400.0,
}


def marks(rep, ref=REF):
    return {v.item: v.ok for v in checks.row_verdicts(rep, ref)}


def changed(path, value, rep=GOOD):
    out = copy.deepcopy(rep)
    d = out
    for key in path[:-1]:
        d = d[key]
    d[path[-1]] = value
    return out


def test_a_report_within_every_bound_passes_every_item():
    assert tuple(marks(GOOD)) == checks.ITEMS
    assert all(marks(GOOD).values())


@pytest.mark.parametrize(
    "path, value, item",
    [
        (("min_sj",), 0.5699, "min SJ"),
        (("n_sj_below_0",), 1, "valid"),
        (("max_edge_ratio",), 10.01, "max ER"),
        (("p99_edge_ratio",), 4.001, "p99 ER"),
        (("hausdorff", "max_rel"), 0.0051, "Hausdorff"),  # the authors' 0.43% is smaller
        (("n_hexes",), 25000, "count"),  # +15.2% of the target
        (("n_hexes",), 18400, "count"),  # -15.2%
        (("topology", "conforming"), False, "topology"),
        (("topology", "n_non_manifold_vertices"), 1, "topology"),
        (("topology", "boundary_euler"), [2, 2], "topology"),  # a cavity filled or a shell split
        (("topology", "boundary_euler"), [0], "topology"),  # another genus
        (("topology", "n_volumes"), 2, "topology"),
        (("final", "optimisation", "wall_guard"), True, "no guard"),
    ],
)
def test_each_item_fails_alone_past_its_bound(path, value, item):
    got = marks(changed(path, value))
    assert got[item] is False
    assert all(ok for name, ok in got.items() if name != item)


def test_bounds_are_inclusive_and_the_authors_larger_hausdorff_is_the_bound():
    at = changed(("min_sj",), 0.57, changed(("max_edge_ratio",), 10.0, changed(("p99_edge_ratio",), 4.0)))
    assert all(marks(at).values())
    assert marks(changed(("hausdorff", "max_rel"), 0.005))["Hausdorff"] is True
    # where the authors' mesh is farther from the surface, their distance is the bound
    assert marks(changed(("hausdorff", "max_rel"), 0.008), dict(REF, ref_hausdorff_rel="0.008"))["Hausdorff"] is True
    assert marks(changed(("hausdorff", "max_rel"), 0.0081), dict(REF, ref_hausdorff_rel="0.008"))["Hausdorff"] is False
    # without the authors' value, 0.5% of the diagonal
    assert marks(changed(("hausdorff", "max_rel"), 0.0051), dict(REF, ref_hausdorff_rel=""))["Hausdorff"] is False


def test_what_the_report_cannot_tell_is_not_judged():
    rep = copy.deepcopy(GOOD)
    del rep["topology"], rep["hausdorff"]
    rep["settings"]["target_hexes"] = None
    got = marks(rep)
    assert got["topology"] is None and got["Hausdorff"] is None and got["count"] is None
    assert [v.mark for v in checks.row_verdicts(rep, REF)].count("n/a") == 3


def test_the_authors_minimum_is_judged_only_where_the_issue_compares_it():
    low = changed(("min_sj",), 0.49)
    assert marks(low)["min SJ"] is False  # at the authors' count
    default = changed(("settings", "target_hexes"), None, low)
    assert checks.run_kind(default, REF) == "default" and marks(default)["min SJ"] is False
    for other in (changed(("settings", "target_hexes"), 1000000, low),  # 1M hexes
                  changed(("settings",), dict(GOOD["settings"], time_budget=10.0), low)):  # a shorter budget
        assert checks.run_kind(other, REF) is None
        got = marks(other)
        assert got["min SJ"] is None and got["max ER"] and got["valid"]


def test_a_failed_run_fails():
    (v,) = checks.row_verdicts({"model": "bunny", "error": "MemoryError"}, REF)
    assert v.ok is False and "MemoryError" in v.measured


def hex_block(n):
    """An n x n x n block of unit hexes (VTK order) and its points."""
    g = np.arange(n + 1)
    idx = np.arange((n + 1) ** 3).reshape(n + 1, n + 1, n + 1)
    i, j, k = (a.ravel() for a in np.meshgrid(g[:-1], g[:-1], g[:-1], indexing="ij"))
    corner = lambda a, b, c: idx[i + a, j + b, k + c]  # noqa: E731
    return np.stack([corner(0, 0, 0), corner(1, 0, 0), corner(1, 1, 0), corner(0, 1, 0),
                     corner(0, 0, 1), corner(1, 0, 1), corner(1, 1, 1), corner(0, 1, 1)], axis=1)


def test_topology_summary_of_a_block_a_ring_and_two_blocks():
    block = hex_block(3)
    sphere = icosphere(1)[1]
    t = checks.topology_summary(block, sphere)
    assert t == {"conforming": True, "n_non_manifold_vertices": 0, "boundary_euler": [2], "shell_euler": [2],
                 "n_volumes": 1}
    ring = block[[h for h in range(27) if h not in (4, 13, 22)]]  # the middle column removed
    t = checks.topology_summary(ring, torus(2.0, 0.5, 12, 8)[1])
    assert t["boundary_euler"] == [0] and t["shell_euler"] == [0] and t["n_volumes"] == 1 and t["conforming"]
    two = np.concatenate([block, block + block.max() + 1])
    t = checks.topology_summary(two, concat(icosphere(1), icosphere(1, r=0.5))[1])
    assert t["n_volumes"] == 2 and t["boundary_euler"] == [2, 2] and t["shell_euler"] == [2, 2]
    # two blocks sharing one corner point: each edge in two quads, but a pinched vertex
    pinch = np.concatenate([block, block + block.max()])  # its node 0 is the first's last
    t = checks.topology_summary(pinch, concat(icosphere(1), icosphere(1, r=0.5))[1])
    assert t["conforming"] and t["n_non_manifold_vertices"] == 1 and t["n_volumes"] == 2
    flipped = block.copy()
    flipped[0] = flipped[0][[4, 5, 6, 7, 0, 1, 2, 3]]  # one hex inside out: shared faces agree
    assert checks.topology_summary(flipped, sphere)["conforming"] is False


def test_the_speed_targets_apply_to_their_rows_only():
    default = changed(("settings",), {"target_hexes": None, "cell_size": 0.3, "stage": "final"})
    (v,) = checks.speed_verdicts([default], {"bunny": REF})
    assert v.item.startswith("bunny") and v.ok is False  # 50 s
    assert checks.speed_verdicts([changed(("seconds_total",), 9.9, default)], {"bunny": REF})[0].ok is True
    # another setting than the defaults, or a target count, is not the bunny's target
    other = changed(("settings",), {"target_hexes": None, "time_budget": 10.0}, default)
    assert checks.speed_verdicts([other, GOOD], {"bunny": REF}) == []
    bumpy_ref = {"ref_hexes": "219832"}
    bumpy = changed(("settings",), {"target_hexes": 219832}, dict(GOOD, model="bumpy_torus", n_hexes=201531))
    assert [v.ok for v in checks.speed_verdicts([bumpy], {"bumpy_torus": bumpy_ref})] == [True]
    million = changed(("settings",), {"target_hexes": 1000000}, dict(bumpy, n_hexes=993753, seconds_total=186.6))
    assert [v.ok for v in checks.speed_verdicts([million], {"bumpy_torus": bumpy_ref})] == [True]
    fat = dict(million, peak_rss_mb=8200.0)
    assert [v.ok for v in checks.speed_verdicts([fat], {"bumpy_torus": bumpy_ref})] == [False]


def test_bench_check_flag_sets_the_exit_status(tmp_path):
    if not REFERENCE_CSV.is_file():
        pytest.fail(f"reference.csv not found at {REFERENCE_CSV}")
    path = tmp_path / "rows.json"
    cmd = [sys.executable, str(REPO / "bench" / "run.py"), "--from-json", str(path)]
    path.write_text(json.dumps([GOOD]))
    ok = subprocess.run(cmd + ["--check"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "must-show items" in ok.stdout
    path.write_text(json.dumps([GOOD, changed(("min_sj",), 0.5)]))
    bad = subprocess.run(cmd + ["--check"], capture_output=True, text=True)
    assert bad.returncode == 1 and "min SJ: 0.5000 (authors 0.57)" in bad.stdout
    assert subprocess.run(cmd, capture_output=True, text=True).returncode == 0


def test_a_speed_line_says_how_fast_the_optimiser_did_its_work_seconds():
    default = changed(("settings",), {"target_hexes": None, "cell_size": 0.3, "stage": "final"})
    (v,) = checks.speed_verdicts([default], {"bunny": REF})
    assert "work s" not in v.measured  # an older report without the fields: nothing made up
    paced = changed(("final",), {"optimisation": {"wall_guard": False}, "work_seconds": 120.07,
                                 "optimiser_wall_seconds": 55.04}, default)
    (v,) = checks.speed_verdicts([paced], {"bunny": REF})
    assert v.measured.endswith("; optimiser 120.1 work s in 55.0 s")
