"""The tracking filter fed every bearing (TrackingEstimator.step_all): same as step for two, sharper with more."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.estimator import TrackerConfig, TrackingEstimator, fix_covariance
from core.fusion import bearing_information
from core.geometry import NoFix, bearing
from core.grid import GridSpec
from core.messages import Bearing, TargetState

GRID = GridSpec((40, 40), 0.2)  # an 8 x 8 m room
FREE = np.zeros(GRID.shape, dtype=bool)
CAMERAS = {"stationary": (0.5, 0.5), "mobile": (7.5, 0.5), "north": (4.0, 7.5), "west": (0.5, 6.0)}


def seen(target, names, noise=None, now=0.0) -> list[Bearing]:
    out = []
    for i, name in enumerate(names):
        c = CAMERAS[name]
        out.append(Bearing(name, c, bearing(c, target) + (0.0 if noise is None else noise[i]), now))
    return out


def walk(n=40, dt=0.1):
    """A straight walk across the room at 0.5 m/s: (time, true position) pairs."""
    return [(i * dt, (2.0 + 0.05 * i, 3.0 + 0.02 * i)) for i in range(n)]


def test_two_bearings_give_the_same_track_as_step():
    rng = np.random.default_rng(3)
    a, b = TrackingEstimator(GRID), TrackingEstimator(GRID)
    for now, p in walk():
        s, m = seen(p, ("stationary", "mobile"), rng.normal(0.0, math.radians(0.5), 2), now)
        ea = a.step(s, m, now, FREE)
        eb = b.step_all([s, m], now, FREE)
        assert ea.state is eb.state
        assert ea.position == pytest.approx(eb.position, abs=1e-9)
        assert np.allclose(ea.covariance, eb.covariance, rtol=1e-6, atol=1e-15)
        assert ea.kappa == pytest.approx(eb.kappa, rel=1e-9)
    assert eb.state is TargetState.OK


def test_more_cameras_track_closer_and_tighter():
    """Four cameras against two on the same noisy walk: smaller mean error and a smaller covariance."""
    rng = np.random.default_rng(11)
    two, four = TrackingEstimator(GRID), TrackingEstimator(GRID)
    err2, err4, det2, det4 = [], [], [], []
    names = ("stationary", "mobile", "north", "west")
    for now, p in walk(80):
        noise = rng.normal(0.0, math.radians(1.0), 4)
        e2 = two.step_all(seen(p, names[:2], noise[:2], now), now, FREE)
        e4 = four.step_all(seen(p, names, noise, now), now, FREE)
        if now >= 1.0:
            err2.append(math.dist(e2.position, p))
            err4.append(math.dist(e4.position, p))
            det2.append(np.linalg.det(np.array(e2.covariance)))
            det4.append(np.linalg.det(np.array(e4.covariance)))
    assert np.mean(err4) < np.mean(err2)
    assert max(det4) < min(det2)


def test_one_bearing_coasts_and_says_why():
    est = TrackingEstimator(GRID, TrackerConfig(confirm=1))
    for now, p in walk(5):
        est.step_all(seen(p, ("stationary", "north")), now, FREE)
    lone = est.step_all(seen((2.3, 3.1), ("north",), now=0.6), 0.6, FREE)
    assert lone.state is TargetState.PREDICTED
    assert "1 camera(s) (north)" in lone.reason
    assert est.step_all([], 0.7, FREE).reason.startswith("bearings from 0 camera(s) (none)")


def test_parallel_bearings_coast_instead_of_raising():
    est = TrackingEstimator(GRID)
    bs = [Bearing("a", (1.0, 1.0), 0.0, 0.0), Bearing("b", (1.0, 2.0), 0.0, 0.0)]
    out = est.step_all(bs, 0.0, FREE)
    assert out.state is TargetState.LOST and "parallel" in out.reason


def test_a_fix_in_a_wall_is_rejected_with_many_cameras():
    occupied = FREE.copy()
    occupied[10:20, 10:20] = True  # x, y in [2, 4) m
    est = TrackingEstimator(GRID)
    out = est.step_all(seen((3.0, 3.0), ("stationary", "mobile", "north")), 0.0, occupied)
    assert out.state is TargetState.LOST
    assert "inside an obstacle" in out.reason


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_bearing_gives_no_fix_and_names_the_camera(bad):
    est = TrackingEstimator(GRID)
    out = est.step_all([Bearing("a", (1.0, 1.0), bad, 0.0), Bearing("b", (6.0, 1.0), 2.0, 0.0)], 0.0, FREE)
    assert out.state is TargetState.LOST and out.position is None
    assert "a camera's bearing must be finite" in out.reason
    out = est.step_all([Bearing("a", (1.0, bad), 0.3, 0.0), Bearing("b", (6.0, 1.0), 2.0, 0.0)], 0.1, FREE)
    assert "a camera's origin must be finite" in out.reason


@settings(max_examples=80, deadline=None)
@given(
    target=st.tuples(st.floats(1.0, 7.0), st.floats(1.5, 7.0)),
    s1=st.floats(1e-4, 0.5), s2=st.floats(1e-4, 0.5),
)
def test_two_cameras_of_unequal_sigma_have_the_inverse_fisher_information_as_covariance(target, s1, s2):
    # Reference: core.fusion's information I = Σ u⊥u⊥ᵀ/(r²σ²), an independent derivation from the Jacobian's.
    c1, c2 = CAMERAS["stationary"], CAMERAS["mobile"]
    try:
        info = bearing_information([c1, c2], target, [s1, s2])
    except NoFix:
        return
    R = fix_covariance(c1, c2, np.asarray(target), (s1, s2))
    assert np.allclose(R, np.linalg.inv(info), rtol=1e-6, atol=0.0)
    assert np.array_equal(fix_covariance(c1, c2, np.asarray(target), (s1, s1)),
                          fix_covariance(c1, c2, np.asarray(target), s1))


def test_step_all_weighs_each_camera_by_its_own_sigma():
    # A camera ten times noisier barely moves the fix when the other three agree.
    target = (4.0, 3.0)
    names = ["stationary", "mobile", "north", "west"]
    off = [0.0, 0.0, 0.0, 0.05]
    fixes = {}
    for label, sigmas in (("equal", [0.01] * 4), ("west noisy", [0.01, 0.01, 0.01, 0.1])):
        est = TrackingEstimator(GRID, TrackerConfig())
        e = est.step_all(seen(target, names, off), 0.0, FREE, sigmas)
        assert e.position is not None
        fixes[label] = math.dist(e.position, target)
    assert fixes["west noisy"] < 0.2 * fixes["equal"]
