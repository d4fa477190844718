"""core.lp.solve_ipm_blocks: block-separable LPs solved block by block, in parallel threads.

(Not under test_lp.py's skip: the blocks go through solve_ipm, which falls back on linprog
where scipy's bindings are not the expected ones.)"""

import numpy as np
import pytest
from scipy.sparse import csr_matrix, random as sparse_random

from core import lp as core_lp


def block_diagonal_lp(seed=0, blocks=3, infeasible=None):
    """A random block-separable LP with its blocks' columns and rows interleaved:
    ``(c, A, b, bounds, col_block)``; block ``infeasible`` (if any) has no feasible point."""
    rng = np.random.default_rng(seed)
    parts, cs, bs = [], [], []
    for k in range(blocks):
        n, m = 30 + 5 * k, 60 + 7 * k
        Ak = sparse_random(m, n, density=0.2, random_state=seed + k).toarray()
        bk = rng.uniform(0.1, 1.0, m)
        if k == infeasible:
            bk = -np.abs(Ak).sum(axis=1) - 1.0
        parts.append(Ak)
        cs.append(rng.normal(size=n))
        bs.append(bk)
    n_tot = sum(p.shape[1] for p in parts)
    col_block = np.concatenate([np.full(p.shape[1], k) for k, p in enumerate(parts)])
    row_block = np.concatenate([np.full(p.shape[0], k) for k, p in enumerate(parts)])
    dense = np.zeros((len(row_block), n_tot))
    r0 = c0 = 0
    for p in parts:
        dense[r0:r0 + p.shape[0], c0:c0 + p.shape[1]] = p
        r0, c0 = r0 + p.shape[0], c0 + p.shape[1]
    col_perm, row_perm = rng.permutation(n_tot), rng.permutation(len(row_block))
    A = csr_matrix(dense[row_perm][:, col_perm])
    return (np.concatenate(cs)[col_perm], A, np.concatenate(bs)[row_perm],
            np.tile([-1.0, 1.0], (n_tot, 1)), col_block[col_perm])


def test_a_block_separable_lp_solved_block_by_block_is_the_joint_optimum(monkeypatch):
    c, A, b, bounds, col_block = block_diagonal_lp()
    x, solved, work = core_lp.solve_ipm_blocks(c, A, b, bounds, col_block, 3, 200, 60.0)
    x_joint, _ = core_lp.solve_ipm(c, A, b, bounds, 200, 60.0)
    assert solved.tolist() == [True, True, True] and work > 0
    assert c @ x == pytest.approx(c @ x_joint, abs=1e-7)
    assert np.all(A @ x <= b + 1e-7) and np.all(np.abs(x) <= 1 + 1e-9)
    for k in range(3):  # each block at its own optimum
        cols = col_block == k
        assert c[cols] @ x[cols] == pytest.approx(c[cols] @ x_joint[cols], abs=1e-7)
    # the same numbers on one thread and on two
    for threads in ("1", "2"):
        monkeypatch.setenv("HEXMESH_THREADS", threads)
        again, solved_again, work_again = core_lp.solve_ipm_blocks(c, A, b, bounds, col_block, 3, 200, 60.0)
        assert np.array_equal(again, x) and work_again == work and solved_again.all()


def test_a_block_without_a_solution_leaves_the_others_as_they_were():
    c, A, b, bounds, col_block = block_diagonal_lp()
    x, _, _ = core_lp.solve_ipm_blocks(c, A, b, bounds, col_block, 3, 200, 60.0)
    c1, A1, b1, bounds1, col_block1 = block_diagonal_lp(infeasible=1)
    assert np.array_equal(col_block1, col_block) and not np.array_equal(b1, b)
    y, solved, _ = core_lp.solve_ipm_blocks(c1, A1, b1, bounds1, col_block1, 3, 200, 60.0)
    assert solved.tolist() == [True, False, True]
    assert np.all(y[col_block == 1] == 0.0)
    assert np.array_equal(y[col_block != 1], x[col_block != 1])
    # an iteration limit that stops every block fails them all
    _, solved, _ = core_lp.solve_ipm_blocks(c, A, b, bounds, col_block, 3, 1, 60.0)
    assert not solved.any()


def test_one_block_is_solve_ipm_and_bad_blocks_are_refused():
    c, A, b, bounds, col_block = block_diagonal_lp()
    x, solved, work = core_lp.solve_ipm_blocks(c, A, b, bounds, np.zeros(len(c), int), 1, 200, 60.0)
    x_ref, nit = core_lp.solve_ipm(c, A, b, bounds, 200, 60.0)
    assert np.array_equal(x, x_ref) and solved.tolist() == [True] and work == A.nnz * nit
    merged = np.where(col_block == 2, 1, col_block)  # still separable: blocks 1 and 2 as one
    y, solved, _ = core_lp.solve_ipm_blocks(c, A, b, bounds, merged, 2, 200, 60.0)
    assert solved.all() and c @ y == pytest.approx(c @ x_ref, abs=1e-7)
    with pytest.raises(ValueError, match="row spans two blocks"):
        core_lp.solve_ipm_blocks(c, A, b, bounds, (col_block + np.arange(len(c))) % 3, 3, 200, 60.0)
    with pytest.raises(ValueError, match="col_block"):
        core_lp.solve_ipm_blocks(c, A, b, bounds, col_block[:-1], 3, 200, 60.0)
    with pytest.raises(ValueError, match="col_block"):
        core_lp.solve_ipm_blocks(c, A, b, bounds, col_block, 2, 200, 60.0)


def test_a_row_without_variables_goes_with_block_zero():
    c, A, b, bounds, col_block = block_diagonal_lp()
    for rhs, ok in ((0.5, True), (-0.5, False)):  # 0 <= 0.5 holds, 0 <= -0.5 does not
        A2 = csr_matrix(np.vstack([A.toarray(), np.zeros((1, len(c)))]))
        x, solved, _ = core_lp.solve_ipm_blocks(c, A2, np.append(b, rhs), bounds, col_block, 3, 200, 60.0)
        assert solved.tolist() == [ok, True, True]
