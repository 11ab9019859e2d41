"""The estimator's delay compensation: bearings stamped when their frames were taken (nodes on other hosts) give the
estimate of ``now``, not of the frame's time; bearings stamped ``now`` behave as before."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.estimator import TrackingEstimator
from core.geometry import bearing
from core.grid import GridSpec
from core.messages import Bearing

GRID = GridSpec((100, 100), 0.1)  # a 10 m x 10 m empty room
OCCUPIED = np.zeros((100, 100), dtype=bool)
CAMERAS = ((1.0, 1.0), (9.0, 1.0))
SPEED = 0.8  # m/s along +x


def person(t: float) -> tuple[float, float]:
    return (2.0 + SPEED * t, 6.0)


def run(delay: float, stamped: bool, cycles: int = 60, dt: float = 0.1) -> tuple[float, float]:
    """Track the walking person with bearings of frames ``delay`` s old, stamped at the frame's time (``stamped``)
    or at the cycle's; the last estimate's error against the person's true position now (m) and its fix age (s)."""
    estimator = TrackingEstimator(GRID)
    estimate = None
    for k in range(1, cycles + 1):
        now = k * dt
        seen = now - delay
        stamp = seen if stamped else now
        bearings = [Bearing(f"c{i}", c, bearing(c, person(seen)), stamp) for i, c in enumerate(CAMERAS)]
        estimate = estimator.step_all(bearings, now, OCCUPIED)
    assert estimate is not None and estimate.position is not None and estimate.ok
    return math.dist(estimate.position, person(cycles * dt)), estimate.fix_age(cycles * dt)


def test_a_delayed_fix_is_carried_to_now() -> None:
    delay = 0.08  # under a cycle, as on a LAN
    lag_error, _ = run(delay, stamped=False)
    compensated, age = run(delay, stamped=True)
    assert lag_error == pytest.approx(SPEED * delay, rel=0.15)  # the reference: uncompensated, it lags v * delay
    assert compensated < 0.1 * lag_error
    assert age == pytest.approx(delay)


def test_two_cameras_stepped_equals_step_all_with_delay() -> None:
    a, b = TrackingEstimator(GRID), TrackingEstimator(GRID)
    for k in range(1, 30):
        now = k * 0.1
        seen = now - 0.05
        pair = [Bearing(n, c, bearing(c, person(seen)), seen) for n, c in zip(("stationary", "mobile"), CAMERAS,
                                                                             strict=True)]
        ea, eb = a.step(pair[0], pair[1], now, OCCUPIED), b.step_all(pair, now, OCCUPIED)
        assert ea.position == pytest.approx(eb.position, abs=1e-9) and ea.state is eb.state


@settings(max_examples=40, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-100, 100)), min_size=2,
                max_size=2))
def test_any_stamp_keeps_the_estimate_finite_and_of_now(stamps: list[float]) -> None:
    """Stamps from the future, the far past, NaN or infinity are clamped: the estimate stays finite and is of now."""
    estimator = TrackingEstimator(GRID)
    for k in range(1, 8):
        now = k * 0.1
        bearings = [Bearing(f"c{i}", c, bearing(c, person(now)), now + s * 0 if k < 7 else s)
                    for i, (c, s) in enumerate(zip(CAMERAS, stamps, strict=True))]
        estimate = estimator.step_all(bearings, now, OCCUPIED)
    assert estimate.stamp == pytest.approx(0.7)
    assert estimate.position is not None and all(math.isfinite(v) for v in estimate.position)
    assert estimate.last_fix_stamp is not None and 0.6 - 1e-9 <= estimate.last_fix_stamp <= 0.7 + 1e-9
