"""Global untangling (core.untangle): the regularised mean-ratio energy, its gradient, and the
untangling of folded grids with fixed and surface nodes."""

import numpy as np
import pytest

from core.quality import scaled_jacobian
from core.untangle import _frame_energy, untangle, untangle_rounds
from test_optimize import grid, perturbed_grid


def plane_closest(z0):
    """Closest points and normals on the plane z = z0."""
    def closest(p):
        q = np.array(p, dtype=np.float64)
        q[:, 2] = z0
        return q, np.tile([0.0, 0.0, 1.0], (len(q), 1))
    return closest


def test_unit_cube_corners_have_mean_ratio_one():
    pts, hexes, _ = grid(1)
    e, nodes, g = _frame_energy(pts, hexes, np.zeros(1))
    assert nodes.shape == (1, 8, 4) and g.shape == (1, 8, 4, 3)
    assert e == pytest.approx(8.0, abs=1e-12)  # eta = 1 at each of the 8 corners
    # a cube is a minimum: the node gradient sums to zero at every node
    total = np.zeros((8, 3))
    np.add.at(total, nodes.reshape(-1), g.reshape(-1, 3))
    assert np.abs(total).max() < 1e-12


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_energy_gradient_matches_finite_differences_also_for_inverted_hexes(seed):
    pts, hexes, _ = grid(2)
    rng = np.random.default_rng(seed)
    pts = pts + rng.uniform(-0.2, 0.2, size=pts.shape)
    pts[np.flatnonzero(np.all(grid(2)[0] == 1.0, axis=1))[0]] += (1.2, 0.5, -0.4)  # fold the centre
    assert scaled_jacobian(pts, hexes).min() <= 0, "the test needs inverted corners"
    delta = np.full(len(hexes), 1e-2)

    def energy(x):
        return _frame_energy(x.reshape(-1, 3), hexes, delta)[0]

    _, nodes, g = _frame_energy(pts, hexes, delta)
    grad = np.zeros_like(pts)
    np.add.at(grad, nodes.reshape(-1), g.reshape(-1, 3))
    x0 = pts.ravel()
    h = 1e-6
    for i in rng.choice(x0.size, size=24, replace=False):
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        fd = (energy(xp) - energy(xm)) / (2 * h)
        assert grad.ravel()[i] == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_folded_grid_is_untangled_and_fixed_nodes_stay():
    pts, hexes, boundary = perturbed_grid(n=6, amplitude=0.45, seed=1)
    n_inv = int(np.count_nonzero(scaled_jacobian(pts, hexes) <= 0))
    assert n_inv > 5
    out, rep = untangle_rounds(pts, hexes, np.zeros(len(pts), bool), plane_closest(0.0), fixed=boundary)
    assert rep["n_inverted_before"] == n_inv
    assert rep["n_inverted_after"] == int(np.count_nonzero(scaled_jacobian(out, hexes) <= 0)) == 0
    assert np.array_equal(out[boundary], pts[boundary])


def test_surface_nodes_stay_on_the_surface_while_untangling():
    # the top layer z = 6 is the "surface": its nodes slide in the plane and are projected back
    pts, hexes, boundary = perturbed_grid(n=6, amplitude=0.45, seed=2)
    top = np.isclose(pts[:, 2], 6.0)
    fixed = boundary & ~top
    out, rep = untangle(pts, hexes, top, plane_closest(6.0), fixed=fixed)
    assert rep["accepted"]
    assert rep["n_inverted_after"] < rep["n_inverted_before"]
    assert np.all(out[top, 2] == 6.0)
    assert np.array_equal(out[fixed], pts[fixed])


def test_nothing_to_do_returns_an_equal_copy():
    pts, hexes, boundary = grid(3)
    out, rep = untangle(pts, hexes, np.zeros(len(pts), bool), plane_closest(0.0), fixed=boundary)
    assert not rep["accepted"] and rep["n_bad_before"] == 0
    assert np.array_equal(out, pts) and out is not pts


def test_strongly_inverted_corners_with_a_tiny_delta_keep_a_finite_energy():
    # (det + sqrt(det^2 + 4 delta^2)) / 2 cancels to 0 in floating point when det << -delta;
    # the energy and its gradient must stay finite (the L-BFGS line search needs them)
    pts, hexes, _ = grid(1)
    pts = pts.copy()
    pts[hexes[0, 6]] = [-3.0, -3.0, -3.0]  # fold the far corner through the cube
    assert scaled_jacobian(pts, hexes).min() < 0
    with np.errstate(all="raise"):
        e, _, g = _frame_energy(pts, hexes, np.full(1, 1e-9))
    assert np.isfinite(e) and np.all(np.isfinite(g))
    assert e > 1e6  # huge, as an inverted corner must be
