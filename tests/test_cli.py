"""Command line: success paths, JSON report, and one-line errors with non-zero exits."""

import argparse
import importlib
import importlib.util
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import REPO, SURFACES
from core import cli as core_cli
from core.exchange import read_hex_mesh, write_surface
from core.exchange import vtk as vtk_io
from core.settings import Settings
from core.samples import box, icosphere


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=cwd or REPO, capture_output=True, text=True)


@pytest.fixture()
def sphere_stl(tmp_path):
    v, t = icosphere(2.0, 3)
    path = tmp_path / "sphere.stl"
    write_surface(path, v, t)
    return path


def test_mesh_dual_stage_writes_vtk_and_report(tmp_path, sphere_stl):
    out, rep = tmp_path / "s.vtk", tmp_path / "s.json"
    r = run_cli("mesh", sphere_stl, "-o", out, "--stage", "dual", "--report", rep, "--resolution", "12", "-q")
    assert r.returncode == 0, r.stderr
    report = json.loads(rep.read_text())
    for key in ("n_vertices", "n_hexes", "min_sj", "mean_sj", "seconds", "peak_rss_mb"):
        assert key in report
    assert report["min_sj"] >= 0.43
    assert report["seconds"]["octree"] >= 0 and report["seconds"]["dual"] >= 0
    points, hexes, cell_data = vtk_io.read_vtk(out)
    assert hexes.shape == (report["n_hexes"], 8) and points.shape == (report["n_vertices"], 3)
    assert "scaled_jacobian" in cell_data


def test_octree_stage(tmp_path, sphere_stl):
    out = tmp_path / "o.vtk"
    r = run_cli("mesh", sphere_stl, "-o", out, "--stage", "octree", "--resolution", "8", "-q")
    assert r.returncode == 0, r.stderr
    points, hexes, cell_data = vtk_io.read_vtk(out)
    assert np.allclose(cell_data["scaled_jacobian"], 1.0)  # octree leaves are cubes
    assert "level" in cell_data


def test_output_in_input_units(tmp_path):
    v, t = icosphere(1.0, 3)
    for scale, shift in ((1.0, 0.0), (1000.0, 5e4)):
        path = tmp_path / f"s{scale}.off"
        write_surface(path, v * scale + shift, t)
        out = tmp_path / f"s{scale}.vtk"
        assert run_cli("mesh", path, "-o", out, "--stage", "dual", "--resolution", "10", "-q").returncode == 0
        points, _, _ = vtk_io.read_vtk(out)
        centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
        assert np.allclose(centre, shift, atol=0.2 * scale)
        assert 1.0 * scale < (points.max(axis=0) - points.min(axis=0)).max() < 4.0 * scale


@pytest.mark.parametrize(
    "args, message",
    [
        (["mesh", "missing.stl", "-o", "{tmp}/x.vtk"], "not found"),
        (["mesh", "{tmp}/open.obj", "-o", "{tmp}/x.vtk", "--stage", "dual"], "open"),
        (["mesh", "{tmp}/bad.raw", "-o", "{tmp}/x.vtk"], "bad.raw"),
        (["mesh", "{tmp}/box.stl", "-o", "{tmp}/x.xyz"], "unsupported output format"),
        (["mesh", "{tmp}/box.stl", "-o", "{tmp}/exists.vtk"], "exists"),
        (["mesh", "{tmp}/box.stl", "-o", "{tmp}/x.vtk", "--resolution", "0"], "resolution"),
        (["mesh", "{tmp}/box.stl", "-o", "{tmp}/nofolder/x.vtk"], "does not exist"),
        (["mesh", "{tmp}/box.stl", "-o", "{tmp}/x.vtk", "--quality-target", "1.5"], "quality_target"),
        (["mesh", "{tmp}/box.stl", "-o", "{tmp}/x.vtk", "--max-deviation", "-0.1"], "max_deviation"),
        (["mesh", "{tmp}/box.stl", "-o", "{tmp}/x.msh", "--stage", "dual", "--report", "{tmp}/exists.vtk"], "report"),
    ],
)
def test_errors_are_one_line_without_traceback(tmp_path, args, message):
    v, t = box()
    write_surface(tmp_path / "box.stl", v, t)
    write_surface(tmp_path / "open.obj", v, t[:-1])
    (tmp_path / "bad.raw").write_text("8 12\n0 0 0\n1 1\n")
    (tmp_path / "exists.vtk").write_text("keep me")
    r = run_cli(*[a.replace("{tmp}", str(tmp_path)) for a in args])
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [line for line in r.stderr.splitlines() if line.startswith("error")]
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert (tmp_path / "exists.vtk").read_text() == "keep me"


def test_usage_error_exits_2():
    r = run_cli("mesh")
    assert r.returncode == 2


def test_sample_command(tmp_path):
    out = tmp_path / "torus.ply"
    r = run_cli("sample", "torus", "-o", out)
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 0


def test_shared_surface_dual(tmp_path):
    out = tmp_path / "bone.vtk"
    r = run_cli("mesh", SURFACES / "bone_tri.raw", "-o", out, "--stage", "dual", "-q", "--binary")
    assert r.returncode == 0, r.stderr
    points, hexes, _ = vtk_io.read_vtk(out)
    assert hexes.shape[0] > 1000


def test_thin_wall_warning_is_printed(tmp_path):
    from core.samples import box

    v1, t1 = box(size=(1.0, 1.0, 1.0), subdivisions=4)
    v2, t2 = box(size=(1.0, 1.0, 0.01), center=(2.0, 0.0, 0.0), subdivisions=(4, 4, 1))
    v, t = np.concatenate([v1, v2]), np.concatenate([t1, t2 + len(v1)])
    path = tmp_path / "block_and_plate.stl"
    write_surface(path, v, t)
    r = run_cli("mesh", path, "-o", tmp_path / "p.vtk", "--resolution", "10", "-q", "--time-budget", "20")
    assert r.returncode == 0, r.stderr
    assert "warning: wall or gap of" in r.stderr, r.stderr
    assert "1 of 2 solids got no core mesh" in r.stderr, r.stderr


# ---------------------------------------------------------------------------------------------
# every hex format, and the option builder shared with ``blender --command hexmesh``


def _option_signature(parser):
    """``{option or positional: (dest, type, choices, default, required, nargs, action class)}``
    plus the mutually exclusive groups, for comparing two parsers."""
    options = {}
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        key = tuple(action.option_strings) or action.dest
        options[key] = (
            action.dest, action.type, tuple(action.choices or ()), action.default, action.required,
            action.nargs, type(action).__name__,
        )
    groups = sorted(sorted(a.dest for a in g._group_actions) for g in parser._mutually_exclusive_groups)
    return options, groups


def _core_mesh_parser():
    parser = core_cli._parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices["mesh"]


_ADDON = "hexmesh_extension_under_test"


def _addon_cli_command():
    """``hexmesh_addon.cli_command`` imported the way Blender does (the repository root as one
    package, ``core`` a sibling of ``hexmesh_addon``) but without bpy: the module needs none."""
    if _ADDON not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            _ADDON, REPO / "__init__.py", submodule_search_locations=[str(REPO)]
        )
        package = importlib.util.module_from_spec(spec)
        sys.modules[_ADDON] = package
        spec.loader.exec_module(package)
    return importlib.import_module(f"{_ADDON}.hexmesh_addon.cli_command")


def test_shared_builder_gives_the_same_options():
    core_parser = _core_mesh_parser()
    options, groups = _option_signature(core_parser)
    # the options `python -m core mesh` always had, plus --quality-target and --finish-after
    assert set(options) == {
        "input", ("-o", "--output"), ("--element-type",), ("--msh-version",), ("--stage",), ("--report",),
        ("--resolution",), ("--cell-size",), ("--target-hexes",), ("--max-refinement",), ("--quality-target",),
        ("--time-budget",), ("--max-deviation",), ("--finish-after",), ("--seed",), ("--binary",), ("--force",),
        ("-q", "--quiet"),
    }
    assert groups == [["cell_size", "resolution", "target_hexes"]]
    assert options[("-o", "--output")][4] is True
    assert options[("--stage",)][2:4] == (("octree", "dual", "final"), "final")
    # a fresh parser built with the public builder is the same
    assert _option_signature(core_cli.add_mesh_arguments(argparse.ArgumentParser())) == (options, groups)
    # and so is the Blender command's (it only has its own program name)
    blender_parser = _addon_cli_command().build_parser()
    assert _option_signature(blender_parser) == (options, groups)
    assert blender_parser.prog == "blender --command hexmesh"


def test_settings_from_args():
    parser = core_cli.add_mesh_arguments(argparse.ArgumentParser())
    args = parser.parse_args(["in.stl", "-o", "out.inp", "--stage", "dual", "--cell-size", "0.5",
                              "--max-refinement", "2", "--quality-target", "0.5", "--time-budget", "7", "--seed", "3",
                              "--max-deviation", "0.002"])
    s = core_cli.settings_from_args(args)
    assert (s.stage, s.cell_size, s.max_refinement, s.quality_target, s.time_budget, s.seed) == ("dual", 0.5, 2, 0.5, 7.0, 3)
    assert s.max_deviation == 0.002
    assert s.resolution == Settings().resolution and s.target_hexes is None
    with pytest.raises(ValueError, match="quality_target"):
        core_cli.settings_from_args(parser.parse_args(["in.stl", "-o", "o.vtk", "--quality-target", "1.5"]))
    assert core_cli.hex_write_options(".msh", parser.parse_args(["i", "-o", "o.msh", "--binary", "--msh-version", "4.1"])) == {
        "version": "4.1", "binary": True}
    assert core_cli.hex_write_options(".inp", parser.parse_args(["i", "-o", "o.inp", "--binary", "--element-type", "C3D8I"])) == {
        "element_type": "C3D8I"}
    assert core_cli.hex_write_options(".vtu", parser.parse_args(["i", "-o", "o.vtu", "--binary"])) == {}


def _meshio_hexes(path):
    meshio = pytest.importorskip("meshio")
    m = meshio.read(path)
    blocks = [c.data for c in m.cells if c.type == "hexahedron"]
    return m.points, np.concatenate(blocks)


@pytest.mark.parametrize(
    "name, extra",
    [
        ("s.inp", ["--element-type", "C3D8R"]),
        ("s.msh", ["--binary"]),
        ("s.msh", ["--msh-version", "2.2"]),
        ("s.mesh", []),
        ("s.bdf", []),
    ],
)
def test_mesh_writes_other_formats(tmp_path, sphere_stl, name, extra):
    out, rep = tmp_path / name, tmp_path / "s.json"
    r = run_cli("mesh", sphere_stl, "-o", out, "--stage", "dual", "--resolution", "8", "--report", rep, "-q", *extra)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""  # -q: no progress lines
    report = json.loads(rep.read_text())
    assert r.stdout.strip().startswith(f"{report['n_hexes']} hexes, {report['n_vertices']} vertices, min SJ ")
    assert r.stdout.strip().endswith(f"-> {out}")
    if name.endswith(".inp"):
        assert "*ELEMENT, TYPE=C3D8R, ELSET=ALL_HEXES" in out.read_text()
    if "2.2" in extra:
        assert out.read_text().startswith("$MeshFormat\n2.2 0 8\n")
        return  # meshio 5.3.5 cannot read 2.2 files with $ElementData (see test_formats.py)
    if name.endswith(".mesh"):
        points, hexes, _ = read_hex_mesh(out)
    else:
        points, hexes = _meshio_hexes(out)
    assert hexes.shape == (report["n_hexes"], 8) and len(points) == report["n_vertices"]


def test_blender_command_writes_every_core_format_without_blender(tmp_path, sphere_stl):
    """``cli_command.run`` outside Blender (it needs no bpy): same formats, same checks."""
    import io

    command = _addon_cli_command()
    out, err = io.StringIO(), io.StringIO()
    inp = tmp_path / "b.inp"
    code = command.run([str(sphere_stl), "-o", str(inp), "--stage", "dual", "--resolution", "8",
                        "--element-type", "C3D8I", "-q"], out=out, err=err)
    assert code == 0, err.getvalue()
    assert "*ELEMENT, TYPE=C3D8I, ELSET=ALL_HEXES" in inp.read_text()
    points, hexes = _meshio_hexes(inp)
    assert out.getvalue().startswith(f"{len(hexes)} hexes, {len(points)} vertices")
    vtk_out = tmp_path / "b.vtk"
    assert run_cli("mesh", sphere_stl, "-o", vtk_out, "--stage", "dual", "--resolution", "8", "-q").returncode == 0
    np.testing.assert_array_equal(hexes, vtk_io.read_vtk(vtk_out)[1])  # same mesh as `python -m core mesh`

    def run(*args):
        err = io.StringIO()
        return command.run([str(a) for a in args], out=io.StringIO(), err=err), err.getvalue()

    (tmp_path / "old.json").write_text("keep")
    for args, code, message in [
        ((sphere_stl, "-o", inp, "-q"), 1, "exists; pass --force"),
        ((sphere_stl, "-o", tmp_path / "x.xyz", "-q"), 1, "unsupported output format"),
        ((sphere_stl, "-o", tmp_path / "x.vtk", "--report", tmp_path / "old.json"), 1, "report"),
        ((sphere_stl, "-o", tmp_path / "x.vtk", "--report", tmp_path / "none" / "r.json"), 1, "does not exist"),
        ((sphere_stl, "-o", tmp_path / "x.vtk", "--quality-target", "2"), 1, "quality_target"),
        ((tmp_path / "missing.stl", "-o", tmp_path / "x.vtk"), 1, "not found"),
        ((sphere_stl,), 2, "required"),
        ((sphere_stl, "-o", tmp_path / "x.vtk", "--resolution", "8", "--cell-size", "1"), 2, "not allowed"),
    ]:
        got, text = run(*args)
        assert got == code and message in text and "Traceback" not in text, (args, got, text)
    assert (tmp_path / "old.json").read_text() == "keep"
    assert not (tmp_path / "x.vtk").exists()


def test_summary_line_names_the_solids_when_there_are_several():
    report = {"n_hexes": 30, "n_vertices": 64, "min_sj": 0.61234, "mean_sj": 0.8, "seconds_total": 1.5}
    assert core_cli.summary_line(report, "x.inp") == "30 hexes, 64 vertices, min SJ 0.6123, mean SJ 0.8000, 1.50 s -> x.inp"
    report["final"] = {"hexes_per_solid": [30]}
    assert core_cli.summary_line(report, "x.inp").startswith("30 hexes, 64 vertices")
    report["final"] = {"hexes_per_solid": [12, 18]}
    assert core_cli.summary_line(report, "x.inp").startswith("30 hexes in 2 solids (12 + 18), 64 vertices, ")


def _start_blob_mesh(tmp_path):
    """``python -m core mesh`` of the blob sample that would optimise for long (quality target
    0.99): ``(process, output, report)`` with stderr piped line by line."""
    from core.samples import blob

    v, t = blob()
    surface = tmp_path / "blob.stl"
    write_surface(surface, v, t)
    out, report = tmp_path / "blob.vtu", tmp_path / "blob.json"
    proc = subprocess.Popen([sys.executable, "-m", "core", "mesh", str(surface), "-o", str(out), "--report", str(report),
                             "--resolution", "24", "--quality-target", "0.99"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, out, report


def _read_until(proc, text, seen):
    for line in proc.stderr:
        seen.append(line)
        if text in line:
            return
    raise AssertionError(f"no line with {text!r}: {''.join(seen)}")


def _finish_process(proc, seen, timeout=300):
    rest_err = proc.stderr.read()
    out = proc.stdout.read()
    proc.wait(timeout=timeout)
    return out, "".join(seen) + rest_err


@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT to a child process")
def test_ctrl_c_while_optimising_finishes_with_the_best_mesh(tmp_path):
    proc, out_path, report_path = _start_blob_mesh(tmp_path)
    seen = []
    try:
        _read_until(proc, "] optimise...", seen)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        out, err = _finish_process(proc, seen)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert "finishing: keeping the best mesh so far" in err
    assert "warning: finished on request at min scaled Jacobian" in err
    report = json.loads(report_path.read_text())
    assert report["final"]["finished_early"] is True
    assert report["final"]["optimisation"]["stop_reason"] == "finished on request"
    assert report["min_sj"] > 0 and report["final"]["work_seconds"] < 120
    points, hexes, _ = read_hex_mesh(out_path)
    assert len(hexes) == report["n_hexes"] and f"-> {out_path}" in out


@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT to a child process")
@pytest.mark.parametrize("when", ["before the optimisation", "twice"])
def test_ctrl_c_otherwise_interrupts_and_writes_nothing(tmp_path, when):
    proc, out_path, report_path = _start_blob_mesh(tmp_path)
    seen = []
    try:
        if when == "twice":
            _read_until(proc, "] optimise...", seen)
            proc.send_signal(signal.SIGINT)
            _read_until(proc, "finishing:", seen)
        else:
            _read_until(proc, "checking and repairing", seen)
        proc.send_signal(signal.SIGINT)
        _, err = _finish_process(proc, seen)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "error: interrupted" in err and "Traceback" not in err
    assert not out_path.exists() and not report_path.exists()


def test_finish_after_keeps_the_best_mesh_at_the_deadline(tmp_path):
    from core.samples import blob

    v, t = blob()
    surface = tmp_path / "blob.stl"
    write_surface(surface, v, t)
    out, report_path = tmp_path / "blob.vtu", tmp_path / "blob.json"
    res = run_cli("mesh", surface, "-o", out, "--report", report_path, "--resolution", "24",
                  "--quality-target", "0.99", "--finish-after", "3")
    assert res.returncode == 0, res.stderr
    report = json.loads(report_path.read_text())
    assert report["final"]["finished_early"] is True and report["min_sj"] > 0
    assert report["final"]["work_seconds"] < 120  # the budget was not spent
    assert "warning: finished on request" in res.stderr and out.exists()
    bad = run_cli("mesh", surface, "-o", tmp_path / "x.vtu", "--finish-after", "0")
    assert bad.returncode == 1 and "--finish-after must be a positive number of seconds" in bad.stderr
    assert not (tmp_path / "x.vtu").exists()
