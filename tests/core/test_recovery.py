"""What to plan for: the estimate, the hidden part of the stationary ray, or nothing (SEARCHING)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.angles import wrap_angle
from core.geometry import bearing
from core.grid import GridSpec
from core.messages import Bearing, TargetEstimate, TargetState
from core.recovery import Aim, hidden_ray_target, plan_target, ray_segment
from core.visibility import line_of_sight

GRID = GridSpec((30, 30), 0.2)  # 6 x 6 m
CAMERA = (0.5, 3.0)
WALL = np.zeros(GRID.shape, dtype=bool)
WALL[10:20, 18] = True  # a wall x in [3.6, 3.8), y in [2.0, 4.0): hides the room's far right from the camera
BLOCK = np.zeros(GRID.shape, dtype=bool)
BLOCK[12:15, 17:20] = True  # x in [3.4, 4.0), y in [2.4, 3.0): hides the upper middle from a robot low right


def ray(target, origin=CAMERA):
    return Bearing("stationary", origin, bearing(origin, target), 0.0)


def estimate(position, state=TargetState.PREDICTED, last_fix=0.0, stamp=0.0):
    return TargetEstimate(position, stamp, state, last_fix_stamp=last_fix)


def test_the_ray_segment_ends_at_the_first_obstacle():
    points = ray_segment(GRID, WALL, CAMERA, 0.0)
    assert points[0][0] > CAMERA[0] and 3.5 < points[-1][0] < 3.6
    assert np.allclose(points[:, 1], 3.0)
    assert 5.85 < ray_segment(GRID, WALL, CAMERA, math.pi / 2)[-1][1] < 6.0  # the room's edge


def test_the_target_is_the_hidden_ray_point_nearest_the_estimate():
    person = (3.0, 4.2)
    robot = (4.5, 1.1)  # a cell centre: the robot and its cell see the same
    assert not line_of_sight(BLOCK, GRID, robot, person)
    stale = (1.9, 3.6)  # the last fix, which the robot still sees
    assert line_of_sight(BLOCK, GRID, robot, stale)
    target = hidden_ray_target(GRID, BLOCK, ray(person), robot, stale)
    assert target is not None and not line_of_sight(BLOCK, GRID, robot, target)
    on_ray = abs(wrap_angle(bearing(CAMERA, target) - bearing(CAMERA, person)))
    assert on_ray < 1e-9
    # A robot that sees the whole ray has no hidden point to go to.
    assert hidden_ray_target(GRID, BLOCK, ray((1.5, 1.0)), (3.0, 1.0), None) is None


def test_without_a_prior_the_target_is_the_hidden_point_nearest_the_middle_of_the_hidden_stretch():
    # A LOST estimate gives no prior: the middle of the hidden stretch, computed independently here.
    person = (3.0, 4.2)
    robot = (4.5, 1.1)
    target = hidden_ray_target(GRID, BLOCK, ray(person), robot, None)
    points = [tuple(p) for p in ray_segment(GRID, BLOCK, CAMERA, bearing(CAMERA, person))]
    hidden = [p for p in points if not line_of_sight(BLOCK, GRID, robot, p)]
    assert target is not None and target in hidden
    assert not line_of_sight(BLOCK, GRID, robot, target)
    # Nearer the middle of the hidden points than either end of them.
    middle = np.mean(hidden, axis=0)
    assert math.dist(target, middle) < min(math.dist(hidden[0], middle), math.dist(hidden[-1], middle))


def test_only_the_stationary_camera_plans_for_the_ray_and_neither_camera_searches():
    robot = (4.5, 1.1)  # a cell centre: the robot and its cell see the same
    person = (3.0, 4.2)
    est = estimate((1.9, 3.6))
    aim = plan_target(GRID, BLOCK, est, ray(person), None, robot, horizon=3.0)
    assert aim.aim is Aim.RAY and aim.target != est.position
    searching = plan_target(GRID, BLOCK, est, None, None, robot, horizon=3.0)
    assert searching.aim is Aim.SEARCHING and searching.target is None and "neither camera" in searching.reason


def test_an_estimate_older_than_the_horizon_is_never_planned_for():
    mobile = Bearing("mobile", (4.5, 1.0), 2.0, 5.0)
    fresh = plan_target(GRID, BLOCK, estimate((3.0, 2.0), last_fix=3.0, stamp=5.0), None, mobile, (4.5, 1.0), 3.0)
    assert fresh.aim is Aim.ESTIMATE and fresh.target == (3.0, 2.0)
    stale = plan_target(GRID, BLOCK, estimate((3.0, 2.0), last_fix=1.0, stamp=5.0), None, mobile, (4.5, 1.0), 3.0)
    assert stale.aim is Aim.SEARCHING and "no fix within 3 s" in stale.reason


def test_without_the_visibility_objective_the_estimate_on_the_stationary_ray_stays_the_target():
    robot = (4.5, 1.1)
    person = (3.0, 4.2)
    lost = estimate(person, state=TargetState.LOST, last_fix=0.0, stamp=30.0)
    kept = plan_target(GRID, BLOCK, lost, ray(person), None, robot, 3.0, seeks_sight=False)
    assert kept.aim is Aim.ESTIMATE and kept.target == pytest.approx(person)
    elsewhere = plan_target(GRID, BLOCK, lost, ray((1.5, 1.0)), None, robot, 3.0, seeks_sight=False)
    assert elsewhere.aim is Aim.SEARCHING  # the ray no longer passes through the old estimate


def test_the_ray_plan_must_see_the_whole_hidden_stretch_not_one_point():
    robot = (4.5, 1.1)
    person = (3.0, 4.2)
    aim = plan_target(GRID, BLOCK, estimate((1.9, 3.6)), ray(person), None, robot, horizon=3.0, person_radius=0.25)
    assert aim.aim is Aim.RAY and len(aim.region) >= 3
    # Every point of the region is on the ray, hidden from the robot, and the run is contiguous: its ends are the
    # last hidden points before the robot sees the ray again (or the ray ends).
    segment = [tuple(p) for p in ray_segment(GRID, BLOCK, CAMERA, bearing(CAMERA, person))]
    for p in aim.region:
        assert p in segment and not line_of_sight(BLOCK, GRID, robot, p)
    first, last = segment.index(aim.region[0]), segment.index(aim.region[-1])
    assert all(not line_of_sight(BLOCK, GRID, robot, p) for p in segment[first:last + 1])
    assert first == 0 or line_of_sight(BLOCK, GRID, robot, segment[first - 1])
    assert last == len(segment) - 1 or line_of_sight(BLOCK, GRID, robot, segment[last + 1])
    assert math.dist(aim.region[0], aim.region[-1]) > GRID.resolution  # a stretch, not the stale point


def test_an_estimate_is_planned_with_the_persons_outline():
    est = estimate((2.0, 2.0), TargetState.OK)
    aim = plan_target(GRID, WALL, est, ray((2.0, 2.0)), ray((2.0, 2.0), (5.0, 5.0)), (5.0, 5.0), horizon=3.0,
                      person_radius=0.25)
    assert aim.aim is Aim.ESTIMATE and len(aim.region) == 8
    assert all(math.dist(p, (2.0, 2.0)) == pytest.approx(0.25) for p in aim.region)
    assert plan_target(GRID, WALL, est, ray((2.0, 2.0)), ray((2.0, 2.0), (5.0, 5.0)), (5.0, 5.0),
                       horizon=3.0).region == ()


def test_without_the_visibility_objective_a_drifted_estimate_on_a_noisy_ray_stays_planned_for():
    """Regression (blind_side, φp alone): a LOST estimate that had coasted 0.19 m off the person, compared with each
    noisy ray against a one-cell threshold, came and went with the noise ("no target" in 105 of 600 cycles). The
    plan keeps the last target's range on the ray instead, so once planned for it stays, on the current ray."""
    robot, person = (4.5, 1.1), (3.0, 4.2)
    true_bearing = bearing(CAMERA, person)
    normal = (-math.sin(true_bearing), math.cos(true_bearing))
    drifted = (person[0] + 0.19 * normal[0], person[1] + 0.19 * normal[1])
    lost = estimate(drifted, state=TargetState.LOST, last_fix=0.0, stamp=30.0)
    noise = math.radians(0.3)
    rays = [Bearing("stationary", CAMERA, true_bearing + (noise if k % 2 == 0 else -noise), 0.0) for k in range(40)]
    # The drifted estimate is within a cell of every other ray only: the old rule alternated.
    offsets = [abs(math.sin(r.bearing - bearing(CAMERA, drifted))) * math.dist(CAMERA, drifted) for r in rays[:2]]
    assert min(offsets) < GRID.resolution < max(offsets)
    previous = None
    targets = set()
    for r in rays:
        previous = plan_target(GRID, BLOCK, lost, r, None, robot, 3.0, previous, seeks_sight=False)
        assert previous.aim is Aim.ESTIMATE and previous.target is not None
        off = abs(math.sin(bearing(CAMERA, previous.target) - r.bearing)) * math.dist(CAMERA, previous.target)
        assert off <= 0.5 * GRID.resolution  # on this cycle's ray, to within the noise
        assert math.dist(previous.target, person) < math.dist(drifted, person)  # nearer the person than the drift
        targets.add(previous.target)
    assert len(targets) == 1  # the noise does not move the target (nor, with it, precision's goals)
    # A person who walks sideways is followed along the ray, half a cell at a time.
    walked = previous
    for k in range(1, 6):
        turned = Bearing("stationary", CAMERA, true_bearing + k * math.radians(2.0), 0.0)
        walked = plan_target(GRID, BLOCK, lost, turned, None, robot, 3.0, walked, seeks_sight=False)
        assert walked.aim is Aim.ESTIMATE and walked.target is not None
        off = abs(math.sin(bearing(CAMERA, walked.target) - turned.bearing)) * math.dist(CAMERA, walked.target)
        assert off <= 0.5 * GRID.resolution
