"""N-observer fusion: the WLS fix, its covariance, κₙ and its identity with the paper's κ, degenerate input."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from core.estimator import fix_covariance
from core.fusion import (
    Fix,
    bearing_information,
    fuse,
    information_shares,
    kappa_n,
    kappa_n_field,
    singular_direction,
)
from core.geometry import MIN_SIN_GAMMA, NoFix, bearing, kappa, kappa_field, triangulate
from core.grid import GridSpec
from core.messages import Bearing

coord = st.floats(-10.0, 10.0, allow_nan=False)
point = st.tuples(coord, coord)
sigma = st.floats(1e-3, 1.0)


def bearings_to(origins, target, noise=None) -> list[Bearing]:
    """Exact (or ``noise``-perturbed, rad per observer) bearings from ``origins`` to ``target``."""
    out = []
    for i, c in enumerate(origins):
        b = bearing(c, target) + (0.0 if noise is None else noise[i])
        out.append(Bearing(f"cam{i}", (float(c[0]), float(c[1])), b, 0.0))
    return out


def spread(origins, target, min_range=0.2, min_sin=1e-2) -> bool:
    """Every observer clear of the target, and some pair of rays well apart (a well-posed fix)."""
    if any(math.dist(c, target) < min_range for c in origins):
        return False
    angles = [bearing(c, target) for c in origins]
    return max(abs(math.sin(a - b)) for a, b in itertools.combinations(angles, 2)) > min_sin


# ---- the identity with the paper's κ (issue 13, "Must show")


@given(point, point, point)
def test_kappa_n_of_two_observers_with_unit_sigma_is_the_papers_kappa(c1, c2, t):
    """κₙ = det(I)^(-1/2) with σ₁ = σ₂ = 1 rad equals κ = r₁r₂/|sin γ| (core.geometry.kappa) wherever κ is defined,
    and both say NoFix at the same places."""
    r1, r2 = math.dist(c1, t), math.dist(c2, t)
    sin_gamma = 0.0
    if r1 * r2 > 0.0:
        # |sin γ| from the cross product; kappa's goes through atan2 and loses ~1e-15 absolute, so at the NoFix
        # threshold itself the two may round to different sides: that sliver is left out.
        sin_gamma = abs((t[0] - c1[0]) * (t[1] - c2[1]) - (t[1] - c1[1]) * (t[0] - c2[0])) / (r1 * r2)
        assume(abs(sin_gamma - MIN_SIN_GAMMA) > 1e-14)
    try:
        expected = kappa(c1, c2, t)
    except NoFix:
        with pytest.raises(NoFix):
            kappa_n([c1, c2], t)
        return
    # kappa's relative error grows as 1e-15 / |sin γ| near the singular line; κₙ keeps full precision there.
    assert kappa_n([c1, c2], t) == pytest.approx(expected, rel=1e-12 + 4e-15 / sin_gamma)


@given(point, point, point, sigma, sigma)
def test_kappa_n_scales_with_both_sigmas(c1, c2, t, s1, s2):
    """κₙ = σ₁σ₂·κ in general; for equal σ it is σ²κ."""
    assume(spread([c1, c2], t))
    assert kappa_n([c1, c2], t, [s1, s2]) == pytest.approx(s1 * s2 * kappa(c1, c2, t), rel=1e-9)
    assert kappa_n([c1, c2], t, s1) == pytest.approx(s1**2 * kappa(c1, c2, t), rel=1e-9)


def test_kappa_n_identity_at_the_papers_figure_geometry():
    """Camera 1 at the origin, target 3 m along +x, the mobile camera above: κ = r1 r2 / sin γ by hand."""
    c1, t, c2 = (0.0, 0.0), (3.0, 0.0), (3.0, 4.0)
    # r1 = 3, r2 = 4, the rays meet at a right angle: κ = 12.
    assert kappa(c1, c2, t) == pytest.approx(12.0)
    assert kappa_n([c1, c2], t) == pytest.approx(12.0, rel=1e-15)
    assert kappa_n([c1, c2], t, 0.01) == pytest.approx(12.0e-4, rel=1e-15)


@given(point, point, point, sigma)
def test_two_observer_covariance_is_the_estimators(c1, c2, t, s):
    """I⁻¹ = σ² J Jᵀ: the N-observer covariance reduces to core.estimator.fix_covariance for two cameras."""
    assume(spread([c1, c2], t))
    cov = np.linalg.inv(bearing_information([c1, c2], t, s))
    ref = fix_covariance(c1, c2, np.asarray(t), s)
    assert np.allclose(cov, ref, rtol=1e-7, atol=1e-12 * float(np.abs(ref).max()))


def test_kappa_n_field_with_one_camera_is_kappa_field():
    grid = GridSpec(shape=(30, 40), resolution=0.25)
    cam, target = (1.1, 2.3), (6.2, 4.9)
    ref, ref_valid = kappa_field(grid, cam, target)
    values, valid = kappa_n_field(grid, [cam], target)
    assert np.array_equal(valid, ref_valid)
    assert np.allclose(values, ref, rtol=1e-9)


def test_kappa_n_field_matches_pointwise_kappa_n_with_many_observers():
    grid = GridSpec(shape=(12, 16), resolution=0.5)
    fixed = [(0.3, 0.4), (7.5, 5.5), (0.2, 5.6)]
    target = (4.1, 2.9)
    values, valid = kappa_n_field(grid, fixed, target, [0.5, 1.0, 2.0], mobile_sigma=0.7)
    xs, ys = grid.cell_centers()
    for iy, ix in itertools.product(range(grid.ny), range(grid.nx)):
        cell = (xs[iy, ix], ys[iy, ix])
        expected = kappa_n([*fixed, cell], target, [0.5, 1.0, 2.0, 0.7])
        assert valid[iy, ix]
        assert values[iy, ix] == pytest.approx(expected, rel=1e-12)


def test_kappa_n_field_without_fixed_observers_is_all_invalid():
    grid = GridSpec(shape=(4, 5), resolution=1.0)
    values, valid = kappa_n_field(grid, [], (2.5, 2.5))
    assert not valid.any()
    assert np.array_equal(values, np.ones(grid.shape))


def test_singular_direction_is_the_camera_target_line_for_one_camera_and_none_for_two():
    d = singular_direction([(0.0, 0.0)], (3.0, 4.0))
    assert d == pytest.approx((0.6, 0.8))
    assert singular_direction([(0.0, 0.0), (6.0, 8.0)], (3.0, 4.0)) is not None  # both on the same line
    assert singular_direction([(0.0, 0.0), (3.0, 0.0)], (3.0, 4.0)) is None
    assert singular_direction([], (3.0, 4.0)) is None


# ---- the fix


@given(point, point, point)
@example((9.3125, 0.0), (-5.75, -8.8125), (-0.5, -5.75))  # sin γ ≈ 1e-3: the steps stalled at 4e-10 m, above 1e-12
def test_fix_of_two_exact_bearings_is_triangulate(c1, c2, t):
    assume(spread([c1, c2], t, min_sin=1e-3))
    bs = bearings_to([c1, c2], t)
    try:
        ref = triangulate(c1, bs[0].bearing, c2, bs[1].bearing)
    except NoFix:
        with pytest.raises(NoFix):
            fuse(bs, 0.01)
        return
    fix = fuse(bs, 0.01)
    scale = max(1.0, math.dist(c1, t), math.dist(c2, t))
    assert np.allclose(fix.z, ref, atol=1e-7 * scale)
    assert np.allclose(fix.residuals, 0.0, atol=1e-7)


@given(st.lists(point, min_size=3, max_size=7), point)
def test_fix_of_exact_bearings_is_the_target(origins, t):
    assume(spread(origins, t))
    fix = fuse(bearings_to(origins, t), 0.02)
    scale = max(1.0, *(math.dist(c, t) for c in origins))
    assert np.allclose(fix.z, t, atol=1e-7 * scale)
    assert sum(fix.shares) == pytest.approx(1.0)
    assert fix.kappa_n == pytest.approx(kappa_n(origins, t, 0.02), rel=1e-6)


@settings(max_examples=60)
@given(
    st.lists(point, min_size=3, max_size=6),
    point,
    st.lists(st.floats(-0.05, 0.05), min_size=6, max_size=6),
    st.lists(st.floats(0.005, 0.05), min_size=6, max_size=6),
)
def test_noisy_fix_is_the_weighted_least_squares_point_of_numpy(origins, t, noise, sigmas):
    """At the fix, numpy's least squares of the lines weighted by 1/(rᵢσᵢ) (ranges to the fix) gives the fix back."""
    assume(spread(origins, t, min_range=1.0, min_sin=0.2))
    s = np.array(sigmas[: len(origins)])
    try:
        fix = fuse(bearings_to(origins, t, noise), s)
    except NoFix:
        return  # noise may put the point behind an observer; checked separately
    c = np.asarray(origins)
    b = np.array([bearing(o, t) + noise[i] for i, o in enumerate(origins)])
    n = np.stack([-np.sin(b), np.cos(b)], axis=1)
    r = np.hypot(*(fix.z[None, :] - c).T)
    sw = 1.0 / (r * s)
    ref = np.linalg.lstsq(n * sw[:, None], (n * c).sum(axis=1) * sw, rcond=None)[0]
    assert np.allclose(fix.z, ref, atol=1e-8 * max(1.0, float(r.max())))


def test_covariance_matches_the_scatter_of_noisy_fixes():
    """Monte Carlo: the spread of fixes from noisy bearings is the reported covariance I⁻¹ (within sampling error)."""
    rng = np.random.default_rng(7)
    origins = [(0.0, 0.0), (8.0, 0.5), (3.0, 7.0)]
    t = (4.0, 2.5)
    s = np.array([0.01, 0.02, 0.005])
    fixes = np.array([fuse(bearings_to(origins, t, rng.normal(0.0, s)), s).z for _ in range(3000)])
    expected = np.linalg.inv(bearing_information(origins, t, s))
    scatter = np.cov(fixes.T)
    assert np.allclose(fixes.mean(axis=0), t, atol=3 * math.sqrt(expected.max() / len(fixes)) + 1e-4)
    # Each entry within 10 % of the largest: 3000 samples give a 2.6 % standard error on a variance.
    assert np.allclose(scatter, expected, atol=0.1 * float(np.abs(expected).max()))


def test_fix_reports_its_observers_residuals_and_shares():
    origins = [(0.0, 0.0), (8.0, 0.0), (4.0, 8.0)]
    fix = fuse(bearings_to(origins, (4.0, 3.0), [0.01, -0.01, 0.0]), 0.01)
    assert isinstance(fix, Fix)
    assert fix.observers == ("cam0", "cam1", "cam2")
    assert len(fix.residuals) == 3 and max(abs(r) for r in fix.residuals) < 0.02
    assert all(0.0 < x < 1.0 for x in fix.shares)
    assert fix.R.shape == (2, 2) and np.allclose(fix.R, fix.R.T)
    assert fix.iterations >= 2


def test_two_observers_share_the_information_equally():
    assert information_shares([(0.0, 0.0), (5.0, 1.0)], (2.0, 3.0)) == pytest.approx([0.5, 0.5])


def test_a_redundant_observer_holds_a_smaller_share():
    """A third camera next to the first adds along the direction the first already pins."""
    shares = information_shares([(0.0, 0.0), (4.0, -4.0), (0.0, 0.1)], (4.0, 0.0))
    assert shares[1] > shares[0] and shares[1] > shares[2]
    assert shares.sum() == pytest.approx(1.0)


# ---- degenerate and hostile input


def test_parallel_bearings_give_no_fix():
    bs = [Bearing(f"c{i}", (0.0, float(i)), 0.3, 0.0) for i in range(4)]
    with pytest.raises(NoFix, match="parallel"):
        fuse(bs, 0.01)


def test_collinear_observers_give_no_kappa_n():
    with pytest.raises(NoFix, match="one line"):
        kappa_n([(0.0, 0.0), (1.0, 0.0), (5.0, 0.0)], (3.0, 0.0))


def test_observer_at_the_target_has_no_bearing():
    with pytest.raises(NoFix, match="at the target"):
        kappa_n([(0.0, 0.0), (3.0, 4.0)], (3.0, 4.0))
    with pytest.raises(NoFix, match="at the target"):
        kappa_n_field(GridSpec(shape=(3, 3), resolution=1.0), [(1.5, 1.5)], (1.5, 1.5))


def test_fix_on_an_observer_is_no_fix():
    # Both lines pass through camera 0's position: the point they meet is the camera itself.
    bs = [Bearing("a", (0.0, 0.0), 0.0, 0.0), Bearing("b", (3.0, 3.0), math.atan2(-3.0, -3.0), 0.0)]
    with pytest.raises(NoFix, match="lies on the a camera"):
        fuse(bs, 0.01)


def test_fix_behind_an_observer_is_no_fix():
    bs = [Bearing("a", (0.0, 0.0), 0.0, 0.0), Bearing("b", (5.0, 5.0), math.pi / 2, 0.0)]  # meet at (5, 0)
    with pytest.raises(NoFix, match="behind the b camera"):
        fuse(bs, 0.01)


def test_fewer_than_two_bearings_is_no_fix():
    with pytest.raises(NoFix, match="two observers"):
        fuse([Bearing("a", (0.0, 0.0), 0.0, 0.0)], 0.01)
    with pytest.raises(NoFix):
        fuse([], 0.01)
    with pytest.raises(NoFix):
        kappa_n([(0.0, 0.0)], (1.0, 1.0))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_bearing_or_origin_is_a_value_error(bad):
    good = Bearing("a", (0.0, 0.0), 0.5, 0.0)
    with pytest.raises(ValueError, match="bad camera's bearing must be finite"):
        fuse([good, Bearing("bad", (3.0, 0.0), bad, 0.0)], 0.01)
    with pytest.raises(ValueError, match="bad camera's origin must be finite"):
        fuse([good, Bearing("bad", (bad, 0.0), 2.0, 0.0)], 0.01)
    with pytest.raises(ValueError, match="target must be finite"):
        kappa_n([(0.0, 0.0), (1.0, 0.0)], (bad, 1.0))
    assert not isinstance(ValueError("x"), NoFix)


@pytest.mark.parametrize("bad", [0.0, -0.01, math.nan, math.inf])
def test_sigma_must_be_finite_and_positive(bad):
    bs = bearings_to([(0.0, 0.0), (4.0, 0.0)], (2.0, 2.0))
    with pytest.raises(ValueError, match="sigma of observer"):
        fuse(bs, bad)
    with pytest.raises(ValueError, match="sigma of observer 1"):
        kappa_n([(0.0, 0.0), (4.0, 0.0)], (2.0, 2.0), [0.1, bad])


def test_wrong_shapes_and_types_are_value_errors():
    with pytest.raises(ValueError, match="shape"):
        kappa_n([(0.0, 0.0, 1.0)], (1.0, 1.0))
    with pytest.raises(ValueError, match="pairs"):
        kappa_n("not points", (1.0, 1.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="sigmas must be"):
        kappa_n([(0.0, 0.0), (1.0, 0.0)], (1.0, 1.0), [0.1, 0.2, 0.3])


def test_huge_coordinates_never_give_nan():
    """Ranges of 1e200 m overflow the weights: the answer is NoFix, never a NaN or an inf fix."""
    bs = bearings_to([(0.0, 0.0), (1e200, 0.0)], (5e199, 5e199))
    with pytest.raises(NoFix):
        fuse(bs, 0.01)
    with pytest.raises(NoFix):
        kappa_n([(0.0, 0.0), (1e200, 0.0)], (5e199, 5e199))


# ---- properties


@given(st.lists(point, min_size=2, max_size=6), point, st.randoms(use_true_random=False), sigma)
def test_kappa_n_and_fix_do_not_depend_on_the_observers_order(origins, t, rnd, s):
    assume(spread(origins, t))
    order = list(range(len(origins)))
    rnd.shuffle(order)
    shuffled = [origins[i] for i in order]
    assert kappa_n(shuffled, t, s) == pytest.approx(kappa_n(origins, t, s), rel=1e-9)
    noise = [0.003 * math.sin(7.0 * i) for i in range(len(origins))]
    try:
        a = fuse(bearings_to(origins, t, noise), s)
    except NoFix:
        return
    b = fuse([bearings_to(origins, t, noise)[i] for i in order], s)
    assert np.allclose(a.z, b.z, atol=1e-9 * max(1.0, *(math.dist(c, t) for c in origins)))
    assert np.allclose(np.array(b.shares), np.array(a.shares)[order], atol=1e-9)


@given(st.lists(point, min_size=2, max_size=6), point, point, sigma, sigma)
def test_adding_an_observer_never_increases_kappa_n(origins, t, extra, s, s_extra):
    """Information only grows: κₙ with one more bearing is at most κₙ without it."""
    assume(spread(origins, t) and math.dist(extra, t) > 1e-3)
    before = kappa_n(origins, t, s)
    after = kappa_n([*origins, extra], t, [s] * len(origins) + [s_extra])
    assert after <= before * (1.0 + 1e-12)
