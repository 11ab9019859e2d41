"""The robot's rectangular footprint against an occupancy grid: exact collision and clearance.

A footprint is ``(length, width)`` in metres, centred on the robot's position, length along its heading. Obstacle
cells are the closed squares of the grid; the map border is a wall.
"""

from __future__ import annotations

import math

import numpy as np

from core.grid import GridSpec


def cspace_radius(robot_radius: float, resolution: float) -> float:
    """The radius (m) the configuration space inflates obstacles by on a grid of ``resolution`` (m): the robot's
    radius (circumscribed footprint plus inflation margin) plus half a cell.

    A free cell says its centre is that far from every obstacle square, but the robot's centre sits off it: without
    that term a robot half a cell off a free cell's centre could come within ``inflation - res/2`` of an obstacle
    (the two_rooms door was passed with 1.8 cm to spare of a promised 5). Half a cell, not half the diagonal: the
    diagonal (0.21 m on the paper room's 0.3 m cells) closed passages the paper room's scenarios need, and the
    robot's centre strays half a cell off along its path, not to the cell's corner; measured, every scene and
    scenario keeps the margin.
    """
    return robot_radius + 0.5 * resolution


def footprint_corners(
    center: tuple[float, float] | np.ndarray, yaw: float, footprint: tuple[float, float]
) -> np.ndarray:
    """World corners (m) of the footprint, shape (4, 2), counter-clockwise."""
    half_l, half_w = footprint[0] / 2.0, footprint[1] / 2.0
    local = np.array([[half_l, half_w], [-half_l, half_w], [-half_l, -half_w], [half_l, -half_w]])
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    corners: np.ndarray = local @ rot.T + np.asarray(center, dtype=np.float64)
    return corners


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances from points ``p`` (..., 2) to segments ``a``-``b`` (..., 2), broadcast."""
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0.0, 1.0)
    distances: np.ndarray = np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)
    return distances


def _rect_square_distances(corners: np.ndarray, squares: np.ndarray) -> np.ndarray:
    """Distance between one convex quad ``corners`` (4, 2) and K squares (K, 4, 2); 0 where they overlap."""
    k = squares.shape[0]
    if k == 0:
        return np.zeros(0)
    # Separating-axis test: the quad's two edge normals and the squares' axes (x and y).
    axes = np.array([corners[1] - corners[0], corners[2] - corners[1], [1.0, 0.0], [0.0, 1.0]])
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    pa = corners @ axes.T  # (4 corners, 4 axes)
    pb = squares @ axes.T  # (K, 4 corners, 4 axes)
    separated = (pa.max(0) < pb.min(1)) | (pb.max(1) < pa.min(0))
    overlap = ~separated.any(axis=1)
    edges_a = (corners, np.roll(corners, -1, axis=0))
    edges_b = (squares, np.roll(squares, -1, axis=1))
    # Vertices of the quad against the squares' edges, and the squares' vertices against the quad's edges.
    d1 = _point_segment_distance(corners[None, :, None, :], edges_b[0][:, None], edges_b[1][:, None])
    d2 = _point_segment_distance(squares[:, :, None, :], edges_a[0][None, None], edges_a[1][None, None])
    dist = np.minimum(d1.reshape(k, -1).min(1), d2.reshape(k, -1).min(1))
    return np.where(overlap, 0.0, dist)


def footprint_clearance(
    occupied: np.ndarray,
    grid: GridSpec,
    center: tuple[float, float] | np.ndarray,
    yaw: float,
    footprint: tuple[float, float],
    search_m: float = 1.5,
) -> float:
    """Distance (m) from the footprint to the nearest obstacle cell or the map border; 0 when they touch or overlap.

    ``occupied``: bool (ny, nx). Obstacles farther than ``search_m`` beyond the footprint are not looked at, so the
    result is exact whenever it is below ``search_m`` (larger values only say "at least search_m").
    """
    corners = footprint_corners(center, yaw, footprint)
    xmin, xmax, ymin, ymax = grid.extent
    border = float(min(
        corners[:, 0].min() - xmin, xmax - corners[:, 0].max(), corners[:, 1].min() - ymin, ymax - corners[:, 1].max()
    ))
    lo = grid.world_to_cells(corners.min(0) - search_m)
    hi = grid.world_to_cells(corners.max(0) + search_m)
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(hi[0] + 1, grid.nx), min(hi[1] + 1, grid.ny)
    iy, ix = np.nonzero(occupied[y0:y1, x0:x1])
    best = max(border, 0.0)
    if ix.size:
        res = grid.resolution
        gx = grid.origin[0] + (ix + x0) * res
        gy = grid.origin[1] + (iy + y0) * res
        squares = np.stack(
            [np.stack([gx, gy], -1), np.stack([gx + res, gy], -1), np.stack([gx + res, gy + res], -1),
             np.stack([gx, gy + res], -1)],
            axis=1,
        )
        best = min(best, float(_rect_square_distances(corners, squares).min()))
    return best


def footprint_collides(
    occupied: np.ndarray,
    grid: GridSpec,
    center: tuple[float, float] | np.ndarray,
    yaw: float,
    footprint: tuple[float, float],
) -> bool:
    """True when the footprint overlaps (or touches) an obstacle cell or leaves the map."""
    return footprint_clearance(occupied, grid, center, yaw, footprint, search_m=0.0) <= 0.0
