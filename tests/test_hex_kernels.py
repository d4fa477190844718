"""core.hex_kernels: the optimiser's energy and gradient kernels against finite differences
and core.quality."""

import math

import numpy as np
import pytest

from core import quality as q
from core.hex_kernels import (component_major, edge_stats, element_sj, energy_terms, min_norm_point,
                              slot_frame_gradients)

CUBE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
                dtype=np.float64)
#: the global sweeps' defaults (core.optimize.OptimizeOptions): t = 0.65 + 0.05, untangle_jn,
#: log(edge_spread), edge_weight
ENERGY_ARGS = dict(t_obj=0.7, eps_j=0.1, log_spread=math.log(2.0), edge_weight=0.1)


def _hexes(seed, n, amp):
    """(n, 8, 3) unit cubes with nodes perturbed in [-amp, amp]^3, scaled and moved."""
    rng = np.random.default_rng(seed)
    c = CUBE[None] + rng.uniform(-amp, amp, (n, 8, 3))
    return c * rng.uniform(0.5, 2.0, (n, 1, 1)) + rng.uniform(-5, 5, (n, 1, 3))


def _energy(C, href):
    return energy_terms(component_major(C), href, want_grad=True, **ENERGY_ARGS)


@pytest.mark.parametrize("amp", [0.35, 0.6])  # 0.6: some frames inverted (the untangling term)
def test_the_energy_gradient_matches_finite_differences(amp):
    C = _hexes(int(amp * 100), 40, amp)
    href = edge_stats(C)[1]
    e, g = _energy(C, href)
    assert e.shape == (40,) and g.shape == (40, 8, 3)
    active = e > 0  # a hex above the target everywhere, edges within the spread, has none
    assert active.sum() >= 10
    assert np.all(g[~active] == 0.0)
    h = 1e-6 * href[:, None]
    fd = np.zeros_like(g)
    for n in range(8):
        for d in range(3):
            plus, minus = C.copy(), C.copy()
            plus[:, n, d] += h[:, 0]
            minus[:, n, d] -= h[:, 0]
            fd[:, n, d] = (_energy(plus, href)[0] - _energy(minus, href)[0]) / (2 * h[:, 0])
    scale = np.abs(fd[active]).max(axis=(1, 2))
    err = np.abs(g[active] - fd[active]).max(axis=(1, 2)) / scale
    assert np.median(err) < 1e-6 and err.max() < 1e-3  # a hinge kink inside 1e-6 would show here
    if amp > 0.5:
        assert (q.frame_scaled_jacobians(C.reshape(-1, 3), np.arange(320).reshape(-1, 8)) < 0).any()


def test_the_energy_of_a_cube_is_zero_and_flat():
    e, g = _energy(CUBE[None] * 3.0, np.array([3.0]))
    assert e[0] == 0.0 and np.all(g == 0.0)


def test_slot_gradients_are_the_frame_gradients_of_that_node():
    C = _hexes(3, 25, 0.3)
    pts, hx = C.reshape(-1, 3), np.arange(200).reshape(-1, 8)
    slot = np.arange(25) % 8
    gsj, gj = slot_frame_gradients(C, slot)
    full_sj = q.frame_scaled_jacobian_gradients(pts, hx)  # (H, 9, 8, 3)
    full_j = q.frame_jacobian_gradients(pts, hx)
    rows = np.arange(25)
    np.testing.assert_allclose(gsj, full_sj[rows, :, slot], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(gj, full_j[rows, :, slot], rtol=1e-10, atol=1e-12)


def test_element_sj_and_edge_stats_take_coordinates_or_points_and_hexes():
    C = _hexes(5, 12, 0.4)
    pts, hx = C.reshape(-1, 3), np.arange(96).reshape(-1, 8)
    np.testing.assert_array_equal(element_sj(C), q.scaled_jacobian(pts, hx))
    np.testing.assert_array_equal(element_sj(pts, hx), element_sj(C))
    er, mean = edge_stats(C)
    np.testing.assert_allclose(er, q.edge_ratio(pts, hx), rtol=1e-14)
    np.testing.assert_allclose(mean, q.edge_lengths(pts, hx).mean(axis=1), rtol=1e-15)
    for a, b in zip(edge_stats(pts, hx), (er, mean)):
        np.testing.assert_array_equal(a, b)


def test_the_min_norm_point_is_the_max_min_ascent_direction():
    rng = np.random.default_rng(11)
    G = rng.normal(size=(200, 5, 3)) + np.array([2.0, 0.0, 0.0])  # mostly a common ascent side
    valid = rng.random((200, 5)) < 0.8
    valid[:, 0] = True
    p = min_norm_point(G, valid, iters=400)
    pp = np.einsum("nd,nd->n", p, p)
    gp = np.einsum("nkd,nd->nk", G, p)
    # optimality of the min-norm point of the hull: g_k . p >= |p|^2 for every valid k
    slack = np.where(valid, gp - pp[:, None], np.inf).min(axis=1)
    scale = np.abs(G).max(axis=(1, 2)) ** 2
    assert np.all(slack >= -1e-3 * scale)
    # the origin in the hull (two opposite gradients): no ascent direction
    opposite = np.array([[[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]])
    assert np.linalg.norm(min_norm_point(opposite, np.ones((1, 2), bool))) < 1e-6
