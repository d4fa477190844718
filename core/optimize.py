"""Jacobian-controlled optimisation of a hex mesh with a monotone min-SJ guarantee.

:func:`optimize_mesh` moves the nodes of a hex mesh (typically the core mesh of the octree dual
plus the buffer layer whose outer nodes lie on the input surface) to raise the minimum element
scaled Jacobian (Verdict 9-frame definition, :func:`core.quality.scaled_jacobian`), while

* every node flagged in ``surface_nodes`` stays on the surface (each of its candidate positions
  is ``project(candidate)``, the closest surface point);
* nodes flagged in ``fixed`` never move;
* the min SJ never decreases (not even between sweeps); an untangled hex never becomes tangled;
* edge ratios are kept in check (rules below);
* the run always ends, with an explicit stop reason, deterministically.

Units and conventions
---------------------
* ``points`` are in input units (any length unit); every step length is a multiple of the local
  edge length and every energy term is dimensionless, so the result does not depend on the
  unit (scaling the input scales the output, up to rounding).
* ``hexes`` are VTK_HEXAHEDRON ``(H, 8)`` node lists with 8 distinct nodes (see
  :mod:`core.quality` for the node order and the 9 frames).
* "SJ" is the element scaled Jacobian: the minimum over the 9 frames, degenerate frames
  counting as -1. A hex is *inverted* when SJ <= 0 and *tangled* when SJ <=
  ``OptimizeOptions.untangle_sj`` (1e-3).

The safeguard (applied to every change: global step, vertex move, Laplacian move)
--------------------------------------------------------------------------------
A change is kept only if every hex it changes satisfies

* ``SJ_new >= global min SJ`` if the hex is tangled, else ``SJ_new >= min(SJ_old, F)`` with
  ``F = untangle_sj`` while untangling, and afterwards ``F = min SJ of the untangled hexes``
  (so that one hopeless tangled hex does not freeze the rest); the smart Laplacian uses
  ``F = max(target_sj, min SJ)``;
* ``edge ratio_new <= max(edge ratio_old, cap)`` with ``cap = max_edge_ratio`` for global
  steps, ``local_edge_ratio`` for vertex and Laplacian moves, and 4 x ``max_edge_ratio`` for
  every move while untangling (folds often need stretched intermediate shapes).

Hence the global min SJ, and the min SJ of the untangled hexes, are non-decreasing. SJs are
always evaluated with :func:`core.quality.scaled_jacobian`, bit-identical to the report.

Algorithm (compare the authors' fixed-step, never-ending loop, ``docs/algorithm.md`` 6, 10.6)
-----------------------------------------------------------------------------------------
A *sweep* is one step of the driver; ``report["history"]`` holds the min SJ after each.

1. **Global sweeps** (``global_iterations`` L-BFGS iterations each). Preconditioned L-BFGS
   (diagonal ``h_v^2``, h_v = mean edge length around node v: scale-free) over an active
   region, on the dimensionless energy, summed over the hexes touching the region::

       E = sum_f max(0, t - SJ_f)^4                               (t = target_sj + margin)
         + sum_f max(0, untangle_jn - J_f / (s_f h^3))^2           (s_f = 64 centre, else 1)
         + edge_weight * sum_e max(0, |log(l_e / mean l)| - log(edge_spread))^2

   (f: the 9 frames, J_f raw frame Jacobian, h the hex's mean edge length at the start of the
   sweep; e: the 12 edges). The first term raises the worst frames; the second is a
   size-normalised Jacobian ascent on inverted or degenerate frames (where SJ has no useful
   gradient); the third keeps edges from collapsing (SJ is blind to edge lengths). Surface
   nodes get tangential gradients and are projected after every step. Each trial step goes
   through the safeguard by per-node backtracking: the displacement of the nodes of every
   violating hex is divided by 4 (then zeroed: exact revert) until nothing violates; the step
   is kept if E decreased (otherwise the step is shortened, then the memory reset).
   *Untangling first*: while some hex is tangled the region is the tangled hexes plus two
   hex rings; afterwards it is the hexes below ``t`` or with an edge ratio above 4.
2. **Band vertex sweeps** after each global quality sweep, and full **vertex sweeps** once
   the global sweeps have converged (relative decrease of E below 1e-3 per sweep, or
   ``patience`` sweeps without progress): a Gauss-Seidel pass over the movable nodes of the
   hexes below ``t`` (band: below the min + 0.05), batched into independent sets (colour
   classes of the "shares a hex" graph, :func:`core.coloring.independent_sets`): the vertices
   of a class share no hex, so their acceptance tests are exact and simultaneous. Each vertex
   tries the steepest max-min ascent direction (min-norm point of the convex hull of the
   gradients of its worst frames, Freitag-Plassmann, with the step where the first other frame
   catches up) and the gradient of a soft minimum of its frames (per-vertex trust radius), each
   at step factors 2, 1, 0.5, 0.2; tangled vertices use the Jacobian ascent direction. A
   candidate passes the safeguard and must raise the min SJ of the vertex's hexes or lower
   ``sum max(0, t - SJ_f)^2``; the best one (highest local min, then lowest objective) is kept.
   Surface nodes move along tangential directions (normal = away from their non-surface edge
   neighbours) and are projected.
3. **Smart Laplacian** of the outer two layers (surface nodes toward the mean of their surface
   neighbours, projected; core-boundary nodes, i.e. non-surface nodes with a surface edge
   neighbour, toward the mean of their edge neighbours), relaxation 1, 0.5 or 0.25 (largest
   accepted): when untangling ends and every ``smooth_every`` vertex sweeps. It evens out the
   node spacing of the buffer layer.
4. **Max-min polish** (:mod:`core.maxmin`, option ``polish``): from the best state,
   sequential linear programs raise the minimum over all hexes near it at once (the sweeps
   leave many hexes at one floor value, which only a coupled move can lift). The sweeps hand
   over as soon as they slow down (min SJ up by less than ``polish_gain`` over the last
   ``polish_window`` quality sweeps) or when their share of the budget (``1 - polish_share``)
   is spent. Measured (bunny at the authors' count, 22k hexes): the polish reaches the same
   0.5676 from 8 sweeps as from 45, in 26 s instead of 67 s. ``polish_gain`` 0.02 (was
   0.005; a hand-over usually after the 4th sweep of a cycle) leaves more of the final
   stage's budget to its refinements at the low spots: at default density on 13 shared models
   the final min SJ rose by 0.0065 on average (glass2 0.613 -> 0.638, bone 0.629 -> 0.662,
   fertility 0.582 -> 0.610, airplane1 0.597 -> 0.615; eight 0.647 -> 0.632, sphereInShell
   0.662 -> 0.655; 6 up, 7 down, 6 of the 13 within 0.003); 0.05 gave +0.003.
5. **Cycles**: after the polish, while time is left and the last cycle raised the min SJ by
   at least ``cycle_gain``, the sweeps start again from the polished state (they redistribute
   the neighbours of the floor hexes) and hand over to the polish again. Measured at default
   density, 120 s: bunny 0.536 -> 0.543 in 5 cycles, glass2 0.600 -> 0.606 in 4.
6. **Stopping**: min SJ >= ``stop_sj`` (default ``target_sj``) -> ``"target reached"``;
   ``patience`` sweeps without progress (min SJ, or min SJ of the untangled hexes, up by
   ``min_gain``; 0.5% fewer hexes below the target; fewer tangled hexes) in the last phase, or
   a cycle below ``cycle_gain`` -> ``"no progress"``; ``max_sweeps`` -> ``"sweep limit"``; the
   time budget (in work seconds of :mod:`core.workclock`, so a run ended by it is deterministic
   too; polled between L-BFGS trials, colour classes and LP iterations) -> ``"time budget"``;
   ``after_cycle`` returning true after a cycle that would be followed by another ->
   ``"handed over"`` (the final stage's octree refinement at the low spots); ``finish()``
   returning true once the untangling is over (polled where the budget is) -> ``"finished on
   request"``. The best state seen
   (highest min SJ, then highest untangled min, then fewest hexes below target) is returned.
   ``cancel()`` is polled at the same points and raises :class:`~core.errors.CancelledError`.
   ``report["cycles"]`` lists per cycle its sweeps, the min SJ after them and after the
   polish, why the polish stopped, and the elapsed seconds; ``report["polish"]`` sums the polish runs.

Determinism: the only random choice is the colouring priorities, drawn from
``numpy.random.default_rng(seed)``; sorts are stable or on unique keys, so identical inputs
give identical outputs (``project`` must be deterministic too).

Cost: only the active region is evaluated (gathered subsets, blocks of 4096 hexes, about
3-6 us per hex and energy+gradient evaluation), plus full-mesh SJ passes at the start and end.
The kernels use element-wise numpy only: BLAS calls (matmul, dot) leave OpenBLAS worker threads
spinning, which made everything else several times slower on the shared 2-core machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import workclock as _wc
from .coloring import conflict_graph, independent_sets
from .errors import CancelledError
from .global_sweep import UNTANGLE_ER_FACTOR, GlobalSweep
from .hex_kernels import (BLOCK, FRAME_SCALE, INVOLVES, edge_stats, element_sj, local_hexes,
                          metered_quality as _q, min_norm_point, slot_frame_gradients, unit_rows)
from .maxmin import polish_min_sj
from .topology import csr_pairs as _csr, gather_rows as _gather
from .unique import unique

__all__ = [
    "OptimizeOptions",
    "optimize_mesh",
    "STOP_TARGET",
    "STOP_NO_PROGRESS",
    "STOP_SWEEPS",
    "STOP_TIME",
    "STOP_FINISHED",
    "STOP_CANCELLED",
]

STOP_TARGET = "target reached"
STOP_NO_PROGRESS = "no progress"
STOP_SWEEPS = "sweep limit"
STOP_TIME = "time budget"
#: ``finish()`` turned true (the user's "finish now"): the best state so far is returned. Not
#: deterministic: the state depends on when it was asked for
STOP_FINISHED = "finished on request"
STOP_CANCELLED = "cancelled"  # never returned: cancellation raises CancelledError
STOP_HANDED_OVER = "handed over"  # ``after_cycle`` asked to stop: the caller has a better use for the budget


# vertex sweeps
_STEP_FACTORS = np.array([2.0, 1.0, 0.5, 0.2])
_SMOOTH_FACTORS = (1.0, 0.5, 0.25)
_ALPHA0 = 0.1  # initial trust radius, in local edge lengths
_ALPHA_MIN = 1e-5
_ALPHA_MAX = 0.5
_FAIL_SHRINK = 0.1
_ACTIVE_DELTA = 0.01  # frames within this SJ of a vertex's worst one join its max-min set
_MAX_ACTIVE = 16  # max frames per vertex in the min-norm problem (the lowest are kept)
_SOFTMIN_BETA = 40.0
_BAND = 0.05  # after each global quality sweep, vertex moves for hexes within this of the min
#: the vertex-move trials of a colour class are evaluated together up to this many hexes
_TRIAL_GROUP_HEXES = 4 * BLOCK


@dataclass
class OptimizeOptions:
    """Options of :func:`optimize_mesh` (SJ values are 9-frame element scaled Jacobians).

    * ``target_sj``: what the objectives aim at (with ``margin``) and, unless ``stop_sj`` is
      given, where the run stops: as soon as the min SJ reaches it.
    * ``stop_sj``: stop as soon as the min SJ reaches this instead (None: ``target_sj``). Below
      ``target_sj`` it ends the same run sooner: the sweeps and the polish aim as they would
      without it (checked between sweeps and after each polish, as ``target_sj`` is).
    * ``time_budget``: work seconds (:mod:`core.workclock`: counted work, deterministic; 0.15-0.5
      wall seconds each on the 2-core machines measured); when spent, the best state seen is
      returned. A wall-clock guard (``WALL_GUARD`` x budget + ``WALL_SLACK``) still ends a run
      on a very slow machine (``report["wall_guard"]``).
    * ``max_sweeps``: maximum number of sweeps (global and vertex sweeps together).
    * ``patience``: sweeps without progress before switching from global to vertex sweeps, and
      then before stopping (``"no progress"``).
    * ``seed``: seed of the colouring priorities.
    * ``min_gain``: min SJ increase that counts as progress.
    * ``margin``: the objectives aim at ``target_sj + margin`` (a cushion: hexes just above the
      target are raised too and leave room to their neighbours).
    * ``untangle_sj``: hexes with SJ <= this are tangled (handled first).
    * ``untangle_jn``: size-normalised frame Jacobian ``J / h^3`` below which a frame is pushed
      up (a cube corner has 1).
    * ``max_edge_ratio``: no global step may raise a hex's edge ratio above ``max(its previous
      ratio, max_edge_ratio)``; ``local_edge_ratio``: the same for vertex and Laplacian moves
      (they would otherwise stretch the neighbours of the worst hexes); while untangling both
      are ``4 * max_edge_ratio``.
    * ``edge_weight``, ``edge_spread``: weight of the edge-length term of the global energy and
      the ratio (edge / mean edge of its hex, either way) it tolerates freely.
    * ``global_iterations``: L-BFGS iterations per global sweep (0: vertex sweeps only).
    * ``smooth_every``: smart-Laplacian pass of the outer two layers every this many vertex
      sweeps (0: only when untangling ends; needs surface nodes).
    * ``polish``: finish with the max-min LP polish (:mod:`core.maxmin`) from the best state;
      ``polish_share`` of ``time_budget`` is kept for it (the sweeps get the rest), and
      ``polish_edge_ratio`` is its edge-ratio cap (a hex may not exceed ``max(its ratio,
      cap)``).
    * ``polish_window``, ``polish_gain``: with ``polish``, the sweeps hand over to the polish as
      soon as the min SJ rose by less than ``polish_gain`` over the last ``polish_window``
      quality sweeps (0: only at the end of the sweeps' share of the budget or the other
      stopping rules). After the polish, while time is left, the sweeps start again from the
      polished state and hand over to the polish again (a *cycle*), as long as the previous
      cycle raised the min SJ by at least ``cycle_gain``.
    """

    target_sj: float = 0.65
    stop_sj: float | None = None
    time_budget: float = 60.0
    max_sweeps: int = 200
    patience: int = 8
    seed: int = 0
    min_gain: float = 1e-4
    margin: float = 0.05
    untangle_sj: float = 1e-3
    untangle_jn: float = 0.1
    max_edge_ratio: float = 8.0
    local_edge_ratio: float = 4.0
    edge_weight: float = 0.1
    edge_spread: float = 2.0
    global_iterations: int = 10
    smooth_every: int = 3
    polish: bool = True
    polish_share: float = 0.5
    polish_edge_ratio: float = 8.0
    polish_window: int = 3
    polish_gain: float = 0.02
    cycle_gain: float = 1e-3

    @property
    def sweep_share(self) -> float:
        """Fraction of ``time_budget`` (and of the progress bar) for the sweeps; the polish gets the rest."""
        return (1.0 - self.polish_share) if self.polish else 1.0

    def validated(self) -> "OptimizeOptions":
        if not (-1.0 < self.target_sj <= 1.0):
            raise ValueError("target_sj must lie in (-1, 1]")
        if self.stop_sj is not None and not (-1.0 < self.stop_sj <= 1.0):
            raise ValueError("stop_sj must lie in (-1, 1] or be None")
        if not self.time_budget >= 0:
            raise ValueError("time_budget must be >= 0")
        if int(self.max_sweeps) < 0 or int(self.patience) < 1:
            raise ValueError("max_sweeps must be >= 0 and patience >= 1")
        if not (self.margin >= 0 and self.min_gain >= 0 and self.untangle_jn > 0):
            raise ValueError("margin, min_gain must be >= 0 and untangle_jn > 0")
        if not (self.max_edge_ratio >= 1 and self.local_edge_ratio >= 1):
            raise ValueError("max_edge_ratio and local_edge_ratio must be >= 1")
        if not (self.edge_weight >= 0 and self.edge_spread >= 1):
            raise ValueError("edge_weight must be >= 0 and edge_spread >= 1")
        if int(self.global_iterations) < 0 or int(self.smooth_every) < 0:
            raise ValueError("global_iterations and smooth_every must be >= 0")
        if not (0.0 <= self.polish_share < 1.0 and self.polish_edge_ratio >= 1.0):
            raise ValueError("polish_share must lie in [0, 1) and polish_edge_ratio be >= 1")
        if int(self.polish_window) < 0 or not (self.polish_gain >= 0 and self.cycle_gain >= 0):
            raise ValueError("polish_window, polish_gain and cycle_gain must be >= 0")
        return self


# --------------------------------------------------------------------------------------------
# CSR helpers and topology
# --------------------------------------------------------------------------------------------

class _Topology:
    """Static adjacency: vertex->hex, vertex->vertex (hex edges), surface neighbours, layers."""

    def __init__(self, hexes, n_points, surface):
        n_hex = max(len(hexes), 1)
        key = unique(hexes.astype(np.int64).ravel() * n_hex
                        + np.repeat(np.arange(len(hexes), dtype=np.int64), 8))
        self.vh_ptr, self.vh_hex = _csr(key // n_hex, key % n_hex, n_points)
        e = np.sort(hexes[:, _q.HEX_EDGES].reshape(-1, 2).astype(np.int64), axis=1)
        e = e[e[:, 0] != e[:, 1]]
        e = unique(e[:, 0] * n_points + e[:, 1])
        a, b = e // n_points, e % n_points
        self.vv_ptr, self.vv_nbr = _csr(np.r_[a, b], np.r_[b, a], n_points)
        both = surface[a] & surface[b]
        sa, sb = a[both], b[both]
        self.sv_ptr, self.sv_nbr = _csr(np.r_[sa, sb], np.r_[sb, sa], n_points)
        touch = np.zeros(n_points, dtype=bool)
        touch[a[surface[b]]] = True
        touch[b[surface[a]]] = True
        self.layer2 = touch & ~surface  # non-surface nodes with a surface edge neighbour
        self.used = np.bincount(hexes.ravel(), minlength=n_points) > 0

    def hexes_of(self, verts):
        """Sorted unique hexes incident to ``verts``."""
        return unique(_gather(self.vh_ptr, self.vh_hex, verts)[1])


# --------------------------------------------------------------------------------------------
# Vertex batches
# --------------------------------------------------------------------------------------------

class _Batch:
    """One independent set of vertices with their (disjoint) incident hexes."""

    def __init__(self, opt, verts):
        self.verts = verts
        owner, hx, counts = _gather(opt.topo.vh_ptr, opt.topo.vh_hex, verts)
        self.owner, self.hex, self.counts = owner, hx, counts
        self.starts = np.cumsum(counts) - counts
        nodes = opt.hexes[hx]
        self.slot_r, self.slot_c = np.nonzero(nodes == verts[owner][:, None])
        first = unique(self.slot_r, return_index=True)[1]
        self.slot = self.slot_c[first]  # (m,) local index of the moving node in each hex
        self.C0 = opt.P[nodes]
        self.m = len(hx)

    def with_positions(self, cand):
        C = self.C0.copy()
        C[self.slot_r, self.slot_c] = cand[self.owner[self.slot_r]]
        return C

    def vmin(self, per_hex):
        return np.minimum.reduceat(per_hex, self.starts)

    def vsum(self, per_hex):
        return np.add.reduceat(per_hex, self.starts, axis=0)

    def vall(self, per_hex_bool):
        return np.minimum.reduceat(per_hex_bool.astype(np.int8), self.starts) > 0


# --------------------------------------------------------------------------------------------
# The optimiser state
# --------------------------------------------------------------------------------------------

class _Optimizer:
    def __init__(self, points, hexes, surface, project, fixed, options, cancel, clock, sweep_nodes=None,
                 finish=None):
        self.o = options
        self.clock = clock
        self.wall_guard = False
        self.P = points
        self.hexes = hexes
        self.surface = surface
        self.project = project
        self.cancel = cancel
        self.finish = finish
        self.finished = False  # finish() was true once the untangling was over
        self.topo = _Topology(hexes, len(points), surface)
        self.movable = self.topo.used & ~fixed
        # the nodes the quality sweeps move (the band and untangling sweeps and the polish move
        # every movable node)
        self.sweep_movable = self.movable if sweep_nodes is None else self.movable & sweep_nodes
        self.alpha = np.full(len(points), _ALPHA0)
        self.rng = np.random.default_rng(options.seed)
        # the sweeps' share of the time budget (the rest is kept for the max-min polish)
        self.budget = options.time_budget * options.sweep_share
        self.sj = _q.scaled_jacobian(points, hexes) if len(hexes) else np.zeros(0)
        self.t_obj = options.target_sj + options.margin
        self.log_spread = math.log(options.edge_spread)
        self.local_er = min(options.max_edge_ratio, options.local_edge_ratio)
        self.timed_out = False
        self.untangling = False
        self.counts = {"vertex_moves": 0, "smooth_moves": 0, "global_steps": 0,
                       "global_backtracked_nodes": 0, "projections": 0}
        self._smooth_classes = None
        self.sweep_counts = {"global": 0, "vertex": 0, "untangle": 0}
        self._since_smooth = 0  # vertex sweeps since the last smart Laplacian

    # -- utilities ---------------------------------------------------------------------------

    def set_points(self, points):
        """Continue from ``points`` (copied): positions and per-hex SJs are replaced."""
        self.P = np.array(points, dtype=np.float64, copy=True)
        self.sj = _q.scaled_jacobian(self.P, self.hexes) if len(self.hexes) else np.zeros(0)

    def elapsed(self):
        """Work seconds spent (:mod:`.workclock`): the budget's clock, deterministic."""
        return self.clock.work

    def out_of_wall_time(self):
        """True (and remembered) once the wall-clock guard of :mod:`.workclock` has passed."""
        if self.clock.wall() > _wc.WALL_GUARD * self.o.time_budget + _wc.WALL_SLACK:
            self.wall_guard = True
        return self.wall_guard

    def finish_requested(self):
        """True (and remembered) once ``finish()`` is true outside the untangling phase: a run
        asked to finish while hexes are still tangled untangles first (its best state would be
        an inverted mesh)."""
        if not self.finished and self.finish is not None and not self.untangling and self.finish():
            self.finished = True
        return self.finished

    def poll(self):
        """Cancel check (raises) and time check (False once the budget is spent or a finish
        was requested)."""
        if self.cancel is not None and self.cancel():
            raise CancelledError("mesh optimisation cancelled")
        if self.elapsed() > self.budget or self.out_of_wall_time() or self.finish_requested():
            self.timed_out = True
        return not self.timed_out

    def keep_levels(self, sj_old, floor=None):
        """Per-hex lowest SJ a change may leave (the safeguard), given the hexes' current SJ.

        A tangled hex (SJ <= untangle_sj) must stay >= the global min SJ. Any other hex must
        keep ``min(SJ_old, F)``, with ``F = floor`` if given, else ``untangle_sj`` while
        untangling (untangled hexes never become tangled again) and, in the quality phase, the
        min SJ of the untangled hexes (which is therefore non-decreasing, even when a few
        hexes stay tangled).
        """
        tangled = self.sj <= self.o.untangle_sj
        gmin = float(self.sj.min()) if len(self.sj) else 1.0
        if floor is None:
            if self.untangling or tangled.all():
                floor = self.o.untangle_sj
            else:
                floor = float(self.sj[~tangled].min())
        return np.where(sj_old > self.o.untangle_sj, np.minimum(sj_old, max(floor, gmin)), gmin)

    def project_nodes(self, x, on_surface):
        if on_surface.any():
            x = x.copy()
            with _wc.timed("project", int(on_surface.sum())):
                x[on_surface] = np.asarray(self.project(x[on_surface]), dtype=np.float64).reshape(-1, 3)
            self.counts["projections"] += int(on_surface.sum())
        return x

    def _colour(self, verts):
        if len(verts) == 0:
            return []
        owner, hx, _ = _gather(self.topo.vh_ptr, self.topo.vh_hex, verts)
        adj = conflict_graph(owner, hx, len(verts), len(self.hexes))
        return [verts[c] for c in independent_sets(adj, rng=self.rng)]

    def normals(self, verts, points=None):
        """Unit rough normals (k,3) of surface vertices: away from their non-surface neighbours.

        ``points``: node positions to use (default: the current state ``self.P``).
        """
        P = self.P if points is None else points
        owner, nb, _ = _gather(self.topo.vv_ptr, self.topo.vv_nbr, verts)
        w = (~self.surface[nb]).astype(np.float64)
        sw = np.bincount(owner, weights=w, minlength=len(verts))
        mean = np.stack([np.bincount(owner, weights=w * P[nb, k], minlength=len(verts))
                         for k in range(3)], axis=1)
        n = np.zeros((len(verts), 3))
        ok = sw > 0
        n[ok] = P[verts[ok]] - mean[ok] / sw[ok, None]
        return unit_rows(n)

    def active_vertices(self, hex_mask, rings=0, everywhere=False):
        """Movable nodes of the masked hexes, grown by ``rings`` hex rings; only those the
        sweeps may move (``sweep_nodes``) unless ``everywhere``."""
        hx = np.flatnonzero(hex_mask)
        if len(hx) == 0:
            return np.zeros(0, dtype=np.int64)
        v = unique(self.hexes[hx].ravel())
        for _ in range(rings):
            v = unique(self.hexes[self.topo.hexes_of(v)].ravel())
        return v[(self.movable if everywhere else self.sweep_movable)[v]]

    # -- vertex sweeps -----------------------------------------------------------------------

    def _objective(self, fs, jn, untangle_hex):
        """Per-hex objective to minimise: U (untangle-mode hexes) or sum (t - SJ_f)^2."""
        q = (np.maximum(0.0, self.t_obj - fs) ** 2).sum(axis=1)
        if jn is not None:
            u = np.maximum(0.0, self.o.untangle_jn - jn).sum(axis=1)
            q = np.where(untangle_hex, u, q)
        return q

    def _maxmin_directions(self, b, fs, gs, h):
        """Max-min ascent direction ``(n, 3)`` (unit or 0) and predicted step ``(n,)`` (or nan).

        Active set of vertex v: frames that use v, have a non-zero gradient, SJ below the
        objective target and within ``_ACTIVE_DELTA`` of v's worst such frame. Direction: the
        min-norm point of the convex hull of their gradients. Predicted step: where the linear
        model of the first other frame of v meets the rising active ones.
        """
        n = len(b.verts)
        d = np.zeros((n, 3))
        step = np.full(n, np.nan)
        inv = INVOLVES[b.slot] & (np.abs(gs).sum(axis=2) > 0)
        m_inv = b.vmin(np.where(inv, fs, np.inf).min(axis=1))
        act = inv & (fs <= m_inv[b.owner][:, None] + _ACTIVE_DELTA) & (fs < self.t_obj)
        r, f = np.nonzero(act)
        if len(r) == 0:
            return d, step
        own = b.owner[r]
        order = np.lexsort((fs[r, f], own))
        r, f, own = r[order], f[order], own[order]
        first = np.r_[0, np.flatnonzero(own[1:] != own[:-1]) + 1]
        rank = np.arange(len(own)) - np.repeat(first, np.diff(np.r_[first, len(own)]))
        keep = rank < _MAX_ACTIVE
        r, f, own, rank = r[keep], f[keep], own[keep], rank[keep]
        G = np.zeros((n, _MAX_ACTIVE, 3))
        valid = np.zeros((n, _MAX_ACTIVE), dtype=bool)
        G[own, rank] = gs[r, f]
        valid[own, rank] = True
        has = np.flatnonzero(valid.any(axis=1))
        p = min_norm_point(G[has], valid[has])
        pn = np.linalg.norm(p, axis=1)
        gmax = np.sqrt(np.einsum("nkd,nkd->nk", G[has], G[has])).max(axis=1)
        ok = pn > 1e-6 * gmax
        idx = has[ok]
        d[idx] = p[ok] / pn[ok, None]
        rate = np.full(n, np.nan)
        rate[idx] = np.where(valid[idx], np.einsum("nkd,nd->nk", G[idx], d[idx]), np.inf).min(axis=1)
        ri, fi = np.nonzero(inv & ~act)
        sig = np.full(n, np.inf)
        if len(ri):
            oi = b.owner[ri]
            closing = rate[oi] - np.einsum("kd,kd->k", gs[ri, fi], d[oi])
            with np.errstate(divide="ignore", invalid="ignore"):
                cross = np.where(closing > 0, (fs[ri, fi] - m_inv[oi]) / closing, np.inf)
            cross[~np.isfinite(cross)] = np.inf
            np.minimum.at(sig, oi, cross)
        step[idx] = np.clip(sig[idx], 1e-6 * h[idx], _ALPHA_MAX * h[idx])
        return d, step

    def ascent_batch(self, verts):
        """Line-search moves of one independent set; returns the number of moved vertices."""
        b = _Batch(self, verts)
        n = len(verts)
        fs0 = _q.frame_scaled_jacobians(b.C0.reshape(-1, 3), local_hexes(b.m))
        er0, hmean0 = edge_stats(b.C0)
        sj_hex0 = fs0.min(axis=1)
        m0 = b.vmin(sj_hex0)
        untangle_v = m0 <= self.o.untangle_sj
        untangle_hex = untangle_v[b.owner]
        jn0 = self._jn(b.C0, hmean0) if untangle_v.any() else None
        obj0 = b.vsum(self._objective(fs0, jn0, untangle_hex))
        h = b.vsum(hmean0) / b.counts
        gs = np.empty((b.m, 9, 3))
        gj = np.empty((b.m, 9, 3))
        for s in range(0, b.m, BLOCK):
            sl = slice(s, min(s + BLOCK, b.m))
            gs[sl], gj[sl] = slot_frame_gradients(b.C0[sl], b.slot[sl])
        x0 = self.P[verts]
        on_s = self.surface[verts]
        if on_s.any():  # surface nodes: gradients on the tangent plane
            nrm = np.zeros((n, 3))
            nrm[on_s] = self.normals(verts[on_s])
            nh = nrm[b.owner][:, None, :]
            gs = gs - np.einsum("mfd,mfd->mf", gs, nh)[:, :, None] * nh
            gj = gj - np.einsum("mfd,mfd->mf", gj, nh)[:, :, None] * nh
        alpha = self.alpha[verts]
        quality_v = ~untangle_v
        dirs = []  # (unit direction (n, 3) or 0, base step (n,) in input units)
        if jn0 is not None:  # untangle mode: Jacobian ascent on the offending frames
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                wu = (jn0 < self.o.untangle_jn) / (hmean0[:, None] ** 3 * FRAME_SCALE[None, :])
            wu[~np.isfinite(wu) | ~untangle_hex[:, None]] = 0.0
            du = unit_rows(b.vsum(np.einsum("mf,mfd->md", wu, gj)))
            du[quality_v] = 0.0
            dirs.append((du, alpha * h))
        # max-min direction with its predicted step (fallback: -grad of the objective)
        d, step = self._maxmin_directions(b, fs0, gs, h)
        fb = ~np.isfinite(step)
        if fb.any():
            wq = 2.0 * np.maximum(0.0, self.t_obj - fs0)
            d[fb] = unit_rows(b.vsum(np.einsum("mf,mfd->md", wq, gs)))[fb]
        d[~quality_v] = 0.0
        dirs.append((d, np.where(fb, alpha * h, step)))
        # soft minimum of v's frames below the objective target, trust-radius step
        inv = INVOLVES[b.slot]
        m_inv = b.vmin(np.where(inv, fs0, np.inf).min(axis=1))
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):
            w = np.exp(-_SOFTMIN_BETA * (fs0 - m_inv[b.owner][:, None]))
        w[~inv | (fs0 >= self.t_obj) | ~np.isfinite(w)] = 0.0
        ds = unit_rows(b.vsum(np.einsum("mf,mfd->md", w, gs)))
        ds[~quality_v] = 0.0
        dirs.append((ds, alpha * h))

        keep = self.keep_levels(sj_hex0)
        er_cap = np.maximum(er0, UNTANGLE_ER_FACTOR * self.o.max_edge_ratio if self.untangling
                            else self.local_er)
        best_f = np.full(n, -1.0)  # accepted relative step (step / h), -1 = none
        best_m = np.full(n, -np.inf)
        best_obj = np.full(n, np.inf)
        best_x = x0.copy()
        best_sj = sj_hex0.copy()
        for ok, step, cand, fs, er, jn in self._trials(b, x0, on_s, dirs, jn0 is not None):
            sjh = fs.min(axis=1)
            mk = b.vmin(sjh)
            objk = b.vsum(self._objective(fs, jn, untangle_hex))
            acc = (ok & np.isfinite(cand).all(axis=1) & b.vall((sjh >= keep) & (er <= er_cap))
                   & ((mk > m0) | (objk < obj0)))
            better_q = (mk > best_m) | ((mk == best_m) & (objk < best_obj))
            better_u = (objk < best_obj) | ((objk == best_obj) & (mk > best_m))
            take = acc & np.where(untangle_v, better_u, better_q)
            if take.any():
                best_f[take] = (step / h)[take]
                best_m[take] = mk[take]
                best_obj[take] = objk[take]
                best_x[take] = cand[take]
                th = take[b.owner]
                best_sj[th] = sjh[th]
        moved = best_f >= 0
        if moved.any():
            self.P[verts[moved]] = best_x[moved]
            hm = moved[b.owner]
            self.sj[b.hex[hm]] = best_sj[hm]
            self.counts["vertex_moves"] += int(moved.sum())
        # trust radius: twice the accepted relative step, or shrunk after a failure
        new_alpha = np.where(moved, 2.0 * best_f, alpha * _FAIL_SHRINK)
        self.alpha[verts] = np.clip(new_alpha, _ALPHA_MIN, _ALPHA_MAX)
        return int(moved.sum())

    def _trials(self, b, x0, on_s, dirs, want_jn):
        """The candidate positions of :meth:`ascent_batch`, in its order (direction by direction,
        step factor by step factor), each as ``(moving mask (n,), step (n,) in input units,
        positions (n, 3), frame SJs (m, 9), edge ratios (m,), normalised Jacobians (m, 9) or
        None)``, m the batch's hexes.

        The candidates do not depend on each other, so they are projected and evaluated
        together, in groups of at most ``_TRIAL_GROUP_HEXES`` hexes: the same values as one at
        a time (every kernel is per point or per hex), with one call of each kernel per group
        instead of per candidate (a colour class of a few vertices costs mostly the calls).
        """
        n = len(x0)
        tries = []
        for d, base in dirs:
            ok = np.any(d != 0, axis=1)
            if ok.any():
                tries += [(ok, base * factor, x0 + (base * factor)[:, None] * d) for factor in _STEP_FACTORS]
        group = max(1, _TRIAL_GROUP_HEXES // max(b.m, 1))
        for g in range(0, len(tries), group):
            part = tries[g:g + group]
            k = len(part)
            cand = self.project_nodes(np.concatenate([x for _, _, x in part]),
                                 np.concatenate([on_s & ok for ok, _, _ in part]))
            C = np.concatenate([b.with_positions(cand[i * n:(i + 1) * n]) for i in range(k)])
            fs = _q.frame_scaled_jacobians(C.reshape(-1, 3), local_hexes(len(C)))
            er, hm = edge_stats(C)
            jn = self._jn(C, hm) if want_jn else None
            for i, (ok, step, _) in enumerate(part):
                h = slice(i * b.m, (i + 1) * b.m)
                yield ok, step, cand[i * n:(i + 1) * n], fs[h], er[h], None if jn is None else jn[h]

    def _jn(self, C, hmean):
        """Frame Jacobians ``(m, 9)`` divided by ``(h * [4 for the centre])^3``; -1 if undefined."""
        jac = _q.frame_jacobians(C.reshape(-1, 3), local_hexes(len(C)))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            jn = jac / (hmean[:, None] ** 3 * FRAME_SCALE[None, :])
        jn[~np.isfinite(jn)] = -1.0
        return jn

    def vertex_sweep(self, untangling, band=None):
        """One Gauss-Seidel pass, colour class by colour class, over the active vertices.

        Active: nodes of the tangled hexes (untangling), else of the hexes below the objective
        target, or only below ``min SJ of the untangled hexes + band`` if ``band`` is given.
        """
        if untangling:
            mask = self.sj <= self.o.untangle_sj
        else:
            limit = self.t_obj
            if band is not None:
                ok = self.sj > self.o.untangle_sj
                limit = min(limit, (float(self.sj[ok].min()) if ok.any() else 0.0) + band)
            mask = self.sj < limit
        moved = 0
        for cls in self._colour(self.active_vertices(mask, everywhere=untangling or band is not None)):
            if not self.poll():
                break
            moved += self.ascent_batch(cls)
        return moved

    # -- smart Laplacian ---------------------------------------------------------------------

    def smooth_batch(self, verts, floor):
        b = _Batch(self, verts)
        n = len(verts)
        sj_hex0 = self.sj[b.hex]
        er0, _ = edge_stats(b.C0)
        x0 = self.P[verts]
        on_s = self.surface[verts]
        # target means: surface nodes over surface neighbours, others over all edge neighbours
        mean = x0.copy()
        for sel, ptr, nbr in ((on_s, self.topo.sv_ptr, self.topo.sv_nbr),
                              (~on_s, self.topo.vv_ptr, self.topo.vv_nbr)):
            if not sel.any():
                continue
            rows = verts[sel]
            owner, nb, counts = _gather(ptr, nbr, rows)
            ok = counts > 0
            sums = np.stack([np.bincount(owner, weights=self.P[nb, k], minlength=len(rows))
                             for k in range(3)], axis=1)
            mm = x0[sel].copy()
            mm[ok] = sums[ok] / counts[ok, None]
            mean[sel] = mm
        keep = self.keep_levels(sj_hex0, floor)
        er_cap = np.maximum(er0, self.local_er)
        done = np.zeros(n, dtype=bool)
        best_x = x0.copy()
        best_sj = sj_hex0.copy()
        for rho in _SMOOTH_FACTORS:
            cand = self.project_nodes(x0 + rho * (mean - x0), on_s & ~done)
            C = b.with_positions(cand)
            sjh = element_sj(C)
            er, _ = edge_stats(C)
            acc = (b.vall((sjh >= keep) & (er <= er_cap)) & np.isfinite(cand).all(axis=1) & ~done
                   & np.any(cand != x0, axis=1))
            if acc.any():
                best_x[acc] = cand[acc]
                th = acc[b.owner]
                best_sj[th] = sjh[th]
                done |= acc
        if done.any():
            self.P[verts[done]] = best_x[done]
            hm = done[b.owner]
            self.sj[b.hex[hm]] = best_sj[hm]
            self.counts["smooth_moves"] += int(done.sum())
        return int(done.sum())

    def sweep(self, phase, global_phase):
        """One sweep of ``phase`` ("untangle" or "quality"); returns ``(kind, converged)``.

        ``global_phase``: an L-BFGS global sweep (plus a band vertex sweep in the quality
        phase), ``converged`` telling whether the global sweeps have converged; otherwise a
        full vertex sweep, with the smart Laplacian every ``smooth_every`` of them in the
        quality phase. Counts go to ``sweep_counts``.
        """
        o = self.o
        converged = False
        if global_phase:
            glob = GlobalSweep(self, untangling=(phase == "untangle"))
            glob.run(int(o.global_iterations))
            converged = glob.converged
            kind = "global"
            self.sweep_counts["global"] += 1
            if phase == "quality" and not self.timed_out:  # and push the worst hexes up
                self.vertex_sweep(untangling=False, band=_BAND)
                kind = "global+band"
        else:
            self.vertex_sweep(untangling=(phase == "untangle"))
            kind = "vertex"
            self.sweep_counts["vertex"] += 1
            self._since_smooth += 1
            if (phase == "quality" and o.smooth_every and self._since_smooth >= o.smooth_every
                    and not self.timed_out):
                self.smooth_sweep()
                self._since_smooth = 0
        if phase == "untangle":
            self.sweep_counts["untangle"] += 1
        return kind, converged

    def smooth_sweep(self):
        """One smart-Laplacian pass: core-boundary layer first, then the surface layer."""
        if not self.surface.any():
            return 0
        if self._smooth_classes is None:
            cls = []
            for layer in (self.topo.layer2, self.surface):
                cls += self._colour(np.flatnonzero(layer & self.sweep_movable))
            self._smooth_classes = cls
        floor = max(self.o.target_sj, float(self.sj.min()))
        moved = 0
        for cls in self._smooth_classes:
            if not self.poll():
                break
            moved += self.smooth_batch(cls, floor)
        return moved


# --------------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------------

def _merge_polish_reports(reports):
    """One report for all the polish runs of the cycles (None if there was none): counts and
    seconds summed, ``min_sj_before`` of the first run, ``min_sj_after`` and ``stop_reason`` of
    the last, ``max_clusters`` the largest; ``runs`` is their number."""
    if not reports:
        return None
    merged = {k: sum(r[k] for r in reports)
              for k in ("iterations", "accepted", "accepted_shortened", "rejected_min", "rejected_edge_ratio",
                        "lp_failures")}
    merged.update(max_clusters=max(r["max_clusters"] for r in reports),
                  max_lp_clusters=max(r["max_lp_clusters"] for r in reports),
                  min_sj_before=reports[0]["min_sj_before"], min_sj_after=reports[-1]["min_sj_after"],
                  seconds=round(sum(r["seconds"] for r in reports), 4),
                  stop_reason=reports[-1]["stop_reason"], runs=len(reports))
    return merged


def _as_mask(x, n, name):
    if x is None:
        return np.zeros(n, dtype=bool)
    m = np.asarray(x, dtype=bool).reshape(-1)
    if m.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {m.shape}")
    return m


def optimize_mesh(points, hexes, surface_nodes=None, project=None, options=None, fixed=None,
                  progress=None, cancel=None, clock=None, after_cycle=None, sweep_nodes=None, finish=None):
    """Raise the min scaled Jacobian of a hex mesh; returns ``(new_points, report)``.

    Parameters
    ----------
    points : (V, 3) float array, input units (not modified).
    hexes : (H, 8) int array, VTK_HEXAHEDRON order, 8 distinct nodes per hex.
    surface_nodes : (V,) bool, nodes that must stay on the surface (assumed to lie on it
        initially; every accepted move puts them at ``project(candidate)``). ``None``: none.
    project : callable ``(n, 3) float -> (n, 3) float`` returning the closest points ON the
        surface (input units). Must be deterministic. If ``None``, surface nodes stay fixed.
    options : :class:`OptimizeOptions` (defaults if ``None``).
    fixed : (V,) bool, nodes that never move (``None``: none).
    progress : optional ``callable(fraction in [0, 1], message)``, called after every sweep.
    clock : optional :class:`~core.workclock.WorkClock` to charge (default: a new one); the
        time budget is in its work seconds (deterministic), see :mod:`core.workclock`.
    cancel : optional ``callable() -> bool``, polled before every sweep, L-BFGS iteration and
        colour class; when it returns true :class:`~core.errors.CancelledError` is raised and
        nothing is returned.
    after_cycle : optional ``callable(points, work_seconds) -> bool``, called with the best
        state and the work seconds spent so far after every polish cycle that would be
        followed by another one; true ends the run with
        ``"handed over"`` (the final stage then refines the octree at the low spots, which
        further cycles cannot change, see :mod:`core.spot_refinement`).
    sweep_nodes : (V,) bool or None: the quality phase's global, full vertex and Laplacian
        sweeps move only these nodes (a warm start whose changes are local); the band vertex
        sweeps, the untangling sweeps and the polish still move every movable node.
        ``None``: all.
    finish : optional ``callable() -> bool`` ("finish now"), polled where the time budget is
        once the untangling phase is over; when true the run ends as if its budget were spent
        and returns the best state so far with stop reason ``"finished on request"`` (then
        ``finish`` may stay true: it is not called again).

    Returns
    -------
    new_points : (V, 3) float64, the best state seen (highest min SJ, then fewest hexes below
        ``target_sj``); unused and fixed nodes are unchanged.
    report : JSON-safe dict: ``stop_reason`` (``"target reached"``, ``"no progress"``,
        ``"sweep limit"``, ``"time budget"``, ``"handed over"`` or ``"finished on request"``), ``sweeps``, ``global_sweeps``,
        ``vertex_sweeps``, ``untangle_sweeps``, ``seconds`` (work seconds, :mod:`core.workclock`),
        ``wall_seconds``, ``wall_guard``, ``work_seconds_by_kind``, ``min_sj_before``/``after``,
        ``n_inverted_before``/``after`` (SJ <= 0), ``n_below_target_before``/``after``,
        ``max_edge_ratio_before``/``after``, ``target_sj``, ``counts`` (moves, global steps,
        projections), ``history`` (min SJ after each sweep, non-decreasing),
        ``history_below_target`` and ``history_phase`` (phase of each sweep).
    """
    o = (options or OptimizeOptions()).validated()
    P = np.array(points, dtype=np.float64, copy=True)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points must have shape (V, 3), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError("points must be finite")
    hx = np.asarray(hexes)
    if hx.size == 0:
        hx = np.zeros((0, 8), dtype=np.int64)
    if hx.ndim != 2 or hx.shape[1] != 8 or not np.issubdtype(hx.dtype, np.integer):
        raise ValueError(f"hexes must be an (H, 8) integer array, got {hx.shape} {hx.dtype}")
    hx = hx.astype(np.int64)
    if len(hx) and (hx.min() < 0 or hx.max() >= len(P)):
        raise ValueError("hex node indices out of range")
    n = len(P)
    surface = _as_mask(surface_nodes, n, "surface_nodes")
    fix = _as_mask(fixed, n, "fixed")
    region = None if sweep_nodes is None else _as_mask(sweep_nodes, n, "sweep_nodes")
    if project is None:
        fix = fix | surface  # nothing could keep them on the surface: leave them in place
    if cancel is not None and cancel():
        raise CancelledError("mesh optimisation cancelled")

    clock = clock if clock is not None else _wc.WorkClock()
    with _wc.running(clock):
        return _optimize(P, hx, surface, project, fix, o, progress, cancel, clock, after_cycle, region, finish)


def _optimize(P, hx, surface, project, fix, o, progress, cancel, clock, after_cycle=None, sweep_nodes=None,
              finish=None):
    """The driver of :func:`optimize_mesh` (inputs validated, ``clock`` active)."""
    opt = _Optimizer(P, hx, surface, project, fix, o, cancel, clock, sweep_nodes, finish)
    target = o.target_sj
    stop_at = target if o.stop_sj is None else float(o.stop_sj)

    def state():
        """(global min SJ, min SJ of the untangled hexes, # below target, # tangled)."""
        if not len(opt.sj):
            return 1.0, 1.0, 0, 0
        ok = opt.sj > o.untangle_sj
        return (float(opt.sj.min()), float(opt.sj[ok].min()) if ok.any() else float(opt.sj.min()),
                int(np.count_nonzero(opt.sj < target)), int(np.count_nonzero(~ok)))

    def key(st):  # the order of "better states"
        return st[0], st[1], -st[2]

    def edge_ratio_max(pts):
        er = _q.edge_ratio(pts, hx) if len(hx) else np.zeros(0)
        er = er[np.isfinite(er)]
        return float(er.max()) if len(er) else None

    st0 = state()
    min0, below0 = st0[0], st0[2]
    # progress: the sweeps fill [0, sweep_share], the polish the rest
    sweep_share = o.sweep_share
    report = {
        "target_sj": float(target),
        "stop_sj": stop_at,
        "min_sj_before": min0,
        "n_inverted_before": int(np.count_nonzero(opt.sj <= 0)),
        "n_below_target_before": below0,
        "max_edge_ratio_before": edge_ratio_max(P),
    }
    history, history_valid, history_below, history_phase = [], [], [], []
    best = st0
    best_P = P.copy()
    phase = "untangle" if np.any(opt.sj <= o.untangle_sj) else "quality"
    opt.untangling = phase == "untangle"
    sweeps = 0
    cycles, polish_reports = [], []

    def spent():  # fraction of the time budget used, for the progress bar (1.0 only when done)
        return min(0.99, opt.elapsed() / max(o.time_budget, 1e-9))

    stop = STOP_TARGET if min0 >= stop_at else None
    while stop is None:  # cycles: sweeps, then the max-min polish from the best state
        cycle_start = best[0]
        cycle_sweeps = 0
        ref = state()  # state at the last progress
        stall = 0
        global_done = o.global_iterations == 0
        quality_history = []  # min SJ after each quality-phase sweep of this cycle
        while stop is None:
            if sweeps >= o.max_sweeps:
                stop = STOP_SWEEPS
                break
            if not opt.poll():
                stop = STOP_TIME
                break
            kind, converged = opt.sweep(phase, global_phase=not global_done)
            global_done = global_done or converged
            sweeps += 1
            cycle_sweeps += 1
            st = state()
            mn, below = st[0], st[2]
            history.append(mn)
            history_valid.append(st[1])
            history_below.append(below)
            history_phase.append(f"{phase}-{kind}")
            if key(st) > key(best):
                best, best_P = st, opt.P.copy()
            if progress is not None:
                frac = sweeps / max(o.max_sweeps, 1)
                if stop_at > min0:
                    frac = max(frac, (mn - min0) / (stop_at - min0))
                # the sweeps fill [0, sweep_share] (or the share of the time budget spent)
                progress(max(sweep_share * min(1.0, float(frac)), spent()),
                         f"sweep {sweeps} ({phase}, {kind}): min SJ {mn:.4f} "
                         f"(untangled {st[1]:.4f}, {st[3]} tangled), {below} below {target:g}")
            if opt.timed_out:
                stop = STOP_TIME
                break
            if mn >= stop_at:
                stop = STOP_TARGET
                break
            if phase == "quality":
                quality_history.append(mn)
                w = int(o.polish_window)
                if (o.polish and w and len(quality_history) > w
                        and quality_history[-1] - quality_history[-1 - w] < o.polish_gain):
                    stop = STOP_NO_PROGRESS  # the sweeps slowed down: the polish does better now
                    break
            if (st[0] >= ref[0] + o.min_gain or st[1] >= ref[1] + o.min_gain or st[3] < ref[3]
                    or below <= ref[2] - max(1, int(0.005 * ref[2]))):
                ref = tuple(max(x, y) if i < 2 else min(x, y) for i, (x, y) in enumerate(zip(st, ref)))
                stall = 0
            else:
                stall += 1
            if not global_done and stall >= o.patience:  # the global sweeps stalled: go local
                global_done = True
                stall = 0
            if phase == "untangle":
                tangled = bool(np.any(opt.sj <= o.untangle_sj))
                if not tangled or stall >= o.patience:
                    # untangling is over (or stuck): smooth the outer layers, then the quality phase
                    phase = "quality"
                    opt.untangling = False
                    opt.smooth_sweep()
                    global_done = o.global_iterations == 0
                    stall = 0
                    ref = state()
            elif stall >= o.patience:
                stop = STOP_NO_PROGRESS
                break
        swept = best[0]
        if key(best) > key(state()):  # continue from the best state
            opt.set_points(best_P)
        if opt.finished or not (o.polish and stop != STOP_TARGET and len(hx) and opt.sj.min() > o.untangle_sj):
            break
        if progress is not None:
            progress(max(sweep_share, spent()), f"max-min polish from min SJ {float(opt.sj.min()):.4f}")
        polished, pr = polish_min_sj(
            opt.P, hx, opt.movable, surface, project,
            lambda pts, verts: opt.normals(verts, pts),
            edge_ratio_cap=o.polish_edge_ratio,
            deadline=lambda: opt.elapsed() > o.time_budget or opt.out_of_wall_time() or opt.finish_requested(),
            cancel=cancel,
        )
        polish_reports.append(pr)
        opt.set_points(polished)
        st = state()
        if key(st) > key(best):
            best, best_P = st, opt.P.copy()
        cycles.append({"sweeps": int(cycle_sweeps), "min_sj_after_sweeps": float(swept),
                       "min_sj_after_polish": float(best[0]), "polish_stop": pr["stop_reason"],
                       "seconds": round(opt.elapsed(), 4)})
        if best[0] >= stop_at:
            stop = STOP_TARGET
        elif pr["stop_reason"] == "time budget" or opt.elapsed() >= o.time_budget:
            stop = STOP_TIME
        elif best[0] < cycle_start + o.cycle_gain or sweeps >= o.max_sweeps:
            stop = STOP_NO_PROGRESS if sweeps < o.max_sweeps else STOP_SWEEPS
        elif after_cycle is not None and after_cycle(best_P, opt.elapsed()):
            stop = STOP_HANDED_OVER
        else:  # time left and the cycle paid off: sweep again from the polished state
            stop = None
            opt.budget = opt.elapsed() + sweep_share * (o.time_budget - opt.elapsed())
            opt.timed_out = False

    if opt.finished and stop != STOP_TARGET:
        stop = STOP_FINISHED
    if key(best) > key(state()):
        opt.set_points(best_P)
    final_P, sj_final = opt.P, opt.sj
    polish_report = _merge_polish_reports(polish_reports)
    report.update({
        "stop_reason": stop,
        "sweeps": int(sweeps),
        "global_sweeps": int(opt.sweep_counts["global"]),
        "vertex_sweeps": int(opt.sweep_counts["vertex"]),
        "untangle_sweeps": int(opt.sweep_counts["untangle"]),
        "seconds": round(opt.elapsed(), 4),
        "wall_seconds": round(clock.wall(), 4),
        "wall_guard": bool(opt.wall_guard),
        "work_seconds_by_kind": {k: round(v, 4) for k, v in clock.by_kind.items()},
        "min_sj_after": float(sj_final.min()) if len(sj_final) else 1.0,
        "n_inverted_after": int(np.count_nonzero(sj_final <= 0)),
        "n_below_target_after": int(np.count_nonzero(sj_final < target)),
        "max_edge_ratio_after": edge_ratio_max(final_P),
        "counts": {k: int(v) for k, v in opt.counts.items()},
        "min_sj_untangled_after": float(sj_final[sj_final > o.untangle_sj].min())
        if np.any(sj_final > o.untangle_sj) else None,
        "history": [float(x) for x in history],
        "history_untangled": [float(x) for x in history_valid],
        "history_below_target": [int(x) for x in history_below],
        "history_phase": history_phase,
        "polish": polish_report,
        "cycles": cycles,
    })
    if progress is not None:
        progress(1.0, f"optimisation: {stop}, min SJ {report['min_sj_after']:.4f}")
    return final_P, report
