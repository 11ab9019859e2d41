"""The velocity control law (Eq. 3), its steepest version, the equivalence class of descent directions, and the
conversion of a planar velocity to (v, omega) for a skid-steer base.

Fields are sampled between cell centres of ``v = 1 - phi`` (goal 1, obstacles 0). ``v`` keeps full relative
precision where ``phi`` rounds to 1, so descent directions stay meaningful on large maps. The direction followed is
the exact gradient of the interpolant that defines ``V = phi`` at the robot (see ``sample_field``), so along it V
decreases to first order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.angles import wrap_angle
from core.grid import GOAL, GridSpec
from core.messages import Command

#: Relative gradient (per cell, relative to the largest v of the four samples) below which a point is a saddle.
#: Ten times the planner's field error (``core.planner.PLAN_TOL`` 1e-6 bounds each cell's relative error, ~1e-7 in
#: fact): a smaller gradient's direction is rounding, so the previous command is reused instead of following it.
SADDLE_RELATIVE_GRADIENT = 1e-6


@dataclass(frozen=True, slots=True)
class FieldSample:
    """A potential at one world point: ``phi`` (1 - v), the gradient of phi (per metre, world frame), flags."""

    phi: float
    grad_phi: tuple[float, float]
    at_goal: bool
    reachable: bool
    saddle: bool

    @property
    def descent(self) -> tuple[float, float] | None:
        """The steepest-descent unit vector (world frame), or None at a goal, a saddle or an unreachable point."""
        gx, gy = self.grad_phi
        norm = math.hypot(gx, gy)
        if not self.reachable or self.at_goal or self.saddle or norm == 0.0:
            return None
        return (-gx / norm, -gy / norm)


def _catmull_rom(t: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Catmull-Rom weights for offsets -1, 0, 1, 2 at fraction ``t`` in [0, 1), and their derivatives in t."""
    t2, t3 = t * t, t * t * t
    w = (0.5 * (-t3 + 2 * t2 - t), 0.5 * (3 * t3 - 5 * t2 + 2), 0.5 * (-3 * t3 + 4 * t2 + t), 0.5 * (t3 - t2))
    dw = (0.5 * (-3 * t2 + 4 * t - 1), 0.5 * (9 * t2 - 10 * t), 0.5 * (-9 * t2 + 8 * t + 1), 0.5 * (3 * t2 - 2 * t))
    return w, dw


def sample_field(v: np.ndarray, labels: np.ndarray, grid: GridSpec, point: tuple[float, float]) -> FieldSample:
    """Sample ``v`` (float64 (ny, nx), 1 - phi) at world ``point`` (m).

    The interpolant is Catmull-Rom bicubic on the cell centres: it passes through every cell's value and its gradient
    is continuous, so a base that follows the gradient slides along a discrete ridge instead of flipping back and
    forth across it, and the direction is the exact gradient of the V = phi that is reported. Cells outside the grid
    count as obstacles (v = 0). ``labels`` (int8 (ny, nx)) tells whether the point's cell is a goal. ``reachable``
    is False when the four nearest centres are all 0: no goal can be reached from here.
    """
    gx, gy = grid.to_grid_units(point)
    fx, fy = gx - 0.5, gy - 0.5  # continuous index of cell centres
    x0, y0 = math.floor(fx), math.floor(fy)
    wx, dwx = _catmull_rom(fx - x0)
    wy, dwy = _catmull_rom(fy - y0)
    ny, nx = v.shape
    # The 4x4 neighbourhood, zero outside the grid (the border is a wall).
    patch = np.zeros((4, 4))
    ys0, ys1 = max(y0 - 1, 0), min(y0 + 3, ny)
    xs0, xs1 = max(x0 - 1, 0), min(x0 + 3, nx)
    if ys0 < ys1 and xs0 < xs1:
        patch[ys0 - (y0 - 1) : ys1 - (y0 - 1), xs0 - (x0 - 1) : xs1 - (x0 - 1)] = v[ys0:ys1, xs0:xs1]
    wx_, wy_, dwx_, dwy_ = np.array(wx), np.array(wy), np.array(dwx), np.array(dwy)
    value = float(wy_ @ patch @ wx_)
    dv_dx = float(wy_ @ patch @ dwx_) / grid.resolution
    dv_dy = float(dwy_ @ patch @ wx_) / grid.resolution
    vmax = float(patch[1:3, 1:3].max())
    cx, cy = math.floor(gx), math.floor(gy)
    # The bicubic may overshoot the goal value by a little next to a goal region: that is arrival too.
    at_goal = (0 <= cx < nx and 0 <= cy < ny and labels[cy, cx] == GOAL) or value >= 1.0
    reachable = vmax > 0.0
    saddle = reachable and not at_goal and math.hypot(dv_dx, dv_dy) * grid.resolution <= SADDLE_RELATIVE_GRADIENT * vmax
    return FieldSample(
        phi=min(max(1.0 - value, 0.0), 1.0),
        grad_phi=(-dv_dx, -dv_dy),
        at_goal=at_goal,
        reachable=reachable,
        saddle=saddle,
    )


def speed(c: float, phi: float) -> float:
    """Eq. 3's reference speed c * sqrt(phi) (m/s); phi is clamped to [0, 1]."""
    return c * math.sqrt(min(max(phi, 0.0), 1.0))


def null_space_direction(
    dominant: tuple[float, float], subordinate: tuple[float, float], cone: float
) -> tuple[float, float] | None:
    """The unit vector of the dominant's equivalence class that descends the subordinate fastest.

    ``dominant``, ``subordinate``: steepest-descent unit vectors of the two potentials. The class used is the cone
    of half-angle ``cone`` (rad, < pi/2) around the dominant's steepest descent, a closed subset of
    {e : grad(phi_d) . e < 0} that keeps a guaranteed descent rate of cos(cone). Returns None when no direction in
    the cone descends the subordinate (it "cannot run").
    """
    dx, dy = dominant
    sx, sy = subordinate
    between = math.atan2(dx * sy - dy * sx, dx * sx + dy * sy)  # signed angle from dominant to subordinate
    if abs(between) <= cone:
        return subordinate
    turn = math.copysign(cone, between)
    c, s = math.cos(turn), math.sin(turn)
    e = (c * dx - s * dy, s * dx + c * dy)
    if e[0] * sx + e[1] * sy <= 0.0:
        return None
    return e


@dataclass(frozen=True, slots=True)
class BaseLimits:
    """Skid-steer limits: speed (m/s), turn rate (rad/s), accelerations (m/s^2, rad/s^2)."""

    max_speed: float
    max_turn_rate: float
    max_accel: float
    max_turn_accel: float
    #: Proportional gain (1/s) from heading error to turn rate.
    heading_gain: float = 2.5


#: The base drives only while cos(angle between its travel and the steepest descent) is at least this. A margin
#: above 0 keeps the travel direction descending while the base turns during one control period; it must stay
#: below cos(cone) of the composition's equivalence class, or the null-space choice could never be driven.
DESCENT_MARGIN = 0.2

#: Hysteresis (rad) on the choice between driving forwards and backwards, so the base does not dither between them.
REVERSE_HYSTERESIS = 0.2


def to_unicycle(
    velocity: tuple[float, float],
    yaw: float,
    previous: Command,
    dt: float,
    limits: BaseLimits,
    now: float,
    descent: tuple[float, float] | None = None,
) -> Command:
    """Turn a world-frame velocity (m/s) into a rate-limited (v, omega) command for a base heading ``yaw`` (rad).

    A skid-steer base drives either way, so it goes forwards or backwards, whichever needs less turning (with
    hysteresis). Its speed scales with the cosine of the remaining heading error, and, when ``descent`` (the
    running controller's steepest-descent unit vector) is given, it moves only while its direction of travel itself
    descends the potential (by at least ``DESCENT_MARGIN``); otherwise it turns in place. That keeps the actual
    motion in the equivalence class of Eq. 3, so the Lyapunov function cannot rise because the base is still turning.
    """
    vx, vy = velocity
    wanted = math.hypot(vx, vy)
    if wanted == 0.0:
        v_des, w_des = 0.0, 0.0
    else:
        err = wrap_angle(math.atan2(vy, vx) - yaw)
        threshold = math.pi / 2 + (REVERSE_HYSTERESIS if previous.v >= 0.0 else -REVERSE_HYSTERESIS)
        direction = -1.0 if abs(err) > threshold else 1.0
        if direction < 0:
            err = wrap_angle(err - math.pi)
        # Turn no faster than the rate from which the base can still stop at the wanted heading, so the heading
        # does not overshoot under the turn-acceleration limit (sqrt(2 a theta) is the braking-limited rate).
        braking = math.sqrt(2.0 * limits.max_turn_accel * abs(err))
        rate = min(limits.max_turn_rate, limits.heading_gain * abs(err), braking)
        w_des = math.copysign(rate, err)
        v_des = direction * min(wanted, limits.max_speed) * max(math.cos(err), 0.0)
        if descent is not None:
            descending = direction * (descent[0] * math.cos(yaw) + descent[1] * math.sin(yaw))
            if descending < DESCENT_MARGIN:
                v_des = 0.0
    dv = limits.max_accel * dt
    dw = limits.max_turn_accel * dt
    v = min(max(v_des, previous.v - dv), previous.v + dv)
    w = min(max(w_des, previous.omega - dw), previous.omega + dw)
    return Command(v, w, now)
