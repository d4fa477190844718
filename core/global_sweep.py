"""The global sweeps of the mesh optimiser (:mod:`.optimize`): preconditioned L-BFGS on the
smooth energy (:func:`.hex_kernels.energy_terms`) over an active region, every trial step
passed through the safeguard by per-node backtracking (see the :mod:`.optimize` docstring,
step 1). Points in input units; step lengths relative to the local edge length.
"""

from __future__ import annotations

import math
import time

import numpy as np

from . import workclock as _wc
from .hex_kernels import BLOCK, edge_stats, element_sj, energy_terms, metered_quality as _q
from .parallel import block_slices, imap_blocks
from .topology import csr_pairs as _csr, gather_rows as _gather
from .unique import unique
from .untangle import dot_1d as _dot  # without BLAS (see the kernels' note)

_LBFGS_MEMORY = 8
_FIRST_REL_STEP = 0.05  # first L-BFGS step: largest node displacement / local edge length
_MAX_REL_STEP = 0.3  # cap of any L-BFGS step, same unit
_LINE_TRIES = 6
_LINE_SHRINK = 0.25
_REVERT_ROUNDS = 40
_MIN_REL_MOVE = 1e-3  # nodes whose step is below this fraction of the largest one stay put
_BACKTRACK = 0.25  # per-node displacement factor applied around a hex that violates the safeguard
_BACKTRACK_MIN = 0.05  # below this factor the node is reverted exactly
_GLOBAL_MIN_DECREASE = 1e-3  # relative energy decrease per sweep below which it has converged
UNTANGLE_ER_FACTOR = 4.0  # edge-ratio cap while untangling, times max_edge_ratio
_ER_ACTIVE = 4.0  # hexes with a larger edge ratio join the global quality region


class GlobalSweep:
    """L-BFGS on the smooth energy over an active region (see :mod:`.optimize`, step 1).

    The region is frozen for the lifetime of the object: active nodes ``act`` (global ids,
    movable), the hexes touching them ``E``, their local node set and reference lengths.
    ``opt`` is the optimiser's state (``core.optimize._Optimizer``: points ``P``, per-hex ``sj``,
    options ``o``, topology, the safeguard's ``keep_levels``, ``project_nodes``, ``poll``); the
    accepted steps are written into it.
    """

    def __init__(self, opt, untangling):
        self.opt = opt
        o = opt.o
        if untangling:
            act = opt.active_vertices(opt.sj <= o.untangle_sj, rings=2, everywhere=True)
            self.er_cap = UNTANGLE_ER_FACTOR * o.max_edge_ratio
        else:
            mask = opt.sj < opt.t_obj
            if np.isfinite(o.max_edge_ratio):  # also shorten the edges of stretched hexes
                mask |= _q.edge_ratio(opt.P, opt.hexes) > _ER_ACTIVE
            act = opt.active_vertices(mask)
            self.er_cap = o.max_edge_ratio
        self.E = opt.topo.hexes_of(act) if len(act) else np.zeros(0, dtype=np.int64)
        nodes, inverse = unique(opt.hexes[self.E].ravel(), return_inverse=True)
        self.nodes = nodes
        self.Hl = inverse.reshape(-1, 8)
        self.HlT = np.ascontiguousarray(self.Hl.T)  # (8, hexes)
        self.act = np.searchsorted(nodes, act)  # local ids of the active nodes
        self.n_act = len(act)
        self.on_s = opt.surface[act]
        self.surf_local = np.zeros(len(nodes), dtype=bool)
        self.surf_local[self.act[self.on_s]] = True
        # local node -> local hex CSR (for re-evaluating hexes around reverted nodes)
        self.nh_ptr, self.nh_hex = _csr(self.Hl.ravel(), np.repeat(np.arange(len(self.E)), 8), len(nodes))
        # per energy block: its local nodes and the block's node slots numbered over them (the
        # gradient is summed per block in the worker thread, then added to the region's)
        self.block_nodes = []
        for sl in block_slices(len(self.E), BLOCK):
            bn, binv = unique(self.Hl[sl].ravel(), return_inverse=True)
            self.block_nodes.append((bn, binv))
        X = opt.P[nodes]
        _, self.href = edge_stats(X, self.Hl) if len(self.E) else (None, np.zeros(0))
        # per active node: mean reference length of its hexes (the preconditioner's scale)
        flat = self.Hl.ravel()
        hw = np.repeat(self.href, 8)
        hs = np.bincount(flat, weights=hw, minlength=len(nodes))
        hc = np.bincount(flat, minlength=len(nodes))
        self.h = (hs / np.maximum(hc, 1))[self.act]
        self.normals = opt.normals(act[self.on_s]) if self.on_s.any() else np.zeros((0, 3))
        self.S, self.Y = [], []
        self.first = True
        self.converged = self.n_act == 0

    # energy and gradient of the region at local positions X (k, 3)
    def energy(self, X, want_grad=True):
        o = self.opt.o
        e = np.empty(len(self.E))
        n_nodes = len(self.nodes)
        XT = np.ascontiguousarray(X.T)  # (3, k): a block's gather is then component-major

        def block(sl):  # in a worker thread: no clock charges here (see core.parallel)
            t0 = time.perf_counter()
            eb, gb = energy_terms(XT[:, self.HlT[:, sl]], self.href[sl], self.opt.t_obj, o.untangle_jn,
                                   self.opt.log_spread, o.edge_weight, want_grad)
            e[sl] = eb
            local = None
            if want_grad:  # the block's gradient summed over its own nodes (in slot order)
                bn, binv = self.block_nodes[sl.start // BLOCK]
                local = np.stack([np.bincount(binv, weights=gb[:, :, k].ravel(), minlength=len(bn))
                                  for k in range(3)], axis=1)
            return local, time.perf_counter() - t0

        g = np.zeros((n_nodes, 3)) if want_grad else None
        # blocks in order, a few computed ahead; each block's sums are added here in block
        # order (the same additions as one node-sized bincount per block, bit for bit)
        for sl, (local, seconds) in imap_blocks(block, len(self.E), BLOCK):
            _wc.charged("energy", sl.stop - sl.start, seconds)  # in block order, as one thread did
            if want_grad:
                g[self.block_nodes[sl.start // BLOCK][0]] += local
        if not want_grad:
            return float(e.sum()), None
        ga = g[self.act]
        if self.on_s.any():
            gs = ga[self.on_s]
            ga[self.on_s] = gs - np.einsum("nd,nd->n", gs, self.normals)[:, None] * self.normals
        ga[~np.isfinite(ga)] = 0.0
        return float(e.sum()), ga

    def _direction(self, g):
        """Two-loop L-BFGS direction with the diagonal preconditioner h^2 (scale-free)."""
        M = np.repeat(self.h ** 2, 3)
        q = g.ravel().copy()
        alphas = []
        for s, y in zip(reversed(self.S), reversed(self.Y)):
            a = _dot(s, q) / _dot(y, s)
            alphas.append(a)
            q -= a * y
        if self.S:
            s, y = self.S[-1], self.Y[-1]
            gamma = _dot(s, y) / _dot(y, M * y)
        else:
            gamma = 1.0
        r = gamma * M * q
        for (s, y), a in zip(zip(self.S, self.Y), reversed(alphas)):
            b = _dot(y, r) / _dot(y, s)
            r += s * (a - b)
        d = -r.reshape(-1, 3)
        if self.on_s.any():
            ds = d[self.on_s]
            d[self.on_s] = ds - np.einsum("nd,nd->n", ds, self.normals)[:, None] * self.normals
        return d

    def _trial(self, X, D, sj_old, er_old):
        """Positions ``X + D`` (surface nodes projected) passed through the safeguard.

        The nodes of every violating hex get their displacement scaled by 1/4 (then zeroed,
        i.e. reverted exactly) until no hex violates. Returns ``(Xt, sj, er, n_backtracked)``.
        """
        opt = self.opt
        keep = opt.keep_levels(sj_old)
        cap = np.maximum(er_old, self.er_cap)
        mu = np.ones(len(X))

        def place(idx):
            x = X[idx] + mu[idx, None] * D[idx]
            return opt.project_nodes(x, self.surf_local[idx] & (mu[idx] > 0))

        moving = np.flatnonzero(np.any(D != 0, axis=1))
        Xt = X.copy()
        Xt[moving] = place(moving)
        sj = element_sj(Xt, self.Hl)
        er, _ = edge_stats(Xt, self.Hl)
        touched = 0
        for _ in range(_REVERT_ROUNDS):
            bad = ~((sj >= keep) & (er <= cap))
            if not bad.any():
                return Xt, sj, er, touched
            rev = unique(self.Hl[bad].ravel())
            rev = rev[mu[rev] > 0]
            if len(rev) == 0:  # cannot happen: unmoved hexes satisfy the safeguard
                break
            mu[rev] = np.where(mu[rev] > _BACKTRACK_MIN, mu[rev] * _BACKTRACK, 0.0)
            Xt[rev] = place(rev)
            touched += len(rev)
            hx = unique(_gather(self.nh_ptr, self.nh_hex, rev)[1])
            sj[hx] = element_sj(Xt, self.Hl[hx])
            er[hx] = edge_stats(Xt, self.Hl[hx])[0]
        return X.copy(), sj_old.copy(), er_old.copy(), touched

    def run(self, iterations):
        """Up to ``iterations`` L-BFGS iterations; returns the relative energy decrease."""
        opt = self.opt
        if self.converged:
            return 0.0
        X = opt.P[self.nodes].copy()
        sj_old = opt.sj[self.E].copy()
        er_old, _ = edge_stats(X, self.Hl)
        E0, g = self.energy(X)
        E = E0
        for _ in range(iterations):
            if not opt.poll():
                break
            d = self._direction(g)
            rel = np.linalg.norm(d, axis=1) / self.h
            big = rel.max() if len(rel) else 0.0
            if not big > 0 or not np.isfinite(big):
                self.converged = True
                break
            tau = min(1.0, (_FIRST_REL_STEP if self.first else _MAX_REL_STEP) / big)
            small = rel * tau < _MIN_REL_MOVE * big * tau  # negligible moves: skip (and skip projecting)
            accepted = False
            for _try in range(_LINE_TRIES):
                if not opt.poll():
                    break
                D = np.zeros_like(X)
                D[self.act] = np.where(small[:, None], 0.0, tau * d)
                Xt, sj_t, er_t, nrev = self._trial(X, D, sj_old, er_old)
                Et, gt = self.energy(Xt)
                if Et < E and np.isfinite(Et):
                    accepted = True
                    break
                tau *= _LINE_SHRINK
            if not accepted:
                if self.S:  # forget the curvature pairs and retry with a gradient step
                    self.S, self.Y = [], []
                    self.first = True
                    continue
                self.converged = True
                break
            s = (Xt[self.act] - X[self.act]).ravel()
            y = (gt - g).ravel()
            if _dot(s, y) > 1e-12 * math.sqrt(_dot(s, s) * _dot(y, y)):
                self.S.append(s)
                self.Y.append(y)
                if len(self.S) > _LBFGS_MEMORY:
                    self.S.pop(0)
                    self.Y.pop(0)
            self.first = False
            X, E, g, sj_old, er_old = Xt, Et, gt, sj_t, er_t
            opt.P[self.nodes[self.act]] = X[self.act]
            opt.sj[self.E] = sj_old
            opt.counts["global_steps"] += 1
            opt.counts["global_backtracked_nodes"] += int(nrev)
        dec = (E0 - E) / E0 if E0 > 0 else 0.0
        if dec < _GLOBAL_MIN_DECREASE:
            self.converged = True
        return dec
