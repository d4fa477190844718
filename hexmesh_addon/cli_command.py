"""Blender command-line command: ``blender --command hexmesh INPUT -o OUTPUT [options]``, and
``blender --command hexmesh optimize MESH [--surface SURFACE] -o OUTPUT [options]``.

Meshes a surface file (``.raw``, ``.stl``, ``.obj``, ``.off``, ``.ply``) into a hex mesh file in
any format the core writes (``.vtk`` ``.vtu`` ``.inp`` ``.msh`` ``.bdf``/``.nas`` ``.k`` ``.mesh``
``.exo``) with the core alone: no scene is opened or changed. The options, the settings, the
output checks and the writing are those of ``python -m core mesh`` (shared through
:mod:`core.cli`: :func:`~core.cli.add_mesh_arguments`, :func:`~core.cli.mesh_file`); only the
program name, the error handling and the report-folder check are this module's. With
``optimize`` as its first argument it runs ``python -m core optimize`` instead (the nodes of an
existing hex mesh optimised again, :func:`core.reoptimize`; :func:`~core.cli.optimize_file`).

Registered with ``bpy.utils.register_cli_command`` (Blender 4.2+) while the add-on is enabled;
:func:`run` is the command (``argv`` without the command name) and returns the exit code:
0 success, 1 bad input or settings, 2 usage, 3 internal error.
"""

from __future__ import annotations

import argparse
import sys

from ..core import cli

COMMAND = "hexmesh"
_handle = None


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _UsageError(message)


#: the first argument that selects ``python -m core optimize`` instead of meshing
OPTIMIZE = "optimize"


def build_parser():
    """The command's parser: the options of ``python -m core mesh`` (:func:`core.cli.add_mesh_arguments`)."""
    p = _Parser(prog=f"blender --command {COMMAND}", description="All-hex meshing of a closed triangle surface file.")
    return cli.add_mesh_arguments(p)


def build_optimize_parser():
    """The parser of ``optimize``: the options of ``python -m core optimize`` (:func:`core.cli.add_optimize_arguments`)."""
    p = _Parser(prog=f"blender --command {COMMAND} {OPTIMIZE}",
                description="Optimise the nodes of an existing hex mesh again, its boundary on the surface.")
    return cli.add_optimize_arguments(p)


def mesh_file(args, out=None, err=None):
    """Mesh ``args.input`` into ``args.output``; returns the report (see :func:`core.cli.mesh_file`).

    The report file, if any, is checked up front like the output (exists without ``--force``,
    missing folder), so no meshing time is spent before such an error.
    """
    if args.report:
        cli.check_output(args.report, args.force, what="report")
    return cli.mesh_file(args, out=out, err=err)


def run(argv, out=None, err=None):
    """The command: parse ``argv`` (list of str) and mesh; returns the exit code, never raises."""
    from ..core.errors import HexMeshError

    out = out or sys.stdout
    err = err or sys.stderr
    argv = list(argv)
    optimize = bool(argv) and argv[0] == OPTIMIZE
    parser = build_optimize_parser() if optimize else build_parser()
    try:
        args = parser.parse_args(argv[1:] if optimize else argv)
    except _UsageError as exc:
        print(parser.format_usage().rstrip(), file=err)
        print(f"error: {exc}", file=err)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    try:
        if optimize:
            if args.report:
                cli.check_output(args.report, args.force, what="report")
            cli.optimize_file(args, out=out, err=err)
        else:
            mesh_file(args, out=out, err=err)
    except (HexMeshError, ValueError) as exc:
        print(f"error: {exc}", file=err)
        return 1
    except MemoryError:
        print(f"error: {cli.OUT_OF_MEMORY}", file=err)
        return 1
    except Exception as exc:  # noqa: BLE001 - a command never shows a traceback
        print(f"internal error: {type(exc).__name__}: {exc}", file=err)
        return 3
    return 0


def register():
    global _handle
    import bpy

    if hasattr(bpy.utils, "register_cli_command"):
        _handle = bpy.utils.register_cli_command(COMMAND, run)


def unregister():
    global _handle
    import bpy

    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None


def is_registered():
    return _handle is not None
