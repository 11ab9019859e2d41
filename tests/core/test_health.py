"""core.health: thresholds grade values OK / AMBER / RED; assess builds one graded Health; hostile values are RED."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.health import UNMEASURED, Gauge, Health, HealthLimits, Level, Threshold, assess


def test_rising_threshold_grades_by_the_limits() -> None:
    t = Threshold(0.5, 2.0)
    assert [t.level(v) for v in (0.0, 0.5, 0.51, 2.0, 2.01, 1e9)] == [
        Level.OK, Level.OK, Level.AMBER, Level.AMBER, Level.RED, Level.RED]


def test_falling_threshold_is_worse_below() -> None:
    t = Threshold(23.25, 22.0, rising=False)
    assert [t.level(v) for v in (25.0, 23.25, 23.0, 22.0, 21.9, 0.0)] == [
        Level.OK, Level.OK, Level.AMBER, Level.AMBER, Level.RED, Level.RED]


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("rising", [True, False])
def test_a_value_nothing_vouches_for_is_red(value: float, rising: bool) -> None:
    t = Threshold(1.0, 2.0) if rising else Threshold(2.0, 1.0, rising=False)
    assert t.level(value) is Level.RED


def test_unmeasured_is_ok() -> None:
    assert Threshold(1.0, 2.0).level(None) is Level.OK


@pytest.mark.parametrize(("amber", "red", "rising", "words"), [
    (2.0, 1.0, True, "below red"),
    (1.0, 1.0, True, "below red"),
    (1.0, 2.0, False, "above red"),
    (math.nan, 1.0, True, "finite"),
    (0.0, math.inf, True, "finite"),
    ("1", 2.0, True, "finite"),
    (True, 2.0, True, "finite"),
    (1.0, None, True, "finite"),
])
def test_threshold_refuses_limits_in_the_wrong_order_or_not_finite(amber, red, rising, words) -> None:
    with pytest.raises(ValueError, match=words):
        Threshold(amber, red, rising)


@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6),
       st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6),
       st.floats(allow_nan=False, allow_infinity=False, min_value=1e-6, max_value=1e6),
       st.booleans())
def test_levels_never_get_better_as_the_value_gets_worse(a: float, b: float, gap: float, rising: bool) -> None:
    amber = min(a, b)
    t = Threshold(amber, amber + gap) if rising else Threshold(amber + gap, amber, rising=False)
    low, high = sorted((a, b))
    worse, better = (high, low) if rising else (low, high)
    assert t.level(worse) >= t.level(better)


DEFAULTS = HealthLimits()


def _assess(limits: HealthLimits = DEFAULTS, **overrides: object) -> Health:
    values: dict[str, object] = {"stamp": 1.0, "stationary_camera_age_s": 0.1, "mobile_camera_age_s": 0.1,
                                 "odometry_age_s": 0.05, "plan_age_s": 0.2, "fix_age_s": 0.0, "latency_s": 0.003,
                                 "link_ok": True, "battery_v": 25.0}
    values.update(overrides)
    return assess(limits, **values)  # type: ignore[arg-type]


def test_a_healthy_moment_is_ok_everywhere() -> None:
    health = _assess()
    assert health.level is Level.OK
    assert [name for name, _ in health.gauges()] == [
        "stationary_camera", "mobile_camera", "odometry", "plan", "fix", "link", "battery"]
    assert health.odometry == Gauge(0.05, Level.OK) and health.stamp == 1.0


@pytest.mark.parametrize(("field", "value", "gauge", "level"), [
    ("mobile_camera_age_s", 0.7, "mobile_camera", Level.AMBER),
    ("stationary_camera_age_s", 3.0, "stationary_camera", Level.RED),
    ("odometry_age_s", 0.4, "odometry", Level.AMBER),
    ("odometry_age_s", 1.5, "odometry", Level.RED),
    ("plan_age_s", 6.0, "plan", Level.RED),
    ("fix_age_s", 3.0, "fix", Level.AMBER),
    ("latency_s", 0.2, "link", Level.AMBER),
    ("latency_s", math.nan, "link", Level.RED),
    ("battery_v", 23.0, "battery", Level.AMBER),
    ("battery_v", 21.0, "battery", Level.RED),
])
def test_one_bad_source_sets_its_gauge_and_the_overall_level(field, value, gauge, level) -> None:
    health = _assess(**{field: value})
    assert getattr(health, gauge).level is level
    assert health.level is level
    assert all(g.level is Level.OK for name, g in health.gauges() if name != gauge)


def test_a_lost_link_is_red_whatever_its_last_round_trip() -> None:
    health = _assess(link_ok=False, latency_s=0.001)
    assert health.link == Gauge(0.001, Level.RED) and health.level is Level.RED


def test_limits_are_the_callers() -> None:
    strict = HealthLimits(odometry_age_s=Threshold(0.01, 0.02))
    assert _assess(strict).odometry.level is Level.RED


def test_unmeasured_health_is_ok_with_nothing_measured() -> None:
    assert UNMEASURED.level is Level.OK
    assert all(g.value is None for _, g in UNMEASURED.gauges())
