"""Scenes: a room map, the stationary camera, the robot, the subject's walk and the planner settings, from TOML.

Every length in a scene file is in metres and every angle in radians (the keys say so: ``*_m``, ``*_rad``), in the
world frame (x right, y up). The paper's "grid location (8, 3)" on 30 cm cells is ``[2.4, 0.9]``.

Any problem with a file raises ``SceneError`` with one line of the form ``PATH: FIELD: what is wrong``. Unknown keys
are errors too, so a typo never silently falls back to a default. Every number is bounded by ``core.limits``, and the
sizes of lists and of the work they imply are checked before anything is allocated; absent fields take the
dataclasses' defaults.
"""

from __future__ import annotations

import enum
import itertools
import math
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from core.errors import SceneError
from core.footprint import cspace_radius, footprint_collides
from core.grid import GridSpec, inflate, inflation_reach
from core.limits import (
    CAMERA_LIMITS,
    GRID_LIMITS,
    PLANNER_LIMITS,
    ROBOT_LIMITS,
    SCENE_SIZE_LIMITS,
    SIMULATION_LIMITS,
    SUBJECT_LIMITS,
    TEAM_LIMITS,
    Limit,
    apply_settings,
    margin_problem,
)
from core.rflex_config import ATRV_MINI
from core.toml_fields import Table, parse_toml, read_toml
from core.toml_fields import describe as _describe

if TYPE_CHECKING:
    from core.scenario import ScenarioEvent

_Spec = TypeVar("_Spec", "CameraSpec", "RobotSpec")

#: Where ``load_scene("paper_room")`` looks for scenes given by name: the ``static_scenes`` package's folder, in a
#: checkout or an installed wheel (a regular package on disk, so ``files`` gives a real path).
SCENES_DIR = Path(str(resources.files("static_scenes")))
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


#: Each observer's bearing standard deviation (rad) unless its table sets ``heading_sigma_deg``: what the fusion and
#: the tracking filter assume about a camera (the weights 1/(r²σ²) of ``core.fusion``). The simulated bearings draw
#: each observer's noise as ``[simulation] bearing_noise`` scaled by ``heading_sigma / HEADING_SIGMA``, so a camera
#: declared twice as noisy is simulated twice as noisy and a scene that sets no σ is simulated as before.
HEADING_SIGMA = math.radians(1.0)


@dataclass(frozen=True, slots=True)
class CameraSpec:
    """A stationary panoramic camera: position (m), yaw of its heading zero (rad), lens height (m), its ``name``
    (unique among a scene's observers; bearings carry it) and ``heading_sigma``, the standard deviation (rad) of its
    bearings (see :data:`HEADING_SIGMA`)."""

    position: tuple[float, float]
    yaw: float = 0.0
    height: float = 1.2
    name: str = "stationary"
    heading_sigma: float = HEADING_SIGMA


@dataclass(frozen=True, slots=True)
class RobotSpec:
    """The mobile base and its camera. Footprint is (length along heading, width) in metres.

    The footprint and acceleration default to the ATRV-Mini's (``core.rflex_config.ATRV_MINI``); the speed limits are
    the planner's, below the base's own clamps.

    The configuration space inflates obstacles by the footprint's circumscribed radius plus ``inflation``, so the
    robot may turn in place anywhere in free space. ``name`` is unique among a scene's observers. ``heading_sigma``
    (rad) is the standard deviation of its camera's bearings (see :data:`HEADING_SIGMA`).
    """

    start: tuple[float, float]
    yaw: float = 0.0
    footprint: tuple[float, float] = (ATRV_MINI.length_m, ATRV_MINI.width_m)
    inflation: float = 0.05
    max_speed: float = 0.6
    max_turn_rate: float = 1.2
    max_accel: float = ATRV_MINI.trans_acc_mps2
    max_turn_accel: float = 1.55
    camera_height: float = 1.0
    name: str = "robot"
    heading_sigma: float = HEADING_SIGMA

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
    half-width (m) of the band along the singular line mapped as an obstacle. Each field's bounds are in
    ``core.limits.PLANNER_LIMITS``, which the loader, ``apply_settings`` and the console's sliders share.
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
class TeamSpec:
    """How several robots share a room: each keeps ``margin`` (m) between its configuration-space disc and every
    other robot's (see :meth:`keep_apart`). Bounds in ``core.limits.TEAM_LIMITS``."""

    margin: float = 0.3

    def keep_apart(self, a: RobotSpec, b: RobotSpec) -> float:
        """The least distance (m) between the centres of robots ``a`` and ``b``: their radii plus the margin."""
        return a.radius + b.radius + self.margin


@dataclass(frozen=True, slots=True)
class Scene:
    """A whole scenario. ``source`` is the file it came from (for messages), or None when built in code.

    ``camera`` and ``robot`` are the first stationary camera and the first robot, which single-observer code uses;
    ``extra_cameras`` and ``extra_robots`` hold the rest (a scene's ``[[stationary_cameras]]`` and ``[[robots]]``
    beyond the first), and ``cameras`` and ``robots`` all of them in file order.
    """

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
    events: tuple[ScenarioEvent, ...] = ()  # scripted events, sorted by time (see core.scenario)
    extra_cameras: tuple[CameraSpec, ...] = ()
    extra_robots: tuple[RobotSpec, ...] = ()
    team: TeamSpec = field(default_factory=TeamSpec)
    # The rasterised map, made on first use. A frozen scene never changes, so one per instance is always current;
    # ``replace`` makes a new instance, which starts without one. Not a constructor argument, not compared.
    _ids: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def cameras(self) -> tuple[CameraSpec, ...]:
        """Every stationary camera, the first (``camera``) first."""
        return (self.camera, *self.extra_cameras)

    @property
    def robots(self) -> tuple[RobotSpec, ...]:
        """Every robot, the first (``robot``) first."""
        return (self.robot, *self.extra_robots)

    def obstacle_ids(self) -> np.ndarray:
        """int16 (ny, nx), read-only: index + 1 of the last obstacle covering each cell, 0 where free.

        Rasterised once per scene; two threads asking at once may both rasterise, and get equal arrays.
        """
        ids = self._ids
        if ids is None:
            ids = rasterize(self.grid, self.obstacles, self.cleared_cells)
            ids.flags.writeable = False  # shared by every caller: nobody may edit it in place
            object.__setattr__(self, "_ids", ids)  # the cache is the one field a frozen scene sets after __init__
        return ids

    def obstacle_mask(self) -> np.ndarray:
        """bool (ny, nx): cells occupied by an obstacle (a cell counts when any part of it is covered).

        A new array each call (callers edit their copy of the map), from the cached ``obstacle_ids``.
        """
        return self.obstacle_ids() > 0

    def cspace_mask(self, obstacles: np.ndarray | None = None) -> np.ndarray:
        """bool (ny, nx): configuration-space obstacles for the robot (see ``core.grid.inflate``), inflated by
        ``core.footprint.cspace_radius``: the robot's radius plus half a cell."""
        mask = self.obstacle_mask() if obstacles is None else obstacles
        return inflate(mask, cspace_radius(self.robot.radius, self.grid.resolution), self.grid.resolution)

    def with_planner(self, **changes: object) -> Scene:
        """This scene with planner settings changed, each checked by ``core.limits.apply_settings``."""
        return replace(self, planner=apply_settings(self.planner, changes))


#: Overlaps thinner than this fraction of a cell are rounding, not coverage.
_EDGE_TOLERANCE = 1e-6


def rasterize(
    grid: GridSpec, obstacles: tuple[Obstacle, ...], cleared: tuple[tuple[int, int], ...] = ()
) -> np.ndarray:
    """Obstacle ids (int16, ``grid.shape``): a cell is covered when its open square overlaps the shape.

    Each shape is tested only on the cells of its bounding box (``obstacle_window``), so the work is the sum of the
    boxes' areas, not obstacles x cells.
    """
    ids = np.zeros(grid.shape, dtype=np.int16)
    xs, ys = grid.cell_centers()
    half = grid.resolution / 2.0
    for k, ob in enumerate(obstacles, start=1):
        if ob.cells is not None:
            cells = np.asarray(ob.cells, dtype=np.int64).reshape(-1, 2)
            ids[cells[:, 1], cells[:, 0]] = k
            continue
        window = obstacle_window(grid, ob)
        x, y = xs[window], ys[window]
        if ob.rect is not None:
            x0, y0, x1, y1 = ob.rect
            # A rectangle edge on a cell boundary must not claim the next cell through rounding (14 * 0.3 > 4.2).
            e = _EDGE_TOLERANCE * grid.resolution
            hit = (x + half > x0 + e) & (x - half < x1 - e) & (y + half > y0 + e) & (y - half < y1 - e)
        else:
            assert ob.circle is not None
            cx, cy, r = ob.circle
            # Distance from the disc centre to the nearest point of each cell square.
            dx = np.maximum(np.abs(x - cx) - half, 0.0)
            dy = np.maximum(np.abs(y - cy) - half, 0.0)
            hit = np.hypot(dx, dy) < r - _EDGE_TOLERANCE * grid.resolution
        ids[window][hit] = k
    for ix, iy in cleared:
        ids[iy, ix] = 0
    return ids


def obstacle_window(grid: GridSpec, ob: Obstacle) -> tuple[slice, slice]:
    """The ``[iy, ix]`` slices of the cells a rect or circle obstacle can cover: its bounding box plus one cell each
    way (so rounding cannot drop a cell), clipped to the grid. A cells obstacle covers its listed cells only."""
    if ob.rect is not None:
        x0, y0, x1, y1 = ob.rect
    elif ob.circle is not None:
        cx, cy, r = ob.circle
        x0, y0, x1, y1 = cx - r, cy - r, cx + r, cy + r
    else:
        raise ValueError(f"obstacle {ob.name!r} has no rect or circle")
    (ox, oy), res = grid.origin, grid.resolution
    ix0, ix1 = math.floor((x0 - ox) / res) - 1, math.ceil((x1 - ox) / res) + 1
    iy0, iy1 = math.floor((y0 - oy) / res) - 1, math.ceil((y1 - oy) / res) + 1
    return slice(max(iy0, 0), min(max(iy1, 0), grid.ny)), slice(max(ix0, 0), min(max(ix1, 0), grid.nx))


def rasterize_work(grid: GridSpec, obstacles: tuple[Obstacle, ...]) -> int:
    """The number of cell tests ``rasterize`` makes for ``obstacles`` (the sum of their windows' areas)."""
    work = 0
    for ob in obstacles:
        if ob.cells is not None:
            work += len(ob.cells)
        else:
            rows, cols = obstacle_window(grid, ob)
            work += (rows.stop - rows.start) * (cols.stop - cols.start)
    return work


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
    """Parse and validate scene TOML text; ``source`` names it in error messages.

    Every number is checked against its entry in ``core.limits``, and every list's length and the work it implies
    (cells, rasterisation, the inflation kernel) before anything is allocated.
    """
    src = str(source)
    top = _Table(src, "", parse_toml(text, src, SceneError))
    name = top.string("name", max_length=MAX_NAME_CHARS)
    description = top.string("description", "", max_length=MAX_DESCRIPTION_CHARS)
    grid, cleared = _parse_grid(top.table("grid"))
    obstacles = _parse_obstacles(top, grid)
    cameras = _parse_observers(top, "stationary_camera", "stationary_cameras", "stationary",
                               lambda t, name: _parse_camera(t, grid, name))
    robots = _parse_observers(top, "robot", "robots", "robot", lambda t, name: _parse_robot(t, grid, name))
    team = _parse_team(top.table("team", required=False))
    subject = _parse_subject(top.table("subject"), grid)
    planner_table = top.table("planner", required=False)
    planner = _parse_planner(planner_table)
    # A margin the file sets must exclude something on its grid (the default is left to the file's grid).
    if planner_table is not None and "visibility_margin_m" in planner_table.data:
        problem = margin_problem(planner.visibility_margin, grid.resolution)
        if problem is not None:
            planner_table.fail("visibility_margin_m", problem)
    simulation = _parse_simulation(top.table("simulation", required=False))
    from core.scenario import parse_events  # core.scenario builds on this module's types

    events = parse_events(top, lambda t, key: _parse_obstacle(src, 0, t.raw(key, MISSING), grid, t.where(key)),
                          {ob.name for ob in obstacles})
    top.finish()

    scene = Scene(
        name=name,
        grid=grid,
        obstacles=obstacles,
        camera=cameras[0],
        robot=robots[0],
        subject=subject,
        planner=planner,
        simulation=simulation,
        description=description,
        cleared_cells=cleared,
        source=Path(source) if not isinstance(source, Path) else source,
        events=events,
        extra_cameras=cameras[1:],
        extra_robots=robots[1:],
        team=team,
    )
    _check_names(src, scene)
    _check_consistency(src, scene)
    return scene


#: The longest scene or obstacle name (characters, one line): names are shown in the console and in CLI lines.
MAX_NAME_CHARS = 120
#: The longest scene description (characters, one line), shown under the console's scene picker.
MAX_DESCRIPTION_CHARS = 1000


def _defaults(cls: type) -> dict[str, Any]:
    """The dataclass ``cls``'s field defaults by field name (fields without a default are left out)."""
    return {f.name: f.default for f in fields(cls) if f.default is not MISSING}


def _parse_grid(g: Table) -> tuple[GridSpec, tuple[tuple[int, int], ...]]:
    resolution = g.number("resolution_m", limit=GRID_LIMITS["resolution"])
    nx, ny = g.numbers("cells", 2, integer=True, limit=GRID_LIMITS["cells"])
    problem = GRID_LIMITS["total_cells"].problem(nx * ny)
    if problem is not None:
        g.fail("cells", f"the number of cells {problem}")
    origin = g.numbers("origin_m", 2, _defaults(GridSpec)["origin"], limit=GRID_LIMITS["origin"])
    for key, size in (("x", nx * resolution), ("y", ny * resolution)):
        problem = GRID_LIMITS["extent"].problem(size)
        if problem is not None:
            g.fail("cells", f"the map's {key} extent (cells x resolution_m) {problem}")
    grid = GridSpec(shape=(ny, nx), resolution=resolution, origin=(origin[0], origin[1]))
    cleared: tuple[tuple[int, int], ...] = ()
    if "cleared_cells" in g.data:
        points = g.points("cleared_cells", integer=True, minimum=0, maximum=_max_cells())
        cleared = tuple((ix, iy) for ix, iy in points)
    for i, (ix, iy) in enumerate(cleared):
        if not grid.contains_cell(ix, iy):
            g.fail(f"cleared_cells[{i}]", f"cell [{ix}, {iy}] is outside the {nx}x{ny} grid")
    g.finish()
    return grid, cleared


def _max_cells() -> int:
    return int(SCENE_SIZE_LIMITS["obstacle_cells"].maximum)


def _parse_obstacles(top: Table, grid: GridSpec) -> tuple[Obstacle, ...]:
    raw = _array(top, "obstacles")
    problem = SCENE_SIZE_LIMITS["obstacles"].problem(len(raw))
    if problem is not None:
        top.fail("obstacles", f"the number of obstacles {problem}")
    obstacles = tuple(_parse_obstacle(top.source, i, item, grid) for i, item in enumerate(raw))
    problem = SCENE_SIZE_LIMITS["rasterize_cells"].problem(rasterize_work(grid, obstacles))
    if problem is not None:
        top.fail("obstacles", f"the cells covered by the obstacles' bounding boxes (summed) {problem}")
    return obstacles


def _array(top: Table, key: str) -> list[Any]:
    value = top.raw(key, [])
    if not isinstance(value, list):
        top.fail(key, f"expected an array of tables ([[{key}]]), got {_describe(value)}")
    return value


def _parse_observers(
    top: Table, single: str, array: str, default_name: str, parse: Callable[[Table, str], _Spec]
) -> tuple[_Spec, ...]:
    """The observers of one kind: the ``[single]`` table or the ``[[array]]`` of tables (exactly one of them).

    Unnamed ones are called ``default_name``, ``default_name2``, ... in file order. The number of entries is bounded
    by ``SCENE_SIZE_LIMITS[array]``.
    """
    if array not in top.data:
        return (parse(top.table(single), default_name),)
    if single in top.data:
        top.fail(array, f"give either [{single}] or [[{array}]], not both")
    raw = _array(top, array)
    problem = SCENE_SIZE_LIMITS[array].problem(len(raw))
    if problem is not None:
        top.fail(array, f"the number of entries {problem}")
    return tuple(
        parse(_Table(top.source, f"{array}[{i}]", item), default_name if i == 0 else f"{default_name}{i + 1}")
        for i, item in enumerate(raw)
    )


def _check_names(src: str, scene: Scene) -> None:
    """Observer names are unique across cameras and robots: bearings and the console tell observers apart by them."""
    cameras = _where(scene.extra_cameras, "stationary_camera", "stationary_cameras")
    robots = _where(scene.extra_robots, "robot", "robots")
    named = [
        *zip(cameras, (c.name for c in scene.cameras), strict=True),
        *zip(robots, (r.name for r in scene.robots), strict=True),
    ]
    seen: dict[str, str] = {}
    for where, name in named:
        if name in seen:
            raise SceneError(f"{src}: {where}.name: {name!r} is already the name of {seen[name]}")
        seen[name] = where


def _parse_team(t: Table | None) -> TeamSpec:
    """The ``[team]`` table (optional): how robots keep apart."""
    if t is None:
        return TeamSpec()
    team = TeamSpec(margin=t.number("margin_m", TeamSpec().margin, limit=TEAM_LIMITS["margin"]))
    t.finish()
    return team


def _parse_camera(t: Table, grid: GridSpec, name: str) -> CameraSpec:
    d = _defaults(CameraSpec)
    camera = CameraSpec(
        position=_point_in(t, "position_m", grid),
        yaw=t.number("yaw_rad", d["yaw"], limit=CAMERA_LIMITS["yaw"]),
        height=t.number("height_m", d["height"], limit=CAMERA_LIMITS["height"]),
        name=t.string("name", name, max_length=MAX_NAME_CHARS),
        heading_sigma=_heading_sigma(t, CAMERA_LIMITS["heading_sigma"], d["heading_sigma"]),
    )
    t.finish()
    return camera


def _heading_sigma(t: Table, limit: Limit, default: float) -> float:
    """``heading_sigma_deg`` of an observer's table, in rad (the file says degrees)."""
    return math.radians(t.number("heading_sigma_deg", math.degrees(default),
                                 limit=limit.scaled(180.0 / math.pi, "deg")))


def _parse_robot(r: Table, grid: GridSpec, name: str) -> RobotSpec:
    d = _defaults(RobotSpec)
    length, width = r.numbers("footprint_m", 2, d["footprint"], limit=ROBOT_LIMITS["footprint"])
    robot = RobotSpec(
        start=_point_in(r, "start_m", grid),
        yaw=r.number("yaw_rad", d["yaw"], limit=ROBOT_LIMITS["yaw"]),
        footprint=(length, width),
        inflation=r.number("inflation_m", d["inflation"], limit=ROBOT_LIMITS["inflation"]),
        max_speed=r.number("max_speed_mps", d["max_speed"], limit=ROBOT_LIMITS["max_speed"]),
        max_turn_rate=r.number("max_turn_rate_radps", d["max_turn_rate"], limit=ROBOT_LIMITS["max_turn_rate"]),
        max_accel=r.number("max_accel_mps2", d["max_accel"], limit=ROBOT_LIMITS["max_accel"]),
        max_turn_accel=r.number("max_turn_accel_radps2", d["max_turn_accel"], limit=ROBOT_LIMITS["max_turn_accel"]),
        camera_height=r.number("camera_height_m", d["camera_height"], limit=ROBOT_LIMITS["camera_height"]),
        name=r.string("name", name, max_length=MAX_NAME_CHARS),
        heading_sigma=_heading_sigma(r, ROBOT_LIMITS["heading_sigma"], d["heading_sigma"]),
    )
    # The configuration space dilates the map by the robot's radius: bound the kernel before it is allocated.
    radius = cspace_radius(robot.radius, grid.resolution)
    reach = inflation_reach(radius, grid.resolution)
    problem = SCENE_SIZE_LIMITS["inflation_reach_cells"].problem(reach)
    if problem is not None:
        r.fail(
            "inflation_m",
            f"the robot's configuration-space radius {radius:g} m is {reach} cells of {grid.resolution:g} m; "
            f"the reach in cells {problem}",
        )
    r.finish()
    return robot


def _parse_subject(s: Table, grid: GridSpec) -> SubjectSpec:
    d = _defaults(SubjectSpec)
    points = s.points("waypoints_m", maximum=int(SUBJECT_LIMITS["waypoint_count"].maximum))
    waypoints = tuple((x, y) for x, y in points)
    for i, p in enumerate(waypoints):
        _check_inside(s, f"waypoints_m[{i}]", p, grid)
    walk_cells = sum(math.dist(a, b) for a, b in itertools.pairwise(waypoints)) / grid.resolution
    problem = SUBJECT_LIMITS["walk_cells"].problem(walk_cells)
    if problem is not None:
        s.fail("waypoints_m", f"the walk's length in cells (metres / resolution_m) {problem}")
    subject = SubjectSpec(
        waypoints=waypoints,
        speed=s.number("speed_mps", d["speed"], limit=SUBJECT_LIMITS["speed"]),
        radius=s.number("radius_m", d["radius"], limit=SUBJECT_LIMITS["radius"]),
        start_delay=s.number("start_delay_s", d["start_delay"], limit=SUBJECT_LIMITS["start_delay"]),
        color=s.color("color", d["color"]),
        height=s.number("height_m", d["height"], limit=SUBJECT_LIMITS["height"]),
    )
    s.finish()
    return subject


def _point_in(t: Table, key: str, grid: GridSpec) -> tuple[float, float]:
    x, y = t.numbers(key, 2)
    _check_inside(t, key, (x, y), grid)
    return x, y


def _check_inside(t: Table, key: str, p: tuple[float, float], grid: GridSpec) -> None:
    if not grid.contains_point(p):
        xmin, xmax, ymin, ymax = grid.extent
        t.fail(key, f"[{p[0]:g}, {p[1]:g}] is outside the map [{xmin:g}, {xmax:g}) x [{ymin:g}, {ymax:g}) m")


def _parse_obstacle(src: str, i: int, raw: Any, grid: GridSpec, prefix: str | None = None) -> Obstacle:
    t = _Table(src, prefix or f"obstacles[{i}]", raw)
    name = t.string("name", f"obstacle {i}", max_length=MAX_NAME_CHARS)
    color = t.color("color", _defaults(Obstacle)["color"])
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
        cells = t.points("cells", integer=True, maximum=_max_cells())
        for j, (ix, iy) in enumerate(cells):
            if not grid.contains_cell(ix, iy):
                t.fail(f"cells[{j}]", f"cell [{ix}, {iy}] is outside the {grid.nx}x{grid.ny} grid")
        ob = Obstacle(name=name, cells=tuple((ix, iy) for ix, iy in cells), color=color)
    t.finish()
    return ob


def _check_overlaps_map(t: Table, key: str, box: tuple[float, float, float, float], grid: GridSpec) -> None:
    xmin, xmax, ymin, ymax = grid.extent
    x0, y0, x1, y1 = box
    if x0 < xmin or y0 < ymin or x1 > xmax or y1 > ymax:
        t.fail(key, f"extends outside the map [{xmin:g}, {xmax:g}] x [{ymin:g}, {ymax:g}] m")


#: Scene-file keys of the planner settings that differ from their PlannerSpec field names (the file says its unit).
_PLANNER_KEYS = {
    "clearance": "clearance_m", "visibility_margin": "visibility_margin_m", "singular_band": "singular_band_m",
}


def _parse_planner(t: Table | None) -> PlannerSpec:
    """The ``[planner]`` table: each field defaults to PlannerSpec's and is checked against ``PLANNER_LIMITS``."""
    spec = PlannerSpec()
    if t is None:
        return spec
    raw_ordering = t.string("ordering", spec.ordering.value)
    try:
        ordering = Ordering(raw_ordering)
    except ValueError:
        t.fail("ordering", f"unknown ordering {raw_ordering!r} (one of: {', '.join(o.value for o in Ordering)})")
    changes: dict[str, object] = {"ordering": ordering}
    for field_name, limit in PLANNER_LIMITS.items():
        key = _PLANNER_KEYS.get(field_name, field_name)
        default = getattr(spec, field_name)
        read = t.integer if limit.integer else t.number
        changes[field_name] = read(key, default, limit=limit)
    t.finish()
    return replace(spec, **changes)  # type: ignore[arg-type]


def _parse_simulation(t: Table | None) -> SimulationSpec:
    spec = SimulationSpec()
    if t is None:
        return spec
    # The file gives the noise in degrees; its limit is in the field's radians.
    noise_limit = SIMULATION_LIMITS["bearing_noise"].scaled(180.0 / math.pi, "deg")
    noise_deg = t.number("bearing_noise_deg", math.degrees(spec.bearing_noise), limit=noise_limit)
    spec = SimulationSpec(
        bearing_noise=math.radians(noise_deg),
        physics_rate_hz=t.number("physics_rate_hz", spec.physics_rate_hz, limit=SIMULATION_LIMITS["physics_rate_hz"]),
    )
    t.finish()
    return spec


def _where(extra: tuple[object, ...], single: str, array: str) -> list[str]:
    """The field paths of a scene's observers of one kind, for messages: ``robot``, or ``robots[0]``, ...."""
    return [single] if not extra else [f"{array}[{i}]" for i in range(len(extra) + 1)]


def _check_consistency(src: str, scene: Scene) -> None:
    """Cross-field checks: nothing starts inside an obstacle and the subject's walk does not cross a wall."""
    grid = scene.grid
    occupied = scene.obstacle_mask()

    def blocked(points: np.ndarray) -> np.ndarray:
        """bool (n,): which world points (m, shape (n, 2), inside the map) lie in an occupied cell."""
        cells = np.clip(grid.world_to_cells(points), 0, (grid.nx - 1, grid.ny - 1))
        return np.asarray(occupied[cells[:, 1], cells[:, 0]], dtype=bool)

    cameras = _where(scene.extra_cameras, "stationary_camera", "stationary_cameras")
    for where, camera in zip(cameras, scene.cameras, strict=True):
        if blocked(np.array([camera.position]))[0]:
            raise SceneError(f"{src}: {where}.position_m: the camera is inside an obstacle")
    robots = _where(scene.extra_robots, "robot", "robots")
    for where, robot in zip(robots, scene.robots, strict=True):
        if footprint_collides(occupied, grid, robot.start, robot.yaw, robot.footprint):
            raise SceneError(f"{src}: {where}.start_m: the robot's footprint overlaps an obstacle at the start")
    for (_, a), (j, b) in itertools.combinations(enumerate(scene.robots), 2):
        gap, least = math.dist(a.start, b.start), scene.team.keep_apart(a, b)
        if gap < least:
            raise SceneError(
                f"{src}: {robots[j]}.start_m: starts {gap:.2f} m from {a.name!r}, closer than their radii and "
                f"team.margin_m ({least:.2f} m)"
            )
    wps = np.asarray(scene.subject.waypoints, dtype=np.float64)
    inside = np.flatnonzero(blocked(wps))
    if inside.size:
        raise SceneError(f"{src}: subject.waypoints_m[{inside[0]}]: the waypoint is inside an obstacle")
    step = grid.resolution / 8.0
    for i in range(len(wps) - 1):
        a, b = wps[i], wps[i + 1]
        n = max(2, math.ceil(float(np.linalg.norm(b - a)) / step) + 1)
        samples = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        if blocked(samples).any():
            raise SceneError(
                f"{src}: subject.waypoints_m[{i}]: the path to waypoints_m[{i + 1}] goes through an obstacle"
            )
