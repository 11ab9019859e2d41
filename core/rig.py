"""Rigs: the real hardware a run drives, from TOML: serial port, robot constants, cameras, and the map it runs in.

A rig file names the rFLEX serial port, the robot's constants (ticks, accelerations, torques, limits, footprint,
sonar), the two panoramic cameras ("stationary" and "mobile": source and calibration), the stationary camera's pose
in the map, and the scene (map) file. Lengths are metres, angles radians, pixels px; controller units (ticks,
torque) are named so (``*_ticks``, ``*_torque``). Schema (every key below is required unless marked optional)::

    name = "..."                          # description = "..." (optional)
    scene = "paper_room"                  # a scene name in static_scenes/, or a path relative to this file
    [serial]   port = "/dev/ttyS1"        # baud = 115200 (optional; the rFLEX only speaks 115200)
    [robot]    ticks_per_m, ticks_per_rad, trans_acc_mps2, rot_acc_ticks, trans_torque, rot_torque,
               stop_trans_acc_mps2, stop_rot_acc_radps2, max_speed_mps, max_turn_rate_radps, footprint_m = [l, w],
               sonar_raw_per_m, sonar_max_raw, sonar_banks = [n, ...], power_offset_v, odometry_period_us
    [cameras.stationary]  source = "/dev/video0" (or a device index, a file, an rtsp:// URL),
                          position_m = [x, y], yaw_rad
    [cameras.stationary.calibration]  width, height, theta0_rad, direction (+1 or -1)
    [cameras.stationary.calibration.donut]  (optional) image_width, image_height, cx, cy, r_inner, r_outer
    [cameras.mobile] source, and [cameras.mobile.calibration] as above (no pose: it rides on the robot)
    [health]   (optional) per gauge, an inline table { amber = A, red = R }: stationary_camera_age_s,
               mobile_camera_age_s, odometry_age_s, plan_age_s, fix_age_s, latency_s (s; amber < red) and
               battery_v (V; amber > red, a lower voltage is worse); a gauge or a limit left out keeps its default
               (core.health.HealthLimits); bounds in core.limits.HEALTH_LIMITS

Any problem raises ``RigError`` with one line ``PATH: FIELD: what is wrong`` (a broken scene file raises the
scene's own ``SceneError``, which names that file). That includes constants that cannot fit the rFLEX frame fields
they are sent in (:func:`core.rflex_config.wire_misfit`), so a rig that loads never crashes the driver. The
``[robot]`` table becomes the driver's :class:`~core.rflex_config.RflexConfig` itself; its fields a rig does not
set (odometry plausibility bounds, DIO and sonar timing, bumper layout) keep the ATRV-Mini defaults. The loader is
pure: it opens no port and no camera.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from core.errors import RigError
from core.health import DEFAULT_HEALTH_LIMITS, THRESHOLD_NAMES, HealthLimits, Threshold
from core.limits import HEALTH_LIMITS
from core.panorama import DonutGeometry, PanoramaCalibration
from core.rflex_config import ConstantError, RflexConfig
from core.scene import CameraSpec, Scene, load_scene, resolve_scene_path
from core.toml_fields import Table, describe, parse_toml, read_toml

#: The only rate the rFLEX speaks (fact sheet §1).
RFLEX_BAUD = 115200


class _Table(Table):
    """A rig table: problems are one-line RigErrors naming the file and the field."""

    error = RigError


@dataclass(frozen=True, slots=True)
class CameraRig:
    """One panoramic camera: its name, ``source`` (device index, /dev/videoN, file path or URL) and calibration.

    ``position`` (world m) and ``yaw`` (rad) are the stationary camera's pose in the map; None for the mobile
    camera, whose pose is the robot's.
    """

    name: str
    source: int | str
    calibration: PanoramaCalibration
    position: tuple[float, float] | None = None
    yaw: float | None = None


@dataclass(frozen=True, slots=True)
class Rig:
    """A whole rig. ``source`` is the rig file; ``scene_path`` the resolved scene file and ``scene`` its contents."""

    name: str
    source: Path
    port: str
    baud: int
    robot: RflexConfig
    stationary: CameraRig
    mobile: CameraRig
    scene_path: Path
    scene: Scene
    description: str = ""
    health: HealthLimits = DEFAULT_HEALTH_LIMITS

    @property
    def cameras(self) -> tuple[CameraRig, CameraRig]:
        """(stationary, mobile)."""
        return self.stationary, self.mobile

    def run_scene(self) -> Scene:
        """The scene as run on this rig: the stationary camera at the rig's pose, the robot's real footprint."""
        assert self.stationary.position is not None and self.stationary.yaw is not None
        camera = CameraSpec(self.stationary.position, self.stationary.yaw, self.scene.camera.height)
        robot = replace(self.scene.robot, footprint=(self.robot.length_m, self.robot.width_m))
        return replace(self.scene, camera=camera, robot=robot)


def load_rig(path: str | Path) -> Rig:
    """Read and validate a rig file; relative scene and camera-file paths are resolved against its folder."""
    path = Path(path)
    text = read_toml(path, RigError)
    return parse_rig(text, source=path)


def parse_rig(text: str, source: str | Path = "<rig>") -> Rig:
    """Parse and validate rig TOML text; ``source`` names it in messages and anchors relative paths."""
    source = Path(source)
    src = str(source)
    top = _Table(src, "", parse_toml(text, src, RigError))
    name = _nonempty(top, "name")
    description = top.string("description", "")
    scene_path = _scene_path(top, source.parent)

    s = top.table("serial")
    port = _nonempty(s, "port")
    if any(ord(ch) < 0x20 or ord(ch) == 0x7F for ch in port):
        s.fail("port", f"must be a device path without control characters, got {port!r}")
    baud = s.integer("baud", RFLEX_BAUD)
    if baud != RFLEX_BAUD:
        s.fail("baud", f"the rFLEX only speaks {RFLEX_BAUD} baud (fact sheet §1), got {baud}")
    s.finish()

    robot = _parse_robot(top.table("robot"))

    cams = top.table("cameras")
    stationary = _parse_camera(cams.table("stationary"), "stationary", source.parent, posed=True)
    mobile = _parse_camera(cams.table("mobile"), "mobile", source.parent, posed=False)
    cams.finish()
    health = _parse_health(top.table("health", required=False))
    top.finish()

    if not scene_path.is_file():
        raise RigError(f"{src}: scene: file not found: {scene_path}")
    scene = load_scene(scene_path)
    assert stationary.position is not None
    grid = scene.grid
    if not grid.contains_point(stationary.position):
        xmin, xmax, ymin, ymax = grid.extent
        x, y = stationary.position
        raise RigError(f"{src}: cameras.stationary.position_m: [{x:g}, {y:g}] is outside the map of {scene_path} "
                       f"[{xmin:g}, {xmax:g}) x [{ymin:g}, {ymax:g}) m")
    ix, iy = grid.world_to_cell(stationary.position)
    if scene.obstacle_mask()[iy, ix]:
        raise RigError(f"{src}: cameras.stationary.position_m: the camera is inside an obstacle of {scene_path}")
    return Rig(name, source, port, baud, robot, stationary, mobile, scene_path, scene, description, health)


def _nonempty(t: _Table, key: str) -> str:
    value = t.string(key)
    if not value.strip():
        t.fail(key, "must not be empty")
    return value


def _scene_path(top: _Table, folder: Path) -> Path:
    """A scene given as a path (it has a suffix or a folder) is relative to the rig's folder; a bare name is looked
    up in static_scenes/ like ``load_scene`` does."""
    value = Path(_nonempty(top, "scene"))
    if value.suffix or len(value.parts) > 1:
        return value if value.is_absolute() else folder / value
    return resolve_scene_path(str(value))


#: The [robot] keys whose names differ from the RflexConfig fields they set (the file says the unit).
_ROBOT_KEYS = {"stop_rot_acc_rps2": "stop_rot_acc_radps2", "max_v_mps": "max_speed_mps",
               "max_omega_rps": "max_turn_rate_radps", "length_m": "footprint_m", "width_m": "footprint_m"}


def _parse_robot(t: _Table) -> RflexConfig:
    length, width = t.numbers("footprint_m", 2)
    if min(length, width) <= 0:
        t.fail("footprint_m", f"both sides must be > 0, got {[length, width]}")
    banks = t.raw("sonar_banks", None)
    if not isinstance(banks, list) or not banks:
        t.fail("sonar_banks", f"expected a list of transducer counts per bank, got {describe(banks)}")
    counts = t.vector("sonar_banks", banks, len(banks), integer=True)
    if any(not 0 < n <= 16 for n in counts):
        t.fail("sonar_banks", f"each bank holds 1..16 transducers (ids 16 x bank + n), got {list(counts)}")
    try:
        constants = RflexConfig(
            ticks_per_m=t.number("ticks_per_m", positive=True),
            ticks_per_rad=t.number("ticks_per_rad", positive=True),
            trans_acc_mps2=t.number("trans_acc_mps2", positive=True),
            rot_acc_ticks=_positive_int(t, "rot_acc_ticks"),
            trans_torque=_positive_int(t, "trans_torque"),
            rot_torque=_positive_int(t, "rot_torque"),
            stop_trans_acc_mps2=t.number("stop_trans_acc_mps2", positive=True),
            stop_rot_acc_rps2=t.number("stop_rot_acc_radps2", positive=True),
            max_v_mps=t.number("max_speed_mps", positive=True),
            max_omega_rps=t.number("max_turn_rate_radps", positive=True),
            length_m=length,
            width_m=width,
            sonar_raw_per_m=t.number("sonar_raw_per_m", positive=True),
            sonar_max_raw=_positive_int(t, "sonar_max_raw"),
            sonar_banks=counts,
            power_offset_v=t.number("power_offset_v", minimum=0.0),
            odometry_period_us=_positive_int(t, "odometry_period_us"),
        )
    except ConstantError as exc:  # a constant that does not fit its frame field (wire_misfit)
        t.fail(_ROBOT_KEYS.get(exc.name, exc.name), exc.reason)
    t.finish()
    return constants


def _parse_health(t: _Table | None) -> HealthLimits:
    """The ``[health]`` thresholds; what the table leaves out keeps the defaults of ``HealthLimits``."""
    if t is None:
        return DEFAULT_HEALTH_LIMITS
    thresholds: dict[str, Threshold] = {}
    for name in THRESHOLD_NAMES:
        g = t.table(name, required=False)
        if g is None:
            continue
        default: Threshold = getattr(DEFAULT_HEALTH_LIMITS, name)
        amber = g.number("amber", default.amber, limit=HEALTH_LIMITS[name])
        red = g.number("red", default.red, limit=HEALTH_LIMITS[name])
        g.finish()
        try:
            thresholds[name] = Threshold(amber, red, default.rising)
        except ValueError as exc:  # amber and red in the wrong order
            t.fail(name, str(exc))
    t.finish()
    return HealthLimits(**thresholds)


def _positive_int(t: _Table, key: str) -> int:
    return t.integer(key, minimum=1)


def _parse_camera(t: _Table, name: str, folder: Path, *, posed: bool) -> CameraRig:
    source = _camera_source(t, folder)
    position = yaw = None
    if posed:
        x, y = t.numbers("position_m", 2)
        position, yaw = (x, y), t.number("yaw_rad")
    calibration = _parse_calibration(t.table("calibration"))
    t.finish()
    return CameraRig(name, source, calibration, position, yaw)


def _camera_source(t: _Table, folder: Path) -> int | str:
    """A device index (int), or a string: /dev/videoN, a URL (kept as is), or a file path (relative to the rig)."""
    value = t.raw("source", None)
    if value is None:
        t.fail("source", "missing required field")
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 0:
            t.fail("source", f"a device index must be >= 0, got {value}")
        return value
    if not isinstance(value, str) or not value.strip():
        t.fail("source", f"expected a device index, /dev/videoN, a file path or a URL, got {describe(value)}")
    if value.isdigit() or "://" in value or Path(value).is_absolute():
        return value
    return str(folder / value)


def _parse_calibration(t: _Table) -> PanoramaCalibration:
    width = _positive_int(t, "width")
    height = _positive_int(t, "height")
    theta0 = t.number("theta0_rad")
    direction = t.integer("direction")
    if direction not in (1, -1):
        t.fail("direction", f"must be +1 (headings grow with the column) or -1, got {direction}")
    d = t.table("donut", required=False)
    donut = None
    if d is not None:
        image_width, image_height = _positive_int(d, "image_width"), _positive_int(d, "image_height")
        cx, cy = d.number("cx"), d.number("cy")
        if not (0.0 <= cx <= image_width - 1 and 0.0 <= cy <= image_height - 1):
            d.fail("cx", f"the mirror centre ({cx:g}, {cy:g}) px is outside the {image_width}x{image_height} image")
        r_inner = d.number("r_inner", minimum=0.0)
        r_outer = d.number("r_outer", positive=True)
        if r_inner >= r_outer:
            d.fail("r_inner", f"must be < r_outer ({r_outer:g} px), got {r_inner:g}")
        d.finish()
        donut = DonutGeometry(image_width, image_height, cx, cy, r_inner, r_outer)
    t.finish()
    return PanoramaCalibration(width, height, theta0, direction, donut)
