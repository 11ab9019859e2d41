"""Triangulation from two bearings, the viewpoint Jacobian and its conditioning metric kappa (paper Eqs. 1, 4, 5).

All positions are world-frame metres, all bearings world-frame radians (counter-clockwise from +x).

For general poses the paper's formulas reduce to a closed form. With ranges ``r_i = |target - c_i|`` and
``gamma = bearing2 - bearing1`` (the angle between the rays at the target)::

    J = 1/sin(gamma) * [[ r1 cos(b2), -r2 cos(b1)],
                        [ r1 sin(b2), -r2 sin(b1)]]
    kappa = sqrt(det(J J^T)) = |det J| = r1 * r2 / |sin(gamma)|

With camera 1 at the origin and the baseline along +x this is exactly Eq. 4 (by the law of sines
``r1 = B sin(b2) / sin(gamma)`` and ``r2 = B sin(b1) / sin(gamma)``).

Degenerate geometry (parallel or anti-parallel rays, a target on the line through both observers, a fix behind an
observer, coincident observers) has no fix. ``triangulate`` and ``kappa`` raise ``NoFix`` for it; nothing returns an
inf or NaN. ``kappa_field`` marks such cells explicitly (see its docstring).
"""

from __future__ import annotations

import math

import numpy as np

from core.grid import GridSpec

#: Rays closer than this to parallel (|sin(gamma)|) give no fix. 1e-9 rad is far below any camera's resolution
#: (0.25 deg per pixel at 1440 columns), so no usable geometry is rejected.
MIN_SIN_GAMMA = 1e-9
#: An observer closer than this (m) to the target coincides with it: bearings from it are undefined.
MIN_RANGE = 1e-9


class NoFix(ValueError):
    """Two bearings do not determine a point: the rays are (anti-)parallel or meet behind an observer."""


def _as_xy(p: np.ndarray | tuple[float, float]) -> tuple[float, float]:
    return float(p[0]), float(p[1])


def bearing(observer: np.ndarray | tuple[float, float], target: np.ndarray | tuple[float, float]) -> float:
    """World bearing (rad) from ``observer`` to ``target`` (both world metres)."""
    ox, oy = _as_xy(observer)
    tx, ty = _as_xy(target)
    return math.atan2(ty - oy, tx - ox)


def triangulate(
    c1: np.ndarray | tuple[float, float],
    bearing1: float,
    c2: np.ndarray | tuple[float, float],
    bearing2: float,
) -> np.ndarray:
    """The point where the ray from ``c1`` along ``bearing1`` meets the ray from ``c2`` along ``bearing2``.

    ``c1``, ``c2``: observer positions, world metres, shape (2,). Bearings: world radians.
    Returns the target position, world metres, shape (2,).
    Raises ``NoFix`` when the rays are within ``MIN_SIN_GAMMA`` of parallel, or when they meet behind an observer.
    """
    x1, y1 = _as_xy(c1)
    x2, y2 = _as_xy(c2)
    d1 = (math.cos(bearing1), math.sin(bearing1))
    d2 = (math.cos(bearing2), math.sin(bearing2))
    # Solve c1 + t1 d1 = c2 + t2 d2 by Cramer's rule; the determinant is -sin(bearing2 - bearing1).
    s = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(s) < MIN_SIN_GAMMA:
        raise NoFix("bearings are parallel: no triangulation fix")
    bx, by = x2 - x1, y2 - y1
    t1 = (bx * d2[1] - by * d2[0]) / s
    t2 = (bx * d1[1] - by * d1[0]) / s
    if t1 <= 0.0 or t2 <= 0.0:
        raise NoFix("rays meet behind an observer: no triangulation fix")
    return np.array([x1 + t1 * d1[0], y1 + t1 * d1[1]])


def _ranges_and_gamma(
    c1: np.ndarray | tuple[float, float], c2: np.ndarray | tuple[float, float], target: np.ndarray | tuple[float, float]
) -> tuple[float, float, float, float, float]:
    b1 = bearing(c1, target)
    b2 = bearing(c2, target)
    r1 = math.dist(_as_xy(c1), _as_xy(target))
    r2 = math.dist(_as_xy(c2), _as_xy(target))
    s = math.sin(b2 - b1)
    if r1 < MIN_RANGE or r2 < MIN_RANGE or abs(s) < MIN_SIN_GAMMA:
        raise NoFix("target lies on the line through both observers: viewpoint Jacobian is singular")
    return b1, b2, r1, r2, s


def viewpoint_jacobian(
    c1: np.ndarray | tuple[float, float],
    c2: np.ndarray | tuple[float, float],
    target: np.ndarray | tuple[float, float],
) -> np.ndarray:
    """The viewpoint Jacobian J (Eq. 4, general poses): ``(dx, dy) = J @ (dbearing1, dbearing2)``.

    Positions in world metres, shape (2,). Returns a (2, 2) array in metres per radian.
    Raises ``NoFix`` on the singular line (target collinear with the observers) or at an observer.
    """
    b1, b2, r1, r2, s = _ranges_and_gamma(c1, c2, target)
    return np.array(
        [
            [r1 * math.cos(b2) / s, -r2 * math.cos(b1) / s],
            [r1 * math.sin(b2) / s, -r2 * math.sin(b1) / s],
        ]
    )


def kappa(
    c1: np.ndarray | tuple[float, float],
    c2: np.ndarray | tuple[float, float],
    target: np.ndarray | tuple[float, float],
) -> float:
    """The scalar uncertainty ``sqrt(det(J J^T))`` (Eq. 5), in square metres per square radian. Lower is better.

    Raises ``NoFix`` where J is singular.
    """
    _, _, r1, r2, s = _ranges_and_gamma(c1, c2, target)
    return r1 * r2 / abs(s)


def kappa_field(
    grid: GridSpec,
    camera: np.ndarray | tuple[float, float],
    target: np.ndarray | tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """kappa for the mobile camera placed at every cell centre, with the stationary ``camera`` and ``target`` fixed.

    Returns ``(kappa, valid)``, both of shape ``grid.shape``: ``kappa`` float64 (m^2/rad^2), ``valid`` bool. Cells
    where the geometry has no fix (on the singular line through camera and target, or at the target) are
    ``valid == False`` and hold the largest finite kappa of the valid cells, so the array is finite everywhere and a
    log-scale display or an argsort needs no special case.
    """
    xs, ys = grid.cell_center_axes()
    cx, cy = _as_xy(camera)
    tx, ty = _as_xy(target)
    r1 = math.hypot(tx - cx, ty - cy)
    # Camera-2 to target vector per cell; r2 * r1 * sin(gamma) is the cross product of the two target rays.
    ux, uy = tx - xs, ty - ys
    r2 = np.hypot(ux, uy)
    cross = np.abs((tx - cx) * uy - (ty - cy) * ux)  # = r1 * r2 * |sin(gamma)|
    with np.errstate(divide="ignore", invalid="ignore"):
        sin_gamma = cross / (r1 * r2)
        values = r1 * r2 / sin_gamma
    valid = (r2 >= MIN_RANGE) & (r1 >= MIN_RANGE) & (sin_gamma >= MIN_SIN_GAMMA) & np.isfinite(values)
    fill = values[valid].max() if valid.any() else 1.0
    return np.where(valid, values, fill), valid
