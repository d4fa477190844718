"""The work clock (core.workclock): deterministic budgets for the optimiser."""

import time

import numpy as np

from core import quality
from core import workclock as wc


def test_charges_go_to_the_active_clock_only():
    wc.charged("hexes", 1000, 0.0)  # no clock: nothing happens
    outer, inner = wc.WorkClock(), wc.WorkClock()
    a, b = wc.COSTS["hexes"]
    with wc.running(outer):
        wc.charged("hexes", 1000, 0.0)
        with wc.running(inner):
            wc.charged("project", 10, 0.0)
        wc.charged("hexes", 0, 0.0)
    assert np.isclose(outer.work, (a + b * 1000) + a)
    assert np.isclose(inner.work, wc.COSTS["project"][0] + wc.COSTS["project"][1] * 10)
    assert inner.by_kind["project"] == inner.work and outer.by_kind["project"] == 0.0


def test_charged_takes_the_size_after_the_call_and_records_its_time():
    clock = wc.WorkClock(record=True)
    a, b = wc.COSTS["lp"]
    with wc.running(clock):
        wc.charged("lp", 2e6, 0.5)
    assert np.isclose(clock.work, a + b * 2e6) and clock.records == [("lp", 2e6, 0.5)]


def test_work_does_not_depend_on_how_long_the_calls_take():
    def run(delay):
        clock = wc.WorkClock(record=True)
        with wc.running(clock):
            for n in (10, 100, 1000):
                with wc.timed("hexes", n):
                    time.sleep(delay)
        return clock, clock.wall()

    (fast, fast_wall), (slow, slow_wall) = run(0.0), run(0.02)
    assert fast.work == slow.work
    assert [r[:2] for r in fast.records] == [r[:2] for r in slow.records]
    assert min(r[2] for r in slow.records) >= 0.02 and slow_wall > fast_wall + 0.05


def test_metered_module_charges_by_hex_count_and_passes_constants():
    metered = wc.Metered(quality, ("scaled_jacobian",))
    assert metered.HEX_EDGES is quality.HEX_EDGES
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    hexes = np.tile(np.arange(8), (5, 1))
    clock = wc.WorkClock()
    with wc.running(clock):
        sj = metered.scaled_jacobian(pts, hexes)
        metered.edge_ratio(pts, hexes)  # not in the metered names: free
    assert np.allclose(sj, 1.0)
    a, b = wc.COSTS["hexes"]
    assert np.isclose(clock.work, a + 5 * b)


def test_fit_costs_recovers_the_linear_laws():
    n = np.arange(1, 50, dtype=float)
    records = [("hexes", x, 0.01 + 0.002 * x) for x in n] + [("lp", x, 0.5 + 0.003 * x) for x in n]
    fit = wc.fit_costs(records)
    assert np.allclose(fit["hexes"][:2], (0.01, 0.002)) and fit["hexes"][2] == len(n)
    assert np.allclose(fit["lp"][:2], (0.5, 0.003))
