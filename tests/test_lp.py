"""core.lp: the polish's LPs solved as linprog solves them, bit for bit."""

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.sparse import csr_matrix, random as sparse_random

from core import lp as core_lp
from core.maxmin import polish_min_sj
from test_maxmin import no_normals, valid_perturbed_grid

pytestmark = pytest.mark.skipif(not core_lp._DIRECT, reason="this scipy's HiGHS bindings are not the expected ones")


def linprog_result(c, A, b, bounds, maxiter=200, time_limit=60.0):
    res = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs-ipm",
                  options={"maxiter": maxiter, "time_limit": time_limit})
    return (res.x if res.status == 0 else None), int(res.nit or 0)


def recorded_polish_lps(monkeypatch):
    """The LPs of a polish run on a perturbed grid, as ``(c, A, b, bounds)``."""
    lps = []
    solve = core_lp.solve_ipm

    def record(c, A, b, bounds, maxiter, time_limit):
        lps.append((c.copy(), A.copy(), b.copy(), bounds.copy()))
        return solve(c, A, b, bounds, maxiter, time_limit)

    monkeypatch.setattr(core_lp, "solve_ipm", record)
    pts, hexes, boundary = valid_perturbed_grid()
    polish_min_sj(pts, hexes, ~boundary, np.zeros(len(pts), bool), None, no_normals, max_iterations=6)
    monkeypatch.undo()
    assert len(lps) >= 3
    return lps


def test_highs_gets_the_arrays_and_options_linprog_gives_it(monkeypatch):
    from scipy.optimize import _linprog_highs

    seen = {}

    def capture(c, indptr, indices, data, lhs, rhs, lb, ub, integrality, options):
        seen.update(c=c, indptr=indptr, indices=indices, data=data, lhs=lhs, rhs=rhs, lb=lb, ub=ub,
                    options=options)
        return {"x": None, "fun": None, "status": None, "message": ""}

    lps = recorded_polish_lps(monkeypatch)
    monkeypatch.setattr(_linprog_highs, "_highs_wrapper", capture)
    for c, A, b, bounds in lps[:3]:
        linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs-ipm", options={"maxiter": 200, "time_limit": 60.0})
        model = core_lp.highs_model(c, A, b, bounds)
        for key in ("c", "indptr", "indices", "data", "lhs", "rhs", "lb", "ub"):
            assert model[key].dtype == np.asarray(seen[key]).dtype, key
            assert np.array_equal(model[key], seen[key]), key
    ours = core_lp.highs_options(200, 60.0)
    for key, value in seen["options"].items():
        if value is None or key == "sense":  # linprog's wrapper skips these
            continue
        if key == "presolve":
            value = "on" if value else "off"
        assert getattr(ours, key) == (value if isinstance(value, (bool, str, float)) else int(value)), key


def highs_lp_as_linprog_fills_it(model):
    """The HighsLp of scipy's linprog wrapper (``_highspy/_highs_wrapper.py``): its fields set
    from the model's arrays."""
    h = core_lp._highs
    lp = h.HighsLp()
    lp.num_col_, lp.num_row_ = model["c"].size, model["rhs"].size
    lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = lp.num_col_, lp.num_row_
    lp.a_matrix_.format_ = h.MatrixFormat.kColwise
    lp.col_cost_, lp.col_lower_, lp.col_upper_ = model["c"], model["lb"], model["ub"]
    lp.row_lower_, lp.row_upper_ = model["lhs"], model["rhs"]
    lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = model["indptr"], model["indices"], model["data"]
    return lp


def test_highs_holds_the_model_linprog_gives_it(monkeypatch):
    """The array form of passModel: HiGHS holds the same LP as after linprog's HighsLp (both
    as HiGHS keeps them, e.g. without the matrix's explicit zeros), continuous, minimised."""
    h = core_lp._highs
    for c, A, b, bounds in recorded_polish_lps(monkeypatch)[:4]:
        model = core_lp.highs_model(c, A, b, bounds)
        ours = core_lp.loaded_highs(model, 200, 60.0)
        ref = h._Highs()
        assert ours is not None and ref.passModel(highs_lp_as_linprog_fills_it(model)) != h.HighsStatus.kError
        held, want = ours.getLp(), ref.getLp()
        assert (held.num_col_, held.num_row_) == (want.num_col_, want.num_row_) == (len(c), len(b))
        for field in ("col_cost_", "col_lower_", "col_upper_", "row_lower_", "row_upper_"):
            assert np.array_equal(getattr(held, field), getattr(want, field)), field
        for field in ("start_", "index_", "value_"):
            assert np.array_equal(getattr(held.a_matrix_, field), getattr(want.a_matrix_, field)), field
        assert held.a_matrix_.format_ == want.a_matrix_.format_
        assert held.sense_ == want.sense_ == h.ObjSense.kMinimize and held.offset_ == want.offset_ == 0.0
        assert not np.any(np.asarray(held.integrality_, dtype=int))  # continuous (or none given)
        assert ours.getOptions().ipm_iteration_limit == 200


def test_polish_lps_have_linprogs_solutions_bit_for_bit(monkeypatch):
    iterations = []
    for c, A, b, bounds in recorded_polish_lps(monkeypatch):
        x, nit = core_lp.solve_ipm(c, A, b, bounds, 200, 60.0)
        x_ref, nit_ref = linprog_result(c, A, b, bounds)
        assert x_ref is not None and np.array_equal(x, x_ref)
        assert nit == nit_ref
        iterations.append(nit)
    assert max(iterations) > 0  # not all solved by presolve alone


def test_random_lps_and_their_failures_match_linprog():
    rng = np.random.default_rng(7)
    for seed in range(6):
        n, m = 40, 90
        A = csr_matrix(sparse_random(m, n, density=0.15, random_state=seed))
        c = rng.normal(size=n)
        bounds = np.tile([-1.0, 1.0], (n, 1))
        for b in (rng.uniform(0.1, 1.0, m), -np.abs(A.sum(axis=1)).A1 - 1.0):  # feasible; infeasible
            for maxiter in (200, 1):  # converged; at the iteration limit
                x, nit = core_lp.solve_ipm(c, A, b, bounds, maxiter, 60.0)
                x_ref, nit_ref = linprog_result(c, A, b, bounds, maxiter=maxiter)
                assert (x is None) == (x_ref is None), (seed, maxiter)
                assert x is None or np.array_equal(x, x_ref)
                assert nit == nit_ref
    # the infeasible and iteration-limited ones were among them
    A = csr_matrix(np.ones((1, 2)))
    assert core_lp.solve_ipm(np.ones(2), A, np.array([-5.0]), np.tile([-1.0, 1.0], (2, 1)), 200, 60.0)[0] is None


def test_without_the_bindings_it_is_linprog(monkeypatch):
    lps = recorded_polish_lps(monkeypatch)
    monkeypatch.setattr(core_lp, "_DIRECT", False)
    for c, A, b, bounds in lps[:3]:
        x, nit = core_lp.solve_ipm(c, A, b, bounds, 200, 60.0)
        x_ref, nit_ref = linprog_result(c, A, b, bounds)
        assert np.array_equal(x, x_ref) and nit == nit_ref


def test_bindings_that_fail_hand_over_to_linprog(monkeypatch):
    lps = recorded_polish_lps(monkeypatch)

    def changed(*args, **kwargs):
        raise TypeError("a changed signature")

    monkeypatch.setattr(core_lp, "_DIRECT", True)  # so that the teardown restores it
    monkeypatch.setattr(core_lp, "_parse_linprog", changed)
    c, A, b, bounds = lps[0]
    x, nit = core_lp.solve_ipm(c, A, b, bounds, 200, 60.0)
    x_ref, nit_ref = linprog_result(c, A, b, bounds)
    assert np.array_equal(x, x_ref) and nit == nit_ref
    assert core_lp._DIRECT is False  # and it stays with linprog
