"""Saving an operator-edited map as a scene file that ``core.scene.load_scene`` reads back to the same map.

The file keeps the original obstacles, adds one ``cells`` obstacle for cells the operator added and lists the
cells the operator removed under ``[grid] cleared_cells``. The planner table holds the settings in use. The TOML is
written here (no writer dependency); ``write_atomically`` puts it on disk so a failed save loses nothing.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np

from core.errors import SceneError
from core.scene import MAX_NAME_CHARS, CameraSpec, Obstacle, PlannerSpec, RobotSpec, Scene, rasterize

#: Longest save name, in UTF-8 bytes (with ".toml" and a temporary suffix it stays under the usual 255-byte limit)
#: and in characters (the file's stem becomes the scene's name, which the loader caps).
MAX_NAME_BYTES = 200


def _num(x: float) -> str:
    if not math.isfinite(x):
        raise SceneError(f"cannot save a non-finite number {x!r}")
    return repr(float(x))


def _vec(values) -> str:
    return "[" + ", ".join(_num(v) for v in values) + "]"


def _ints(values) -> str:
    return "[" + ", ".join(str(int(v)) for v in values) + "]"


def _cells(cells) -> str:
    return "[" + ", ".join(f"[{int(ix)}, {int(iy)}]" for ix, iy in cells) + "]"


def _str(text: str) -> str:
    """A TOML basic string: every character literal except quote, backslash and control characters (escaped).

    Not ``json.dumps``: JSON writes characters beyond the BMP as surrogate pairs, which TOML refuses."""
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def edits(scene: Scene, occupied: np.ndarray) -> tuple[tuple[tuple[int, int], ...], tuple[tuple[int, int], ...]]:
    """(added, cleared) cells (ix, iy) of ``occupied`` (bool (ny, nx)) relative to the scene's own obstacles."""
    original = rasterize(scene.grid, scene.obstacles) > 0
    added = np.argwhere(occupied & ~original)
    cleared = np.argwhere(original & ~occupied)
    return (tuple((int(ix), int(iy)) for iy, ix in added), tuple((int(ix), int(iy)) for iy, ix in cleared))


def _obstacle(ob: Obstacle) -> list[str]:
    lines = ["[[obstacles]]", f"name = {_str(ob.name)}"]
    if ob.rect is not None:
        lines.append(f"rect_m = {_vec(ob.rect)}")
    elif ob.circle is not None:
        lines.append(f"circle_m = {_vec(ob.circle)}")
    else:
        lines.append(f"cells = {_cells(ob.cells or ())}")
    lines += [f"color = {_ints(ob.color)}", ""]
    return lines


def _camera_keys(cam: CameraSpec) -> list[tuple[str, str]]:
    return [("name", _str(cam.name)), ("position_m", _vec(cam.position)), ("yaw_rad", _num(cam.yaw)),
            ("height_m", _num(cam.height)), ("heading_sigma_deg", _num(math.degrees(cam.heading_sigma)))]


def _robot_keys(r: RobotSpec) -> list[tuple[str, str]]:
    return [
        ("name", _str(r.name)), ("start_m", _vec(r.start)), ("yaw_rad", _num(r.yaw)),
        ("footprint_m", _vec(r.footprint)), ("inflation_m", _num(r.inflation)),
        ("max_speed_mps", _num(r.max_speed)), ("max_turn_rate_radps", _num(r.max_turn_rate)),
        ("max_accel_mps2", _num(r.max_accel)), ("max_turn_accel_radps2", _num(r.max_turn_accel)),
        ("camera_height_m", _num(r.camera_height)), ("heading_sigma_deg", _num(math.degrees(r.heading_sigma))),
    ]


def _table(header: str, keys: list[tuple[str, str]]) -> list[str]:
    """A TOML table: the header line, ``key = value`` lines (values already TOML), a blank line."""
    return [header, *(f"{key} = {value}" for key, value in keys), ""]


def _observers(scene: Scene) -> list[str]:
    """The cameras and robots: single tables for one of a kind, arrays of tables for more, and ``[team]``."""
    out: list[str] = []
    several = len(scene.cameras) > 1
    for cam in scene.cameras:
        out += _table("[[stationary_cameras]]" if several else "[stationary_camera]", _camera_keys(cam))
    several = len(scene.robots) > 1
    for robot in scene.robots:
        out += _table("[[robots]]" if several else "[robot]", _robot_keys(robot))
    if several:
        out += _table("[team]", [("margin_m", _num(scene.team.margin))])
    return out


def scene_to_toml(
    scene: Scene, occupied: np.ndarray, settings: PlannerSpec | None = None, name: str | None = None
) -> str:
    """The scene with map ``occupied`` (bool (ny, nx)) and planner ``settings`` as scene-file TOML text."""
    added, cleared = edits(scene, occupied)
    p = settings or scene.planner
    g, s, sim = scene.grid, scene.subject, scene.simulation
    out = [
        "# Saved from the viewpoint console: the original obstacles, plus operator edits (an added `cells` obstacle",
        "# and `[grid] cleared_cells`).",
        f"name = {_str(name or scene.name)}",
        f"description = {_str(scene.description)}",
        "",
        "[grid]",
        f"resolution_m = {_num(g.resolution)}",
        f"cells = {_ints((g.nx, g.ny))}",
        f"origin_m = {_vec(g.origin)}",
    ]
    if cleared:
        out.append(f"cleared_cells = {_cells(cleared)}")
    out.append("")
    obstacles = list(scene.obstacles)
    if added:
        obstacles.append(Obstacle(name="operator edits", cells=added, color=(40, 42, 48)))
    for ob in obstacles:
        out += _obstacle(ob)
    out += _observers(scene)
    out += [
        "[subject]",
        "waypoints_m = [" + ", ".join(_vec(w) for w in s.waypoints) + "]",
        f"speed_mps = {_num(s.speed)}",
        f"radius_m = {_num(s.radius)}",
        f"start_delay_s = {_num(s.start_delay)}",
        f"color = {_ints(s.color)}",
        f"height_m = {_num(s.height)}",
        "",
        "[planner]",
        f"ordering = {_str(p.ordering.value)}",
        f"c = {_num(p.c)}",
        f"precision_goals = {int(p.precision_goals)}",
        f"clearance_m = {_num(p.clearance)}",
        f"visibility_margin_m = {_num(p.visibility_margin)}",
        f"singular_band_m = {_num(p.singular_band)}",
        f"plan_rate_hz = {_num(p.plan_rate_hz)}",
        f"control_rate_hz = {_num(p.control_rate_hz)}",
        "",
        "[simulation]",
        f"bearing_noise_deg = {_num(math.degrees(sim.bearing_noise))}",
        f"physics_rate_hz = {_num(sim.physics_rate_hz)}",
        "",
    ]
    return "\n".join(out)


def save_path(directory: Path, file_name: str) -> Path:
    """``directory / file_name`` with ``.toml`` added; only a plain file name is accepted (a browser must not pick
    arbitrary paths on the robot's computer): any printable Unicode, no path separator, no control character, not
    starting with a dot, at most ``MAX_NAME_BYTES`` bytes. Raises SceneError with one line otherwise."""
    name = file_name.strip()
    if name.endswith(".toml"):
        name = name[:-5]
    shown = repr(file_name) if len(file_name) <= 60 else repr(file_name[:57] + "...")
    if not name or name.startswith(".") or any(ch in "/\\" or not ch.isprintable() for ch in name):
        raise SceneError(f"{shown}: save name must be a plain file name (no /, \\, control characters or leading dot)")
    if len(name) > MAX_NAME_CHARS or len(name.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES:
        raise SceneError(f"{shown}: save name longer than {MAX_NAME_CHARS} characters or {MAX_NAME_BYTES} bytes")
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        raise SceneError(f"{shown}: save name is not valid Unicode text") from None
    return directory / f"{name}.toml"


def write_atomically(path: Path, text: str) -> None:
    """Replace ``path`` with ``text`` (UTF-8) so that a reader or a crash sees the old file or the new, never a part.

    Writes a temporary file beside it, fsyncs it, renames it over ``path`` and fsyncs the folder. On any failure the
    temporary file is removed, ``path`` is untouched, and the OSError propagates.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".saving-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
