"""Triangulation, the viewpoint Jacobian and kappa against independent references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from core.geometry import NoFix, bearing, kappa, kappa_field, triangulate, viewpoint_jacobian
from core.grid import GridSpec

coord = st.floats(-10.0, 10.0, allow_nan=False)
point = st.tuples(coord, coord)


def least_squares_intersection(c1, b1, c2, b2) -> np.ndarray:
    """The point minimising the summed squared distance to both lines (an independent reference)."""
    a_rows, rhs = [], []
    for c, b in ((c1, b1), (c2, b2)):
        n = np.array([-math.sin(b), math.cos(b)])  # line normal
        a_rows.append(n)
        rhs.append(n @ np.asarray(c))
    return np.linalg.lstsq(np.array(a_rows), np.array(rhs), rcond=None)[0]


def well_posed(c1, c2, t) -> bool:
    r1, r2 = math.dist(c1, t), math.dist(c2, t)
    if min(r1, r2) < 0.05:
        return False
    s = math.sin(bearing(c2, t) - bearing(c1, t))
    return abs(s) > 1e-3


@given(point, point, point)
def test_triangulate_matches_least_squares(c1, c2, t):
    assume(well_posed(c1, c2, t))
    b1, b2 = bearing(c1, t), bearing(c2, t)
    p = triangulate(c1, b1, c2, b2)
    ref = least_squares_intersection(c1, b1, c2, b2)
    scale = max(1.0, math.dist(c1, t), math.dist(c2, t))
    assert np.allclose(p, ref, atol=1e-6 * scale)
    assert np.allclose(p, t, atol=1e-6 * scale)


def test_paper_equation_1_baseline_frame():
    """With camera 1 at the origin and the baseline along +x, Eq. 1 gives the same point."""
    baseline = 3.0
    target = (1.2, 2.5)
    b1, b2 = bearing((0, 0), target), bearing((baseline, 0), target)
    eq1 = np.array(
        [
            baseline * math.cos(b1) * math.sin(b2) / math.sin(b2 - b1),
            baseline * math.sin(b1) * math.sin(b2) / math.sin(b2 - b1),
        ]
    )
    assert np.allclose(triangulate((0, 0), b1, (baseline, 0), b2), eq1)
    assert np.allclose(eq1, target)


@pytest.mark.parametrize(
    "c1,b1,c2,b2",
    [
        ((0, 0), 0.3, (1, 0), 0.3),  # parallel
        ((0, 0), 0.0, (2, 0), math.pi),  # anti-parallel, along the baseline
        ((0, 0), math.pi / 4, (2, 0), math.pi / 4 + 1e-12),  # parallel within rounding
        ((0, 0), -math.pi / 4, (2, 0), -3 * math.pi / 4 + math.pi),  # meet behind observer 2
        ((0, 0), math.pi + math.pi / 4, (2, 0), 3 * math.pi / 4),  # behind observer 1
    ],
)
def test_triangulate_no_fix(c1, b1, c2, b2):
    with pytest.raises(NoFix):
        triangulate(c1, b1, c2, b2)


@given(point, point, point)
@settings(max_examples=200)
def test_jacobian_matches_finite_differences_of_triangulate(c1, c2, t):
    assume(well_posed(c1, c2, t))
    assume(abs(math.sin(bearing(c2, t) - bearing(c1, t))) > 0.05)
    b1, b2 = bearing(c1, t), bearing(c2, t)
    J = viewpoint_jacobian(c1, c2, t)
    h = 1e-6
    d1 = (triangulate(c1, b1 + h, c2, b2) - triangulate(c1, b1 - h, c2, b2)) / (2 * h)
    d2 = (triangulate(c1, b1, c2, b2 + h) - triangulate(c1, b1, c2, b2 - h)) / (2 * h)
    fd = np.column_stack([d1, d2])
    assert np.allclose(J, fd, rtol=1e-4, atol=1e-5 * (1 + np.abs(J).max()))


def test_jacobian_is_paper_equation_4_in_baseline_frame():
    baseline, target = 2.0, (0.7, 1.9)
    b1, b2 = bearing((0, 0), target), bearing((baseline, 0), target)
    s = math.sin(b2 - b1)
    eq4 = baseline / s**2 * np.array(
        [
            [math.cos(b2) * math.sin(b2), -math.cos(b1) * math.sin(b1)],
            [math.sin(b2) ** 2, -math.sin(b1) ** 2],
        ]
    )
    assert np.allclose(viewpoint_jacobian((0, 0), (baseline, 0), target), eq4)


@given(point, point, point)
def test_kappa_is_sqrt_det_jjt(c1, c2, t):
    assume(well_posed(c1, c2, t))
    J = viewpoint_jacobian(c1, c2, t)
    assert kappa(c1, c2, t) == pytest.approx(math.sqrt(np.linalg.det(J @ J.T)), rel=1e-6)


def test_kappa_singular_line_has_no_fix():
    with pytest.raises(NoFix):
        kappa((0, 0), (4, 0), (2, 0))  # target on the baseline
    with pytest.raises(NoFix):
        kappa((0, 0), (1, 1), (3, 3))  # target beyond both, collinear
    with pytest.raises(NoFix):
        viewpoint_jacobian((0, 0), (1, 0), (0, 0))  # target at an observer


def test_kappa_field_matches_scalar_and_marks_singular_cells():
    grid = GridSpec(shape=(21, 21), resolution=0.3)
    cam, target = (2.4, 0.9), (3.45, 4.35)
    field, valid = kappa_field(grid, cam, target)
    assert np.all(np.isfinite(field))
    xs, ys = grid.cell_centers()
    checked = 0
    for iy in range(0, 21, 3):
        for ix in range(0, 21, 3):
            p = (xs[iy, ix], ys[iy, ix])
            try:
                expected = kappa(cam, p, target)
            except NoFix:
                assert not valid[iy, ix]
                continue
            assert valid[iy, ix]
            assert field[iy, ix] == pytest.approx(expected, rel=1e-9)
            checked += 1
    assert checked > 40
    # The target sits on the centre of its cell: a camera there has no bearing to it.
    ix, iy = grid.world_to_cell(target)
    assert not valid[iy, ix]
    assert field[iy, ix] == field[valid].max()


def test_kappa_field_is_bimodal_about_the_singular_line():
    """Figure 1: the metric is symmetric under reflection across the camera-target line."""
    cam, target = np.array([0.0, 0.0]), np.array([4.0, 0.0])
    for p in [(1.0, 1.0), (3.0, 2.5), (5.0, 0.7)]:
        mirrored = (p[0], -p[1])
        assert kappa(cam, p, target) == pytest.approx(kappa(cam, mirrored, target))
