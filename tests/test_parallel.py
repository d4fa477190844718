"""Blocked kernels on threads (core.parallel): the same numbers as one thread, in order."""

import threading

import numpy as np
import pytest

from core import optimize, parallel
from core import workclock as wc
from core.global_sweep import GlobalSweep
from core.hex_kernels import BLOCK


def _perturbed_cubes(m, seed=0):
    rng = np.random.default_rng(seed)
    cube = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    C = cube[None] + 0.2 * rng.standard_normal((m, 8, 3)) + rng.uniform(-50, 50, (m, 1, 3))
    return C.reshape(-1, 3), np.arange(8 * m).reshape(m, 8)


def test_few_blocks_stay_in_the_calling_thread(monkeypatch):
    monkeypatch.setenv("HEXMESH_THREADS", "2")
    caller = threading.current_thread().name
    names = parallel.map_blocks(lambda sl: threading.current_thread().name, 3, 1, min_blocks=4)
    assert names == [caller] * 3


def test_blocks_cover_the_range_in_order():
    slices = parallel.block_slices(10, 4)
    assert [(s.start, s.stop) for s in slices] == [(0, 4), (4, 8), (8, 10)]
    assert parallel.block_slices(0, 4) == []


def test_map_blocks_runs_on_several_threads_and_keeps_the_order(monkeypatch):
    monkeypatch.setenv("HEXMESH_THREADS", "2")
    seen = set()
    barrier = threading.Barrier(2, timeout=10)

    def fn(sl):
        seen.add(threading.current_thread().name)
        if sl.start < 2:  # the first two blocks wait for each other: only two threads pass
            barrier.wait()
        return sl.start

    assert parallel.map_blocks(fn, 7, 1) == list(range(7))
    assert len(seen) == 2


def test_the_callers_error_state_holds_in_the_threads(monkeypatch):
    monkeypatch.setenv("HEXMESH_THREADS", "2")

    def fn(sl):
        return np.geterr()["divide"]

    with np.errstate(divide="raise"):
        assert set(parallel.map_blocks(fn, 4, 1)) == {"raise"}


def test_a_bad_thread_count_is_refused(monkeypatch):
    monkeypatch.setenv("HEXMESH_THREADS", "many")
    with pytest.raises(ValueError, match="HEXMESH_THREADS"):
        parallel.thread_count()


def test_the_optimisers_energy_is_bit_identical_and_charged_alike(monkeypatch):
    """Energy and gradient of a global sweep region, and the work charged for them, do not
    depend on the thread count (blocks summed in block order; charges made by the caller)."""
    P, H = _perturbed_cubes(2 * BLOCK + 5, seed=1)
    opt = optimize._Optimizer(P, H, np.zeros(len(P), bool), None, np.zeros(len(P), bool),
                              optimize.OptimizeOptions(), None, wc.WorkClock())
    region = GlobalSweep(opt, untangling=False)
    assert len(region.E) > BLOCK  # several blocks
    X = P[region.nodes] * 1.01
    out = {}
    for threads in ("1", "2"):
        monkeypatch.setenv("HEXMESH_THREADS", threads)
        clock = wc.WorkClock()
        with wc.running(clock):
            e, g = region.energy(X)
            e_only, _ = region.energy(X, want_grad=False)
        out[threads] = (e, g, e_only, clock.work)
    assert out["1"][0] == out["2"][0] == out["1"][2]
    assert np.array_equal(out["1"][1], out["2"][1])
    assert out["1"][3] == out["2"][3] > 0


def test_the_untangling_energy_is_bit_identical_on_one_and_two_threads(monkeypatch):
    from core.untangle import _BLOCK, _frame_energy

    P, H = _perturbed_cubes(4 * _BLOCK + 9, seed=2)  # five blocks: threaded
    delta = np.full(len(H), 1e-3)
    out = []
    for threads in ("1", "2"):
        monkeypatch.setenv("HEXMESH_THREADS", threads)
        out.append(_frame_energy(P, H, delta))
    assert out[0][0] == out[1][0]
    assert np.array_equal(out[0][1], out[1][1]) and np.array_equal(out[0][2], out[1][2])


def test_triangle_cube_overlaps_are_the_same_on_one_and_two_threads(monkeypatch):
    from core.triangle_box import _BLOCK, triangles_overlap_cubes

    rng = np.random.default_rng(4)
    n = 2 * _BLOCK + 11
    centres = rng.uniform(0, 10, (n, 3))
    tri = [centres + rng.normal(0, 1, (n, 3)) for _ in range(3)]
    half = rng.uniform(0.1, 1.0, n)
    out = []
    for threads in ("1", "2"):
        monkeypatch.setenv("HEXMESH_THREADS", threads)
        out.append(triangles_overlap_cubes(centres, half, *tri))
    assert np.array_equal(out[0], out[1]) and 0.2 < out[0].mean() < 0.9


def test_imap_blocks_yields_in_order_and_computes_only_a_window_ahead(monkeypatch):
    monkeypatch.setenv("HEXMESH_THREADS", "2")
    started = []
    lock = threading.Lock()

    def fn(sl):
        with lock:
            started.append(sl.start)
        return sl.start * 10

    seen = []
    for sl, value in parallel.imap_blocks(fn, 20, 1, window=3):
        assert value == sl.start * 10
        with lock:
            assert len(started) <= len(seen) + 1 + 3  # the block yielded and at most 3 ahead
        seen.append(sl.start)
    assert seen == list(range(20)) and sorted(started) == list(range(20))
    monkeypatch.setenv("HEXMESH_THREADS", "1")
    assert [v for _, v in parallel.imap_blocks(fn, 4, 1)] == [0, 10, 20, 30]
