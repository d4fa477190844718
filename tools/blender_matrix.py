"""Install the built extension into several Blender versions and mesh a sample: ``make test-blender-matrix``.

    python tools/blender_matrix.py                  # every version in VERSIONS
    python tools/blender_matrix.py --only 4.2 5.3   # some of them
    python tools/blender_matrix.py --all            # also 4.5 and 5.1 (EXTRA_VERSIONS)
    python tools/blender_matrix.py --json out.json  # also write the results

For each Blender version (a ``bpy`` package from PyPI in its own virtual environment, created
once and reused: ``.venv-bpy42``, the project's ``.venv`` for 5.0, ``.venv-bpy313``) it installs
the linux-x64 zip built by ``tools/build_extension.py`` exactly as a user does
(``bpy.ops.extensions.package_install_files`` into a temporary ``BLENDER_USER_RESOURCES``), then
checks, in two fresh processes:

1. *install*: Python started with ``-S`` on a copy of the venv's site-packages **without scipy**
   (symlinks), so scipy can only come from the extension's bundled wheel; Blender's own
   validator accepts the zip; the add-on enables; ``scipy.__file__`` lies in
   ``<user>/extensions/.local/lib/pythonX.Y/site-packages``; numpy is Blender's (not bundled);
   a UV sphere is meshed with ``hexmesh.generate`` (final stage; its cage then edited,
   measured with ``hexmesh.update_quality`` and optimised with ``hexmesh.reoptimize``) and with the Python API
   (``api.mesh_object``, dual stage), and ``blender --command hexmesh`` (``cli_command.run``)
   meshes a file: counts, 6 faces per hex, min scaled Jacobian > 0; the polish's block LPs
   (``core.lp.solve_ipm_blocks``) run on two threads with the bundled scipy's HiGHS ten times,
   each time the one-thread solution bit for bit;
2. *restart*: a normal Python (venv site-packages visible, scipy included where installed):
   Blender puts the extension site-packages before them on ``sys.path`` at start-up, the
   installed add-on enables (``addon_utils.enable``: the bpy module reads no saved
   preferences), scipy still comes from the wheel, a sample meshes.

The in-Blender part is this file's ``inside`` command (standard library only before
``import bpy``); ``tests/test_extension_install.py`` runs the same command with the project's
venv.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "bl_ext.user_default.hexmesh"
RESULT_PREFIX = "HEXMESH_RESULT "


# ---------------------------------------------------------------------------------------------
# inside Blender (runs in the bpy venv; only the standard library before `import bpy`)


def _site_without(site_dir, shadow, hidden=("scipy",)):
    """``shadow``: symlinks to everything in ``site_dir`` except the ``hidden`` distributions."""
    pattern = re.compile(r"^(%s)([-.].*)?$" % "|".join(re.escape(h) for h in hidden), flags=re.I)
    shadow.mkdir(parents=True, exist_ok=True)
    skipped = []
    for entry in sorted(Path(site_dir).iterdir()):
        if pattern.match(entry.name):
            skipped.append(entry.name)
            continue
        os.symlink(entry, shadow / entry.name)
    return skipped


def _sample_stl(path):
    """A closed octahedron-subdivided sphere as ASCII STL (written without the add-on's code)."""
    import math

    verts = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
    faces = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)]
    for _ in range(3):
        cache = {}

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                p = [(verts[a][i] + verts[b][i]) / 2 for i in range(3)]
                n = math.sqrt(sum(c * c for c in p))
                verts.append(tuple(c / n for c in p))
                cache[key] = len(verts) - 1
            return cache[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
        faces = new
    lines = ["solid sphere"]
    for face in faces:
        lines.append("facet normal 0 0 0\n outer loop")
        lines += [" vertex %.9g %.9g %.9g" % verts[i] for i in face]
        lines.append(" endloop\nendfacet")
    lines.append("endsolid sphere")
    Path(path).write_text("\n".join(lines) + "\n", encoding="ascii")


def inside(args):
    """The checks in one Blender process; prints ``HEXMESH_RESULT {json}``; exit code 0 = passed."""
    t_start = time.perf_counter()
    user = Path(args.user).resolve()
    result = {"phase": args.phase, "python": "%d.%d.%d" % sys.version_info[:3], "checks": []}

    def note(name, ok, detail=""):
        result["checks"].append({"name": name, "ok": bool(ok), "detail": str(detail)})
        print(("PASS " if ok else "FAIL ") + name + (": " + str(detail) if detail else ""), flush=True)
        return ok

    def finish(code):
        result["seconds"] = round(time.perf_counter() - t_start, 2)
        result["ok"] = code == 0 and all(c["ok"] for c in result["checks"])
        print(RESULT_PREFIX + json.dumps(result), flush=True)
        return 0 if result["ok"] else 1

    import importlib.util
    import site

    if args.site:
        if args.hide_scipy:
            shadow = user.parent / "site-without-scipy"
            skipped = _site_without(args.site, shadow)
            site.addsitedir(str(shadow))
            note("venv scipy hidden", importlib.util.find_spec("scipy") is None, f"left out {skipped or 'nothing (venv has no scipy)'}")
        else:
            site.addsitedir(args.site)
    os.environ["BLENDER_USER_RESOURCES"] = str(user)

    try:
        return finish(_inside_blender(args, user, result, note))
    except Exception:  # noqa: BLE001
        import traceback

        note("no exception", False, traceback.format_exc())
        return finish(1)


def _inside_blender(args, user, result, note):
    import importlib

    t0 = time.perf_counter()
    import bpy
    import addon_utils

    result["import_bpy_s"] = round(time.perf_counter() - t0, 2)
    result["blender"] = ".".join(map(str, bpy.app.version))
    ext_dir = Path(bpy.utils.user_resource("EXTENSIONS")).resolve()
    if not note("user folder is the temporary one", str(ext_dir).startswith(str(user)), ext_dir):
        return 1  # never install into a real user configuration
    site_packages = ext_dir / ".local" / "lib" / ("python%d.%d" % sys.version_info[:2]) / "site-packages"
    result["ext_site_packages"] = str(site_packages)

    if args.phase == "install":
        t0 = time.perf_counter()
        status = bpy.ops.extensions.package_install_files(filepath=str(Path(args.zip).resolve()), repo="user_default", enable_on_install=True)
        result["install_s"] = round(time.perf_counter() - t0, 2)
        note("package_install_files", status == {"FINISHED"}, status)
        note("add-on enabled after install", addon_utils.check(PACKAGE)[1])
    else:
        # sys.path as Blender set it up at start-up (before anything is enabled)
        paths = [str(Path(p).resolve()) for p in sys.path if p]
        ext_index = paths.index(str(site_packages)) if str(site_packages) in paths else None
        venv_index = paths.index(str(Path(args.site).resolve())) if args.site and str(Path(args.site).resolve()) in paths else None
        note(
            "extension site-packages first on sys.path",
            ext_index is not None and (venv_index is None or ext_index < venv_index),
            f"extension at {ext_index}, venv site-packages at {venv_index}",
        )
        # A restarted Blender enables the add-on from its saved preferences; the bpy module reads
        # none (and bpy 4.2 crashes in wm.read_userpref), so enable the installed add-on here.
        addon_utils.enable(PACKAGE, default_set=True)
        note("installed add-on enables in a new process", addon_utils.check(PACKAGE)[1])
    if not note("hexmesh.generate registered", hasattr(bpy.ops.hexmesh, "generate") and hasattr(bpy.types, "VIEW3D_PT_hexmesh")):
        return 1

    import numpy
    import scipy
    import scipy.spatial

    scipy_file = Path(scipy.__file__).resolve()
    result["scipy"] = f"{scipy.__version__} from {scipy_file.parent}"
    result["numpy"] = f"{numpy.__version__} from {Path(numpy.__file__).resolve().parent}"
    note("scipy from the bundled wheel", str(scipy_file).startswith(str(site_packages) + os.sep), scipy_file)
    note("numpy is Blender's (not bundled)", not str(Path(numpy.__file__).resolve()).startswith(str(ext_dir)), numpy.__file__)

    def sphere(name, **kwargs):
        bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)
        bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, segments=32, ring_count=16, **kwargs)
        obj = bpy.context.active_object
        obj.name = name
        return obj

    def check_cage(label, cage, report):
        n_hex = report["n_hexes"]
        counts = {"hexes": n_hex, "vertices": len(cage.data.vertices), "faces": len(cage.data.polygons), "min_sj": round(report["min_sj"], 4)}
        result.setdefault("meshes", {})[label] = counts
        note(f"{label}: hexes > 100", n_hex > 100, counts)
        note(f"{label}: 6 faces per hex", counts["faces"] == 6 * n_hex, counts)
        note(f"{label}: min scaled Jacobian > 0", report["min_sj"] > 0, report["min_sj"])

    # the operator, as the panel's Generate button runs it (synchronous execute headless)
    src = sphere("Ball", location=(0.5, 0.0, 0.0))
    t0 = time.perf_counter()
    stage = "final" if args.phase == "install" else "dual"
    status = bpy.ops.hexmesh.generate(stage=stage, resolution=10, time_budget=5.0)
    result["generate_s"] = round(time.perf_counter() - t0, 2)
    note(f"hexmesh.generate(stage={stage!r})", status == {"FINISHED"}, status)
    cage = bpy.data.objects.get("Ball_hex")
    if not note("cage object Ball_hex", cage is not None and cage.hexmesh.source == src):
        return 1
    check_cage(f"operator {stage}", cage, cage.hexmesh.report())
    if args.phase == "install":  # the fix step: nodes moved by hand, measured and optimised again
        co = [v.co.copy() for v in cage.data.vertices]
        cage.data.vertices[0].co = co[0] * 0.8 + co[-1] * 0.2
        cage.data.update()
        bpy.context.view_layer.objects.active = cage
        status = bpy.ops.hexmesh.update_quality()
        edited = cage.hexmesh.report().get("edited")
        note("hexmesh.update_quality", status == {"FINISHED"} and edited is True, (status, edited))
        cage.data.vertices[1].co = co[1] * 0.9 + co[-2] * 0.1
        cage.data.update()
        status = bpy.ops.hexmesh.reoptimize(scope="MOVED")
        report = cage.hexmesh.report()
        note("hexmesh.reoptimize(scope='MOVED')", status == {"FINISHED"} and report.get("min_sj", -1) > 0,
             (status, report.get("min_sj"), (report.get("reoptimize") or {}).get("n_movable")))

    if args.phase == "install":
        # the Python API of the README's headless section
        api = importlib.import_module(PACKAGE + ".hexmesh_addon.api")
        obj = sphere("Orb")
        cage, report = api.mesh_object(obj, stage="dual", resolution=8)
        check_cage("api.mesh_object dual", cage, report)
        points, hexes, _cell_data = api.read_cage(cage)
        note("api.read_cage", hexes.shape == (report["n_hexes"], 8) and points.shape[1] == 3, (points.shape, hexes.shape))
        # `blender --command hexmesh` runs cli_command.run with the arguments after the name
        cli = importlib.import_module(PACKAGE + ".hexmesh_addon.cli_command")
        src_file, out_file = user.parent / "sphere.stl", user.parent / "sphere_hex.vtu"
        _sample_stl(src_file)
        code = cli.run([str(src_file), "-o", str(out_file), "--stage", "dual", "--resolution", "8", "-q"])
        wrote = out_file.stat().st_size if out_file.exists() else 0
        note("blender --command hexmesh (cli_command.run)", code == 0 and wrote > 1000, f"exit {code}, {wrote} bytes")
        _threaded_lps(importlib.import_module(PACKAGE + ".core.lp"), note)
    return 0


def _threaded_lps(lp, note, rounds=10):
    """The polish's block LPs (``core.lp.solve_ipm_blocks``) with the bundled scipy's HiGHS on
    two threads, ``rounds`` times: every block solved, the one-thread solution bit for bit."""
    import numpy
    from scipy.sparse import block_diag, random as sparse_random

    n_blocks, rows, cols = 4, 400, 200
    A = block_diag([sparse_random(rows, cols, density=0.05, random_state=k) for k in range(n_blocks)], format="csr")
    rng = numpy.random.default_rng(0)
    c, b = rng.normal(size=A.shape[1]), rng.uniform(0.1, 1.0, A.shape[0])
    bounds = numpy.tile([-1.0, 1.0], (A.shape[1], 1))
    col_block = numpy.repeat(numpy.arange(n_blocks), cols)
    before = os.environ.get("HEXMESH_THREADS")
    try:
        os.environ["HEXMESH_THREADS"] = "1"
        x1, solved1, _ = lp.solve_ipm_blocks(c, A, b, bounds, col_block, n_blocks, 200, 60.0)
        os.environ["HEXMESH_THREADS"] = "2"
        same = [numpy.array_equal(lp.solve_ipm_blocks(c, A, b, bounds, col_block, n_blocks, 200, 60.0)[0], x1)
                for _ in range(rounds)]
    finally:
        if before is None:
            os.environ.pop("HEXMESH_THREADS", None)
        else:
            os.environ["HEXMESH_THREADS"] = before
    note("polish LPs on two threads (HiGHS)", bool(solved1.all()) and all(same),
         f"{sum(same)} of {rounds} threaded runs as on one thread")


# ---------------------------------------------------------------------------------------------
# driver: one venv per Blender version


class Version:
    def __init__(self, label, venv, python, pins, note):
        self.label, self.venv, self.python, self.pins, self.note = label, REPO / venv, python, pins, note

    @property
    def exe(self):
        return self.venv / "bin" / "python"


def _is_python(candidate, version):
    if not candidate or not Path(candidate).exists():
        return False
    try:
        out = subprocess.run([candidate, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"], capture_output=True, text=True, timeout=60)
    except OSError:
        return False
    return out.returncode == 0 and out.stdout.strip() == version


def find_python(version):
    """A working Python ``version`` ("3.13"): $HEXMESH_PYTHON313 (etc.), pythonX.Y on PATH
    (a pyenv shim only counts if it runs), or pyenv's own installation."""
    env = os.environ.get("HEXMESH_PYTHON" + version.replace(".", ""))
    candidates = [env, shutil.which("python" + version)]
    try:
        root = subprocess.run(["pyenv", "root"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        root = str(Path.home() / ".pyenv")
    candidates += [str(p) for p in sorted(Path(root).glob(f"versions/{version}*/bin/python{version}"), reverse=True)]
    for candidate in candidates:
        if _is_python(candidate, version):
            return candidate
    return None


# Blender releases as bpy packages, with the numpy that Blender itself bundles (Blender's
# build_files/build_environment/cmake/versions.cmake): 4.2 LTS ships numpy 1.24.3 (bpy 4.2 does
# not pin numpy, pip would pick 2.x), 5.0 numpy 1.26.4 (= the project's .venv), the 5.x series
# with Python 3.13 numpy 2.3.4 (bpy 5.3 accepts >=2.2,<3; with numpy 2.5 the bundled scipy 1.15.3
# still works but warns that it wants numpy < 2.5).
VERSIONS = [
    Version("4.2", ".venv-bpy42", "3.11", ["bpy==4.2.23", "numpy==1.24.3"], "Blender 4.2 LTS, Python 3.11"),
    Version("5.0", ".venv", None, None, "Blender 5.0, Python 3.11 (the project's .venv, make venv)"),
    Version("5.3", ".venv-bpy313", "3.13", ["bpy==5.3.1", "numpy==2.3.4"], "newest bpy for Python 3.13"),
]
# Between those, run with --all (or --only 4.5 5.1): not in `make test-blender-matrix`.
EXTRA_VERSIONS = [
    Version("4.5", ".venv-bpy45", "3.11", ["bpy==4.5.17", "numpy==1.26.4"], "Blender 4.5 LTS, last with Intel Macs"),
    Version("5.1", ".venv-bpy51", "3.13", ["bpy==5.1.2", "numpy==2.3.4"], "first Blender with Python 3.13"),
]


def ensure_venv(version, log=print):
    """Create / update the version's venv once (a stamp names the pins); returns seconds spent."""
    if version.pins is None:
        if not version.exe.exists():
            raise RuntimeError(f"{version.venv} is missing: run `make venv` first")
        return 0.0
    stamp = version.venv / (".matrix-" + "_".join(p.replace("==", "-") for p in version.pins))
    if stamp.exists() and version.exe.exists():
        return 0.0
    python = find_python(version.python)
    if not python:
        env = "HEXMESH_PYTHON" + version.python.replace(".", "")
        raise RuntimeError(f"Python {version.python} not found (for Blender {version.label}); install it or set {env}")
    t0 = time.perf_counter()
    if version.venv.exists():
        shutil.rmtree(version.venv)
    log(f"[{version.label}] creating {version.venv.name} with {python}: pip install {' '.join(version.pins)}")
    subprocess.run([python, "-m", "venv", str(version.venv)], check=True)
    subprocess.run([str(version.exe), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", *version.pins], check=True)
    stamp.touch()
    return time.perf_counter() - t0


def site_packages(exe):
    code = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    return subprocess.run([str(exe), "-c", code], capture_output=True, text=True, check=True).stdout.strip()


def parse_result(stdout):
    for line in reversed(stdout.splitlines()):
        if line.startswith(RESULT_PREFIX):
            return json.loads(line[len(RESULT_PREFIX):])
    return None


def run_inside(exe, zip_path, workdir, phase, timeout=600):
    """Run the ``inside`` checks with ``exe``; returns ``(result dict or None, stdout+stderr)``."""
    workdir = Path(workdir)
    user = workdir / "user"
    sp = site_packages(exe)
    env = dict(os.environ)
    env["HOME"] = str(workdir / "home")  # belt and braces: nothing may reach a real ~/.config
    (workdir / "home").mkdir(parents=True, exist_ok=True)
    env.pop("PYTHONPATH", None)
    cmd = [str(exe)]
    if phase == "install":
        cmd += ["-S"]
    cmd += [str(Path(__file__).resolve()), "inside", "--phase", phase, "--zip", str(zip_path), "--user", str(user), "--site", sp]
    if phase == "install":
        cmd += ["--hide-scipy"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=str(workdir))
    output = proc.stdout + ("\n--- stderr ---\n" + proc.stderr if proc.stderr.strip() else "")
    result = parse_result(proc.stdout)
    if result is not None and proc.returncode != 0:
        result["ok"] = False
    return result, output


def validate_with(exe, zip_path):
    """Validate ``zip_path`` with this Blender version's own ``blender_ext.py``."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import build_extension

    origin = subprocess.run([str(exe), "-c", "import importlib.util; print(importlib.util.find_spec('bpy').origin)"], capture_output=True, text=True, check=True).stdout.strip()
    builder, tags = build_extension.blender_tools(origin)
    proc = subprocess.run([str(exe), str(builder), "validate", "--valid-tags", str(tags), str(zip_path)], capture_output=True, text=True)
    return proc.returncode == 0, (proc.stdout + proc.stderr).strip()


def matrix(args):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import build_extension

    t_all = time.perf_counter()
    known = VERSIONS + EXTRA_VERSIONS
    unknown = sorted(set(args.only or ()) - {v.label for v in known})
    if unknown:
        print(f"unknown Blender version {unknown[0]}; known: {', '.join(v.label for v in known)}", file=sys.stderr)
        return 2
    if args.only:
        selected = [v for v in known if v.label in args.only]
    else:
        selected = known if args.all else VERSIONS
    work = Path(tempfile.mkdtemp(prefix="hexmesh_matrix_"))
    rows, results = [], []
    try:
        t0 = time.perf_counter()
        zips = build_extension.build(work / "dist", ["linux-x64"])
        zip_path = zips["linux-x64"]
        print(f"built {zip_path.name} in {time.perf_counter() - t0:.1f} s", flush=True)
        for version in selected:
            entry = {"blender": version.label, "note": version.note, "ok": False}
            results.append(entry)
            try:
                entry["venv_s"] = round(ensure_venv(version), 1)
                ok, text = validate_with(version.exe, zip_path)
                entry["validate"] = ok
                print(f"[{version.label}] Blender's validator: {'ok' if ok else 'FAILED'} {text if not ok else ''}", flush=True)
                phases = {}
                for phase in ("install", "restart"):
                    t0 = time.perf_counter()
                    result, output = run_inside(version.exe, zip_path, work / f"bpy{version.label}", phase)
                    wall = time.perf_counter() - t0
                    warned = "is required for this version of SciPy" in output
                    phases[phase] = {"result": result, "wall_s": round(wall, 1), "scipy_numpy_warning": warned}
                    if warned:
                        print(f"[{version.label}] {phase}: scipy warns about the numpy version", flush=True)
                    good = bool(result and result.get("ok"))
                    print(f"[{version.label}] {phase}: {'PASS' if good else 'FAIL'} ({wall:.1f} s)", flush=True)
                    if not good:
                        print(output[-6000:], flush=True)
                entry["phases"] = phases
                entry["ok"] = ok and all(p["result"] and p["result"].get("ok") for p in phases.values())
            except Exception as exc:  # noqa: BLE001
                entry["error"] = f"{type(exc).__name__}: {exc}"
                print(f"[{version.label}] ERROR {entry['error']}", flush=True)
            inst = (entry.get("phases", {}).get("install") or {}).get("result") or {}
            rows.append((
                version.label, inst.get("blender", "?"), inst.get("python", "?"),
                (inst.get("numpy") or "?").split(" ")[0], (inst.get("scipy") or "?").split(" ")[0],
                ((inst.get("meshes") or {}).get("operator final") or {}),
                entry.get("venv_s", 0.0), sum(p["wall_s"] for p in entry.get("phases", {}).values()),
                "PASS" if entry["ok"] else "FAIL",
            ))
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
        else:
            print(f"kept {work}")
    print()
    print(f"{'blender':8s} {'bpy':8s} {'python':7s} {'numpy':7s} {'scipy':7s} {'hexes':>6s} {'min SJ':>7s} {'venv s':>7s} {'run s':>6s}  result")
    for label, bpy_v, py, np_v, sp_v, mesh, venv_s, run_s, status in rows:
        print(f"{label:8s} {bpy_v:8s} {py:7s} {np_v:7s} {sp_v:7s} {mesh.get('hexes', '-')!s:>6s} {mesh.get('min_sj', '-')!s:>7s} {venv_s:7.1f} {run_s:6.1f}  {status}")
    failed = sum(1 for r in rows if r[-1] != "PASS")
    total = time.perf_counter() - t_all
    print(f"blender matrix took {total:.1f} s")
    print(f"matrix: {len(rows) - failed} passed, {failed} failed")
    if args.json:
        Path(args.json).write_text(json.dumps({"results": results, "seconds": round(total, 1)}, indent=2), encoding="utf-8")
    return 1 if failed else 0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command")
    run = sub.add_parser("run", help="the matrix (default)")
    for p in (parser, run):
        p.add_argument("--only", nargs="*", help="Blender versions to run, e.g. 4.2 5.3")
        p.add_argument("--all", action="store_true", help="also the versions in between (4.5, 5.1)")
        p.add_argument("--json", help="also write the results to this file")
        p.add_argument("--keep", action="store_true", help="keep the temporary folder")
    ins = sub.add_parser("inside", help="(internal) the checks inside one bpy process")
    ins.add_argument("--phase", choices=("install", "restart"), required=True)
    ins.add_argument("--zip", required=True)
    ins.add_argument("--user", required=True, help="BLENDER_USER_RESOURCES (a temporary folder)")
    ins.add_argument("--site", help="the venv's site-packages (the process runs with -S)")
    ins.add_argument("--hide-scipy", action="store_true", help="expose --site without scipy")
    args = parser.parse_args(argv)
    if args.command == "inside":
        return inside(args)
    return matrix(args)


if __name__ == "__main__":
    sys.exit(main())
