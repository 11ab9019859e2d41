"""The velocity law's pieces: field sampling, the equivalence-class choice, the skid-steer conversion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.angles import wrap_angle
from core.control import BaseLimits, null_space_direction, sample_field, speed, to_unicycle
from core.grid import FREE, GOAL, GridSpec
from core.messages import Command

G = GridSpec(shape=(12, 12), resolution=0.25)
LABELS = np.full(G.shape, FREE, dtype=np.int8)
LIMITS = BaseLimits(max_speed=0.6, max_turn_rate=1.2, max_accel=0.7, max_turn_accel=1.55)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


def smooth_field() -> np.ndarray:
    xs, ys = G.cell_centers()
    return 0.2 + 0.1 * np.sin(1.3 * xs) * np.cos(0.7 * ys) + 0.05 * xs


@given(st.floats(0.9, 2.1), st.floats(0.9, 2.1))
@settings(max_examples=60)
def test_sampled_gradient_is_the_derivative_of_the_sampled_value(x, y):
    v = smooth_field()
    s = sample_field(v, LABELS, G, (x, y))
    h = 1e-6
    fx = (sample_field(v, LABELS, G, (x + h, y)).phi - sample_field(v, LABELS, G, (x - h, y)).phi) / (2 * h)
    fy = (sample_field(v, LABELS, G, (x, y + h)).phi - sample_field(v, LABELS, G, (x, y - h)).phi) / (2 * h)
    assert s.grad_phi == pytest.approx((fx, fy), rel=1e-4, abs=1e-6)


def test_sample_interpolates_cell_values_and_detects_goal_and_unreachable():
    v = smooth_field()
    c = G.cell_center(5, 6)
    assert sample_field(v, LABELS, G, c).phi == pytest.approx(1 - v[6, 5])
    labels = LABELS.copy()
    labels[6, 5] = GOAL
    assert sample_field(v, labels, G, c).at_goal
    dead = sample_field(np.zeros(G.shape), LABELS, G, c)
    assert not dead.reachable and dead.descent is None


def test_gradient_is_continuous_across_cell_centre_lines():
    v = smooth_field()
    y = 1.4
    xc = G.cell_center(5, 5)[0]
    left = sample_field(v, LABELS, G, (xc - 1e-9, y)).grad_phi
    right = sample_field(v, LABELS, G, (xc + 1e-9, y)).grad_phi
    assert left == pytest.approx(right, abs=1e-6)


def test_speed_is_c_sqrt_phi():
    assert speed(0.6, 0.25) == pytest.approx(0.3)
    assert speed(0.6, -1e-3) == 0.0 and speed(0.6, 2.0) == pytest.approx(0.6)


@given(angle, angle, st.floats(0.05, 1.5))
def test_null_space_direction_stays_in_the_cone_and_is_optimal(a_d, a_s, cone):
    d = (math.cos(a_d), math.sin(a_d))
    s = (math.cos(a_s), math.sin(a_s))
    e = null_space_direction(d, s, cone)
    gap = abs(wrap_angle(a_s - a_d))
    if e is None:
        # No direction of the cone descends the subordinate: it is more than cone + 90 degrees away.
        assert gap >= cone + math.pi / 2 - 1e-9
        return
    assert math.hypot(*e) == pytest.approx(1.0)
    assert d[0] * e[0] + d[1] * e[1] >= math.cos(cone) - 1e-9  # inside the dominant's class
    assert s[0] * e[0] + s[1] * e[1] > 0  # descends the subordinate
    # Optimal: no direction of the cone descends the subordinate faster.
    best = max(
        s[0] * math.cos(a_d + t) + s[1] * math.sin(a_d + t) for t in np.linspace(-cone, cone, 721)
    )
    assert s[0] * e[0] + s[1] * e[1] >= best - 1e-4


@given(angle, angle, st.floats(0.0, 0.6), st.floats(-1.0, 1.0))
def test_unicycle_respects_limits(target_angle, yaw, wanted, prev_w):
    prev = Command(0.2, prev_w, 0.0)
    vel = (wanted * math.cos(target_angle), wanted * math.sin(target_angle))
    cmd = to_unicycle(vel, yaw, prev, 0.1, LIMITS, 0.1)
    assert abs(cmd.v - prev.v) <= LIMITS.max_accel * 0.1 + 1e-12
    assert abs(cmd.omega - prev.omega) <= LIMITS.max_turn_accel * 0.1 + 1e-12


def test_unicycle_drives_forwards_backwards_and_turns_in_place():
    rest = Command(0.0, 0.0, 0.0)
    fwd = to_unicycle((0.5, 0.0), 0.0, Command(0.5, 0.0, 0.0), 0.1, LIMITS, 0.1)
    assert fwd.v == pytest.approx(0.5) and fwd.omega == pytest.approx(0.0)
    back = to_unicycle((-0.5, 0.0), 0.0, Command(-0.5, 0.0, 0.0), 0.1, LIMITS, 0.1)
    assert back.v == pytest.approx(-0.5)
    side = to_unicycle((0.0, 0.5), 0.0, rest, 0.1, LIMITS, 0.1)
    assert side.v == pytest.approx(0.0) and side.omega > 0


def test_unicycle_does_not_drive_along_a_heading_that_ascends():
    # The requested direction is 60 degrees off the heading but the steepest descent points the other way.
    moving = Command(0.3, 0.0, 0.0)
    cmd = to_unicycle((0.25, 0.43), 0.0, moving, 0.1, LIMITS, 0.1, descent=(-1.0, 0.0))
    assert cmd.v < moving.v  # braking, not accelerating along an ascending heading
