"""The panoramic camera model as calibration data: column ↔ heading, donut pixel → heading, donut unwarping.

Frames and angles
-----------------
A *camera-frame heading* is the azimuth of a ray measured counter-clockwise from the forward axis of the body that
carries the camera (the robot's +x axis for the mobile camera, the mount's +x axis for the stationary one), in
radians, wrapped to (−π, π]. The *world bearing* of the same ray is ``camera_yaw + heading`` (see
:func:`world_bearing`), where ``camera_yaw`` is the body's world yaw (``Pose2D.yaw``). The heading offset ``theta0``
is therefore a property of how the camera is mounted, not of where the body points: it never changes when the
robot turns. Setting ``theta0 = yaw`` of a fixed camera (and using yaw 0 afterwards) turns camera headings into
world bearings directly; :func:`world_bearing` keeps the two apart on purpose.

Images
------
The unwarped cylinder is an (H, W, 3) image, indexed ``[row, col]``. Column ``u`` spans the heading interval whose
centre is ``theta0 + s·2π·(u + 0.5)/W``; the left edge of column 0 looks along ``theta0``. Row 0 is the outer radius
of the donut and row H−1 the inner one. Columns wrap: column W is column 0 (the 360° seam).

A raw catadioptric "donut" image has pixel centres at integer (x, y) = (col, row). A pixel's heading is
``theta0 + s·atan2(y − cy, x − cx)``. For a single-viewpoint camera with its axis on the mirror axis, image azimuth
is world azimuth whatever the mirror profile, so heading-only use needs no radial calibration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from core.angles import TAU, wrap_angle


def world_bearing(camera_yaw: float, heading: float) -> float:
    """The world bearing (rad, (−π, π]) of a camera-frame heading (rad) seen from a body with world yaw (rad)."""
    return float(wrap_angle(camera_yaw + heading))


@dataclass(frozen=True, slots=True)
class DonutGeometry:
    """Where the mirror's ring sits in a raw catadioptric image.

    ``image_width``/``image_height`` are the raw image size (px); ``cx``, ``cy`` the mirror centre (px, pixel centres
    at integers); ``r_inner`` < ``r_outer`` the radii (px) of the ring that is unwarped.
    """

    image_width: int
    image_height: int
    cx: float
    cy: float
    r_inner: float
    r_outer: float

    def __post_init__(self) -> None:
        if self.image_width <= 0 or self.image_height <= 0:
            raise ValueError(f"donut image size must be positive, got {self.image_width}×{self.image_height}")
        if not 0.0 <= self.r_inner < self.r_outer:
            raise ValueError(f"donut radii must satisfy 0 <= r_inner < r_outer, got {self.r_inner}, {self.r_outer}")


@dataclass(frozen=True, slots=True)
class PanoramaCalibration:
    """A panoramic camera: the unwarped cylinder size, heading offset and direction, and optionally the donut.

    ``width`` × ``height`` (px) is the cylinder image; ``theta0`` (rad) is the camera-frame heading of the left edge
    of column 0; ``direction`` (+1 or −1) is whether headings grow with the column index (+1) or shrink. ``donut`` is
    None when the camera delivers cylinder images directly (e.g. the simulated renderer).
    """

    width: int = 1440
    height: int = 360
    theta0: float = 0.0
    direction: int = 1
    donut: DonutGeometry | None = None

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"panorama size must be positive, got {self.width}×{self.height}")
        if self.direction not in (1, -1):
            raise ValueError(f"panorama direction must be +1 or -1, got {self.direction}")

    @property
    def shape(self) -> tuple[int, int, int]:
        """The (H, W, 3) shape of the cylinder image."""
        return (self.height, self.width, 3)

    @property
    def source_shape(self) -> tuple[int, int, int]:
        """The (H, W, 3) shape of the images the camera delivers: the donut's if there is one, else the cylinder's."""
        if self.donut is None:
            return self.shape
        return (self.donut.image_height, self.donut.image_width, 3)

    @property
    def rad_per_column(self) -> float:
        """The angular width (rad) of one cylinder column."""
        return TAU / self.width

    def column_to_heading(self, u: float | np.ndarray) -> float | np.ndarray:
        """The camera-frame heading (rad, (−π, π]) of column coordinate ``u`` (column index; may be fractional).

        Integer ``u`` gives the centre of that column; ``u = x + (w − 1)/2`` the centre of a w-wide window at x.
        """
        return wrap_angle(self.theta0 + self.direction * TAU * (np.asarray(u, dtype=np.float64) + 0.5) / self.width)

    def heading_to_column(self, heading: float | np.ndarray) -> float | np.ndarray:
        """The fractional column coordinate in [0, W) that looks along ``heading`` (rad, camera frame).

        The inverse of :meth:`column_to_heading` modulo W; ``round(u) % W`` is the nearest column index.
        """
        turns = self.direction * (np.asarray(heading, dtype=np.float64) - self.theta0) / TAU
        u = np.mod(turns * self.width - 0.5, self.width)
        u = np.where(u >= self.width, 0.0, u)  # np.mod(-tiny, W) rounds to W itself
        return float(u) if np.ndim(u) == 0 else u

    def donut_heading(self, x: float | np.ndarray, y: float | np.ndarray) -> float | np.ndarray:
        """The camera-frame heading (rad, (−π, π]) of raw donut pixel(s) at column ``x``, row ``y`` (px)."""
        if self.donut is None:
            raise ValueError("this panorama calibration has no donut geometry")
        dy = np.asarray(y, dtype=np.float64) - self.donut.cy
        dx = np.asarray(x, dtype=np.float64) - self.donut.cx
        azimuth = np.arctan2(dy, dx)
        return wrap_angle(self.theta0 + self.direction * azimuth)


@dataclass(frozen=True, slots=True, eq=False)
class Unwarper:
    """Precomputed ``cv2.remap`` maps from a donut image to the cylinder of a :class:`PanoramaCalibration`.

    Build it once per calibration (:meth:`build`); :meth:`__call__` then costs one remap (~2 ms at 1440×360) instead
    of ``warpPolar``'s per-call map rebuild.
    """

    calibration: PanoramaCalibration
    map1: np.ndarray = field(repr=False)
    map2: np.ndarray = field(repr=False)

    @staticmethod
    def build(calibration: PanoramaCalibration) -> Unwarper:
        """Build the maps: cylinder pixel (u, v) samples the donut at heading(u) and radius r(v).

        r(v) = r_out − (r_out − r_in)·(v + 0.5)/H, so row centres split the ring evenly; the donut azimuth of
        column u is s·(heading(u) − θ0) = 2π·(u + 0.5)/W, which makes :meth:`PanoramaCalibration.column_to_heading` and
        :meth:`PanoramaCalibration.donut_heading` agree on every unwarped pixel.
        """
        donut = calibration.donut
        if donut is None:
            raise ValueError("cannot unwarp: this panorama calibration has no donut geometry")
        W, H = calibration.width, calibration.height
        azimuth = TAU * (np.arange(W, dtype=np.float64) + 0.5) / W
        radius = donut.r_outer - (donut.r_outer - donut.r_inner) * (np.arange(H, dtype=np.float64) + 0.5) / H
        map_x = (donut.cx + radius[:, None] * np.cos(azimuth)[None, :]).astype(np.float32)
        map_y = (donut.cy + radius[:, None] * np.sin(azimuth)[None, :]).astype(np.float32)
        map1, map2 = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
        return Unwarper(calibration, map1, map2)

    def __call__(self, donut_image: np.ndarray) -> np.ndarray:
        """Unwarp a raw (Hd, Wd, C) uint8 donut image to the (H, W, C) cylinder; outside the image reads black."""
        return cv2.remap(
            donut_image, self.map1, self.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )
