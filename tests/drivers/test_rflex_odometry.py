"""Host-side odometry: baseline, int32 wrap-around, jump rejection, straight and turning integration against the
analytic pose."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.angles import wrap_angle
from core.messages import Pose2D
from core.rflex_config import ATRV_MINI
from drivers.rflex.odometry import OdometryIntegrator, counter_delta
from drivers.rflex.protocol import to_int32

TPM = ATRV_MINI.ticks_per_m
TPR = ATRV_MINI.ticks_per_rad
INT32_MAX = 2**31 - 1


@given(st.integers(-2**31, INT32_MAX), st.integers(-2**30, 2**30))
def test_counter_delta_survives_wrap_around(start: int, step: int) -> None:
    assert counter_delta(to_int32(start + step), start) == step


def _feed(odo: OdometryIntegrator, distance_ticks, bearing_ticks, period=0.1, t0=0.0) -> float:
    t = t0
    for d, b in zip(distance_ticks, bearing_ticks, strict=False):
        odo.update(0, to_int32(round(d)), t)
        odo.update(1, to_int32(round(b)), t)
        t += period
    return t


def test_first_report_is_only_the_baseline() -> None:
    odo = OdometryIntegrator(ATRV_MINI)
    assert odo.pose() is None
    odo.update(0, 123456, 0.0)
    assert odo.pose() is None
    odo.update(1, -98765, 0.0)
    assert odo.pose() == Pose2D(0.0, 0.0, 0.0)


def test_straight_line_across_the_int32_limit() -> None:
    odo = OdometryIntegrator(ATRV_MINI)
    start = INT32_MAX - round(0.3 * TPM)  # wraps after 0.3 m
    steps = [start + i * 0.05 * TPM for i in range(41)]  # 2 m at 0.5 m/s, 10 Hz
    _feed(odo, steps, [-2**31 + 5] * 41)
    pose = odo.pose()
    assert pose.x == pytest.approx(2.0, abs=1e-5)
    assert pose.y == pytest.approx(0.0, abs=1e-9) and pose.yaw == pytest.approx(0.0, abs=1e-9)
    assert odo.stats().rejected == 0


def test_backwards_across_the_negative_int32_limit() -> None:
    odo = OdometryIntegrator(ATRV_MINI, Pose2D(1.0, 2.0, math.pi / 2))
    start = -2**31 + round(0.1 * TPM)
    _feed(odo, [start - i * 0.03 * TPM for i in range(21)], [0] * 21)  # 0.6 m backwards facing +y
    pose = odo.pose()
    assert pose.x == pytest.approx(1.0, abs=1e-5) and pose.y == pytest.approx(1.4, abs=1e-5)


def test_rotation_across_the_int32_limit() -> None:
    odo = OdometryIntegrator(ATRV_MINI)
    start = INT32_MAX - 1000
    _feed(odo, [0] * 31, [start + i * 0.1 * TPR for i in range(31)])  # 3 rad
    assert odo.pose().yaw == pytest.approx(wrap_angle(3.0), abs=1e-5)


def test_turning_integration_matches_the_analytic_arc() -> None:
    v, w, period, n = 0.4, 0.5, 0.1, 60  # a 0.8 m radius arc for 6 s (3 rad)
    odo = OdometryIntegrator(ATRV_MINI, Pose2D(0.5, -0.5, 0.2))
    _feed(odo, [v * period * i * TPM for i in range(n + 1)], [w * period * i * TPR for i in range(n + 1)])
    t = n * period
    radius = v / w
    x = 0.5 + radius * (math.sin(0.2 + w * t) - math.sin(0.2))
    y = -0.5 - radius * (math.cos(0.2 + w * t) - math.cos(0.2))
    pose = odo.pose()
    # Only tick rounding separates the two: 1 tick is 5 µm.
    assert pose.x == pytest.approx(x, abs=1e-4) and pose.y == pytest.approx(y, abs=1e-4)
    assert pose.yaw == pytest.approx(wrap_angle(0.2 + w * t), abs=1e-5)


def test_a_dropped_report_delays_motion_but_does_not_lose_it() -> None:
    odo = OdometryIntegrator(ATRV_MINI)
    odo.update(0, 0, 0.0)
    odo.update(1, 0, 0.0)
    odo.update(0, round(0.05 * TPM), 0.1)  # the rotation report of this cycle is lost
    odo.update(0, round(0.10 * TPM), 0.2)
    odo.update(1, round(0.0 * TPR), 0.2)
    assert odo.pose().x == pytest.approx(0.10, abs=1e-5)


def test_implausible_jumps_are_rejected_and_counted() -> None:
    odo = OdometryIntegrator(ATRV_MINI)
    t = _feed(odo, [i * 0.05 * TPM for i in range(11)], [0] * 11)  # 0.5 m
    good = odo.pose()
    # A corrupted distance reading 1000 m away, then back to normal: two steps rejected, no pose error.
    odo.update(0, round(1000 * TPM), t)
    odo.update(0, round(0.55 * TPM), t + 0.1)
    assert odo.stats().rejected == 2
    assert odo.pose() == good  # the 0.05 m step straddling the glitch is lost with it
    # A rotation glitch.
    odo.update(1, round(50 * TPR), t + 0.2)
    assert odo.stats().rejected == 3
    # After the glitch the baseline has moved: normal motion resumes from there.
    odo.update(1, round(50.1 * TPR), t + 0.3)
    assert odo.pose().yaw == pytest.approx(0.1, abs=1e-5)


def test_a_long_gap_allows_a_proportionally_longer_step() -> None:
    odo = OdometryIntegrator(ATRV_MINI)
    odo.update(0, 0, 0.0)
    odo.update(1, 0, 0.0)
    odo.update(0, round(2.0 * TPM), 2.0)  # 2 m in 2 s after an outage: plausible, kept
    odo.update(1, 0, 2.0)
    assert odo.pose().x == pytest.approx(2.0, abs=1e-5)
    assert odo.stats().rejected == 0


def test_counter_reset_costs_one_step() -> None:
    odo = OdometryIntegrator(ATRV_MINI)
    _feed(odo, [5000 * TPM + i * 0.05 * TPM for i in range(5)], [0] * 5)
    before = odo.pose()
    _feed(odo, [i * 0.05 * TPM for i in range(5)], [0] * 5, t0=0.5)  # the base restarted from 0
    assert odo.stats().rejected == 1
    assert odo.pose().x == pytest.approx(before.x + 0.2, abs=1e-5)


def test_lost_frames_do_not_shift_the_pairing_of_distance_and_turn() -> None:
    # Constant curvature, so integrating over two periods as one arc is exact: with frames lost, the pose must
    # equal the lossless one. (Pairing by arrival order would pair each distance with the previous period's turn.)
    v, w, period, n = 0.6, 0.8, 0.1, 50
    lossless, lossy = OdometryIntegrator(ATRV_MINI), OdometryIntegrator(ATRV_MINI)
    lost = {(7, 0), (8, 1), (20, 1), (21, 1), (33, 0), (34, 0), (40, 1)}  # (period, axis)
    for k in range(n + 1):
        for axis, rate, scale in ((0, v, TPM), (1, w, TPR)):
            counter = to_int32(round(rate * period * k * scale))
            lossless.update(axis, counter, k * period)
            if (k, axis) not in lost:
                lossy.update(axis, counter, k * period + 0.001 * axis)
    a, b = lossless.pose(), lossy.pose()
    assert (b.x, b.y, b.yaw) == pytest.approx((a.x, a.y, a.yaw), abs=1e-6)  # tick rounding only
