"""core.sizing: target sizes, and the curvature/thickness fields reused across cell sizes."""

import numpy as np
import pytest

import core.thickness as thickness
from core.pipeline import THICKNESS_REACH, generate
from core.samples import uv_torus
from core.settings import Settings
from core.sizing import SurfaceSizeFields, triangle_target_sizes
from core.surface import Surface

from shapes import box, concat, icosphere


@pytest.fixture(scope="module")
def torus():
    v, t = uv_torus(1.0, 0.35, 48, 24)
    return Surface.from_arrays(v, t)


@pytest.fixture(scope="module")
def shell_and_plates():
    """A spherical shell (wall 0.3) beside a thin plate under a second one (gap 0.03, plate
    0.1): thicknesses and gaps from 0.03 to past 2, so every range below cuts some off."""
    outer, inner = icosphere(2, 1.0), icosphere(2, 0.7)
    inner = (inner[0], inner[1][:, ::-1])  # the cavity's boundary faces into it
    plate = box([1.5, -0.5, -0.5], [2.5, 0.5, -0.4], 6)
    lid = box([1.7, -0.3, -0.37], [2.3, 0.3, 0.6], 2)
    return concat(outer, inner, plate, lid)


@pytest.mark.parametrize("fraction", [0.02, 0.1, 0.35, 0.6, 0.999, 1.0])
def test_thickness_for_a_shorter_range_is_exactly_a_fresh_cast_at_that_range(shell_and_plates, fraction):
    v, t = shell_and_plates
    fields = SurfaceSizeFields(Surface.from_arrays(v, t))
    full = fields.thickness(2.5)
    assert np.isfinite(full).all()  # the longest range sees every wall
    r = 2.5 * fraction
    np.testing.assert_array_equal(fields.thickness(r), thickness.triangle_thickness(v, t, max_distance=r))


@pytest.fixture
def casts(monkeypatch):
    """The ``max_distance`` of every thickness ray cast made while the test runs."""
    made = []
    original = thickness.triangle_thickness

    def counted(*args, **kwargs):
        made.append(kwargs["max_distance"])
        return original(*args, **kwargs)

    monkeypatch.setattr(thickness, "triangle_thickness", counted)
    return made


def test_rays_are_cast_once_for_ranges_within_reach(shell_and_plates, casts):
    v, t = shell_and_plates
    fields = SurfaceSizeFields(Surface.from_arrays(v, t), reach=2.0)
    for r in (0.4, 0.6, 0.79, 0.1, 0.8):
        fields.thickness(r)
    assert casts == [0.8]
    fields.thickness(0.81)
    assert casts == [0.8, 1.62]
    np.testing.assert_array_equal(fields.thickness(0.81), thickness.triangle_thickness(v, t, max_distance=0.81))
    with pytest.raises(ValueError, match="reach"):
        SurfaceSizeFields(Surface.from_arrays(v, t), reach=0.5)


def test_target_sizes_with_shared_fields_equal_fresh_ones(torus):
    settings = Settings()
    fields = SurfaceSizeFields(torus, reach=2.0)
    for h in (0.1, 0.07, 0.15, 0.05):
        np.testing.assert_array_equal(
            triangle_target_sizes(torus, h, settings, fields), triangle_target_sizes(torus, h, settings)
        )


def test_the_density_search_casts_its_rays_once(torus, casts):
    """Three cell sizes tried for 3,000 hexes on the torus (0.0675, 0.117, 0.104: coarser than
    the first, within THICKNESS_REACH of it): one ray cast, where each probe used to cast its
    own; the mesh is the one a direct run at the chosen cell size gives."""
    r = generate(torus, Settings(stage="dual", target_hexes=3000))
    history = r.report["density_search"]
    sizes = [e["cell_size"] for e in history]
    assert len(history) >= 3 and max(sizes) > sizes[0] and max(sizes) <= THICKNESS_REACH * sizes[0]
    assert len(casts) == 1
    direct = generate(torus, Settings(stage="dual", cell_size=r.report["surface_cell_size"]))
    np.testing.assert_array_equal(r.hexes, direct.hexes)
    np.testing.assert_array_equal(r.points, direct.points)
