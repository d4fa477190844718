"""Command line: ``python -m core mesh INPUT -o OUTPUT.vtk [options]``, ``python -m core optimize
MESH --surface SURFACE -o OUTPUT.vtk [options]`` (move the nodes of an existing hex mesh again,
:func:`core.reoptimize`) and ``python -m core sample NAME -o FILE``.

Errors exit non-zero with one line on stderr, never a traceback (``--debug`` shows it).
Exit codes: 0 success, 1 bad input or settings, 2 usage, 3 internal error, 130 interrupted.

Ctrl-C (SIGINT) while the final stage optimises (its progress lines "optimise", "refine",
"recut", "resume", "fit", "restart") means *finish now*: the run stops optimising, writes the
best mesh so far and exits 0 (with a warning that names its quality); a second Ctrl-C, or one
at any other time, interrupts (130, nothing written).

The ``mesh`` options and the meshing/writing path are public so that the Blender command
(``blender --command hexmesh``, :mod:`hexmesh_addon.cli_command`) shares them:
:func:`add_mesh_arguments`, :func:`settings_from_args`, :func:`check_output`, :func:`write_hex`,
:func:`write_report`, :func:`summary_line` and :func:`mesh_file` (all of them without bpy).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import threading
import time

from .errors import HexMeshError
from .settings import STAGES, Settings

#: Settings fields set from the option of the same name (``None``: keep the default).
SETTINGS_OPTIONS = ("resolution", "cell_size", "target_hexes", "max_refinement", "quality_target", "time_budget",
                    "max_deviation", "seed")

#: The one-line message of a MemoryError (after ``error: ``).
OUT_OF_MEMORY = "out of memory; lower the density (--resolution, --cell-size or --target-hexes)"


def add_mesh_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the options of the ``mesh`` command to ``parser`` (and return it).

    ``input`` and ``-o/--output`` (required), the format options ``--element-type``,
    ``--msh-version`` and ``--binary``, ``--stage``, ``--report``, one of ``--resolution`` /
    ``--cell-size`` / ``--target-hexes``, ``--max-refinement``, ``--quality-target``,
    ``--time-budget``, ``--max-deviation``, ``--seed``, ``--force`` and ``-q/--quiet``. Used by ``python -m core mesh``
    and by the Blender command, so both accept exactly the same options.
    """
    m = parser
    m.add_argument("input", help="surface file: .raw, .stl, .obj, .off or .ply")
    m.add_argument(
        "-o", "--output", required=True,
        help="hex mesh file: .vtk .vtu .inp (Abaqus) .msh (Gmsh) .bdf/.nas (Nastran) .k (LS-DYNA) .mesh (medit) .exo",
    )
    m.add_argument("--element-type", choices=("C3D8", "C3D8R", "C3D8I"), help="Abaqus element type (default C3D8)")
    m.add_argument("--msh-version", choices=("4.1", "2.2"), help="Gmsh file version (default 4.1)")
    m.add_argument("--stage", choices=STAGES, default="final", help="stop after this stage (default: final)")
    m.add_argument("--report", help="write a JSON report (counts, quality, seconds, peak memory)")
    dens = m.add_mutually_exclusive_group()
    dens.add_argument("--resolution", type=float, help="surface cells across the longest side (default 40)")
    dens.add_argument("--cell-size", type=float, help="surface cell side in input units")
    dens.add_argument("--target-hexes", type=int, help="aim for this many hexes in the final mesh")
    m.add_argument("--max-refinement", type=int, help="extra levels for curvature/thickness (default 3)")
    m.add_argument("--quality-target", type=float,
                   help="min scaled Jacobian at which the run ends (default 0.65); a lower one ends the same "
                   "run sooner (the optimiser aims at 0.65 at least)")
    m.add_argument("--time-budget", type=float,
                   help="optimisation budget in work seconds (counted work, not wall time: 0.15-0.5 wall "
                   "seconds each on the 2-core machines measured; results do not depend on the machine's load)")
    m.add_argument("--max-deviation", type=float,
                   help="largest distance of the mesh boundary from the surface, as a share of the bounding-box "
                   "diagonal: the octree is refined where the mesh deviates more (default 0.005; 0: off)")
    m.add_argument("--finish-after", type=float, metavar="SECONDS",
                   help="wall seconds from the start after which the final stage stops optimising and keeps "
                   "the best mesh so far (a deadline: the mesh then depends on the machine's speed; default: none)")
    m.add_argument("--seed", type=int, help="random seed (default 0)")
    m.add_argument("--binary", action="store_true", help="binary output (VTK legacy, Gmsh 4.1)")
    m.add_argument("--force", action="store_true", help="overwrite an existing output file")
    m.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    return parser


def add_optimize_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the options of the ``optimize`` command: ``mesh`` (a hex mesh: .vtk, .vtu or .mesh),
    ``-o/--output`` (required), ``--surface`` (default: the mesh's own boundary), ``--report``, ``--quality-target``,
    ``--time-budget``, ``--max-deviation``, ``--seed``, ``--finish-after``, the format options,
    ``--force`` and ``-q/--quiet``."""
    m = parser
    m.add_argument("mesh", help="hex mesh file to optimise: .vtk, .vtu or .mesh (medit)")
    m.add_argument("--surface", help="the closed surface it fills: .raw, .stl, .obj, .off or .ply (default: the "
                   "mesh's own boundary, whose shape the boundary nodes then keep)")
    m.add_argument("-o", "--output", required=True, help="hex mesh file (the formats of the mesh command)")
    m.add_argument("--element-type", choices=("C3D8", "C3D8R", "C3D8I"), help="Abaqus element type (default C3D8)")
    m.add_argument("--msh-version", choices=("4.1", "2.2"), help="Gmsh file version (default 4.1)")
    m.add_argument("--report", help="write a JSON report (quality before and after, moves, seconds)")
    m.add_argument("--quality-target", type=float, help="min scaled Jacobian at which it stops (default 0.65)")
    m.add_argument("--time-budget", type=float, help="optimisation budget in work seconds (default 120)")
    m.add_argument("--max-deviation", type=float,
                   help="the deviation from the surface the report compares with, share of the diagonal (default 0.005)")
    m.add_argument("--finish-after", type=float, metavar="SECONDS",
                   help="wall seconds after which it stops and keeps the best nodes so far (default: none)")
    m.add_argument("--seed", type=int, help="random seed (default 0)")
    m.add_argument("--binary", action="store_true", help="binary output (VTK legacy, Gmsh 4.1)")
    m.add_argument("--force", action="store_true", help="overwrite an existing output file")
    m.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    return parser


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m core", description="All-hex meshing of closed triangle surfaces.")
    p.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = p.add_subparsers(dest="command", required=True)

    add_mesh_arguments(sub.add_parser("mesh", help="mesh a closed triangle surface"))

    add_optimize_arguments(sub.add_parser(
        "optimize", help="optimise the nodes of an existing hex mesh again (e.g. edited by hand), its boundary on "
        "the surface"))

    s = sub.add_parser("sample", help="write a built-in sample surface (for demos and tests)")
    s.add_argument("name", choices=("sphere", "torus", "blob", "nested_spheres", "box"))
    s.add_argument("-o", "--output", required=True, help="surface file (.raw, .stl, .obj, .off, .ply)")
    s.add_argument("--force", action="store_true", help="overwrite an existing output file")
    return p


def settings_from_args(args) -> Settings:
    """Validated :class:`~core.settings.Settings` from parsed ``mesh`` options.

    ``args.stage`` is always used; every name in :data:`SETTINGS_OPTIONS` that is present on
    ``args`` and not None overrides the default. Raises ValueError naming a bad field.
    """
    changes = {"stage": args.stage}
    for name in SETTINGS_OPTIONS:
        value = getattr(args, name, None)
        if value is not None:
            changes[name] = value
    return Settings(**changes).validated()


def check_output(path: str, force: bool, allowed=None, what: str = "output") -> str:
    """Check that ``path`` may be written before any work is done; returns its lower-case extension.

    HexMeshError when ``allowed`` (extensions with the dot; None: any) lacks the extension, when
    the file exists and ``force`` is false, or when its folder does not exist. ``what`` names
    the file in the messages ("output", "report").
    """
    ext = os.path.splitext(path)[1].lower()
    if allowed is not None and ext not in allowed:
        raise HexMeshError(f"unsupported {what} format {ext or '(none)'!r}; use one of {', '.join(sorted(allowed))}")
    if os.path.exists(path) and not force:
        raise HexMeshError(f"{what} {path} exists; pass --force to overwrite it")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise HexMeshError(f"{what} folder {parent} does not exist")
    return ext


def hex_write_options(ext: str, args) -> dict:
    """The :func:`core.exchange.write_hex_mesh` options that the parsed ``args`` ask for.

    ``--binary`` for ``.vtk`` and ``.msh``, ``--msh-version`` for ``.msh``, ``--element-type`` for
    ``.inp``; options that do not apply to the format are ignored.
    """
    options = {}
    binary = bool(getattr(args, "binary", False))
    if ext == ".vtk" and binary:
        options["binary"] = True
    if ext == ".msh":
        if getattr(args, "msh_version", None):
            options["version"] = args.msh_version
        if binary:
            options["binary"] = True
    if ext == ".inp" and getattr(args, "element_type", None):
        options["element_type"] = args.element_type
    return options


def write_hex(path: str, ext: str, result, args) -> None:
    """Write ``result`` (a :class:`~core.pipeline` result with ``points``, ``hexes`` and
    ``cell_data``) to ``path`` in the format of ``ext`` (from :func:`check_output`), atomically,
    with the format options of ``args`` (:func:`hex_write_options`)."""
    from .exchange import write_hex_mesh

    write_hex_mesh(path, result.points, result.hexes, cell_data=result.cell_data, **hex_write_options(ext, args))


def write_report(path: str, report: dict) -> None:
    """Write ``report`` as indented JSON to ``path`` atomically (``path.part``, then ``os.replace``)."""
    tmp = path + ".part"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(report, f, indent=2)
    os.replace(tmp, path)


def summary_line(report: dict, output: str) -> str:
    """The one line printed after meshing: counts, quality, time and the output file."""
    r = report
    per_solid = (r.get("final") or {}).get("hexes_per_solid") or []
    solids = f" in {len(per_solid)} solids ({' + '.join(map(str, per_solid))})" if len(per_solid) > 1 else ""
    return (
        f"{r['n_hexes']} hexes{solids}, {r['n_vertices']} vertices, min SJ {r['min_sj']:.4f}, "
        f"mean SJ {r['mean_sj']:.4f}, {r['seconds_total']:.2f} s -> {output}"
    )


class FinishRequest:
    """The ``finish`` callback of :func:`core.pipeline.generate` for the command line: true after
    Ctrl-C while the final stage optimises (see the module docstring) or once ``after`` wall
    seconds have passed since it was made (``--finish-after``; None: no deadline).

    ``stage(name)`` records the stage the progress callback last named; :meth:`requested` is
    the callback; :meth:`installed` puts the SIGINT handler in place for a block (main thread
    only; elsewhere it does nothing).
    """

    def __init__(self, err, after=None):
        from .pipeline import OPTIMISING_STAGES

        if after is not None and not (math.isfinite(after) and after > 0):
            raise ValueError(f"--finish-after must be a positive number of seconds, not {after}")
        self.err = err
        self.stages = OPTIMISING_STAGES
        self.current = None
        self.flag = False
        self.deadline = None if after is None else time.perf_counter() + float(after)

    def stage(self, name):
        self.current = name

    def requested(self):
        return self.flag or (self.deadline is not None and time.perf_counter() > self.deadline)

    def _handler(self, signum, frame):
        if self.flag or self.current not in self.stages:
            raise KeyboardInterrupt
        self.flag = True
        print("finishing: keeping the best mesh so far (Ctrl-C again to interrupt)", file=self.err)

    @contextlib.contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = signal.signal(signal.SIGINT, self._handler)
        try:
            yield self
        finally:
            signal.signal(signal.SIGINT, previous)


def mesh_file(args, out=None, err=None, finish_on_interrupt=False) -> dict:
    """Mesh ``args.input`` into ``args.output`` (options of :func:`add_mesh_arguments`).

    Settings and the output files are checked before the surface is read; progress lines (unless
    ``args.quiet``) and warnings go to ``err``, the summary line to ``out`` (default: the
    current ``sys.stderr`` / ``sys.stdout``). Returns the report (the core's report plus the
    absolute ``input`` and ``output`` paths), also written to ``args.report`` if given. Errors
    propagate (HexMeshError or ValueError for bad input or settings). ``finish_on_interrupt``:
    Ctrl-C while the final stage optimises finishes the run (:class:`FinishRequest`;
    ``python -m core mesh``), otherwise it interrupts. ``args.finish_after`` (wall seconds, from
    the start of this call) finishes it at that deadline.
    """
    from .exchange import HEX_FORMATS, read_surface
    from .pipeline import generate

    out = out if out is not None else sys.stdout
    err = err if err is not None else sys.stderr
    settings = settings_from_args(args)
    finish = FinishRequest(err, getattr(args, "finish_after", None))  # its deadline counts from here
    ext = check_output(args.output, args.force, HEX_FORMATS)
    if args.report and os.path.exists(args.report) and not args.force:
        raise HexMeshError(f"report {args.report} exists; pass --force to overwrite it")
    t0 = time.perf_counter()
    surface = read_surface(args.input)

    def progress(stage, fraction, message):
        finish.stage(stage)
        if not args.quiet and fraction == 0.0:
            print(f"[{time.perf_counter() - t0:7.2f}s] {message}", file=err)

    with finish.installed() if finish_on_interrupt else contextlib.nullcontext():
        result = generate(surface, settings, progress=progress, finish=finish.requested)
    write_hex(args.output, ext, result, args)
    report = dict(result.report, input=os.path.abspath(args.input), output=os.path.abspath(args.output))
    if args.report:
        write_report(args.report, report)
    for warning in result.report.get("warnings", []):
        print(f"warning: {warning}", file=err)
    print(summary_line(result.report, args.output), file=out)
    return report


def _cmd_mesh(args) -> int:
    mesh_file(args, finish_on_interrupt=True)
    return 0


def optimize_file(args, out=None, err=None, finish_on_interrupt=False) -> dict:
    """Optimise the hex mesh ``args.mesh`` on the surface ``args.surface`` into ``args.output``
    (options of :func:`add_optimize_arguments`), as :func:`mesh_file` does for meshing: the
    outputs are checked first, progress and warnings go to ``err``, the summary to ``out``; the
    mesh's other cell data (``kind``, ``solid``) is written back with the new
    ``scaled_jacobian``. Returns the report (plus ``input``, ``surface``, ``output``)."""
    from .exchange import HEX_FORMATS, read_hex_mesh, read_surface
    from .existing_mesh import reoptimize

    out = out if out is not None else sys.stdout
    err = err if err is not None else sys.stderr
    settings = settings_from_args(argparse.Namespace(stage="final", **{
        name: getattr(args, name, None) for name in ("quality_target", "time_budget", "max_deviation", "seed")}))
    finish = FinishRequest(err, getattr(args, "finish_after", None))
    ext = check_output(args.output, args.force, HEX_FORMATS)
    if args.report and os.path.exists(args.report) and not args.force:
        raise HexMeshError(f"report {args.report} exists; pass --force to overwrite it")
    t0 = time.perf_counter()
    points, hexes, cell_data = read_hex_mesh(args.mesh)
    surface = read_surface(args.surface) if args.surface else None

    def progress(stage, fraction, message):
        finish.stage(stage)
        if not args.quiet and fraction == 0.0:
            print(f"[{time.perf_counter() - t0:7.2f}s] {message}", file=err)

    with finish.installed() if finish_on_interrupt else contextlib.nullcontext():
        result = reoptimize(points, hexes, surface, settings, progress=progress, finish=finish.requested)
    result.cell_data = dict({k: v for k, v in cell_data.items() if len(v) == len(hexes)}, **result.cell_data)
    write_hex(args.output, ext, result, args)
    report = dict(result.report, input=os.path.abspath(args.mesh),
                  surface=os.path.abspath(args.surface) if args.surface else None, output=os.path.abspath(args.output))
    if args.report:
        write_report(args.report, report)
    for warning in result.report.get("warnings", []):
        print(f"warning: {warning}", file=err)
    before = result.report["reoptimize"]["min_sj_before"]
    print(f"min SJ {before:.4f} -> " + summary_line(result.report, args.output), file=out)
    return report


def _cmd_optimize(args) -> int:
    optimize_file(args, finish_on_interrupt=True)
    return 0


def _cmd_sample(args) -> int:
    from . import samples
    from .exchange import write_surface

    ext = os.path.splitext(args.output)[1].lower()
    if os.path.exists(args.output) and not args.force:
        raise HexMeshError(f"output {args.output} exists; pass --force to overwrite it")
    maker = {
        "sphere": lambda: samples.icosphere(1.0, 3),
        "torus": lambda: samples.uv_torus(),
        "blob": lambda: samples.blob(),
        "nested_spheres": lambda: samples.nested_spheres(),
        "box": lambda: samples.box(),
    }[args.name]
    vertices, triangles = maker()
    write_surface(args.output, vertices, triangles)
    print(f"{args.name}: {len(vertices)} vertices, {len(triangles)} triangles -> {args.output} ({ext})")
    return 0


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "mesh":
            return _cmd_mesh(args)
        if args.command == "optimize":
            return _cmd_optimize(args)
        return _cmd_sample(args)
    except (HexMeshError, ValueError) as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        print(f"error: {OUT_OF_MEMORY}", file=sys.stderr)
        return 1
    except Exception as exc:  # never a traceback for users
        if args.debug:
            raise
        print(f"internal error: {type(exc).__name__}: {exc} (run with --debug for details)", file=sys.stderr)
        return 3
