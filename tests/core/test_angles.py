"""core.angles: one wrapping convention, (−π, π], for scalars and arrays alike."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.angles import TAU, wrap_angle

FINITE = st.floats(min_value=-1e12, max_value=1e12, allow_nan=False)


@given(FINITE)
def test_a_wrapped_angle_lies_in_the_half_open_range_and_points_the_same_way(angle: float) -> None:
    wrapped = wrap_angle(angle)
    assert -math.pi < wrapped <= math.pi
    # The same direction: whole turns apart, up to the rounding of removing them (ulp of the input's size).
    assert math.cos(wrapped - angle) == pytest.approx(1.0, abs=1e-6)


@given(st.floats(min_value=-math.pi, max_value=math.pi, exclude_min=True))
def test_an_angle_in_range_comes_back_bit_for_bit(angle: float) -> None:
    assert wrap_angle(angle) == angle and wrap_angle(wrap_angle(angle)) == angle


@pytest.mark.parametrize(("angle", "expected"), [(math.pi, math.pi), (-math.pi, math.pi), (1e-20, 1e-20),
                                                 (-1e-20, -1e-20), (3 * math.pi, math.pi), (TAU, 0.0),
                                                 (-0.5 * math.pi - TAU, -0.5 * math.pi)])
def test_the_ends_and_small_angles(angle: float, expected: float) -> None:
    assert wrap_angle(angle) == pytest.approx(expected, abs=1e-15, rel=1e-12)


def test_atan2_results_are_already_wrapped() -> None:
    """Bearings from atan2, -π included as atan2(-0.0, -1.0) gives it, are fixed points (apart from -π -> π)."""
    ys, xs = np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41))
    bearings = np.arctan2(ys, xs).ravel()
    assert np.array_equal(wrap_angle(bearings), bearings)
    assert wrap_angle(math.atan2(-0.0, -1.0)) == math.pi


def test_arrays_and_scalars_give_the_same_bits() -> None:
    angles = np.random.default_rng(0).uniform(-1e6, 1e6, 10_000)
    wrapped = wrap_angle(angles)
    assert wrapped.shape == angles.shape
    assert all(wrap_angle(float(a)) == w for a, w in zip(angles, wrapped, strict=True))


def test_a_scalar_gives_a_float_and_an_array_an_array_of_its_shape() -> None:
    assert type(wrap_angle(7.0)) is float and type(wrap_angle(np.float64(7.0))) is float
    assert wrap_angle(np.zeros((2, 3))).shape == (2, 3)


def test_non_finite_angles_become_nan() -> None:
    assert math.isnan(wrap_angle(math.inf)) and math.isnan(wrap_angle(-math.inf))
    assert np.isnan(wrap_angle(np.array([math.inf, math.nan]))).all()
