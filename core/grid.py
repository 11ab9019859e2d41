"""Occupancy grids: boundary-condition labels and the mapping between world metres and cells.

Arrays are indexed ``[iy, ix]``. Cell ``(ix, iy)`` covers ``[ox + ix*res, ox + (ix+1)*res)`` along x and the same along
y, so cell centres sit at ``ox + (ix + 0.5)*res``. The world frame has x right, y up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

FREE: int = 0
OBSTACLE: int = 1
GOAL: int = 2

LABEL_DTYPE = np.int8

#: The largest cell index ``GridSpec.world_to_cell`` returns (far beyond any grid ``core.limits`` allows).
FAR_CELL = 10**15


@dataclass(frozen=True, slots=True)
class GridSpec:
    """Geometry of a grid: ``shape = (ny, nx)`` cells of ``resolution`` metres, lower-left corner at ``origin`` (m)."""

    shape: tuple[int, int]
    resolution: float
    origin: tuple[float, float] = (0.0, 0.0)

    @property
    def nx(self) -> int:
        return self.shape[1]

    @property
    def ny(self) -> int:
        return self.shape[0]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """World bounds ``(xmin, xmax, ymin, ymax)`` in metres."""
        ox, oy = self.origin
        return (ox, ox + self.nx * self.resolution, oy, oy + self.ny * self.resolution)

    def world_to_cell(self, xy: np.ndarray | tuple[float, float]) -> tuple[int, int]:
        """The cell ``(ix, iy)`` holding world point ``xy`` (m); it may lie outside the grid (see ``contains_cell``).

        A finite point so far off that its cell index overflows a float (a corrupt pose of 1e307 m) is clamped to
        ``±FAR_CELL``, still outside every grid."""
        x, y = float(xy[0]), float(xy[1])
        return (
            int(np.clip(np.floor((x - self.origin[0]) / self.resolution), -FAR_CELL, FAR_CELL)),
            int(np.clip(np.floor((y - self.origin[1]) / self.resolution), -FAR_CELL, FAR_CELL)),
        )

    def world_to_cells(self, xy: np.ndarray) -> np.ndarray:
        """Vectorised ``world_to_cell``: ``xy`` of shape (..., 2) in metres -> int64 (..., 2) as ``(ix, iy)``."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.floor((xy - np.asarray(self.origin, dtype=np.float64)) / self.resolution).astype(np.int64)

    def to_grid_units(self, xy: np.ndarray | tuple[float, float]) -> np.ndarray:
        """Continuous cell coordinates of world point ``xy``: cell ``(ix, iy)`` spans ``[ix, ix+1) x [iy, iy+1)``."""
        return (np.asarray(xy, dtype=np.float64) - np.asarray(self.origin, dtype=np.float64)) / self.resolution

    def cell_center(self, ix: int, iy: int) -> np.ndarray:
        """World position (m) of the centre of cell ``(ix, iy)``, shape (2,)."""
        return np.array(
            [self.origin[0] + (ix + 0.5) * self.resolution, self.origin[1] + (iy + 0.5) * self.resolution]
        )

    def cell_center_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """World x (m) of the cell centres as a row ``(1, nx)`` and y as a column ``(ny, 1)``: they broadcast to the
        grid's shape, so a per-cell formula of x and y costs one pass over the grid instead of first building both
        ``(ny, nx)`` arrays (on the office map a distance map took 0.33 ms instead of 0.97)."""
        xs = self.origin[0] + (np.arange(self.nx) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(self.ny) + 0.5) * self.resolution
        return xs[np.newaxis, :], ys[:, np.newaxis]

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World x and y (m) of every cell centre, each of shape ``(ny, nx)``."""
        xs, ys = self.cell_center_axes()
        return np.meshgrid(xs.ravel(), ys.ravel())

    def contains_cell(self, ix: int, iy: int) -> bool:
        return 0 <= ix < self.nx and 0 <= iy < self.ny

    def contains_point(self, xy: np.ndarray | tuple[float, float]) -> bool:
        xmin, xmax, ymin, ymax = self.extent
        return xmin <= float(xy[0]) < xmax and ymin <= float(xy[1]) < ymax


def inflation_reach(radius_m: float, resolution: float) -> int:
    """Half-width (cells) of ``inflation_kernel(radius_m, resolution)``; the kernel is ``2 * reach + 1`` square.

    Loaders check it before a kernel is allocated: it grows with the square of ``radius_m / resolution``.
    """
    if not (math.isfinite(radius_m) and radius_m >= 0.0 and math.isfinite(resolution) and resolution > 0.0):
        raise ValueError(f"inflation needs a finite radius >= 0 and resolution > 0, got {radius_m!r}, {resolution!r}")
    return math.ceil(radius_m / resolution + 0.5)


def inflation_kernel(radius_m: float, resolution: float) -> np.ndarray:
    """Structuring element (uint8, odd square) of the cell offsets whose squares come closer than ``radius_m``.

    Offset ``(dx, dy)`` cells from a cell centre to an obstacle cell's square is at distance
    ``res * hypot(max(|dx| - 1/2, 0), max(|dy| - 1/2, 0))``, so dilating an obstacle mask with this kernel marks
    exactly the cells whose centre lies within ``radius_m`` of an obstacle cell.
    """
    reach = inflation_reach(radius_m, resolution)
    d = np.arange(-reach, reach + 1)
    dx, dy = np.meshgrid(d, d)
    gap = resolution * np.hypot(np.maximum(np.abs(dx) - 0.5, 0.0), np.maximum(np.abs(dy) - 0.5, 0.0))
    return (gap < radius_m).astype(np.uint8)


def inflate(obstacles: np.ndarray, radius_m: float, resolution: float) -> np.ndarray:
    """Configuration-space obstacles: cells whose centre lies within ``radius_m`` of an obstacle cell or the border.

    ``obstacles``: bool (ny, nx). Returns bool (ny, nx). The map border counts as a wall, so the band of cells within
    ``radius_m`` of the outside is marked too.
    """
    # A cell centre is at most (min(ny, nx) // 2 + 1/2) cells from the border's nearest outside square: a larger
    # radius marks every cell, so answer without a kernel that could be far larger than the map.
    if radius_m > resolution * (min(obstacles.shape) // 2 + 0.5):
        return np.ones(obstacles.shape, dtype=bool)
    kernel = inflation_kernel(radius_m, resolution)
    pad = kernel.shape[0] // 2
    padded = np.pad(obstacles.astype(np.uint8), pad, constant_values=1)
    grown = cv2.dilate(padded, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=1)
    return grown[pad:-pad, pad:-pad].astype(bool) if pad else grown.astype(bool)
