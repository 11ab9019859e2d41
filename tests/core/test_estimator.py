"""The tracking filter: J Σθ Jᵀ weighting, Mahalanobis and map gating, confirmation, coasting and loss."""

from __future__ import annotations

import itertools
import math

import numpy as np

from core.estimator import TrackerConfig, TrackingEstimator, fix_covariance
from core.geometry import bearing
from core.grid import GridSpec
from core.messages import Bearing, TargetState

GRID = GridSpec((30, 30), 0.2)  # a 6 x 6 m room
FREE = np.zeros(GRID.shape, dtype=bool)
CAMERA = (0.5, 0.5)
ROBOT = (5.5, 0.5)


def bearings(target, robot=ROBOT, now=0.0):
    """Exact (stationary, mobile) bearings to ``target`` (world m)."""
    return (
        Bearing("stationary", CAMERA, bearing(CAMERA, target), now),
        Bearing("mobile", robot, bearing(robot, target), now),
    )


def track(estimator, points, t0=0.0, dt=0.1, occupied=FREE, robot=ROBOT):
    """Feed a fix at each point, ``dt`` s apart (bearings stamped at their cycle's time); returns the estimates."""
    return [estimator.step(*bearings(p, robot, t0 + i * dt), t0 + i * dt, occupied) for i, p in enumerate(points)]


def walking(n, start=(2.0, 3.0), velocity=(0.5, 0.0), dt=0.1):
    return [(start[0] + velocity[0] * i * dt, start[1] + velocity[1] * i * dt) for i in range(n)]


def test_a_walk_is_confirmed_then_tracked_with_its_velocity():
    est = TrackingEstimator(GRID)
    out = track(est, walking(30))
    assert [e.state for e in out[:2]] == [TargetState.SUSPECT] * 2  # one false match cannot start an OK track
    assert all(e.state is TargetState.OK for e in out[2:])
    last = out[-1]
    assert math.dist(last.position, walking(30)[-1]) < 0.02
    assert np.allclose(last.velocity, (0.5, 0.0), atol=0.05)
    assert last.last_fix_stamp == out[-1].stamp


def test_an_outlier_ten_metres_away_is_rejected_and_the_track_holds():
    big = GridSpec((100, 100), 0.2)  # a 20 m room, so that only the Mahalanobis gate can reject the outlier
    free = np.zeros(big.shape, dtype=bool)
    est = TrackingEstimator(big)
    track(est, [(3.0, 3.0)] * 10, occupied=free)
    far = (3.0 + 10.0 / math.sqrt(2), 3.0 + 10.0 / math.sqrt(2))  # 10 m on along the stationary camera's ray
    out = est.step(*bearings(far), 1.0, free)
    assert out.state is TargetState.SUSPECT and "jumped 10.00 m" in out.reason
    assert math.dist(out.position, (3.0, 3.0)) < 0.01


def test_a_fix_outside_the_room_or_inside_an_obstacle_is_never_ok():
    occupied = FREE.copy()
    occupied[14:16, 14:16] = True  # (2.8..3.2, 2.8..3.2) m
    for target, words in (((3.0, 3.0), "inside an obstacle"), ((3.0, 7.0), "outside the room")):
        est = TrackingEstimator(GRID)
        out = track(est, [target] * 20, occupied=occupied)
        assert all(e.state is TargetState.LOST and words in e.reason for e in out)
        assert all(e.position is None for e in out)


def test_a_fix_near_the_singular_line_is_weak():
    on_baseline = (3.0, 0.52)  # almost on the line through both observers
    good = (3.0, 3.0)
    weak_cov = fix_covariance(CAMERA, ROBOT, np.array(on_baseline), math.radians(1.0))
    good_cov = fix_covariance(CAMERA, ROBOT, np.array(good), math.radians(1.0))
    assert np.linalg.eigvalsh(weak_cov)[-1] > 100 * np.linalg.eigvalsh(good_cov)[-1]
    # A track at the singular line never reaches OK on its own fixes: the filter knows they are weak.
    est = TrackingEstimator(GRID)
    out = track(est, [on_baseline] * 20)
    assert all(e.state is not TargetState.OK for e in out)
    # On a track confirmed at (3, 3), the same fix 0.1 m off along the camera's ray moves the estimate far less when
    # the robot stands almost in line with the camera and the target than when it sees them at right angles.
    offset = (3.07, 3.07)
    moved = {}
    for name, robot in (("weak", (5.0, 5.05)), ("strong", ROBOT)):
        est = TrackingEstimator(GRID)
        track(est, [(3.0, 3.0)] * 20)
        out = est.step(*bearings(offset, robot), 2.0, FREE)
        assert "rejected" not in out.reason
        moved[name] = math.dist(out.position, (3.0, 3.0))
    assert moved["weak"] < 0.2 * moved["strong"]


def test_coasting_is_predicted_with_a_growing_covariance_then_lost_after_the_horizon():
    config = TrackerConfig(horizon=2.0)
    est = TrackingEstimator(GRID, config)
    track(est, walking(20))
    s, _ = bearings((3.0, 3.0))
    spreads, states = [], []
    for i in range(1, 30):
        out = est.step(s, None, 1.9 + 0.1 * i, FREE)
        states.append(out.state)
        if out.covariance is not None:
            spreads.append(np.trace(out.covariance))
    assert states[:19] == [TargetState.PREDICTED] * 19  # 2 s after the last fix at 1.9 s
    assert set(states[20:]) == {TargetState.LOST}
    assert all(b > a for a, b in itertools.pairwise(spreads))
    assert out.fix_age(4.8) > config.horizon


def test_after_a_track_is_dropped_a_new_one_starts_where_the_fixes_are():
    config = TrackerConfig(drop_after=5)
    est = TrackingEstimator(GRID, config)
    track(est, [(1.5, 4.5)] * 10)
    out = track(est, [(4.5, 2.0)] * 12, t0=1.0)
    assert [e.state for e in out[:5]] == [TargetState.SUSPECT] * 4 + [TargetState.LOST]
    assert out[-1].state is TargetState.OK and math.dist(out[-1].position, (4.5, 2.0)) < 0.01


def test_a_tentative_track_contradicted_by_the_next_fix_is_dropped():
    est = TrackingEstimator(GRID)
    track(est, [(1.0, 5.0)])  # one false match
    out = track(est, [(4.0, 2.0)] * 4, t0=0.1)
    assert out[0].state is TargetState.LOST and "tentative track dropped" in out[0].reason
    assert out[-1].state is TargetState.OK and math.dist(out[-1].position, (4.0, 2.0)) < 0.01
