"""Panorama model: column ↔ heading, seam wrap, donut headings and unwarp geometry."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.angles import wrap_angle
from core.panorama import DonutGeometry, PanoramaCalibration, Unwarper, world_bearing


@settings(max_examples=200, deadline=None)
@given(
    width=st.integers(8, 4000),
    theta0=st.floats(-10.0, 10.0),
    direction=st.sampled_from([1, -1]),
    frac=st.floats(0.0, 1.0, exclude_max=True),
)
def test_column_heading_round_trip(width: int, theta0: float, direction: int, frac: float) -> None:
    cal = PanoramaCalibration(width=width, height=10, theta0=theta0, direction=direction)
    u = frac * width
    heading = cal.column_to_heading(u)
    assert -math.pi < heading <= math.pi
    back = cal.heading_to_column(heading)
    assert 0.0 <= back < width
    # equal modulo W (u just below W may come back as just above 0)
    assert min(abs(back - u), width - abs(back - u)) < 1e-6 * width


def test_headings_wrap_at_the_seam() -> None:
    cal = PanoramaCalibration(width=1440, height=360, theta0=math.radians(170.0), direction=1)
    step = cal.rad_per_column
    # columns on either side of the seam are one column apart in heading, across ±π
    assert wrap_angle(cal.column_to_heading(0) - cal.column_to_heading(1439)) == pytest.approx(step)
    assert cal.column_to_heading(1440) == pytest.approx(cal.column_to_heading(0))
    # theta0 is the left edge of column 0, which is the right edge of column W−1 as well
    assert cal.heading_to_column(cal.theta0 + step / 2) == pytest.approx(0.0, abs=1e-9)
    assert cal.heading_to_column(cal.theta0 - step / 2) == pytest.approx(1439.0)
    # the π boundary falls inside the ring without a jump in columns
    u_pi = cal.heading_to_column(math.pi)
    assert cal.heading_to_column(math.pi - 1e-9) == pytest.approx(u_pi, abs=1e-5)
    assert cal.heading_to_column(-math.pi + 1e-9) == pytest.approx(u_pi, abs=1e-5)


def test_direction_reverses_headings() -> None:
    plus = PanoramaCalibration(width=360, height=10, theta0=0.3, direction=1)
    minus = PanoramaCalibration(width=360, height=10, theta0=0.3, direction=-1)
    for u in (0.0, 45.5, 200.0):
        turned = wrap_angle(plus.column_to_heading(u) - 0.3)
        assert turned == pytest.approx(-wrap_angle(minus.column_to_heading(u) - 0.3))


def test_world_bearing_is_yaw_plus_heading_wrapped() -> None:
    assert world_bearing(math.radians(170), math.radians(20)) == pytest.approx(math.radians(-170))
    assert world_bearing(-math.pi / 2, math.pi / 4) == pytest.approx(-math.pi / 4)


@pytest.mark.parametrize("theta0, direction", [(0.0, 1), (1.1, -1), (-2.5, 1)])
@pytest.mark.parametrize("azimuth_deg", [10.0, 137.0, 251.0, 359.9])
def test_marker_in_donut_lands_in_expected_column(theta0: float, direction: int, azimuth_deg: float) -> None:
    donut = DonutGeometry(image_width=481, image_height=461, cx=240.0, cy=230.0, r_inner=50.0, r_outer=220.0)
    cal = PanoramaCalibration(width=720, height=120, theta0=theta0, direction=direction, donut=donut)
    image = np.zeros(cal.source_shape, dtype=np.uint8)
    radius = 120.0
    a = math.radians(azimuth_deg)
    mx, my = donut.cx + radius * math.cos(a), donut.cy + radius * math.sin(a)
    cv2.circle(image, (round(mx), round(my)), 4, (255, 255, 255), -1)

    unwarped = Unwarper.build(cal)(image)
    assert unwarped.shape == cal.shape
    column_mass = unwarped[..., 0].astype(float).sum(axis=0)
    row_mass = unwarped[..., 0].astype(float).sum(axis=1)
    # circular centroid of the marker's columns (it may sit on the seam)
    phase = np.angle((column_mass * np.exp(2j * np.pi * np.arange(720) / 720)).sum())
    column = (phase / (2 * np.pi) * 720) % 720
    row = (row_mass * np.arange(120)).sum() / row_mass.sum()

    expected_column = cal.heading_to_column(cal.donut_heading(round(mx), round(my)))
    assert min(abs(column - expected_column), 720 - abs(column - expected_column)) < 1.0
    # radius r ↦ row (r_out − r)/(r_out − r_in)·H − 0.5
    assert row == pytest.approx((220.0 - math.hypot(round(mx) - 240, round(my) - 230)) / 170.0 * 120 - 0.5, abs=1.0)
    # and the unwarped column's heading is the donut pixel's heading
    error = wrap_angle(cal.column_to_heading(column) - cal.donut_heading(mx, my))
    assert error == pytest.approx(0.0, abs=2 * cal.rad_per_column)


def test_unwarp_maps_are_fixed_point() -> None:
    donut = DonutGeometry(image_width=200, image_height=200, cx=100, cy=100, r_inner=10, r_outer=90)
    unwarper = Unwarper.build(PanoramaCalibration(width=360, height=60, donut=donut))
    assert unwarper.map1.dtype == np.int16 and unwarper.map1.shape == (60, 360, 2)


def test_bad_calibrations_are_rejected() -> None:
    with pytest.raises(ValueError):
        PanoramaCalibration(direction=0)
    with pytest.raises(ValueError):
        DonutGeometry(image_width=10, image_height=10, cx=5, cy=5, r_inner=6, r_outer=5)
    with pytest.raises(ValueError):
        Unwarper.build(PanoramaCalibration())
