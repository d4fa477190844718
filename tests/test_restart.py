"""The final stage's restart with the next seed (core/final.py ``_restarted``)."""

from dataclasses import replace

import numpy as np

from test_recut import _first_attempt


def _unreached(context, first, **settings):
    """``first`` and its context with a quality target it does not reach (and ``settings``)."""
    context = replace(context, settings=context.settings.with_(quality_target=0.95, max_deviation=0.0, **settings))
    return context, replace(first, context=context)


def test_a_run_with_budget_left_restarts_with_the_next_seed_and_keeps_the_better_mesh():
    final, context, cleared, first = _first_attempt(time_budget=2.0)
    context, first = _unreached(context, first, seed=3)
    spent = 0.5 * context.settings.time_budget  # 50% left >= RESTART_MIN_SHARE
    best, attempts = final._restarted(context, cleared, first, [{"kind": "recut"}], spent)
    assert [a["kind"] for a in attempts][:2] == ["recut", "restart"]
    restart = attempts[1]
    # the budget left (the optimiser checks it between steps, so a step may end past it)
    assert restart["seed"] == 4 and 0 < restart["work_seconds"] <= spent + 0.1 * context.settings.time_budget
    assert all(a["branch"].startswith("restart") for a in attempts[2:])
    # the better of the two is kept: the minimum never drops
    assert best.sj.min() >= first.sj.min()
    assert restart["kept"] == (best is not first) == (restart["best_min_sj"] > first.sj.min())
    assert np.isclose(best.sj.min(), max(first.sj.min(), restart["best_min_sj"]))
    assert "restart" in context.runner.seconds


def test_the_restart_optimises_with_another_seed(monkeypatch):
    final, context, cleared, first = _first_attempt(time_budget=2.0)
    context, first = _unreached(context, first)
    seeds = []
    real = final._mesh_from_core

    def recording(c, *args, **kwargs):
        seeds.append((c.settings.seed, args[1]))  # (seed, budget)
        return real(c, *args, **kwargs)

    monkeypatch.setattr(final, "_mesh_from_core", recording)
    monkeypatch.setattr(final, "_improve_from", lambda best, spent, top_level: (best, [], spent))
    final._restarted(context, cleared, first, [], 0.5)
    assert seeds == [(1, 1.5)]


def test_a_worse_restart_is_dropped(monkeypatch):
    final, context, cleared, first = _first_attempt(time_budget=2.0)
    context, first = _unreached(context, first)
    worse = replace(first, sj=first.sj - 0.05)
    monkeypatch.setattr(final, "_mesh_from_core", lambda *args, **kwargs: worse)
    monkeypatch.setattr(final, "_improve_from", lambda best, spent, top_level: (best, [], spent))
    best, attempts = final._restarted(context, cleared, first, [], 0.0)
    assert best is first and attempts[-1]["kind"] == "restart" and attempts[-1]["kept"] is False


def test_no_restart_with_little_budget_left_or_the_target_reached(monkeypatch):
    final, context, cleared, first = _first_attempt(time_budget=2.0)
    monkeypatch.setattr(final, "_mesh_from_core", lambda *args, **kwargs: (_ for _ in ()).throw(AssertionError))
    unreached_context, unreached = _unreached(context, first)
    budget = context.settings.time_budget
    little = (1 - 0.99 * final.RESTART_MIN_SHARE) * budget
    assert final._restarted(unreached_context, cleared, unreached, [], little) == (unreached, [])
    reached_context = replace(context, settings=context.settings.with_(quality_target=float(first.sj.min()),
                                                                       max_deviation=0.0))
    reached = replace(first, context=reached_context)
    assert final._restarted(reached_context, cleared, reached, [], 0.0) == (reached, [])
