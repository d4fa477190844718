"""A deterministic clock for the optimiser's time budget: counted work, not wall time.

With a wall-clock budget, a run that ends at its budget stops after a different number of
steps when the machine is busier, and the optimiser's path (hence the mesh) changes: the
same input and settings gave wrench (default density) 0.541 alone on the machine, 0.539 and
0.534 with one or two other jobs beside it. The optimiser and the max-min polish therefore
measure their budget in *work seconds*: every costly primitive they call (quality kernels,
the energy kernel, projections onto the surface, the polish iterations) is charged
``a + b * n`` seconds, ``n`` its size (hexes, points, LP non-zeros times iterations), with
constants fitted on the reference 2-core machine (``COSTS``, see :func:`fit_costs`). On that
machine, alone, a work second was about a wall second when they were fitted; the kernels have
got faster since without a re-fit (see below), so a work second is now about half a wall
second there (a bunny optimisation charged its quality kernels 3x, its LPs 2.4x and its energy
kernels 1.6x their wall time; the bunny's four optimisations, 120 work seconds, took 55 s).
On a slower or busier machine the run takes longer and gives the same mesh.

A wall-clock guard remains (``WALL_GUARD`` times the budget, plus ``WALL_SLACK`` seconds) so a
run on a much slower machine still ends; a run it stops says so (``report["wall_guard"]``),
and only such a run depends on the machine (as would an LP solve that took 60 s,
:data:`.maxmin.LP_TIME_LIMIT`; the polish's LPs are bounded by an iteration limit instead).

A consequence: making a kernel faster no longer buys more optimisation within a budget until
``COSTS`` is fitted again (record a run with ``WorkClock(record=True)`` passed as
``optimize_mesh(..., clock=...)``, then :func:`fit_costs` on ``clock.records``; multiply by
wall time / recorded time).

The active clock is a :class:`contextvars.ContextVar`, so the worker thread of the Blender
add-on and nested optimisations (re-cuts) each charge their own clock; code running without a
clock charges nothing.
"""

from __future__ import annotations

import contextlib
import contextvars
import time

import numpy as np

#: kind -> (seconds per call, seconds per unit): a call of size n costs ``a + b * n``. Fitted
#: with :func:`fit_costs` on recorded optimisations on the reference machine (2 cores, numpy
#: 2.4 / scipy 1.17): the kernels on the bunny (22k hexes) and wrench (73k hexes), multiplied
#: by 1.2 (the charged calls took 82% of the wall time: the rest is bookkeeping between them);
#: the polish iterations (assembly + LP solve, size = LP non-zeros x interior-point
#: iterations) on the bunny, holes3 (35k) and sphereInShell (108k) at the authors' counts. A
#: first fit of the LPs growing with the square of that size matched bunny and wrench but
#: charged holes3 and sphereInShell 2-3x their time (their optimisations got half the
#: steps: sphereInShell 0.629 -> 0.615); the linear law is within 25% of the LP time on the
#: four recorded runs, and their total work within 6% of their wall time. The same
#: bunny run took 33 s and 46 s of wall time on two occasions: the machine's own speed varies
#: that much, the work clock does not. Re-fitted for "project" after the closest-point fast
#: path (:mod:`.distance`, sample tree) and the batched vertex-move trials: the same bunny
#: optimisation recorded with the old and the new code on one machine (same calls, same
#: mesh): the projections took 0.26x the time; the new fit, scaled by the old charge / old
#: recorded time of that machine, was (3.1e-3, 1.3e-5) -> (1.1e-3, 6.3e-6). The other kinds'
#: per-call and per-hex fits were unchanged (within the machine's 10% drift). The LP cost
#: scaled by 0.6 in session 24 (was (5.0e-3, 1.4e-7)): the LPs had got faster than the energy
#: kernels since the fit, on two machines alike (charged / wall time: LPs 2.4x, energy 1.6x on
#: the bunny run of the module docstring; 6.6x and 3.8x on four recorded runs of session 24),
#: so they were charged 1.5-1.7 times what the energy kernels were for the same wall time. With
#: 0.6 both tables rose on 12 of 28 rows and fell on none by more than 2e-5 (docs/method-choices.md:
#: "The time budget counts work").
COSTS = {
    "hexes": (3.9e-4, 8.2e-7),  # a quality kernel (SJ, frames, edges, gradients), per hex
    "energy": (1.9e-4, 4.1e-6),  # the energy (+ gradient) kernels, per hex
    "project": (1.1e-3, 6.3e-6),  # closest surface points, per point (re-fitted, see above)
    # one polish iteration, per LP non-zero x iteration; an LP solved in groups of clusters
    # (maxmin.LP_GROUPS) is charged the sum over its groups: their one-thread work, however
    # many threads solve them
    "lp": (3.0e-3, 8.4e-8),
}
#: the wall-clock guard: a run ends once this many times its budget (+ slack) has passed
WALL_GUARD = 4.0
WALL_SLACK = 30.0

_current = contextvars.ContextVar("hexmesh_work_clock", default=None)


class WorkClock:
    """Work seconds charged so far (deterministic) and wall seconds since creation.

    With ``record=True`` every charge also stores ``(kind, n, wall seconds of the call)`` in
    ``records``, to fit ``COSTS``.
    """

    def __init__(self, record=False):
        self.work = 0.0
        self.t0 = time.perf_counter()
        self.records = [] if record else None
        self.by_kind = {k: 0.0 for k in COSTS}

    def charge(self, kind, n):
        a, b = COSTS[kind]
        cost = a + b * float(n)
        self.work += cost
        self.by_kind[kind] += cost

    def wall(self):
        return time.perf_counter() - self.t0


@contextlib.contextmanager
def running(clock: WorkClock):
    """Make ``clock`` the one :func:`charged` and :func:`timed` charge inside the block."""
    token = _current.set(clock)
    try:
        yield clock
    finally:
        _current.reset(token)


def charged(kind, n, seconds):
    """Charge the active clock (if any) for one ``kind`` call of size ``n`` that took ``seconds``
    (kept by a recording clock)."""
    clock = _current.get()
    if clock is not None:
        clock.charge(kind, n)
        if clock.records is not None:
            clock.records.append((kind, float(n), float(seconds)))


@contextlib.contextmanager
def timed(kind, n):
    """:func:`charged` for the call in the block, with its wall time."""
    t0 = time.perf_counter()
    yield
    charged(kind, n, time.perf_counter() - t0)


class Metered:
    """``module`` with its ``(points, hexes, ...)`` functions in ``names`` charged as ``"hexes"``
    by ``len(hexes)`` (the second argument); other attributes pass through unchanged."""

    def __init__(self, module, names):
        self._module = module
        self._names = frozenset(names)

    def __getattr__(self, name):
        attr = getattr(self._module, name)
        if name not in self._names:
            return attr

        def metered(*args, **kwargs):
            with timed("hexes", len(args[1])):
                return attr(*args, **kwargs)

        return metered


def fit_costs(records):
    """Least-squares ``(a, b)`` per kind from ``(kind, n, seconds)`` records, for ``a + b * n``;
    returns kind -> ``(a, b, number of records, their total seconds)``, ``a`` and ``b`` clipped
    at 0."""
    out = {}
    kinds = sorted({r[0] for r in records})
    for kind in kinds:
        n = np.array([r[1] for r in records if r[0] == kind])
        t = np.array([r[2] for r in records if r[0] == kind])
        A = np.stack([np.ones_like(n), n], axis=1)
        (a, b), *_ = np.linalg.lstsq(A, t, rcond=None)
        out[kind] = (max(float(a), 0.0), max(float(b), 0.0), int(n.size), float(t.sum()))
    return out
