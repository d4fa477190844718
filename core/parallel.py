"""Blocked per-element kernels on the machine's cores: threads, same results as one thread.

numpy releases the GIL inside its loops, so the blocks of a per-hex kernel (a few thousand
hexes each) run in parallel threads. That pays only for kernels with much arithmetic per
numpy call: measured on the bunny (authors' count, 15 work s, one vs two threads), the
optimiser's energy 2.28 -> 1.72 s and the octree's triangle/cube tests 1.77 -> 1.32 s, but
the quality kernels (about 30 small numpy calls per block of 2,048 hexes) got slower, 0.51 ->
0.71 s (the threads queue for the GIL between calls), and the untangling energy on two blocks
0.58 -> 0.64 s: those stay in one thread (quality) or use threads only from four blocks on.

The max-min polish's LP groups go through :func:`map_blocks` too (one block per group,
:func:`.lp.solve_ipm_blocks`; HiGHS releases the GIL while it solves).

Every block writes its own slice of the output, and whatever a caller sums over blocks it
sums in block order after they are done, so the result is bit for bit the one a single
thread computes: the thread count changes the wall time, never the mesh.

The work clock (:mod:`.workclock`) is charged by the caller's thread only (a worker thread
does not see the caller's clock): a block function must not charge it; callers charge once per
call (or per block, in block order) as before.

``HEXMESH_THREADS`` (environment) sets the number of threads (1: everything in the calling
thread); the default is the number of cores available to the process, at most
``MAX_THREADS``.
"""

from __future__ import annotations

import os
import threading
from collections import deque
from concurrent.futures import ThreadPoolExecutor

import numpy as np

#: a cap on the default thread count (measured on two cores only; the GIL is taken between
#: numpy calls, so more threads than this are unlikely to pay on these block sizes)
MAX_THREADS = 4

_pool = None
_pool_threads = 0
_pool_lock = threading.Lock()


def thread_count() -> int:
    """Threads the blocked kernels use: ``HEXMESH_THREADS`` or the available cores (<= MAX_THREADS)."""
    env = os.environ.get("HEXMESH_THREADS", "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise ValueError(f"HEXMESH_THREADS must be a positive integer, not {env!r}") from None
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return max(1, min(MAX_THREADS, cores))


def _executor(threads):
    """The shared pool of ``threads`` workers (made again when the count changes)."""
    global _pool, _pool_threads
    with _pool_lock:
        if _pool is None or _pool_threads != threads:
            if _pool is not None:
                _pool.shutdown(wait=False)
            _pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="hexmesh-kernel")
            _pool_threads = threads
        return _pool


def block_slices(n, block):
    """``slice`` objects covering ``range(n)`` in blocks of ``block``."""
    return [slice(s, min(s + block, n)) for s in range(0, n, block)]


def map_blocks(fn, n, block, min_blocks=2, threads=None):
    """``[fn(slice) for slice in block_slices(n, block)]``, the blocks in parallel threads when
    there are at least ``min_blocks`` (results in block order; the caller's ``np.errstate``
    applies in the threads too). ``threads``: how many (default :func:`thread_count`). A block
    function called from a worker thread runs its own blocks in that thread (no nested waits
    on the pool)."""
    return [r for _, r in imap_blocks(fn, n, block, window=max(1, -(-n // block)), threads=threads,
                                      min_blocks=min_blocks)]


def imap_blocks(fn, n, block, window=None, threads=None, min_blocks=2):
    """Like :func:`map_blocks`, but yields ``(slice, fn(slice))`` in block order with at most
    ``window`` blocks (default: twice the threads) computed ahead of the one yielded, so that a
    caller folding big per-block results in order holds only a few of them at once."""
    slices = block_slices(n, block)
    threads = thread_count() if threads is None else max(1, int(threads))
    if (threads <= 1 or len(slices) < max(2, min_blocks)
            or threading.current_thread().name.startswith("hexmesh-kernel")):
        for sl in slices:
            yield sl, fn(sl)
        return
    err = np.geterr()

    def run(sl):
        with np.errstate(**err):
            return fn(sl)

    pool = _executor(threads)
    ahead = max(1, int(window or 2 * threads))
    pending = deque()
    for sl in slices:
        pending.append((sl, pool.submit(run, sl)))
        if len(pending) > ahead:
            done, fut = pending.popleft()
            yield done, fut.result()
    while pending:
        done, fut = pending.popleft()
        yield done, fut.result()
