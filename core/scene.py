"""Scenes: a room map, the stationary camera, the robot, the subject's walk and the planner settings, from TOML.

Every length in a scene file is in metres and every angle in radians (the keys say so: ``*_m``, ``*_rad``), in the
world frame (x right, y up). The paper's "grid location (8, 3)" on 30 cm cells is ``[2.4, 0.9]``.

Any problem with a file raises ``SceneError`` with one line of the form ``PATH: FIELD: what is wrong``. Unknown keys
are errors too, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from core.errors import SceneError
from core.footprint import footprint_collides
from core.grid import GridSpec, inflate
from core.toml_fields import Table, parse_toml, read_toml
from core.toml_fields import describe as _describe

#: Where ``load_scene("paper_room")`` looks for scenes given by name.
SCENES_DIR = Path(__file__).resolve().parents[1] / "static_scenes"
DEFAULT_SCENE = "paper_room"


class Ordering(enum.Enum):
    """Which objectives run, and which is dominant (Section 7). ``A_SUBJECT_TO_B``: A runs in the null space of B."""

    PRECISION_SUBJECT_TO_VISIBILITY = "precision_subject_to_visibility"
    VISIBILITY_SUBJECT_TO_PRECISION = "visibility_subject_to_precision"
    VISIBILITY_ONLY = "visibility_only"
    PRECISION_ONLY = "precision_only"

    @property
    def symbol(self) -> str:
        """Compact notation for displays: ``phi_p <| phi_v`` and so on."""
        return {
            Ordering.PRECISION_SUBJECT_TO_VISIBILITY: "φp ◁ φv",
            Ordering.VISIBILITY_SUBJECT_TO_PRECISION: "φv ◁ φp",
            Ordering.VISIBILITY_ONLY: "φv",
            Ordering.PRECISION_ONLY: "φp",
        }[self]


@dataclass(frozen=True, slots=True)
class Obstacle:
    """One obstacle of the map, in world metres. Exactly one of ``rect``, ``circle`` or ``cells`` is set.

    ``rect = (x0, y0, x1, y1)``; ``circle = (x, y, r)``; ``cells = ((ix, iy), ...)`` for hand-edited cells.
    ``color`` is sRGB 0-255 (used by the simulated cameras and the console).
    """

    name: str
    rect: tuple[float, float, float, float] | None = None
    circle: tuple[float, float, float] | None = None
    cells: tuple[tuple[int, int], ...] | None = None
    color: tuple[int, int, int] = (90, 90, 96)


@dataclass(frozen=True, slots=True)
class CameraSpec:
    """The stationary panoramic camera: position (m), yaw of its heading zero (rad), lens height (m)."""

    position: tuple[float, float]
    yaw: float = 0.0
    height: float = 1.2


@dataclass(frozen=True, slots=True)
class RobotSpec:
    """The mobile base and its camera. Footprint is (length along heading, width) in metres.

    The configuration space inflates obstacles by the footprint's circumscribed radius plus ``inflation``, so the
    robot may turn in place anywhere in free space.
    """

    start: tuple[float, float]
    yaw: float = 0.0
    footprint: tuple[float, float] = (0.63, 0.54)
    inflation: float = 0.05
    max_speed: float = 0.6
    max_turn_rate: float = 1.2
    max_accel: float = 0.7
    max_turn_accel: float = 1.55
    camera_height: float = 1.0

    @property
    def radius(self) -> float:
        """The configuration-space radius (m): circumscribed radius of the footprint plus the inflation margin."""
        return 0.5 * math.hypot(*self.footprint) + self.inflation


@dataclass(frozen=True, slots=True)
class SubjectSpec:
    """The person: walks the polyline ``waypoints`` (m) at ``speed`` (m/s) after ``start_delay`` (s), then stands."""

    waypoints: tuple[tuple[float, float], ...]
    speed: float = 0.6
    radius: float = 0.25
    start_delay: float = 5.0
    color: tuple[int, int, int] = (200, 40, 40)
    height: float = 1.75


@dataclass(frozen=True, slots=True)
class PlannerSpec:
    """Planner and controller settings (Sections 4-7).

    ``c``: the gain of v = c sqrt(phi) e (m/s). ``precision_goals``: N, the number of most precise cells mapped as
    goals. ``clearance``: radius (m) of the disc around the target mapped as an obstacle for precision.
    ``visibility_margin``: visibility goals lie at least this far (m) from any invisible cell. ``singular_band``:
    half-width (m) of the band along the singular line mapped as an obstacle.
    """

    ordering: Ordering = Ordering.PRECISION_SUBJECT_TO_VISIBILITY
    c: float = 0.6
    precision_goals: int = 8
    clearance: float = 1.0
    visibility_margin: float = 0.3
    singular_band: float = 0.15
    plan_rate_hz: float = 4.0
    control_rate_hz: float = 10.0


@dataclass(frozen=True, slots=True)
class SimulationSpec:
    """Simulated sensing: bearing noise (rad, 1 sigma) of the ideal-observation model and its physics rate (Hz)."""

    bearing_noise: float = math.radians(0.25)
    physics_rate_hz: float = 50.0


@dataclass(frozen=True, slots=True)
class Scene:
    """A whole scenario. ``source`` is the file it came from (for messages), or None when built in code."""

    name: str
    grid: GridSpec
    obstacles: tuple[Obstacle, ...]
    camera: CameraSpec
    robot: RobotSpec
    subject: SubjectSpec
    planner: PlannerSpec = field(default_factory=PlannerSpec)
    simulation: SimulationSpec = field(default_factory=SimulationSpec)
    description: str = ""
    cleared_cells: tuple[tuple[int, int], ...] = ()
    source: Path | None = None

    def obstacle_ids(self) -> np.ndarray:
        """int16 (ny, nx): index + 1 of the last obstacle covering each cell, 0 where free."""
        return rasterize(self.grid, self.obstacles, self.cleared_cells)

    def obstacle_mask(self) -> np.ndarray:
        """bool (ny, nx): cells occupied by an obstacle (a cell counts when any part of it is covered)."""
        return self.obstacle_ids() > 0

    def cspace_mask(self, obstacles: np.ndarray | None = None) -> np.ndarray:
        """bool (ny, nx): configuration-space obstacles for the robot (see ``core.grid.inflate``)."""
        mask = self.obstacle_mask() if obstacles is None else obstacles
        return inflate(mask, self.robot.radius, self.grid.resolution)

    def with_planner(self, **changes: Any) -> "Scene":
        return replace(self, planner=replace(self.planner, **changes))


#: Overlaps thinner than this fraction of a cell are rounding, not coverage.
_EDGE_TOLERANCE = 1e-6


def rasterize(
    grid: GridSpec, obstacles: tuple[Obstacle, ...], cleared: tuple[tuple[int, int], ...] = ()
) -> np.ndarray:
    """Obstacle ids (int16, ``grid.shape``): a cell is covered when its open square overlaps the shape."""
    ids = np.zeros(grid.shape, dtype=np.int16)
    xs, ys = grid.cell_centers()
    half = grid.resolution / 2.0
    for k, ob in enumerate(obstacles, start=1):
        if ob.rect is not None:
            x0, y0, x1, y1 = ob.rect
            # A rectangle edge on a cell boundary must not claim the next cell through rounding (14 * 0.3 > 4.2).
            e = _EDGE_TOLERANCE * grid.resolution
            hit = (xs + half > x0 + e) & (xs - half < x1 - e) & (ys + half > y0 + e) & (ys - half < y1 - e)
        elif ob.circle is not None:
            cx, cy, r = ob.circle
            # Distance from the disc centre to the nearest point of each cell square.
            dx = np.maximum(np.abs(xs - cx) - half, 0.0)
            dy = np.maximum(np.abs(ys - cy) - half, 0.0)
            hit = np.hypot(dx, dy) < r - _EDGE_TOLERANCE * grid.resolution
        else:
            hit = np.zeros(grid.shape, dtype=bool)
            for ix, iy in ob.cells or ():
                hit[iy, ix] = True
        ids[hit] = k
    for ix, iy in cleared:
        ids[iy, ix] = 0
    return ids


# --------------------------------------------------------------------------------------------------------------------
# Loading and validation


class _Table(Table):
    """A scene table: problems are one-line SceneErrors naming the file and the field."""

    error = SceneError


def resolve_scene_path(name_or_path: str | Path) -> Path:
    """A path as given if it exists (or looks like a path), else ``static_scenes/NAME.toml``."""
    path = Path(name_or_path)
    if path.exists() or path.suffix or len(path.parts) > 1:
        return path
    return SCENES_DIR / f"{name_or_path}.toml"


def load_scene(name_or_path: str | Path = DEFAULT_SCENE) -> Scene:
    """Read and validate a scene file (a path, or the name of one in ``static_scenes/``)."""
    path = resolve_scene_path(name_or_path)
    text = read_toml(path, SceneError)
    return parse_scene(text, source=path)


def parse_scene(text: str, source: str | Path = "<scene>") -> Scene:
    """Parse and validate scene TOML text; ``source`` names it in error messages."""
    src = str(source)
    top = _Table(src, "", parse_toml(text, src, SceneError))
    name = top.string("name")
    description = top.string("description", "")

    g = top.table("grid")
    resolution = g.number("resolution_m", positive=True)
    nx, ny = g.numbers("cells", 2, integer=True)
    if nx < 2 or ny < 2 or nx * ny > 4_000_000:
        g.fail("cells", f"must be at least [2, 2] and at most 4 000 000 cells, got [{nx}, {ny}]")
    origin = g.numbers("origin_m", 2, (0.0, 0.0))
    grid = GridSpec(shape=(ny, nx), resolution=resolution, origin=origin)
    cleared = tuple(g.points("cleared_cells", integer=True, minimum=0)) if "cleared_cells" in g.data else ()
    for i, (ix, iy) in enumerate(cleared):
        if not grid.contains_cell(ix, iy):
            g.fail(f"cleared_cells[{i}]", f"cell [{ix}, {iy}] is outside the {nx}x{ny} grid")
    g.finish()

    obstacles = tuple(_parse_obstacle(src, i, raw, grid) for i, raw in enumerate(_array(top, "obstacles")))

    cam_t = top.table("stationary_camera")
    camera = CameraSpec(
        position=_point_in(cam_t, "position_m", grid),
        yaw=cam_t.number("yaw_rad", 0.0),
        height=cam_t.number("height_m", 1.2, positive=True),
    )
    cam_t.finish()

    r = top.table("robot")
    footprint = r.numbers("footprint_m", 2, (0.63, 0.54))
    if min(footprint) <= 0:
        r.fail("footprint_m", f"both sides must be > 0, got {list(footprint)}")
    robot = RobotSpec(
        start=_point_in(r, "start_m", grid),
        yaw=r.number("yaw_rad", 0.0),
        footprint=footprint,
        inflation=r.number("inflation_m", 0.05, minimum=0.0),
        max_speed=r.number("max_speed_mps", 0.6, positive=True),
        max_turn_rate=r.number("max_turn_rate_radps", 1.2, positive=True),
        max_accel=r.number("max_accel_mps2", 0.7, positive=True),
        max_turn_accel=r.number("max_turn_accel_radps2", 1.55, positive=True),
        camera_height=r.number("camera_height_m", 1.0, positive=True),
    )
    r.finish()

    s = top.table("subject")
    waypoints = s.points("waypoints_m")
    for i, p in enumerate(waypoints):
        _check_inside(s, f"waypoints_m[{i}]", p, grid)
    subject = SubjectSpec(
        waypoints=waypoints,
        speed=s.number("speed_mps", 0.6, positive=True),
        radius=s.number("radius_m", 0.25, positive=True),
        start_delay=s.number("start_delay_s", 5.0, minimum=0.0),
        color=s.color("color", (200, 40, 40)),
        height=s.number("height_m", 1.75, positive=True),
    )
    s.finish()

    planner = _parse_planner(top.table("planner", required=False))
    simulation = _parse_simulation(top.table("simulation", required=False))
    top.finish()

    scene = Scene(
        name=name,
        grid=grid,
        obstacles=obstacles,
        camera=camera,
        robot=robot,
        subject=subject,
        planner=planner,
        simulation=simulation,
        description=description,
        cleared_cells=cleared,
        source=Path(source) if not isinstance(source, Path) else source,
    )
    _check_consistency(src, scene)
    return scene


def _array(top: _Table, key: str) -> list:
    value = top.raw(key, [])
    if not isinstance(value, list):
        top.fail(key, f"expected an array of tables ([[{key}]]), got {_describe(value)}")
    return value


def _point_in(t: _Table, key: str, grid: GridSpec) -> tuple[float, float]:
    p = t.numbers(key, 2)
    _check_inside(t, key, p, grid)
    return p


def _check_inside(t: _Table, key: str, p: tuple[float, float], grid: GridSpec) -> None:
    if not grid.contains_point(p):
        xmin, xmax, ymin, ymax = grid.extent
        t.fail(key, f"[{p[0]:g}, {p[1]:g}] is outside the map [{xmin:g}, {xmax:g}) x [{ymin:g}, {ymax:g}) m")


def _parse_obstacle(src: str, i: int, raw: Any, grid: GridSpec) -> Obstacle:
    t = _Table(src, f"obstacles[{i}]", raw)
    name = t.string("name", f"obstacle {i}")
    color = t.color("color", (90, 90, 96))
    shapes = [k for k in ("rect_m", "circle_m", "cells") if k in t.data]
    if len(shapes) != 1:
        t.fail("", f"needs exactly one of rect_m, circle_m, cells; got {shapes or 'none'}")
    if shapes[0] == "rect_m":
        x0, y0, x1, y1 = t.numbers("rect_m", 4)
        if not (x1 > x0 and y1 > y0):
            t.fail("rect_m", f"expected [x0, y0, x1, y1] with x1 > x0 and y1 > y0, got {[x0, y0, x1, y1]}")
        _check_overlaps_map(t, "rect_m", (x0, y0, x1, y1), grid)
        ob = Obstacle(name=name, rect=(x0, y0, x1, y1), color=color)
    elif shapes[0] == "circle_m":
        cx, cy, rad = t.numbers("circle_m", 3)
        if rad <= 0:
            t.fail("circle_m", f"radius must be > 0, got {rad:g}")
        _check_overlaps_map(t, "circle_m", (cx - rad, cy - rad, cx + rad, cy + rad), grid)
        ob = Obstacle(name=name, circle=(cx, cy, rad), color=color)
    else:
        cells = t.points("cells", integer=True)
        for j, (ix, iy) in enumerate(cells):
            if not grid.contains_cell(ix, iy):
                t.fail(f"cells[{j}]", f"cell [{ix}, {iy}] is outside the {grid.nx}x{grid.ny} grid")
        ob = Obstacle(name=name, cells=cells, color=color)
    t.finish()
    return ob


def _check_overlaps_map(t: _Table, key: str, box: tuple[float, float, float, float], grid: GridSpec) -> None:
    xmin, xmax, ymin, ymax = grid.extent
    x0, y0, x1, y1 = box
    if x0 < xmin or y0 < ymin or x1 > xmax or y1 > ymax:
        t.fail(key, f"extends outside the map [{xmin:g}, {xmax:g}] x [{ymin:g}, {ymax:g}] m")


def _parse_planner(t: _Table | None) -> PlannerSpec:
    if t is None:
        return PlannerSpec()
    d = PlannerSpec()
    raw_ordering = t.string("ordering", d.ordering.value)
    try:
        ordering = Ordering(raw_ordering)
    except ValueError:
        t.fail("ordering", f"unknown ordering {raw_ordering!r} (one of: {', '.join(o.value for o in Ordering)})")
    spec = PlannerSpec(
        ordering=ordering,
        c=t.number("c", d.c, positive=True),
        precision_goals=t.integer("precision_goals", d.precision_goals, minimum=1),
        clearance=t.number("clearance_m", d.clearance, minimum=0.0),
        visibility_margin=t.number("visibility_margin_m", d.visibility_margin, minimum=0.0),
        singular_band=t.number("singular_band_m", d.singular_band, minimum=0.0),
        plan_rate_hz=t.number("plan_rate_hz", d.plan_rate_hz, positive=True),
        control_rate_hz=t.number("control_rate_hz", d.control_rate_hz, positive=True),
    )
    t.finish()
    return spec


def _parse_simulation(t: _Table | None) -> SimulationSpec:
    if t is None:
        return SimulationSpec()
    d = SimulationSpec()
    spec = SimulationSpec(
        bearing_noise=math.radians(t.number("bearing_noise_deg", math.degrees(d.bearing_noise), minimum=0.0)),
        physics_rate_hz=t.number("physics_rate_hz", d.physics_rate_hz, positive=True),
    )
    t.finish()
    return spec


def _check_consistency(src: str, scene: Scene) -> None:
    """Cross-field checks: nothing starts inside an obstacle and the subject's walk does not cross a wall."""
    grid = scene.grid
    occupied = scene.obstacle_mask()

    def blocked(p: tuple[float, float]) -> bool:
        ix, iy = grid.world_to_cell(p)
        return bool(occupied[iy, ix])

    if blocked(scene.camera.position):
        raise SceneError(f"{src}: stationary_camera.position_m: the camera is inside an obstacle")
    if footprint_collides(occupied, grid, scene.robot.start, scene.robot.yaw, scene.robot.footprint):
        raise SceneError(f"{src}: robot.start_m: the robot's footprint overlaps an obstacle at the start")
    wps = scene.subject.waypoints
    for i, p in enumerate(wps):
        if blocked(p):
            raise SceneError(f"{src}: subject.waypoints_m[{i}]: the waypoint is inside an obstacle")
    step = grid.resolution / 8.0
    for i in range(len(wps) - 1):
        a, b = np.asarray(wps[i]), np.asarray(wps[i + 1])
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / step)) + 1)
        for t in np.linspace(0.0, 1.0, n):
            if blocked(tuple(a + t * (b - a))):
                raise SceneError(
                    f"{src}: subject.waypoints_m[{i}]: the path to waypoints_m[{i + 1}] goes through an obstacle"
                )
