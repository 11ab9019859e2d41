"""The velocity control law (Eq. 3), its steepest version, the equivalence class of descent directions, and the
conversion of a planar velocity to (v, omega) for a skid-steer base.

Fields are sampled by bilinear interpolation between cell centres of ``v = 1 - phi`` (goal 1, obstacles 0). ``v``
keeps full relative precision where ``phi`` rounds to 1, so descent directions stay meaningful on large maps. The
direction used is the exact gradient of the same interpolant that defines ``V = phi`` at the robot, so along the
commanded direction V decreases (to first order) wherever the interpolant's gradient is non-zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.geometry import wrap_angle
from core.grid import GOAL, GridSpec
from core.messages import Command

#: Relative gradient (per cell, relative to the largest v of the four samples) below which a point is a saddle.
SADDLE_RELATIVE_GRADIENT = 1e-9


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


def sample_field(v: np.ndarray, labels: np.ndarray, grid: GridSpec, point: tuple[float, float]) -> FieldSample:
    """Sample ``v`` (float64 (ny, nx), 1 - phi) at world ``point`` (m) by bilinear interpolation of cell centres.

    Cells outside the grid count as obstacles (v = 0). ``labels`` (int8 (ny, nx)) tells whether the point's cell is
    a goal. ``reachable`` is False when all four samples are 0: no goal can be reached from here.
    """
    gx, gy = grid.to_grid_units(point)
    fx, fy = gx - 0.5, gy - 0.5  # continuous index of cell centres
    x0, y0 = math.floor(fx), math.floor(fy)
    tx, ty = fx - x0, fy - y0
    ny, nx = v.shape

    def at(ix: int, iy: int) -> float:
        return float(v[iy, ix]) if 0 <= ix < nx and 0 <= iy < ny else 0.0

    v00, v10, v01, v11 = at(x0, y0), at(x0 + 1, y0), at(x0, y0 + 1), at(x0 + 1, y0 + 1)
    value = (1 - tx) * (1 - ty) * v00 + tx * (1 - ty) * v10 + (1 - tx) * ty * v01 + tx * ty * v11
    dv_dx = ((1 - ty) * (v10 - v00) + ty * (v11 - v01)) / grid.resolution
    dv_dy = ((1 - tx) * (v01 - v00) + tx * (v11 - v10)) / grid.resolution
    vmax = max(v00, v10, v01, v11)
    cx, cy = int(math.floor(gx)), int(math.floor(gy))
    at_goal = 0 <= cx < nx and 0 <= cy < ny and labels[cy, cx] == GOAL
    reachable = vmax > 0.0
    saddle = reachable and not at_goal and math.hypot(dv_dx, dv_dy) * grid.resolution <= SADDLE_RELATIVE_GRADIENT * vmax
    return FieldSample(
        phi=1.0 - value, grad_phi=(-dv_dx, -dv_dy), at_goal=at_goal, reachable=reachable, saddle=saddle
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
    descends the potential; otherwise it turns in place. That keeps the actual motion in the equivalence class of
    Eq. 3, so the Lyapunov function cannot rise because the base is still turning.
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
        w_des = max(-limits.max_turn_rate, min(limits.max_turn_rate, limits.heading_gain * err))
        v_des = direction * min(wanted, limits.max_speed) * max(math.cos(err), 0.0)
        if descent is not None and direction * (descent[0] * math.cos(yaw) + descent[1] * math.sin(yaw)) <= 0.0:
            v_des = 0.0
    dv = limits.max_accel * dt
    dw = limits.max_turn_accel * dt
    v = min(max(v_des, previous.v - dv), previous.v + dv)
    w = min(max(w_des, previous.omega - dw), previous.omega + dw)
    return Command(v, w, now)
