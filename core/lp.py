"""The max-min polish's linear programs: HiGHS' interior point without linprog's dual post-processing.

``scipy.optimize.linprog(method="highs-ipm")`` builds the HiGHS model, runs it, and then turns
the dual solution into bound marginals with a Python loop over the columns (scipy 1.15-1.17,
``_highspy/_highs_wrapper.py``). Its wrapper's own time was 10% of the polish's LP time
(bumpy_torus at the authors' count 3.1 of 30.4 s, the bunny at default density 3.5 of
24.2 s), most of it the bindings converting the model's numpy arrays element by element.
:func:`solve_ipm` gives HiGHS the same model (scipy's own input parsing, the same sparse
conversion, the same infinities) through the bindings' array form of ``passModel`` (their
buffers copied in C++, not a Python float per value as linprog's ``HighsLp`` fields take
them) with the same options, reads only the primal solution and applies linprog's status
rules (HiGHS' model status, then scipy's feasibility check ``_check_result`` with its default
tolerance): linprog's solution bit for bit (``tests/test_lp.py`` compares the arrays HiGHS
receives, the model it holds and the results). Time: on 40 recorded bunny LPs 3.72 s with
linprog, 3.58 s with the model's vectors as lists; on the 121 LPs of a bunny run at default
density 15.3 s with lists, 12.4 s with arrays (scipy 1.17.1; 14.9 -> 11.8 s with 1.15.3),
the same solutions and iteration counts on those and on the 85 of bumpy_torus at the
authors' count. Where scipy's HiGHS bindings are not the ones this was written against
(scipy's private modules move between releases: missing names, or a call that fails on a
changed signature), it calls linprog itself from then on.

Problem form (the polish's): minimise ``c @ x`` subject to ``A_ub @ x <= b_ub`` and
``bounds[:, 0] <= x <= bounds[:, 1]``; ``A_ub`` a scipy sparse matrix, ``bounds`` (n, 2).

Block-separable LPs (the polish's clusters share no variable and no row) can be solved one
block at a time with :func:`solve_ipm_blocks`, the blocks in parallel threads (HiGHS releases
the GIL while it runs: four recorded LPs took 24.7 s one after the other and 13.0 s two at a
time on the 2-core machine, scipy 1.17.1; 28.7 / 14.6 s with 1.15.3). Each block's solution
depends only on that block, so the thread count never changes the result.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog
from scipy.sparse import csr_matrix

from .parallel import map_blocks

try:  # scipy's own HiGHS bindings and input parsing (private: checked, else linprog)
    from scipy.optimize._highspy import _core as _highs
    from scipy.optimize._linprog_highs import _replace_inf
    from scipy.optimize._linprog_util import _LPProblem, _check_result, _parse_linprog
    from scipy.sparse import csc_array, issparse, vstack

    _DIRECT = all(hasattr(_highs, name) for name in (
        "_Highs", "HighsOptions", "MatrixFormat", "ObjSense", "HighsModelStatus", "HighsStatus",
        "simplex_constants"))
except ImportError:  # pragma: no cover - depends on the scipy release
    _DIRECT = False

#: linprog's default feasibility tolerance (``options["tol"]``), from which ``_check_result``
#: derives its own
_LINPROG_TOL = 1e-9


def solve_ipm(c, A_ub, b_ub, bounds, maxiter, time_limit):
    """``(x, nit)``: linprog's ``res.x`` (None unless its ``status`` is 0) and ``res.nit`` for
    ``linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs-ipm",
    options={"maxiter": maxiter, "time_limit": time_limit})``."""
    global _DIRECT
    if _DIRECT:
        try:
            return _run(highs_model(c, A_ub, b_ub, bounds), maxiter, time_limit)
        except (AttributeError, TypeError):  # bindings other than these (a scipy release's change)
            _DIRECT = False
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs-ipm",
                  options={"maxiter": maxiter, "time_limit": time_limit})
    return (res.x if res.status == 0 else None), int(getattr(res, "nit", 0) or 0)


def solve_ipm_blocks(c, A_ub, b_ub, bounds, col_block, n_blocks, maxiter, time_limit):
    """Solve a block-separable LP block by block: ``(x, solved, work)``.

    ``col_block`` (n,) int in ``[0, n_blocks)``: the block of every variable. A row belongs to
    the block of its variables (every row's non-zeros must lie in one block, else ValueError;
    a row without one goes with block 0). Each block is the LP of its rows and columns, solved
    as :func:`solve_ipm` solves a whole LP, the blocks in parallel threads
    (:func:`.parallel.map_blocks`). ``x`` (n,): the blocks' solutions, 0 in a block that has
    none; ``solved`` (n_blocks,) bool: which blocks have one (an empty block has, trivially);
    ``work``: the sum over the blocks of their non-zeros times ``max(iterations, 1)`` (the
    work clock's LP size). One block: :func:`solve_ipm` on the arguments as given.
    """
    n = len(c)
    col_block = np.asarray(col_block, dtype=np.int64)
    bounds = np.asarray(bounds, dtype=np.float64)
    if col_block.shape != (n,) or (n and (col_block.min() < 0 or col_block.max() >= n_blocks)):
        raise ValueError(f"col_block must be ({n},) ints in [0, {n_blocks})")
    if n_blocks == 1:
        x, nit = solve_ipm(c, A_ub, b_ub, bounds, maxiter, time_limit)
        solved = x is not None
        return (x if solved else np.zeros(n)), np.array([solved]), A_ub.nnz * max(nit, 1)
    A = csr_matrix(A_ub, copy=True)
    A.sum_duplicates()
    A.eliminate_zeros()
    row_of_entry = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
    row_block = np.zeros(A.shape[0], dtype=np.int64)
    has = np.diff(A.indptr) > 0
    row_block[has] = col_block[A.indices[A.indptr[:-1][has]]]
    if np.any(col_block[A.indices] != row_block[row_of_entry]):
        raise ValueError("the LP is not separable by col_block: a row spans two blocks")
    cols = [np.flatnonzero(col_block == k) for k in range(n_blocks)]
    rows = [np.flatnonzero(row_block == k) for k in range(n_blocks)]
    c = np.asarray(c, dtype=np.float64)
    b_ub = np.asarray(b_ub, dtype=np.float64)

    def solve(sl):
        k = sl.start
        if len(cols[k]) == 0:  # only rows without a variable: 0 <= b
            return np.zeros(0), bool(np.all(b_ub[rows[k]] >= 0)), 0
        Ak = A[rows[k]][:, cols[k]]
        xk, nit = solve_ipm(c[cols[k]], Ak, b_ub[rows[k]], bounds[cols[k]], maxiter, time_limit)
        return xk, xk is not None, Ak.nnz * max(nit, 1)

    x = np.zeros(n)
    solved = np.zeros(n_blocks, dtype=bool)
    work = 0
    for k, (xk, ok, w) in enumerate(map_blocks(solve, n_blocks, 1)):
        solved[k] = ok
        work += w
        if ok:
            x[cols[k]] = xk
    return x, solved, work


def highs_model(c, A_ub, b_ub, bounds):
    """The arrays linprog hands to HiGHS: ``dict(c, indptr, indices, data, lhs, rhs, lb, ub)``
    (a column-wise matrix, HiGHS' infinity for the missing sides) plus the parsed ``bounds``
    (n, 2) that its feasibility check uses."""
    lp = _LPProblem(c, A_ub, b_ub, None, None, bounds, None, None)
    lp, _ = _parse_linprog(lp, {}, "highs-ipm")
    c, A_ub, b_ub, A_eq, b_eq, bounds, _, _ = lp
    lb, ub = bounds.T.copy()
    with np.errstate(invalid="ignore"):
        lhs_ub = -np.ones_like(b_ub) * np.inf
    lhs = np.concatenate((lhs_ub, b_eq))
    rhs = np.concatenate((b_ub, b_eq))
    A = vstack((A_ub, A_eq)) if issparse(A_ub) or issparse(A_eq) else np.vstack((A_ub, A_eq))
    A = csc_array(A)  # scipy 1.15's linprog converts with csc_matrix: the same arrays
    for x in (rhs, lhs, lb, ub):
        _replace_inf(x)  # in place, as linprog does
    return {"c": c, "indptr": A.indptr, "indices": A.indices, "data": A.data, "lhs": lhs, "rhs": rhs,
            "lb": lb, "ub": ub, "bounds": bounds, "n_ub": len(b_ub)}


def highs_options(maxiter, time_limit):
    """The HiGHS options linprog sets for ``method="highs-ipm"`` with ``maxiter`` and
    ``time_limit`` (the others at their defaults, as linprog leaves them)."""
    options = _highs.HighsOptions()
    options.presolve = "on"
    options.solver = "ipm"
    options.time_limit = float(time_limit)
    options.highs_debug_level = 0  # kHighsDebugLevelNone
    options.log_to_console = False
    options.output_flag = False
    options.simplex_strategy = int(_highs.simplex_constants.SimplexStrategy.kSimplexStrategyDual)
    options.ipm_iteration_limit = int(maxiter)
    options.simplex_iteration_limit = int(maxiter)
    return options


def loaded_highs(model, maxiter, time_limit):
    """A HiGHS instance holding ``model`` (:func:`highs_model`) and linprog's options, or None
    when HiGHS refuses either. The model goes in through the bindings' array form of
    ``passModel`` (they copy the buffers: the same numbers as the ``HighsLp`` that linprog
    fills, without a Python float per value), every column continuous as in linprog's LP."""
    highs = _highs._Highs()
    error = _highs.HighsStatus.kError
    if highs.passOptions(highs_options(maxiter, time_limit)) == error:
        return None
    f64, i32 = np.float64, np.int32
    status = highs.passModel(
        model["c"].size, model["rhs"].size, int(model["indptr"][-1]), int(_highs.MatrixFormat.kColwise),
        int(_highs.ObjSense.kMinimize), 0.0,
        *(np.ascontiguousarray(model[k], dtype=f64) for k in ("c", "lb", "ub", "lhs", "rhs")),
        np.ascontiguousarray(model["indptr"], dtype=i32), np.ascontiguousarray(model["indices"], dtype=i32),
        np.ascontiguousarray(model["data"], dtype=f64), np.zeros(model["c"].size, dtype=i32))
    return None if status == error else highs


def _run(model, maxiter, time_limit):
    highs = loaded_highs(model, maxiter, time_limit)
    error = _highs.HighsStatus.kError
    if highs is None:
        return None, 0
    if highs.run() == error:
        return None, 0
    info = highs.getInfo()
    nit = int(info.simplex_iteration_count or info.ipm_iteration_count or 0)
    if highs.getModelStatus() != _highs.HighsModelStatus.kOptimal:
        return None, nit  # linprog: no solution, status 1-4
    solution = highs.getSolution()
    x = np.array(solution.col_value)
    slack = model["rhs"] - solution.row_value
    n_ub = model["n_ub"]
    status, _ = _check_result(x, info.objective_function_value, 0, np.array(slack[:n_ub]), np.array(slack[n_ub:]),
                              model["bounds"], _LINPROG_TOL, "", None)
    return (x if status == 0 else None), nit
