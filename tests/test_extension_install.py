"""The extension as users get it: the linux-x64 zip of ``make extension``, installed into Blender.

The zip is built by ``tools/build_extension.py`` (the code path of ``make extension``: real scipy
wheels fetched with ``pip download`` into ``wheels/``, Blender's builder with
``--split-platforms``, Blender's validator). It is then installed into a fresh Blender process
(this venv's python importing bpy, ``BLENDER_USER_RESOURCES`` a temporary folder) by
``tools/blender_matrix.py inside``, the same checks ``make test-blender-matrix`` runs per
Blender version:

* *install*: the process runs with ``python -S`` on a copy of this venv's site-packages without
  scipy, so ``import scipy`` can only find the extension's wheel, extracted by Blender into
  ``<user>/extensions/.local/lib/python3.11/site-packages``; the add-on meshes a UV sphere;
* *restart*: a normal process with this venv's scipy visible: Blender puts the extension's
  site-packages first on ``sys.path``, so scipy still comes from the wheel.

The manifest checks at the top need neither bpy nor the network.
"""

import importlib.util
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tools"))
import fetch_wheels  # noqa: E402

HAS_BPY = importlib.util.find_spec("bpy") is not None


def needs_bpy(fn):
    fn = pytest.mark.skipif(not HAS_BPY, reason="needs the bpy package (pip install bpy==5.0.1)")(fn)
    return pytest.mark.blender(fn)


# ---------------------------------------------------------------------------------------------
# manifest <-> fetch script (no network)


def test_manifest_lists_one_wheel_per_platform_and_python():
    text = fetch_wheels.manifest_text()
    listed = fetch_wheels.manifest_wheels(text)
    wants = fetch_wheels.wanted()
    assert fetch_wheels.manifest_platforms(text) == list(fetch_wheels.TARGETS)
    for want in wants:
        matching = [name for name in listed if want.matches(name)]
        assert len(matching) == 1, f"{want}: manifest lists {matching}; run `make wheels`"
    for name in listed:
        assert sum(w.matches(name) for w in wants) == 1, f"{name} is not a wheel tools/fetch_wheels.py fetches"
    assert len(listed) == len(wants) == 9
    assert not [n for n in listed if "numpy" in n.lower()], "numpy must never be bundled"
    assert all(w.startswith("./wheels/") for w in fetch_wheels.manifest_data(text)["wheels"])


def test_wheel_choice():
    wants = {(w.platform, w.python): w for w in fetch_wheels.wanted()}
    # cp311 for Blender 4.2-5.0, cp313 for 5.1+; no Blender with Python 3.13 runs on Intel Macs
    assert ("macos-x64", "3.11") in wants and ("macos-x64", "3.13") not in wants
    # the tests' scipy is what users get, except where it has no wheel (see fetch_wheels.py)
    pin = fetch_wheels.pinned_version()
    assert {w.version for (p, _), w in wants.items() if p != "windows-arm64"} == {pin}
    cmd = fetch_wheels.pip_download_command(wants[("linux-x64", "3.11")], "/tmp/x")
    for flag in ("--no-deps", "--only-binary=:all:", "--implementation", "--abi"):
        assert flag in cmd
    assert cmd[cmd.index("--python-version") + 1] == "3.11" and cmd[cmd.index("--abi") + 1] == "cp311"


def test_check_manifest_catches_a_stale_list():
    text = fetch_wheels.manifest_text()
    names = fetch_wheels.manifest_wheels(text)
    fetched = {want: Path("/nowhere") / name for want, name in zip(fetch_wheels.wanted(), names)}
    fetch_wheels.check_manifest(fetched, text)  # as committed: consistent
    stale = fetch_wheels.with_wheels(text, names[:-1])
    with pytest.raises(fetch_wheels.WheelError, match="make wheels"):
        fetch_wheels.check_manifest(fetched, stale)
    linux = {w: p for w, p in fetched.items() if w.platform == "linux-x64"}
    fetch_wheels.check_manifest(linux, text, partial=True)
    bumped = {w: p.with_name(p.name.replace(w.version, "9.9.9")) for w, p in linux.items()}
    with pytest.raises(fetch_wheels.WheelError, match="not listed"):
        fetch_wheels.check_manifest(bumped, text, partial=True)


def test_manifest_version_range_and_fields():
    data = fetch_wheels.manifest_data(fetch_wheels.manifest_text())
    assert data["id"] == "hexmesh" and data["type"] == "add-on" and data["schema_version"] == "1.0.0"
    assert len(data["tagline"]) <= 64 and data["tagline"][-1].isalnum()
    assert data["blender_version_min"] == "4.2.0"
    assert data["license"] == ["SPDX:GPL-3.0-or-later"]
    assert "files" in data["permissions"]


# ---------------------------------------------------------------------------------------------
# build + install (bpy, network for the wheels the first time)


@pytest.fixture(scope="module")
def linux_zip(tmp_path_factory):
    import build_extension

    out = tmp_path_factory.mktemp("dist")
    zips = build_extension.build(out, ["linux-x64"])
    return zips["linux-x64"]


@pytest.fixture(scope="module")
def phases(linux_zip, tmp_path_factory):
    import blender_matrix

    work = tmp_path_factory.mktemp("blender")
    results = {}
    for phase in ("install", "restart"):
        result, output = blender_matrix.run_inside(sys.executable, linux_zip, work, phase)
        results[phase] = (result, output, work)
    return results


def _ok(phases, phase):
    result, output, _work = phases[phase]
    assert result is not None, f"the {phase} process reported nothing (crash?):\n{output[-5000:]}"
    failed = [c for c in result["checks"] if not c["ok"]]
    assert not failed, f"{phase}: failed checks {failed}\n{output[-5000:]}"
    assert result["ok"], output[-5000:]
    return result


@needs_bpy
def test_linux_zip_contents(linux_zip):
    assert linux_zip.name == "hexmesh-0.1.0-linux_x64.zip"
    with zipfile.ZipFile(linux_zip) as zf:
        names = zf.namelist()
    wheels = sorted(n for n in names if n.endswith(".whl"))
    pin = fetch_wheels.pinned_version()
    assert [w.split("/")[-1].split("-")[2] for w in wheels] == ["cp311", "cp313"]
    assert all(w.startswith(f"wheels/scipy-{pin}-") and "manylinux" in w for w in wheels)
    assert "hexmesh_addon/operators.py" in names and "core/pipeline.py" in names
    assert not [n for n in names if n.startswith(("tests/", "bench/", "docs/", "tools/", ".")) or "__pycache__" in n]


@needs_bpy
def test_install_uses_the_bundled_scipy(phases):
    result = _ok(phases, "install")
    _result, _output, work = phases["install"]
    site = (work / "user" / "extensions" / ".local" / "lib" / "python3.11" / "site-packages").resolve()
    assert result["ext_site_packages"] == str(site)
    assert result["scipy"] == f"{fetch_wheels.pinned_version()} from {site / 'scipy'}"
    names = {c["name"] for c in result["checks"]}
    assert "venv scipy hidden" in names and "scipy from the bundled wheel" in names


@needs_bpy
def test_the_bundled_scipy_solves_the_polish_lps_on_two_threads(phases):
    result = _ok(phases, "install")
    lps = [c for c in result["checks"] if c["name"] == "polish LPs on two threads (HiGHS)"]
    assert len(lps) == 1 and lps[0]["ok"] and lps[0]["detail"].startswith("10 of 10 "), lps


@needs_bpy
def test_installed_addon_meshes_a_sphere(phases):
    result = _ok(phases, "install")
    final = result["meshes"]["operator final"]
    assert final["hexes"] > 100 and final["faces"] == 6 * final["hexes"] and final["min_sj"] > 0
    dual = result["meshes"]["api.mesh_object dual"]
    assert dual["hexes"] > 100 and dual["min_sj"] > 0


@needs_bpy
def test_new_process_prefers_the_bundled_scipy(phases):
    # this venv has its own scipy: the wheel must still win on sys.path
    assert importlib.util.find_spec("scipy") is not None
    result = _ok(phases, "restart")
    assert "/extensions/.local/lib/python3.11/site-packages/scipy" in result["scipy"]
    assert result["meshes"]["operator dual"]["min_sj"] > 0
