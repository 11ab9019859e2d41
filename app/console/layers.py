"""What the console draws, as plain arrays: the ground image with its field layers, obstacle meshes, camera overlays.

Nothing here touches viser, so it is tested (and timed) on its own. Ground images are RGB uint8 indexed like the grid
(row 0 is iy = 0, the map's low-y edge: that is how viser lays an image flat in its XY plane); cells are upscaled
to ``px`` pixels each so they stay crisp.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from app.vision import VisionBearings
from core.compose import SolvedObjective
from core.grid import GOAL, GridSpec
from core.planner import Plan
from core.scene import Scene

# Palette (sRGB). Obstacles dark, configuration space lighter, goals green, robot orange, target red.
FLOOR = (238, 237, 232)
GRID_LINE = (214, 213, 208)
CSPACE = (186, 190, 202)
OBSTACLE = (58, 60, 68)
EDITED = (40, 42, 48)
GOAL_DOMINANT = (30, 170, 70)
GOAL_FINAL = (24, 150, 60)
INVISIBLE = (92, 112, 160)
ROBOT = (245, 130, 20)
TARGET = (215, 30, 35)
TRUTH = (120, 20, 20)
CAMERA = (40, 110, 220)


class Field(enum.Enum):
    """Which scalar field is laid over the floor."""

    NONE = "none"
    RUNNING = "composed (running controller)"
    VISIBILITY = "φv visibility"
    PRECISION = "φp precision"
    KAPPA = "κ conditioning (log)"


@dataclass(frozen=True, slots=True)
class LayerConfig:
    """One client's choice of layers (the ground image is composed once per distinct choice)."""

    field: Field = Field.RUNNING
    visibility: bool = False
    goals: bool = True
    cspace: bool = True


def pixels_per_cell(grid: GridSpec, target: int = 512) -> int:
    """Upscale factor so the longer side of the ground image is about ``target`` px (1..16 px per cell)."""
    return int(max(1, min(16, target // max(grid.nx, grid.ny))))


def _colormap(t: np.ndarray, cmap: int) -> np.ndarray:
    """RGB (ny, nx, 3) uint8 of ``t`` in [0, 1] (float (ny, nx)) through an OpenCV colour map."""
    u8 = np.clip(t * 255.0, 0, 255).astype(np.uint8)
    return cv2.applyColorMap(u8, cmap)[..., ::-1]


def _log_normalised(values: np.ndarray, valid: np.ndarray, top: float | None = None) -> np.ndarray:
    """log10 of positive ``values`` scaled to [0, 1] over the ``valid`` cells (0 elsewhere).

    ``top`` fixes the value mapped to 1 (else the largest valid value); a field that is flat at ``top`` maps to 1.
    """
    out = np.zeros(values.shape, dtype=np.float64)
    ok = valid & (values > 0) & np.isfinite(values)
    if not ok.any():
        return out
    logs = np.log10(values[ok])
    lo = float(logs.min())
    hi = float(logs.max()) if top is None else math.log10(top)
    out[ok] = np.clip((logs - lo) / (hi - lo), 0.0, 1.0) if hi > lo else 1.0
    return out


def _log_range(values: np.ndarray, valid: np.ndarray) -> tuple[float, float] | None:
    """(min, max) of the positive finite ``values`` on ``valid`` cells, or None when there are none."""
    ok = valid & (values > 0) & np.isfinite(values)
    return (float(values[ok].min()), float(values[ok].max())) if ok.any() else None


def _css_gradient(cmap: int, stops: int = 9) -> str:
    """A CSS linear-gradient, left to right, through the OpenCV colour map as the ground image uses it (t: 0 -> 1)."""
    rgb = _colormap(1.0 - np.linspace(0.0, 1.0, stops)[None, :], cmap)[0]
    return "linear-gradient(to right, " + ", ".join(f"rgb({r},{g},{b})" for r, g, b in rgb) + ")"


def colour_bar_html(plan: Plan | None, which: Field, running: str) -> str:
    """The numeric colour bar for the ground field a tab shows: bright = best (goal / most precise), both ends
    labelled in the field's own units (κ in m²/rad²; potentials as log10 v, where v = 1 - φ)."""
    if plan is None or which is Field.NONE:
        return ""
    if which is Field.KAPPA:
        span = _log_range(plan.kappa, plan.kappa_valid & ~plan.cspace)
        cmap, label = cv2.COLORMAP_MAGMA, "κ (m²/rad², log scale)"
        ends = None if span is None else (f"{span[0]:.3g}", f"{span[1]:.3g}")
    else:
        chosen = _chosen_objective(plan, which, running)
        span = None if chosen is None else _log_range(chosen.v, (chosen.labels != 1) & (chosen.v > 0))
        cmap, label = cv2.COLORMAP_VIRIDIS, f"log₁₀ v of {chosen.name if chosen is not None else 'the field'}"
        ends = None if span is None else ("0 (goal)", f"{math.log10(span[0]):.1f} (far)")
    if ends is None:
        return '<div style="font-size:11px;color:#667">no values to show for this field yet</div>'
    bar = f'<div style="height:10px;border-radius:3px;background:{_css_gradient(cmap)}"></div>'
    return (f'<div style="font-size:11px">{label}{bar}<div style="display:flex;justify-content:space-between">'
            f"<span>{ends[0]}</span><span>{ends[1]}</span></div></div>")


def _chosen_objective(plan: Plan, which: Field, running: str) -> SolvedObjective | None:
    """The objective a potential layer shows (``Field.RUNNING``: the running controller's), or None."""
    name = {Field.VISIBILITY: "visibility", Field.PRECISION: "precision"}.get(which)
    chosen = None
    for objective in plan.objectives:
        running_one = which is Field.RUNNING and objective.name == (running or plan.dominant.name)
        if running_one or (name is not None and objective.name == name):
            chosen = objective
    return chosen


def field_values(plan: Plan, which: Field, running: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, mask): the field as t in [0, 1] (0 = best: goal or most precise) and the cells it is defined on.

    Potentials are shown as log v (v = 1 - phi, exact far from goals where phi rounds to 1), so large maps keep
    contrast. ``running`` names the field of the running controller (``Decision.running``). None if the plan has no
    such field (e.g. phi_p under visibility only).
    """
    if which is Field.KAPPA:
        t = _log_normalised(plan.kappa, plan.kappa_valid & ~plan.cspace)
        return t, plan.kappa_valid & ~plan.cspace
    chosen = _chosen_objective(plan, which, running)
    if chosen is None:
        return None
    # Cells with v = 0 cannot reach a goal: left uncoloured rather than shown as "far".
    reachable = (chosen.labels != 1) & (chosen.v > 0)
    t = 1.0 - _log_normalised(chosen.v, reachable, top=1.0)
    return t, reachable


class GroundPainter:
    """Composes the ground image for a scene: floor and grid lines, a field layer, goals, visibility, c-space."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.grid = scene.grid
        self.px = pixels_per_cell(self.grid)
        self._obstacle_rgb = self._scene_colours(scene)

    @staticmethod
    def _scene_colours(scene: Scene) -> np.ndarray:
        """Per-cell obstacle colour (ny, nx, 3): each obstacle's own colour darkened, so all obstacles read as dark."""
        ids = scene.obstacle_ids()
        table = np.array([EDITED] + [tuple(int(c * 0.5) for c in ob.color) for ob in scene.obstacles], np.uint8)
        return table[ids]

    def compose(
        self, occupied: np.ndarray, plan: Plan | None, config: LayerConfig, running: str = ""
    ) -> np.ndarray:
        """The ground image, RGB uint8 (ny * px, nx * px, 3), rows along +y like the grid."""
        img = np.empty(occupied.shape + (3,), np.float32)
        img[:] = FLOOR
        if plan is not None and config.field is not Field.NONE:
            fv = field_values(plan, config.field, running)
            if fv is not None:
                t, mask = fv
                cmap = cv2.COLORMAP_MAGMA if config.field is Field.KAPPA else cv2.COLORMAP_VIRIDIS
                colours = _colormap(1.0 - t, cmap).astype(np.float32)
                img[mask] = 0.35 * img[mask] + 0.65 * colours[mask]
        if plan is not None and config.visibility:
            hidden = ~plan.visible
            img[hidden] = 0.55 * img[hidden] + 0.45 * np.asarray(INVISIBLE, np.float32)
        if plan is not None and config.goals:
            goals = plan.subordinate_within if plan.subordinate_within is not None else plan.dominant
            img[goals.labels == GOAL] = GOAL_FINAL
        if config.cspace:
            cspace = self.scene.cspace_mask(occupied) & ~occupied
            img[cspace] = 0.45 * img[cspace] + 0.55 * np.asarray(CSPACE, np.float32)
        base = self.scene.obstacle_mask()
        img[occupied & base] = self._obstacle_rgb[occupied & base]
        img[occupied & ~base] = EDITED
        out = img.astype(np.uint8)
        px = self.px
        if px > 1:
            out = np.repeat(np.repeat(out, px, axis=0), px, axis=1)
            if px >= 6:
                # Cell boundaries, so an operator can see what one click edits; not over obstacles.
                lines = np.zeros(out.shape[:2], bool)
                lines[::px, :] = True
                lines[:, ::px] = True
                dark = out.sum(axis=2) < 3 * 120
                out[lines & ~dark] = GRID_LINE
        if plan is not None and config.goals and plan.subordinate is not None:
            # The dominant goal set as an outline, so the field inside it stays readable.
            mask = np.repeat(np.repeat((plan.dominant.labels == GOAL).astype(np.uint8), px, 0), px, 1)
            contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(out, contours, -1, GOAL_DOMINANT, max(1, px // 6))
        return np.ascontiguousarray(out)

    def cell_at(self, point: tuple[float, float]) -> tuple[int, int] | None:
        """The cell under world point (m), or None off the map."""
        ix, iy = self.grid.world_to_cell(point)
        return (ix, iy) if self.grid.contains_cell(ix, iy) else None


def ray_to_ground(
    origin: tuple[float, float, float], direction: tuple[float, float, float]
) -> tuple[float, float] | None:
    """Where a view ray (world m, z up) meets the floor z = 0, or None if it points away from it."""
    oz, dz = origin[2], direction[2]
    if abs(dz) < 1e-9:
        return None
    s = -oz / dz
    if s <= 0:
        return None
    return (origin[0] + s * direction[0], origin[1] + s * direction[1])


def screen_ray(
    position: tuple[float, float, float] | np.ndarray,
    wxyz: tuple[float, float, float, float] | np.ndarray,
    fov: float,
    aspect: float,
    uv: tuple[float, float],
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The view ray (world origin, unit direction) through normalised screen point ``uv`` of a viser camera.

    viser's conventions (1.1.1, checked in its client source): ``uv`` is OpenCV-style, (0, 0) the top-left corner of
    the canvas and (1, 1) the bottom-right, u to the right and v down (``opencvXyFromPointerXy``: ``(px + 0.5) /
    clientWidth``); ``client.camera.wxyz`` is R_world_camera with the camera frame x right, y down, z forward;
    ``fov`` is the vertical field of view (rad) and ``aspect`` is width / height.
    """
    w, x, y, z = (float(c) for c in wxyz)
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    t = math.tan(fov / 2.0)
    d_cam = np.array([(2.0 * uv[0] - 1.0) * t * aspect, (2.0 * uv[1] - 1.0) * t, 1.0])
    d = rot @ d_cam
    d /= np.linalg.norm(d)
    o = np.asarray(position, dtype=float)
    return (float(o[0]), float(o[1]), float(o[2])), (float(d[0]), float(d[1]), float(d[2]))


def screen_rect_to_ground(
    position: tuple[float, float, float] | np.ndarray,
    wxyz: tuple[float, float, float, float] | np.ndarray,
    fov: float,
    aspect: float,
    screen_min: tuple[float, float],
    screen_max: tuple[float, float],
) -> tuple[tuple[float, float], ...] | None:
    """The floor (z = 0) quadrilateral under a screen rectangle, corners in screen order (top-left, top-right,
    bottom-right, bottom-left), or None when a corner's ray does not reach the floor (above the horizon)."""
    (u0, v0), (u1, v1) = screen_min, screen_max
    corners = []
    for uv in ((u0, v0), (u1, v0), (u1, v1), (u0, v1)):
        p = ray_to_ground(*screen_ray(position, wxyz, fov, aspect, uv))
        if p is None:
            return None
        corners.append(p)
    return tuple(corners)


def quad_cells(grid: GridSpec, quad: tuple[tuple[float, float], ...]) -> tuple[tuple[int, int], ...]:
    """The grid cells whose centres lie inside (or on the edge of) the convex quadrilateral ``quad`` (world m).

    A screen rectangle whose corners all reach the floor projects to a convex quadrilateral (a perspective map keeps
    straight lines and convexity on the near side of the horizon), so this is exactly "the cells whose centres were
    inside the dragged box on screen". Only cells of the quad's bounding box, clipped to the grid, are tested.
    """
    q = np.asarray(quad, dtype=float)
    lo = grid.world_to_cell((float(q[:, 0].min()), float(q[:, 1].min())))
    hi = grid.world_to_cell((float(q[:, 0].max()), float(q[:, 1].max())))
    ix = np.arange(max(lo[0], 0), min(hi[0], grid.nx - 1) + 1)
    iy = np.arange(max(lo[1], 0), min(hi[1], grid.ny - 1) + 1)
    if ix.size == 0 or iy.size == 0:
        return ()
    gx, gy = np.meshgrid(ix, iy)
    res, (ox, oy) = grid.resolution, grid.origin
    px, py = ox + (gx + 0.5) * res, oy + (gy + 0.5) * res
    nxt = np.roll(q, -1, axis=0)
    area2 = float(np.sum(q[:, 0] * nxt[:, 1] - nxt[:, 0] * q[:, 1]))
    if abs(area2) < 1e-12:
        return ()
    sign = 1.0 if area2 > 0 else -1.0
    eps = 1e-9 * res
    inside = np.ones(gx.shape, bool)
    for (ax, ay), (bx, by) in zip(q, nxt, strict=True):
        cross = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
        inside &= sign * cross >= -eps * math.hypot(bx - ax, by - ay)
    return tuple((int(x), int(y)) for x, y in zip(gx[inside], gy[inside], strict=True))


def rectangle_cells(a: tuple[int, int], b: tuple[int, int]) -> tuple[tuple[int, int], ...]:
    """Every cell of the axis-aligned rectangle with corners ``a`` and ``b`` (inclusive), as (ix, iy)."""
    x0, x1 = sorted((a[0], b[0]))
    y0, y1 = sorted((a[1], b[1]))
    return tuple((ix, iy) for iy in range(y0, y1 + 1) for ix in range(x0, x1 + 1))


def obstacle_mesh(occupied: np.ndarray, grid: GridSpec, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) float32 and faces (m, 3) uint32 of boxes over the occupied cells, world metres.

    Runs of occupied cells along each row become one box, so even a 240 x 240 office stays a few thousand faces.
    """
    boxes = []
    res = grid.resolution
    ox, oy = grid.origin
    for iy in range(occupied.shape[0]):
        row = np.concatenate([[False], occupied[iy], [False]])
        edges = np.flatnonzero(np.diff(row.astype(np.int8)))
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            boxes.append((ox + start * res, oy + iy * res, ox + stop * res, oy + (iy + 1) * res))
    if not boxes:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32)
    b = np.asarray(boxes, np.float32)
    corners = np.array(
        [[0, 1, 0], [2, 1, 0], [2, 3, 0], [0, 3, 0], [0, 1, 1], [2, 1, 1], [2, 3, 1], [0, 3, 1]], np.int64
    )
    verts = np.empty((len(b), 8, 3), np.float32)
    for k, (ix, iy, top) in enumerate(corners):
        verts[:, k, 0] = b[:, ix]
        verts[:, k, 1] = b[:, iy]
        verts[:, k, 2] = height * top
    cube = np.array(
        [[4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]],
        np.uint32,
    )
    faces = (cube[None, :, :] + 8 * np.arange(len(b), dtype=np.uint32)[:, None, None]).reshape(-1, 3)
    return verts.reshape(-1, 3), faces


def circle_segments(center: tuple[float, float], radius: float, z: float, n: int = 32) -> np.ndarray:
    """Line segments (n, 2, 3) of a circle in the plane z (world m)."""
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    pts = np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a), np.full_like(a, z)], axis=1)
    return np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)


def ellipse_segments(
    center: tuple[float, float], covariance: tuple[tuple[float, float], tuple[float, float]], sigmas: float, z: float,
    n: int = 32,
) -> np.ndarray:
    """Line segments (n, 2, 3) of the ``sigmas``-sigma ellipse of a 2x2 position ``covariance`` (m^2, world frame)
    around ``center`` (world m), in the plane z."""
    values, vectors = np.linalg.eigh(np.asarray(covariance, dtype=np.float64))
    axes = vectors * (sigmas * np.sqrt(np.maximum(values, 0.0)))  # columns: the semi-axes (m)
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    xy = np.asarray(center) + (axes @ np.stack([np.cos(a), np.sin(a)])).T
    pts = np.column_stack([xy, np.full(n + 1, z)])
    return np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)


def polyline_segments(points: np.ndarray, z: float) -> np.ndarray:
    """Segments (n-1, 2, 3) joining consecutive (x, y) points (n, 2) at height z; (0, 2, 3) for fewer than 2."""
    if len(points) < 2:
        return np.zeros((0, 2, 3), np.float32)
    p = np.column_stack([points, np.full(len(points), z)]).astype(np.float32)
    return np.stack([p[:-1], p[1:]], axis=1)


class Trail:
    """A bounded history of positions, thinned so a standing robot does not fill it with copies."""

    def __init__(self, maxlen: int = 600, min_step: float = 0.03):
        self.points: deque[tuple[float, float]] = deque(maxlen=maxlen)
        self.min_step = min_step

    def add(self, p: tuple[float, float] | None) -> None:
        if p is None:
            return
        if not self.points or math.dist(self.points[-1], p) >= self.min_step:
            self.points.append((float(p[0]), float(p[1])))

    def array(self) -> np.ndarray:
        return np.asarray(self.points, np.float64).reshape(-1, 2)

    def clear(self) -> None:
        self.points.clear()


class History:
    """Bounded telemetry series sharing one time axis, for uPlot (which wants finite numbers of one length).

    A missing value repeats the series' last one. Before a series' first value there is nothing to repeat: it is
    padded with 0 and, once the first value comes, back-filled with it (a padded 0 is drawn as a value, and on a log
    axis, κ's, it blanked the whole plot until it scrolled out of the window).
    """

    def __init__(self, names: tuple[str, ...], maxlen: int = 300):
        self.names = names
        self.t: deque[float] = deque(maxlen=maxlen)
        self.series: dict[str, deque[float]] = {n: deque(maxlen=maxlen) for n in names}
        self._seen: set[str] = set()  # the series that have had a value since the last clear

    def add(self, t: float, **values: float | None) -> None:
        self.t.append(float(t))
        for name in self.names:
            v = values.get(name)
            col = self.series[name]
            if v is None or not math.isfinite(v):
                v = col[-1] if col else 0.0
            elif name not in self._seen:
                self._seen.add(name)
                for i in range(len(col)):
                    col[i] = float(v)
            col.append(float(v))

    def data(self, *names: str) -> tuple[np.ndarray, ...]:
        return (np.asarray(self.t, np.float64),) + tuple(np.asarray(self.series[n], np.float64) for n in names)

    def clear(self) -> None:
        self.t.clear()
        for col in self.series.values():
            col.clear()
        self._seen.clear()


Box = tuple[int, int, int, int]


def _box_parts(box: Box, width: int) -> list[tuple[int, int, int, int]]:
    """(x0, y0, x1, y1) pieces of an (x, y, w, h) box on a 360° image ``width`` px wide (split at the seam)."""
    x, y, w, h = box
    x %= width
    parts = [(x, y, min(x + w, width), y + h)]
    if x + w > width:
        parts.append((0, y, x + w - width, y + h))
    return parts


def draw_camera_view(
    frame: np.ndarray,
    detection: Box | None = None,
    search: Box | None = None,
    best: Box | None = None,
    score_map: np.ndarray | None = None,
    width: int = 480,
) -> np.ndarray:
    """A panorama (RGB uint8 (h, w, 3)) downscaled to ``width`` px with the vision overlays drawn in.

    Boxes are (x, y, w, h) in the frame's pixels and may run past the right edge (the 360° seam): ``detection`` the
    motion blob or tracked window (yellow), ``search`` the search area (cyan), ``best`` the best window (red).
    ``score_map`` (float (ny, nx), higher = better) is blended in as a heat map over the search area.
    """
    h, w = frame.shape[:2]
    scale = width / float(w)
    out = cv2.resize(frame, (width, max(1, int(round(h * scale)))), interpolation=cv2.INTER_AREA)
    if score_map is not None and score_map.size and search is not None:
        s = np.nan_to_num(score_map.astype(np.float32))
        lo, hi = float(s.min()), float(s.max())
        t = (s - lo) / (hi - lo) if hi > lo else np.zeros_like(s)
        sx, sy, sw, sh = (int(round(v * scale)) for v in search)
        sw, sh = max(sw, 1), max(sh, 1)
        heat = _colormap(cv2.resize(t, (sw, sh), interpolation=cv2.INTER_LINEAR), cv2.COLORMAP_JET)
        for x0, y0, x1, y1 in _box_parts((sx, sy, sw, sh), out.shape[1]):
            y1 = min(y1, out.shape[0])
            if x1 > x0 and y1 > y0:
                offset = (x0 - sx) % out.shape[1]
                roi = out[y0:y1, x0:x1]
                out[y0:y1, x0:x1] = (0.5 * roi + 0.5 * heat[: y1 - y0, offset : offset + (x1 - x0)]).astype(np.uint8)
    for box, colour, thick in ((search, (0, 220, 255), 1), (detection, (255, 220, 0), 2), (best, (255, 40, 40), 2)):
        if box is None:
            continue
        scaled = tuple(int(round(v * scale)) for v in box)
        for x0, y0, x1, y1 in _box_parts(scaled, out.shape[1]):  # type: ignore[arg-type]
            cv2.rectangle(out, (x0, y0), (max(x0, x1 - 1), max(y0, y1 - 1)), colour, thick)
    return out


def camera_views(vision: VisionBearings) -> dict[str, dict[str, Any]]:
    """Per-camera frames and overlays from ``vision.status`` (an ``app.vision.VisionStatus``): name -> keyword
    arguments of ``draw_camera_view``. The detection box is drawn on the stationary view, the search area, best
    window and score map on the mobile one; cameras without a frame yet are left out."""
    status = vision.status
    out: dict[str, dict[str, Any]] = {}
    if status.stationary_frame is not None:
        out["stationary camera"] = {"frame": status.stationary_frame.image, "detection": status.detection}
    if status.mobile_frame is not None:
        out["robot camera"] = {
            "frame": status.mobile_frame.image,
            "search": status.search_area,
            "best": status.best_window,
            "score_map": status.score_map,
        }
    return out


def camera_images(vision: VisionBearings | None, width: int) -> dict[str, np.ndarray] | None:
    """The vision stage's camera views with their overlays, ``width`` px wide: name -> RGB uint8 (h, width, 3); None
    when there is no vision stage (simulated bearings)."""
    if vision is None:
        return None
    return {name: draw_camera_view(**view, width=width) for name, view in camera_views(vision).items()}
