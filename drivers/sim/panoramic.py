"""A simulated panoramic camera: the 360° view of the simulated room from a camera pose, as real pixels.

What is drawn
-------------
Every image column is a ray in the ground plane. It is cast through the live occupancy grid (an exact grid traversal)
to the first occupied cell or the map border. Walls (the border) and obstacles are floor-to-ceiling (``ceiling``
metres), which is what the 2-D line of sight of :mod:`core.visibility` assumes, so a person is hidden in the image
exactly when the planner thinks it is. Each column then shows, from the top row down: the ceiling, the wall or obstacle
face it hit (the obstacle's ``color``, with a fixed per-obstacle texture of stripes and noise and a darker shade on
faces across x than across y), and the floor (two-tone tiles). The subject is a vertical cylinder of
``subject.radius`` and ``subject.height`` (dark trousers, a ``subject.color`` shirt, a narrower skin-toned head,
shaded by its curvature, with a fixed cloth texture) drawn only in columns where it is nearer than the wall or
obstacle hit, so it occludes and is occluded per column.

Geometry
--------
Cylinder column ``u`` looks along camera-frame heading ``calibration.column_to_heading(u)`` (see
:mod:`core.panorama`); its world azimuth is ``yaw + heading``, so a mobile camera's heading zero turns with the robot.
Rows are a true cylinder: row ``v`` sees elevation ``atan((v_h − v − 0.5) / f)`` with ``f = W / 2π`` px/rad (square
pixels in angle at the horizon) and the horizon at ``v_h = horizon · H``. A point at horizontal range ``d`` and
height ``z`` therefore lands on row ``v_h − f·(z − camera height)/d``: near objects are tall, far ones short.

Light and noise
---------------
Radiance is multiplied by a global gain that drifts sinusoidally between ``gain_min`` and ``gain_max`` (a cloud, a
dimmer) and, optionally, by a moving gradient ``1 + gradient · ((p − c)·ê(t)) / R`` over world points ``p`` (a lamp
carried round the room: ``c`` the room centre, ``R`` its half-diagonal, ``ê(t)`` turning once per
``gradient_period``). Both are multiplicative, so rg chromaticity is unchanged up to rounding and saturation.
Sensor noise is Gaussian (``noise_sigma`` grey levels): drawing 1.5 M normal samples per frame would cost more than
the whole render, so each frame takes one of a few pre-drawn seeded noise fields at a random circular offset.

A camera that stands still (the stationary one, the robot's while it holds) sees the same room frame after frame:
in uniform light the renderer keeps, per pose and map, what each pixel sees (ceiling, floor tile and texel, wall
texel row: one int32 a pixel) and composes later frames from it (gain, person, noise), bit-for-bit the images it
would shade in full, without working out the floor's and walls' geometry again.

Output is the unwarped cylinder (``calibration.shape``) or, when the calibration has a :class:`DonutGeometry`, a raw
donut image (``calibration.source_shape``) made by forward-mapping the cylinder with ``cv2.remap``, the exact inverse
of :class:`core.panorama.Unwarper`'s sampling. Images are (H, W, 3) uint8 RGB.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from core.angles import TAU
from core.frames import Frame
from core.panorama import PanoramaCalibration
from core.scene import Scene
from drivers.sim.world import SimWorld

#: The colours (sRGB) of the room's own surfaces and of the person's other parts.
WALL_COLOR = (185, 175, 160)
FLOOR_COLORS = ((120, 110, 98), (96, 90, 84))
CEILING_COLOR = (215, 215, 222)
TROUSERS_COLOR = (40, 52, 105)
SKIN_COLOR = (200, 150, 120)
#: Colour of cells occupied in the live map but belonging to no scene obstacle (operator edits).
EDITED_COLOR = (128, 128, 128)

#: Surface ids in the traced columns: the map border, and an occupied cell that is no scene obstacle.
_BORDER = 0
_TEXTURE_SIZE = 32  # texels per side of each surface's repeating texture
_TEXEL_M = 0.06  # texel size (m) on walls and obstacles
_FLOOR_TILE_M = 0.5
_NOISE_FIELDS = 4


@dataclass(frozen=True, slots=True)
class Lighting:
    """Illumination over time ``t`` (s): a global gain in [``gain_min``, ``gain_max``] and an optional gradient.

    gain(t) = mid + half·sin(2π t / ``period`` + ``phase``). ``gradient`` is the fractional amplitude (0 = off) of a
    linear brightness ramp across the room whose direction turns once per ``gradient_period`` (s).
    """

    gain_min: float = 0.6
    gain_max: float = 1.2
    period: float = 40.0
    phase: float = 0.0
    gradient: float = 0.0
    gradient_period: float = 90.0

    def __post_init__(self) -> None:
        if not 0.0 < self.gain_min <= self.gain_max:
            raise ValueError(f"need 0 < gain_min <= gain_max, got {self.gain_min}, {self.gain_max}")
        if self.period <= 0.0 or self.gradient_period <= 0.0:
            raise ValueError("lighting periods must be > 0 s")
        if not 0.0 <= self.gradient < 1.0:
            raise ValueError(f"lighting gradient must be in [0, 1), got {self.gradient}")

    def gain(self, t: float) -> float:
        """The global gain at time ``t`` (s)."""
        mid, half = 0.5 * (self.gain_max + self.gain_min), 0.5 * (self.gain_max - self.gain_min)
        return mid + half * math.sin(TAU * t / self.period + self.phase)

    def gradient_direction(self, t: float) -> float:
        """The world direction (rad) in which the gradient brightens, at time ``t`` (s)."""
        return TAU * t / self.gradient_period


#: Constant light: gain 1, no gradient.
STEADY = Lighting(gain_min=1.0, gain_max=1.0)


@njit(cache=True, nogil=True)
def _trace_columns(
    occupied: np.ndarray,
    surface_ids: np.ndarray,
    origin_x: float,
    origin_y: float,
    resolution: float,
    eye_x: float,
    eye_y: float,
    cos_az: np.ndarray,
    sin_az: np.ndarray,
    dist: np.ndarray,
    surface: np.ndarray,
    across_x: np.ndarray,
    along: np.ndarray,
) -> None:
    """Cast one ground-plane ray per column to the first occupied cell or the border (Amanatides & Woo).

    ``occupied`` (ny, nx) bool, ``surface_ids`` (ny, nx) int16 (surface index of each cell). Per column ``u`` (W,):
    ``dist`` the range (m), ``surface`` the surface index (``_BORDER`` for the map edge), ``across_x`` whether the ray
    entered the hit cell across an x boundary (an x-facing face), ``along`` the world coordinate along that face (m).
    The eye's own cell never blocks (a camera grazing an edited cell still sees out).
    """
    ny, nx = occupied.shape
    gx = (eye_x - origin_x) / resolution
    gy = (eye_y - origin_y) / resolution
    inf = 1e300
    for u in range(cos_az.shape[0]):
        dx, dy = cos_az[u], sin_az[u]
        ix, iy = int(math.floor(gx)), int(math.floor(gy))
        step_x = 1 if dx > 0 else -1
        step_y = 1 if dy > 0 else -1
        t_dx = abs(1.0 / dx) if dx != 0.0 else inf
        t_dy = abs(1.0 / dy) if dy != 0.0 else inf
        t_x = ((ix + 1 - gx) if dx > 0 else (gx - ix)) * t_dx if dx != 0.0 else inf
        t_y = ((iy + 1 - gy) if dy > 0 else (gy - iy)) * t_dy if dy != 0.0 else inf
        while True:
            if t_x < t_y:
                t = t_x
                ix += step_x
                t_x += t_dx
                x_face = True
            else:
                t = t_y
                iy += step_y
                t_y += t_dy
                x_face = False
            if ix < 0 or iy < 0 or ix >= nx or iy >= ny:
                sid = _BORDER
                break
            if occupied[iy, ix]:
                sid = surface_ids[iy, ix]
                break
        d = t * resolution
        dist[u] = d
        surface[u] = sid
        across_x[u] = x_face
        along[u] = (eye_y + d * dy) if x_face else (eye_x + d * dx)


# Not inline="always": numba's IR-level inlining of this store made the pixel loop twice as slow; LLVM inlines it.
@njit(cache=True, nogil=True)
def _put(row: np.ndarray, u: int, r: float, g: float, b: float, light: float) -> None:
    """Store one pixel's lit radiance (r, g, b) × ``light`` in the (W, 3) float row buffer."""
    row[u, 0] = r * light
    row[u, 1] = g * light
    row[u, 2] = b * light


@njit(cache=True, nogil=True)
def _expose(out: np.ndarray, v: int, row: np.ndarray, noise: np.ndarray, noise_v: int, noise_dx: int) -> None:
    """Write row ``v`` of ``out`` (H, W, 3) uint8: the (W, 3) radiance plus row ``noise_v`` of ``noise`` (H, W, 3)
    int8 shifted by ``noise_dx`` columns, rounded and saturated to 0 … 255."""
    W = row.shape[0]
    # Flat (3W,) views and the shifted noise in two runs (before and after its wrap), so the loops have no branch
    # and vectorise: the same sums, 4× faster than a loop over pixels that wraps the noise column.
    radiance = row.reshape(-1)
    noise_row = noise[noise_v].reshape(-1)
    out_row = out[v].reshape(-1)
    shift = 3 * (noise_dx % W)
    first = 3 * W - shift
    for k in range(first):
        out_row[k] = min(max(radiance[k] + noise_row[k + shift] + 0.5, 0.0), 255.0)
    for k in range(first, 3 * W):
        out_row[k] = min(max(radiance[k] + noise_row[k - first] + 0.5, 0.0), 255.0)


@njit(cache=True, nogil=True)
def _compose(
    out: np.ndarray,
    radiance: np.ndarray,
    tan_elev: np.ndarray,
    cos_az: np.ndarray,
    sin_az: np.ndarray,
    dist: np.ndarray,
    surface: np.ndarray,
    across_x: np.ndarray,
    along: np.ndarray,
    subject_dist: np.ndarray,
    subject_offset: np.ndarray,
    surface_colors: np.ndarray,
    surface_textures: np.ndarray,
    stripe_wavelengths: np.ndarray,
    floor_colors: np.ndarray,
    ceiling_color: np.ndarray,
    person_colors: np.ndarray,
    person_texture: np.ndarray,
    eye_x: float,
    eye_y: float,
    eye_z: float,
    ceiling: float,
    subject_height: float,
    subject_radius: float,
    gain: float,
    gradient: float,
    grad_cx: float,
    grad_cy: float,
    grad_ux: float,
    grad_uy: float,
    noise: np.ndarray,
    noise_dy: int,
    noise_dx: int,
) -> None:
    """Shade every pixel of ``out`` (H, W, 3) uint8 from the traced columns (see the module docstring).

    What depends only on the column is computed once per column, and pixels are shaded a row at a time into a
    (W, 3) float buffer: the room first, then the person over it in the columns that see them
    (:func:`_subject_row`), then :func:`_expose` adds the noise and rounds; every walk follows ``out`` and ``noise``
    in memory. Bit-for-bit equal to :func:`_compose_reference`, and about 3× faster (1440×360, ``viewpoint bench
    vision``).

    ``radiance`` (H, W, 3) float64 is the room of a camera standing still at unit light (:func:`_room_radiance`), or
    (0, W, 3) when there is none: with it a row of the room is its radiance times ``gain`` (uniform light only, so
    ``gradient`` must be 0), without it the row's pixels are classified and shaded (:func:`_room_row`). The products
    that make a pixel are the same either way (a unit light multiplies exactly), so the images are bit-for-bit equal.

    ``tan_elev`` (H,) is tan(elevation) of each row, decreasing down the image; per column (W,): ray direction, wall
    range and surface, and the subject's range (inf where the ray misses it) and signed lateral offset (m).
    ``surface_colors`` (S, 3) and ``surface_textures`` (S, T, T, 3) are per surface (T a power of two);
    ``person_colors`` (3, 3) are trousers, shirt, head. ``noise`` (H, W, 3) int8 is added at circular offset
    (``noise_dy``, ``noise_dx``). ``gradient`` is the gradient amplitude per metre along (``grad_ux``, ``grad_uy``).
    """
    H, W = out.shape[0], out.shape[1]
    wall_rgb, wall_light, wall_texel = _wall_columns(
        cos_az, sin_az, dist, surface, across_x, along, surface_colors, stripe_wavelengths,
        surface_textures.shape[1] - 1, eye_x, eye_y, gain, gradient, grad_cx, grad_cy, grad_ux, grad_uy,
    )  # fmt: skip
    person = _person_columns(
        cos_az, sin_az, dist, subject_dist, subject_offset, person_texture.shape[0], eye_x, eye_y, subject_radius,
        gain, gradient, grad_cx, grad_cy, grad_ux, grad_uy,
    )  # fmt: skip
    row = np.empty((W, 3))
    code_row = np.empty(W, dtype=np.int32)
    light_row = np.empty(W)
    cached = radiance.shape[0] == H
    flat_row = row.reshape(-1)
    for v in range(H):
        if cached:
            room = radiance[v].reshape(-1)
            for k in range(flat_row.shape[0]):
                flat_row[k] = room[k] * gain
        else:
            _room_row(
                row, code_row, light_row, tan_elev[v], cos_az, sin_az, dist, surface, wall_rgb, wall_light,
                wall_texel, surface_textures, floor_colors, ceiling_color, eye_x, eye_y, eye_z, ceiling, gain,
                gradient, grad_cx, grad_cy, grad_ux, grad_uy,
            )  # fmt: skip
        _subject_row(row, tan_elev[v], subject_dist, person, person_colors, person_texture, eye_z, subject_height)
        _expose(out, v, row, noise, (v + noise_dy) % H, noise_dx)


@njit(cache=True, nogil=True)
def _room_radiance(
    radiance: np.ndarray,
    tan_elev: np.ndarray,
    cos_az: np.ndarray,
    sin_az: np.ndarray,
    dist: np.ndarray,
    surface: np.ndarray,
    across_x: np.ndarray,
    along: np.ndarray,
    surface_colors: np.ndarray,
    surface_textures: np.ndarray,
    stripe_wavelengths: np.ndarray,
    floor_colors: np.ndarray,
    ceiling_color: np.ndarray,
    eye_x: float,
    eye_y: float,
    eye_z: float,
    ceiling: float,
) -> None:
    """Fill ``radiance`` (H, W, 3) float64 with the view's room, person left out, at unit light: what
    :func:`_room_row` shades before the light multiplies it (same arguments as :func:`_compose`)."""
    H, W = radiance.shape[0], radiance.shape[1]
    T = surface_textures.shape[1]
    wall_rgb, unit, wall_texel = _wall_columns(
        cos_az, sin_az, dist, surface, across_x, along, surface_colors, stripe_wavelengths, T - 1, eye_x, eye_y, 1.0,
        0.0, 0.0, 0.0, 0.0, 0.0,
    )  # fmt: skip
    code_row = np.empty(W, dtype=np.int32)
    for v in range(H):
        te = tan_elev[v]
        floor_range, ceiling_range = _row_ranges(te, eye_z, ceiling)
        for u in range(W):
            code_row[u] = _room_code(te, floor_range, ceiling_range, dist[u], cos_az[u], sin_az[u], eye_x, eye_y,
                                     eye_z, T)
        _shade_room_row(radiance[v], code_row, unit, unit, surface, wall_rgb, wall_texel, surface_textures,
                        floor_colors, ceiling_color)


#: What a room pixel sees, in the low two bits of its code (:func:`_room_code`).
_CEILING, _FLOOR, _WALL = 0, 1, 2


@njit(cache=True, nogil=True)
def _row_ranges(te: float, eye_z: float, ceiling: float) -> tuple[float, float]:
    """Where a row's rays (tan(elevation) ``te``) meet the floor and the ceiling (m), inf where they never do."""
    floor_range = -eye_z / te if te < 0.0 else np.inf
    ceiling_range = (ceiling - eye_z) / te if te > 0.0 else np.inf
    return floor_range, ceiling_range


@njit(cache=True, nogil=True)
def _room_code(
    te: float,
    floor_range: float,
    ceiling_range: float,
    d: float,
    cx: float,
    sy: float,
    eye_x: float,
    eye_y: float,
    eye_z: float,
    texture_size: int,
) -> int:
    """What the ray of a pixel (row ``te``, column with wall range ``d`` and direction (``cx``, ``sy``)) sees:
    ``_CEILING``; ``_FLOOR`` | tile << 2 | texel i << 3 | texel j << 11; ``_WALL`` | texel row << 3 (T ≤ 256)."""
    mask = texture_size - 1
    if ceiling_range < d:
        return _CEILING
    if floor_range < d:
        px, py = eye_x + floor_range * cx, eye_y + floor_range * sy
        fx, fy = math.floor(px / _TEXEL_M), math.floor(py / _TEXEL_M)
        tile = (int(math.floor(px / _FLOOR_TILE_M)) + int(math.floor(py / _FLOOR_TILE_M))) & 1
        return _FLOOR | (tile << 2) | ((int(fx) & mask) << 3) | ((int(fy) & mask) << 11)
    return _WALL | ((int(math.floor((eye_z + d * te) / _TEXEL_M)) & mask) << 3)


@njit(cache=True, nogil=True)
def _shade_room_row(
    row: np.ndarray,
    code_row: np.ndarray,
    light_row: np.ndarray,
    wall_light: np.ndarray,
    surface: np.ndarray,
    wall_rgb: np.ndarray,
    wall_texel: np.ndarray,
    surface_textures: np.ndarray,
    floor_colors: np.ndarray,
    ceiling_color: np.ndarray,
) -> None:
    """Put the room's radiance in ``row`` (W, 3) from the row's pixel codes (W,) (:func:`_room_code`): times
    ``light_row`` (W,) on the ceiling and floor, times ``wall_light`` (W,) on the walls (per-column terms from
    :func:`_wall_columns`). A whole row per call: a call per pixel, even inlined, costs ten times the shading."""
    for u in range(row.shape[0]):
        code = code_row[u]
        kind = code & 3
        if kind == _CEILING:
            _put(row, u, ceiling_color[0], ceiling_color[1], ceiling_color[2], light_row[u])
        elif kind == _FLOOR:
            tile, i, j = (code >> 2) & 1, (code >> 3) & 0xFF, (code >> 11) & 0xFF
            _put(
                row, u, floor_colors[tile, 0] * surface_textures[0, i, j, 0],
                floor_colors[tile, 1] * surface_textures[0, i, j, 1],
                floor_colors[tile, 2] * surface_textures[0, i, j, 2], light_row[u],
            )  # fmt: skip
        else:
            sid, i, j = surface[u], wall_texel[u], code >> 3
            _put(
                row, u, wall_rgb[u, 0] * surface_textures[sid, i, j, 0],
                wall_rgb[u, 1] * surface_textures[sid, i, j, 1], wall_rgb[u, 2] * surface_textures[sid, i, j, 2],
                wall_light[u],
            )  # fmt: skip


@njit(cache=True, nogil=True)
def _wall_columns(
    cos_az: np.ndarray,
    sin_az: np.ndarray,
    dist: np.ndarray,
    surface: np.ndarray,
    across_x: np.ndarray,
    along: np.ndarray,
    surface_colors: np.ndarray,
    stripe_wavelengths: np.ndarray,
    mask: int,
    eye_x: float,
    eye_y: float,
    gain: float,
    gradient: float,
    grad_cx: float,
    grad_cy: float,
    grad_ux: float,
    grad_uy: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per column (W,): the face's colour (W, 3) with its stripe shading, its light and its texel column."""
    W = dist.shape[0]
    lit = gradient != 0.0
    wall_rgb = np.empty((W, 3))
    wall_light = np.empty(W)
    wall_texel = np.empty(W, dtype=np.int64)
    for u in range(W):
        cx, sy = cos_az[u], sin_az[u]
        d = dist[u]
        sid = surface[u]
        shade = (0.8 if across_x[u] else 1.0) * (1.0 + 0.08 * math.sin(TAU * along[u] / stripe_wavelengths[sid]))
        wall_rgb[u, 0] = surface_colors[sid, 0] * shade
        wall_rgb[u, 1] = surface_colors[sid, 1] * shade
        wall_rgb[u, 2] = surface_colors[sid, 2] * shade
        wall_texel[u] = int(math.floor(along[u] / _TEXEL_M)) & mask
        wall_light[u] = gain
        if lit:
            wall_light[u] *= 1.0 + gradient * (
                (eye_x + d * cx - grad_cx) * grad_ux + (eye_y + d * sy - grad_cy) * grad_uy
            )
    return wall_rgb, wall_light, wall_texel


@njit(cache=True, nogil=True)
def _person_columns(
    cos_az: np.ndarray,
    sin_az: np.ndarray,
    dist: np.ndarray,
    subject_dist: np.ndarray,
    subject_offset: np.ndarray,
    P0: int,
    eye_x: float,
    eye_y: float,
    subject_radius: float,
    gain: float,
    gradient: float,
    grad_cx: float,
    grad_cy: float,
    grad_ux: float,
    grad_uy: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The columns whose ray meets the person before the wall (n,) and, per such column, the body's curvature
    shade, its texel column, whether the narrower head is in it, and the person's light (each (n,))."""
    lit = gradient != 0.0
    columns = np.flatnonzero(subject_dist < dist)
    n = columns.shape[0]
    body_shade = np.empty(n)
    body_texel = np.empty(n, dtype=np.int64)
    has_head = np.empty(n, dtype=np.bool_)
    subject_light = np.empty(n)
    for i in range(n):
        u = columns[i]
        ts = subject_dist[u]
        b = subject_offset[u] / subject_radius  # -1 … 1 across the body
        body_shade[i] = 0.55 + 0.45 * math.sqrt(max(0.0, 1.0 - b * b))
        body_texel[i] = min(int((b + 1.0) * 0.5 * P0), P0 - 1)
        has_head[i] = abs(b) < 0.55
        subject_light[i] = gain
        if lit:
            subject_light[i] *= 1.0 + gradient * (
                (eye_x + ts * cos_az[u] - grad_cx) * grad_ux + (eye_y + ts * sin_az[u] - grad_cy) * grad_uy
            )
    return columns, body_shade, body_texel, has_head, subject_light


@njit(cache=True, nogil=True)
def _room_row(
    row: np.ndarray,
    code_row: np.ndarray,
    light_row: np.ndarray,
    te: float,
    cos_az: np.ndarray,
    sin_az: np.ndarray,
    dist: np.ndarray,
    surface: np.ndarray,
    wall_rgb: np.ndarray,
    wall_light: np.ndarray,
    wall_texel: np.ndarray,
    surface_textures: np.ndarray,
    floor_colors: np.ndarray,
    ceiling_color: np.ndarray,
    eye_x: float,
    eye_y: float,
    eye_z: float,
    ceiling: float,
    gain: float,
    gradient: float,
    grad_cx: float,
    grad_cy: float,
    grad_ux: float,
    grad_uy: float,
) -> None:
    """Shade one row (tan(elevation) ``te``) of the room, without the person, into the (W, 3) float ``row``;
    ``code_row`` (W,) int32 and ``light_row`` (W,) float are scratch (the pixels' codes and ceiling/floor light)."""
    T = surface_textures.shape[1]
    lit = gradient != 0.0
    floor_range, ceiling_range = _row_ranges(te, eye_z, ceiling)
    for u in range(row.shape[0]):
        code = _room_code(te, floor_range, ceiling_range, dist[u], cos_az[u], sin_az[u], eye_x, eye_y, eye_z, T)
        code_row[u] = code
        light = gain
        if lit and (code & 3) != _WALL:
            r = ceiling_range if (code & 3) == _CEILING else floor_range
            px, py = eye_x + r * cos_az[u], eye_y + r * sin_az[u]
            light *= 1.0 + gradient * ((px - grad_cx) * grad_ux + (py - grad_cy) * grad_uy)
        light_row[u] = light
    _shade_room_row(row, code_row, light_row, wall_light, surface, wall_rgb, wall_texel, surface_textures,
                    floor_colors, ceiling_color)


@njit(cache=True, nogil=True)
def _subject_row(
    row: np.ndarray,
    te: float,
    subject_dist: np.ndarray,
    person: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    person_colors: np.ndarray,
    person_texture: np.ndarray,
    eye_z: float,
    subject_height: float,
) -> None:
    """Shade the person over the room in one row (tan(elevation) ``te``) of ``row`` (W, 3), in the columns of
    ``person`` (:func:`_person_columns`) where the row's ray passes below the top of their body or head."""
    columns, body_shade, body_texel, has_head, subject_light = person
    P1 = person_texture.shape[1]
    trousers_top = 0.46 * subject_height
    head_bottom = 0.83 * subject_height
    for i in range(columns.shape[0]):
        u = columns[i]
        z = eye_z + subject_dist[u] * te
        if 0.0 <= z <= subject_height:
            part = 0 if z < trousers_top else (1 if z < head_bottom else 2)
            if part < 2 or has_head[i]:
                k = body_shade[i] * person_texture[body_texel[i], min(int(z / subject_height * P1), P1 - 1)]
                _put(
                    row, u, person_colors[part, 0] * k, person_colors[part, 1] * k, person_colors[part, 2] * k,
                    subject_light[i],
                )  # fmt: skip


@njit(cache=True, nogil=True, inline="always")
def _put_pixel(out: np.ndarray, v: int, u: int, r: float, g: float, b: float, light: float, noise: np.ndarray) -> None:
    """Write one lit, noisy pixel; ``noise`` is this pixel's (3,) int8 noise."""
    out[v, u, 0] = min(max(r * light + noise[0] + 0.5, 0.0), 255.0)
    out[v, u, 1] = min(max(g * light + noise[1] + 0.5, 0.0), 255.0)
    out[v, u, 2] = min(max(b * light + noise[2] + 0.5, 0.0), 255.0)


@njit(cache=True, nogil=True)
def _compose_reference(
    out: np.ndarray,
    radiance: np.ndarray,
    tan_elev: np.ndarray,
    cos_az: np.ndarray,
    sin_az: np.ndarray,
    dist: np.ndarray,
    surface: np.ndarray,
    across_x: np.ndarray,
    along: np.ndarray,
    subject_dist: np.ndarray,
    subject_offset: np.ndarray,
    surface_colors: np.ndarray,
    surface_textures: np.ndarray,
    stripe_wavelengths: np.ndarray,
    floor_colors: np.ndarray,
    ceiling_color: np.ndarray,
    person_colors: np.ndarray,
    person_texture: np.ndarray,
    eye_x: float,
    eye_y: float,
    eye_z: float,
    ceiling: float,
    subject_height: float,
    subject_radius: float,
    gain: float,
    gradient: float,
    grad_cx: float,
    grad_cy: float,
    grad_ux: float,
    grad_uy: float,
    noise: np.ndarray,
    noise_dy: int,
    noise_dx: int,
) -> None:
    """The reference for :func:`_compose`, bit-for-bit: the renderer's kernel before issue 11 (slow).

    Each pixel is shaded where it stands, column by column, and stored through a numba-IR-inlined ``_put_pixel``
    (that inlining alone made it twice as slow as the same arithmetic without it). Kept as the test reference of the
    fast kernel and the anchor of ``viewpoint bench vision``; same arguments as :func:`_compose`, but ``radiance``
    is not read: every pixel is classified as it is shaded.
    """
    H, W = out.shape[0], out.shape[1]
    mask = surface_textures.shape[1] - 1
    P0 = person_texture.shape[0]
    P1 = person_texture.shape[1]
    trousers_top = 0.46 * subject_height
    head_bottom = 0.83 * subject_height
    # Per row: where the floor and the ceiling are met (m along the ray), and which noise row applies.
    floor_range = np.full(H, np.inf)
    ceiling_range = np.full(H, np.inf)
    noise_rows = np.empty(H, dtype=np.int64)
    for v in range(H):
        te = tan_elev[v]
        if te < 0.0:
            floor_range[v] = -eye_z / te
        elif te > 0.0:
            ceiling_range[v] = (ceiling - eye_z) / te
        noise_rows[v] = (v + noise_dy) % H
    lit = gradient != 0.0
    for u in range(W):
        cx, sy = cos_az[u], sin_az[u]
        nu = (u + noise_dx) % W
        d = dist[u]
        sid = surface[u]
        shade = (0.8 if across_x[u] else 1.0) * (1.0 + 0.08 * math.sin(TAU * along[u] / stripe_wavelengths[sid]))
        wr = surface_colors[sid, 0] * shade
        wg = surface_colors[sid, 1] * shade
        wb = surface_colors[sid, 2] * shade
        tex_i = int(math.floor(along[u] / _TEXEL_M)) & mask
        wall_light = gain
        if lit:
            wall_light *= 1.0 + gradient * ((eye_x + d * cx - grad_cx) * grad_ux + (eye_y + d * sy - grad_cy) * grad_uy)
        ts = subject_dist[u]
        sees_subject = ts < d
        b = subject_offset[u] / subject_radius  # -1 … 1 across the body
        body_shade = 0.55 + 0.45 * math.sqrt(max(0.0, 1.0 - b * b))
        pi = min(int((b + 1.0) * 0.5 * P0), P0 - 1)
        has_head = abs(b) < 0.55
        subject_light = gain
        if lit and sees_subject:
            subject_light *= 1.0 + gradient * (
                (eye_x + ts * cx - grad_cx) * grad_ux + (eye_y + ts * sy - grad_cy) * grad_uy
            )
        for v in range(H):
            te = tan_elev[v]
            pixel_noise = noise[noise_rows[v], nu]
            if sees_subject:
                z = eye_z + ts * te
                if 0.0 <= z <= subject_height:
                    part = 0 if z < trousers_top else (1 if z < head_bottom else 2)
                    if part < 2 or has_head:
                        k = body_shade * person_texture[pi, min(int(z / subject_height * P1), P1 - 1)]
                        _put_pixel(
                            out, v, u, person_colors[part, 0] * k, person_colors[part, 1] * k,
                            person_colors[part, 2] * k, subject_light, pixel_noise,
                        )  # fmt: skip
                        continue
            if ceiling_range[v] < d:
                light = gain
                if lit:
                    r = ceiling_range[v]
                    px, py = eye_x + r * cx, eye_y + r * sy
                    light *= 1.0 + gradient * ((px - grad_cx) * grad_ux + (py - grad_cy) * grad_uy)
                _put_pixel(out, v, u, ceiling_color[0], ceiling_color[1], ceiling_color[2], light, pixel_noise)
            elif floor_range[v] < d:
                r = floor_range[v]
                px, py = eye_x + r * cx, eye_y + r * sy
                fx, fy = math.floor(px / _TEXEL_M), math.floor(py / _TEXEL_M)
                tile = (int(math.floor(px / _FLOOR_TILE_M)) + int(math.floor(py / _FLOOR_TILE_M))) & 1
                texel = surface_textures[0, int(fx) & mask, int(fy) & mask]
                light = gain
                if lit:
                    light *= 1.0 + gradient * ((px - grad_cx) * grad_ux + (py - grad_cy) * grad_uy)
                _put_pixel(
                    out, v, u, floor_colors[tile, 0] * texel[0], floor_colors[tile, 1] * texel[1],
                    floor_colors[tile, 2] * texel[2], light, pixel_noise,
                )  # fmt: skip
            else:
                texel = surface_textures[sid, tex_i, int(math.floor((eye_z + d * te) / _TEXEL_M)) & mask]
                _put_pixel(out, v, u, wr * texel[0], wg * texel[1], wb * texel[2], wall_light, pixel_noise)


def _subject_hits(
    eye: tuple[float, float], subject: tuple[float, float], radius: float, cos_az: np.ndarray, sin_az: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per column (W,): range (m) to the near side of the subject's cylinder (inf on a miss) and lateral offset (m).

    The offset is the signed distance from the cylinder axis to the ray, positive to the ray's left.
    """
    rx, ry = subject[0] - eye[0], subject[1] - eye[1]
    along = rx * cos_az + ry * sin_az  # range to the closest approach of the axis
    offset = rx * sin_az - ry * cos_az
    half_chord_sq = radius * radius - offset * offset
    hit = (half_chord_sq >= 0.0) & (along > 0.0)
    near = along - np.sqrt(np.maximum(half_chord_sq, 0.0))
    # A camera inside the body (it never should be) sees it from within rather than nothing.
    return np.where(hit, np.maximum(near, 1e-3), np.inf), offset


class PanoramaRenderer:
    """Renders 360° views of a scene's room; shared by both cameras (same walls, textures and light).

    ``shade`` is the pixel kernel (:func:`_compose`; tests and the benchmark swap in :func:`_compose_reference`).

    ``calibration`` gives the image size and the column → heading map (and the donut, if images are raw donuts).
    ``lighting`` is the illumination over time, ``noise_sigma`` the sensor noise (grey levels, 1 sigma), ``horizon``
    the horizon row as a fraction of H, ``ceiling`` the height (m) of walls and obstacles. ``texture_seed`` fixes the
    room's textures (the same room for every run); ``seed`` the sensor noise fields.
    """

    def __init__(
        self,
        scene: Scene,
        calibration: PanoramaCalibration = PanoramaCalibration(),
        *,
        lighting: Lighting = Lighting(),
        noise_sigma: float = 3.0,
        horizon: float = 0.45,
        ceiling: float = 2.5,
        texture_seed: int = 0,
        seed: int = 0,
        shade: Callable[..., None] = _compose,
    ) -> None:
        if noise_sigma < 0.0:
            raise ValueError(f"noise_sigma must be >= 0, got {noise_sigma}")
        if not 0.0 < horizon < 1.0:
            raise ValueError(f"horizon must be a fraction of the image height in (0, 1), got {horizon}")
        self.scene = scene
        self.calibration = calibration
        self.lighting = lighting
        self.ceiling = ceiling
        self._shade = shade
        W, H = calibration.width, calibration.height
        self._headings = np.asarray(calibration.column_to_heading(np.arange(W)), dtype=np.float64)
        focal = W / TAU
        self._tan_elev = (horizon * H - (np.arange(H) + 0.5)) / focal
        # Surface 0 is the map border (and the floor's texture), 1 … n the scene's obstacles, n + 1 edited cells.
        obstacles = scene.obstacles
        self._surface_ids = scene.obstacle_ids().astype(np.int16)
        self._edited = np.int16(len(obstacles) + 1)
        colors = [WALL_COLOR] + [ob.color for ob in obstacles] + [EDITED_COLOR]
        self._surface_colors = np.asarray(colors, dtype=np.float64)
        texture_rng = np.random.default_rng(texture_seed)
        n = len(colors)
        grain = texture_rng.normal(1.0, 0.07, (n, _TEXTURE_SIZE, _TEXTURE_SIZE, 1))
        tint = texture_rng.normal(0.0, 0.025, (n, _TEXTURE_SIZE, _TEXTURE_SIZE, 3))
        self._surface_textures = np.clip(grain + tint, 0.6, 1.4)
        self._stripes = texture_rng.uniform(0.15, 0.6, n)
        self._person_texture = np.clip(texture_rng.normal(1.0, 0.05, (24, 48)), 0.8, 1.2)
        self._person_colors = np.asarray([TROUSERS_COLOR, scene.subject.color, SKIN_COLOR], dtype=np.float64)
        self._floor_colors = np.asarray(FLOOR_COLORS, dtype=np.float64)
        self._ceiling_color = np.asarray(CEILING_COLOR, dtype=np.float64)
        xmin, xmax, ymin, ymax = scene.grid.extent
        self._room_centre = (0.5 * (xmin + xmax), 0.5 * (ymin + ymax))
        self._room_half_diagonal = 0.5 * math.hypot(xmax - xmin, ymax - ymin)
        noise_rng = np.random.default_rng(seed)
        self._noise = np.clip(np.rint(noise_rng.normal(0.0, noise_sigma, (_NOISE_FIELDS, H, W, 3))), -127, 127).astype(
            np.int8
        )
        self._donut_maps = None if calibration.donut is None else _donut_maps(calibration)
        # Per-column scratch, reused frame after frame (one renderer renders one frame at a time).
        self._dist = np.empty(W)
        self._surface = np.empty(W, dtype=np.int16)
        self._across_x = np.empty(W, dtype=np.bool_)
        self._along = np.empty(W)
        self._no_radiance = np.empty((0, W, 3))  # a view without its room's radiance: shade from the geometry
        # Views seen lately (most recent last), for rendering a still camera from its cached room (see render).
        self._views: list[_View] = []

    def render(
        self,
        eye: tuple[float, float],
        yaw: float,
        eye_height: float,
        subject: tuple[float, float] | None,
        t: float,
        occupied: np.ndarray,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """The view from ``eye`` (world m) at body yaw ``yaw`` (rad) and lens height ``eye_height`` (m) at time ``t``.

        ``subject`` is the person's world position (m), or None for an empty room; ``occupied`` (ny, nx) bool is the
        live map. ``rng`` picks this frame's noise field and offset. Returns the cylinder ``calibration.shape``, or
        the raw donut ``calibration.source_shape`` when the calibration has one; uint8 RGB.
        """
        cal = self.calibration
        azimuth = yaw + self._headings
        cos_az, sin_az = np.cos(azimuth), np.sin(azimuth)
        occupied = np.ascontiguousarray(occupied, dtype=np.bool_)
        light = self.lighting
        key = (float(eye[0]), float(eye[1]), float(yaw), float(eye_height))
        view = self._view(key, occupied, cos_az, sin_az) if light.gradient == 0.0 and self._shade is _compose else None
        if view is None:
            self._trace(eye, occupied, cos_az, sin_az, self._dist, self._surface, self._across_x, self._along)
            dist, surface, across_x, along = self._dist, self._surface, self._across_x, self._along
        else:
            dist, surface, across_x, along = view.dist, view.surface, view.across_x, view.along
        spec = self.scene.subject
        if subject is None:
            subject_dist, subject_offset = np.full(cal.width, np.inf), np.zeros(cal.width)
        else:
            subject_dist, subject_offset = _subject_hits(eye, subject, spec.radius, cos_az, sin_az)
        direction = light.gradient_direction(t)
        out = np.empty(cal.shape, dtype=np.uint8)
        k = int(rng.integers(_NOISE_FIELDS))
        dy, dx = int(rng.integers(cal.height)), int(rng.integers(cal.width))
        room = view.radiance if view is not None and view.radiance is not None else self._no_radiance
        self._shade(
            out, room, self._tan_elev, cos_az, sin_az, dist, surface, across_x, along, subject_dist, subject_offset,
            self._surface_colors, self._surface_textures, self._stripes, self._floor_colors, self._ceiling_color,
            self._person_colors, self._person_texture, float(eye[0]), float(eye[1]), float(eye_height), self.ceiling,
            spec.height, spec.radius, light.gain(t), light.gradient / self._room_half_diagonal, self._room_centre[0],
            self._room_centre[1], math.cos(direction), math.sin(direction), self._noise[k], dy, dx,
        )  # fmt: skip
        if self._donut_maps is None:
            return out
        map_x, map_y = self._donut_maps
        # One wrapped column each side, so donut pixels near the 360° seam interpolate across it.
        padded = np.concatenate([out[:, -1:], out, out[:, :1]], axis=1)
        return cv2.remap(padded, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


    def _trace(
        self,
        eye: tuple[float, float],
        occupied: np.ndarray,
        cos_az: np.ndarray,
        sin_az: np.ndarray,
        dist: np.ndarray,
        surface: np.ndarray,
        across_x: np.ndarray,
        along: np.ndarray,
    ) -> None:
        """Cast every column's ray from ``eye`` through the live map ``occupied`` into the four (W,) outputs."""
        grid = self.scene.grid
        # Cells occupied in the live map but by no scene obstacle (edits) take the edited colour; cleared ones vanish.
        ids = np.where(occupied & (self._surface_ids == 0), self._edited, self._surface_ids)
        _trace_columns(
            occupied, ids, grid.origin[0], grid.origin[1], grid.resolution, eye[0], eye[1], cos_az, sin_az,
            dist, surface, across_x, along,
        )  # fmt: skip

    def _view(
        self, key: tuple[float, float, float, float], occupied: np.ndarray, cos_az: np.ndarray, sin_az: np.ndarray
    ) -> _View:
        """The view for camera pose ``key`` (x, y, yaw, height) on map ``occupied``: cached, or traced now.

        A camera that stands still (the stationary one always, the robot's while it holds) sees the same room frame
        after frame; only the light's gain, the person and the noise change. The first frame of a pose is shaded
        in full and the pose remembered; the second shades its room at unit light (:func:`_room_radiance`), and from
        then on frames are composed from it (:func:`_compose` given the radiance, bit-for-bit the image it shades
        without it, in about 0.6 of the time). The last ``_VIEWS`` poses are kept; only uniform light (no gradient)
        is cached, and only with the fast kernel (the reference shades every frame)."""
        for i, view in enumerate(self._views):
            if view.key == key and np.array_equal(view.occupied, occupied):
                if view.radiance is None:
                    view.radiance = np.empty(self.calibration.shape)
                    _room_radiance(
                        view.radiance, self._tan_elev, cos_az, sin_az, view.dist, view.surface, view.across_x,
                        view.along, self._surface_colors, self._surface_textures, self._stripes, self._floor_colors,
                        self._ceiling_color, key[0], key[1], key[3], self.ceiling,
                    )  # fmt: skip
                self._views.append(self._views.pop(i))
                return view
        W = self.calibration.width
        view = _View(key, occupied.copy(), np.empty(W), np.empty(W, dtype=np.int16), np.empty(W, dtype=np.bool_),
                     np.empty(W))
        self._trace((key[0], key[1]), occupied, cos_az, sin_az, view.dist, view.surface, view.across_x, view.along)
        self._views = self._views[-(_VIEWS - 1) :] + [view]
        return view


#: Camera poses whose rays (and, once seen twice, room radiance: 12 MB at 1440×360) a renderer keeps: both cameras.
_VIEWS = 2


@dataclass(slots=True, eq=False)
class _View:
    """One camera pose's traced rays on one map (each (W,), see :func:`_trace_columns`) and, once built, its room's
    ``radiance`` (H, W, 3) float64 (:func:`_room_radiance`). Mutable: it is filled in on the pose's second frame."""

    key: tuple[float, float, float, float]
    occupied: np.ndarray
    dist: np.ndarray
    surface: np.ndarray
    across_x: np.ndarray
    along: np.ndarray
    radiance: np.ndarray | None = None


def _donut_maps(calibration: PanoramaCalibration) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` maps from a raw donut pixel to the (one-column-padded) cylinder: the inverse of ``Unwarper``.

    A donut pixel at azimuth a = atan2(y − cy, x − cx) ∈ [0, 2π) and radius r reads cylinder column
    u = a·W/2π − 0.5 and row v = (r_out − r)·H/(r_out − r_in) − 0.5; pixels off the ring read black.
    """
    donut = calibration.donut
    if donut is None:
        raise ValueError("donut maps need a donut calibration (calibration.donut is None)")
    W, H = calibration.width, calibration.height
    ys, xs = np.mgrid[0 : donut.image_height, 0 : donut.image_width].astype(np.float64)
    dx, dy = xs - donut.cx, ys - donut.cy
    azimuth = np.mod(np.arctan2(dy, dx), TAU)
    radius = np.hypot(dx, dy)
    u = azimuth * W / TAU - 0.5 + 1.0  # + 1 for the padding column
    v = (donut.r_outer - radius) * H / (donut.r_outer - donut.r_inner) - 0.5
    outside = (radius > donut.r_outer) | (radius < donut.r_inner)
    u[outside] = -10.0
    v[outside] = -10.0
    return cv2.convertMaps(u.astype(np.float32), v.astype(np.float32), cv2.CV_16SC2)


class SimPanoramicCamera:
    """One simulated panoramic camera on the world: a frame source with ``latest()``, like ``OpenCVCamera``.

    ``pose`` gives the camera body's true pose (x, y, yaw) in world m / rad and ``height`` its lens height (m);
    :meth:`stationary` and :meth:`mobile` build the two cameras of a scene. A frame is rendered when the world's
    clock has moved since the last one (so every reader at one instant gets the same frame) and stamped with the
    world time. ``rng`` draws the sensor noise.
    """

    def __init__(
        self,
        world: SimWorld,
        renderer: PanoramaRenderer,
        name: str,
        pose: Callable[[], tuple[float, float, float]],
        height: float,
        rng: np.random.Generator,
    ) -> None:
        self.world = world
        self.renderer = renderer
        self.name = name
        self._pose = pose
        self._height = height
        self._rng = rng
        self._latest: Frame | None = None
        self._seq = 0
        self.subject_visible = True  # tests and background learning render the empty room

    @staticmethod
    def stationary(world: SimWorld, renderer: PanoramaRenderer, rng: np.random.Generator) -> SimPanoramicCamera:
        """The scene's fixed camera at ``scene.camera`` (position, mount yaw, height)."""
        cam = world.scene.camera
        return SimPanoramicCamera(world, renderer, "stationary", lambda: (*cam.position, cam.yaw), cam.height, rng)

    @staticmethod
    def mobile(world: SimWorld, renderer: PanoramaRenderer, rng: np.random.Generator) -> SimPanoramicCamera:
        """The robot's camera at the world's true robot pose (its heading zero turns with the robot)."""
        return SimPanoramicCamera(
            world, renderer, "mobile", lambda: (world.pose.x, world.pose.y, world.pose.yaw),
            world.scene.robot.camera_height, rng,
        )  # fmt: skip

    def render(self, t: float) -> Frame:
        """Render a new frame of the world as it is now, stamped ``t`` (s)."""
        x, y, yaw = self._pose()
        subject = self.world.subject_position() if self.subject_visible else None
        image = self.renderer.render((x, y), yaw, self._height, subject, t, self.world.occupied, self._rng)
        frame = Frame(image, t, self.name, self._seq)
        self._seq += 1
        return frame

    def latest(self) -> Frame | None:
        """The frame of the world's current instant, rendered on first request."""
        if self._latest is None or self._latest.stamp != self.world.t:
            self._latest = self.render(self.world.t)
        return self._latest


def warmup() -> None:
    """Compile (or load from numba's cache) the render kernels on a tiny scene."""
    from core.scene import parse_scene

    scene = parse_scene(
        'name = "warmup"\n[grid]\nresolution_m = 1.0\ncells = [4, 4]\n'
        '[[obstacles]]\nrect_m = [3.0, 3.0, 4.0, 4.0]\n'
        "[stationary_camera]\nposition_m = [0.5, 0.5]\n[robot]\nstart_m = [2.0, 0.6]\nfootprint_m = [0.4, 0.4]\n"
        "[subject]\nwaypoints_m = [[1.5, 2.5]]\n"
    )
    renderer = PanoramaRenderer(scene, PanoramaCalibration(width=16, height=8))
    for _ in range(3):  # in full, then the still camera's room built, then composed from it
        renderer.render((0.5, 0.5), 0.0, 1.0, (1.5, 2.5), 0.0, scene.obstacle_mask(), np.random.default_rng(0))
