"""The meshing job: core pipeline + cage arrays on numpy data only (safe in a worker thread).

A :class:`MeshingJob` receives world-space triangles (float64 / int64 arrays) and a core
``Settings``; :meth:`MeshingJob.run` meshes them and prepares every cage array
(:func:`.analysis.cage_arrays`) without touching bpy, so the modal operator can run it with
:meth:`MeshingJob.start` in a thread while the UI stays responsive. The main thread polls
:meth:`MeshingJob.snapshot` and, when :attr:`MeshingJob.done`, turns the result into a cage.
:meth:`MeshingJob.cancel` sets a flag the core polls at its progress points; the run then ends
with ``cancelled = True`` and no result. :meth:`MeshingJob.finish` ("Finish Now") sets the
core's ``finish`` flag instead: once the final stage optimises, the run stops optimising and
the best mesh so far becomes the result (its report says ``final.finished_early``).
"""

from __future__ import annotations

import threading
import time
import traceback

from ..core.errors import CancelledError, HexMeshError

#: share of the progress bar per stage (unknown stages keep the current position)
_STAGE_WEIGHTS = (
    ("check", 0.02),
    ("density", 0.25),
    ("sizing", 0.05),
    ("octree", 0.13),
    ("dual", 0.12),
    ("distance_index", 0.03),
    ("signed_distance", 0.05),
    ("clearing", 0.03),
    ("components", 0.02),
    ("restriction", 0.03),
    ("buffer_layer", 0.05),
    # the octree refined for the fit before the first optimisation (when its start deviates)
    ("fit_first", 0.03),
    ("optimise", 0.15),
    # the improvement attempts after the first optimisation, in the order they usually run
    # (a kind that runs again keeps the bar where it is: the bar never goes back)
    ("fit", 0.04),
    ("refine", 0.05),
    ("recut", 0.04),
    ("resume", 0.02),
    ("restart", 0.04),
    ("deviation", 0.01),
    ("report", 0.02),
    ("cage", 0.05),
)

_running_jobs = set()
_registry_lock = threading.Lock()


def running_jobs():
    """Jobs whose thread is alive (for cancelling them on file load / unregister)."""
    with _registry_lock:
        return list(_running_jobs)


def cancel_all():
    for job in running_jobs():
        job.cancel()


class _Progress:
    """Maps (stage, fraction) from the core onto one monotone overall fraction."""

    def __init__(self, weights=_STAGE_WEIGHTS):
        # spans in unnormalised weight units: the last stage ends exactly at ``total`` (the
        # same additions in the same order), so its fraction 1.0 maps to exactly 1.0
        self.total = sum(w for _, w in weights)
        start = 0.0
        self.span = {}
        for name, weight in weights:
            self.span[name] = (start, weight)
            start += weight
        self.overall = 0.0

    def update(self, stage, fraction):
        if stage not in self.span:
            return self.overall
        base, width = self.span[stage]
        value = (base + width * min(max(float(fraction), 0.0), 1.0)) / self.total
        self.overall = max(self.overall, min(value, 1.0))
        return self.overall


class MeshingJob:
    """Mesh ``vertices`` (n,3) float64 / ``triangles`` (m,3) int64 with ``settings``.

    After :meth:`run` (or the thread of :meth:`start`) ends, exactly one of ``result`` (with
    ``arrays``), ``error`` (a one-line message) or ``cancelled`` is set. ``progress(stage,
    overall_fraction, message)`` and ``cancel() -> bool`` are optional extra callbacks, called in
    the thread that runs the job (only useful for synchronous runs); so is ``finish() -> bool``
    (true: :meth:`finish`).
    """

    #: the progress bar's share per stage of this kind of job
    STAGE_WEIGHTS = _STAGE_WEIGHTS

    def __init__(self, vertices, triangles, settings, name=None, progress=None, cancel=None, finish=None):
        self.vertices = vertices
        self.triangles = triangles
        self.settings = settings
        self.name = name
        self.result = None
        self.arrays = None
        self.error = None
        self.traceback = None
        self.cancelled = False
        self.seconds = None
        self._cancel = threading.Event()
        self._finish = threading.Event()
        self._lock = threading.Lock()
        self._progress = _Progress(self.STAGE_WEIGHTS)
        self._stage = "waiting"
        self._message = ""
        self._thread = None
        self._finished = threading.Event()
        self._on_progress = progress
        self._extra_cancel = cancel
        self._extra_finish = finish

    # -- called from any thread ---------------------------------------------------------------
    def cancel(self):
        self._cancel.set()

    @property
    def cancel_requested(self):
        return self._cancel.is_set()

    def finish(self):
        """Stop optimising and keep the best mesh so far (see :func:`core.pipeline.generate`)."""
        self._finish.set()

    @property
    def finish_requested(self):
        return self._finish.is_set()

    @property
    def can_finish(self):
        """Whether the job is in a stage that :meth:`finish` ends (the final stage's optimisation
        or its improvement attempts) and not cancelled or finishing already."""
        from ..core.pipeline import OPTIMISING_STAGES

        with self._lock:
            stage = self._stage
        return stage in OPTIMISING_STAGES and not (self.done or self.cancel_requested or self.finish_requested)

    @property
    def done(self):
        return self._finished.is_set()

    def snapshot(self):
        """``(stage, overall fraction in [0, 1], message)`` of the running job."""
        with self._lock:
            return self._stage, self._progress.overall, self._message

    def wait(self, timeout=None):
        return self._finished.wait(timeout)

    # -- worker side --------------------------------------------------------------------------
    def _report(self, stage, fraction, message):
        with self._lock:
            self._stage = stage
            self._message = message
            overall = self._progress.update(stage, fraction)
        if self._on_progress is not None:
            self._on_progress(stage, overall, message)

    def _check_finish(self):
        if self._extra_finish is not None and self._extra_finish():
            self._finish.set()
        return self._finish.is_set()

    def _check_cancel(self):
        if self._extra_cancel is not None and self._extra_cancel():
            self._cancel.set()
        return self._cancel.is_set()

    def _compute(self):
        """``(result, arrays)``: the core's result and the cage arrays made from it."""
        from ..core.pipeline import generate
        from ..core.surface import Surface
        from .analysis import cage_arrays

        surface = Surface.from_arrays(self.vertices, self.triangles, name=self.name)
        result = generate(surface, self.settings, progress=self._report, cancel=self._check_cancel,
                          finish=self._check_finish)
        self._report("cage", 0.0, "preparing the cage")
        if self._check_cancel():
            raise CancelledError("cancelled while preparing the cage")
        arrays = cage_arrays(result.points, result.hexes, result.cell_data, sj=result.cell_data.get("scaled_jacobian"))
        self._report("cage", 1.0, "done")
        return result, arrays

    def run(self):
        """Run synchronously in the calling thread (no bpy access); returns self."""
        t0 = time.perf_counter()
        try:
            self.result, self.arrays = self._compute()
        except CancelledError:
            self.cancelled = True
        except (HexMeshError, ValueError) as exc:
            self.error = str(exc)
        except MemoryError:
            self.error = "out of memory; lower the density (resolution, cell size or target hexes)"
        except Exception as exc:  # noqa: BLE001 - shown to the user as one line, traceback kept
            self.error = f"internal error: {type(exc).__name__}: {exc}"
            self.traceback = traceback.format_exc()
        finally:
            self.seconds = time.perf_counter() - t0
            with _registry_lock:
                _running_jobs.discard(self)
            self._finished.set()
        return self

    def start(self):
        """Run in a daemon thread; poll :attr:`done` / :meth:`snapshot` from the main thread."""
        with _registry_lock:
            _running_jobs.add(self)
        self._thread = threading.Thread(target=self.run, name="hexmesh-job", daemon=True)
        self._thread.start()
        return self


#: the progress bar's share per stage of :class:`ReoptimizeJob` (:func:`core.reoptimize`'s stages)
_REOPTIMIZE_WEIGHTS = (
    ("check", 0.03),
    ("distance_index", 0.03),
    ("project", 0.02),
    ("untangle", 0.06),
    ("optimise", 0.76),
    ("deviation", 0.04),
    ("report", 0.02),
    ("cage", 0.04),
)


class ReoptimizeJob(MeshingJob):
    """Optimise the nodes of a cage again (:func:`core.reoptimize`) on numpy data only.

    ``points`` (V, 3) float64 / ``hexes`` (H, 8) the cage in world space (VTK order, positively
    oriented), ``vertices`` / ``triangles`` its source surface in world space (None: the cage's
    own boundary, for a cage without a source), ``movable`` (V,)
    bool or None, ``to_local`` (4, 4) or None: the inverse of the cage object's transform, for
    the local node positions written back. Afterwards ``result`` is the core's result (world
    space) and ``arrays`` a dict: ``local_points`` (V, 3), ``edge_ratio`` and ``hex_centers``
    (local), per hex. Cancel and finish as for :class:`MeshingJob`.
    """

    STAGE_WEIGHTS = _REOPTIMIZE_WEIGHTS

    def __init__(self, points, hexes, vertices, triangles, settings, movable=None, to_local=None, name=None,
                 progress=None, cancel=None, finish=None):
        super().__init__(vertices, triangles, settings, name=name, progress=progress, cancel=cancel, finish=finish)
        self.points = points
        self.hexes = hexes
        self.movable = movable
        self.to_local = to_local

    def _compute(self):
        import numpy as np

        from ..core.existing_mesh import reoptimize
        from ..core.quality import edge_ratio
        from ..core.surface import Surface
        from .analysis import hex_centers

        surface = None if self.vertices is None else Surface.from_arrays(self.vertices, self.triangles, name=self.name)
        result = reoptimize(self.points, self.hexes, surface, self.settings, movable=self.movable,
                            progress=self._report, cancel=self._check_cancel, finish=self._check_finish)
        self._report("cage", 0.0, "preparing the cage")
        if self._check_cancel():
            raise CancelledError("cancelled while preparing the cage")
        local = result.points
        if self.to_local is not None:
            m = np.asarray(self.to_local, dtype=np.float64)
            local = result.points @ m[:3, :3].T + m[:3, 3]
        arrays = {"local_points": local, "edge_ratio": edge_ratio(result.points, result.hexes),
                  "hex_centers": hex_centers(local, result.hexes)}
        self._report("cage", 1.0, "done")
        return result, arrays
