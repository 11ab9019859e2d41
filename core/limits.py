"""The bounds of every number a scene file, a settings change or the command line may set, in one table.

The scene loader, the live settings path (:func:`apply_settings`, called by the pipeline for the console) and the
console's sliders all read these tables, so each bound is defined once. Bounds are physical (a gain above 1.5 m/s or a
control rate of 1 kHz is not a setting this robot can use) or computational (a map of 10^12 cells cannot be
allocated); both kinds are refused before anything is allocated or run.

Every table is keyed by the field name of the dataclass it bounds (``PlannerSpec.c``, ``RobotSpec.max_speed``...), and
every value is in that field's SI unit (m, rad, s, Hz), whatever unit the file's key uses.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING

from core.errors import SettingsError

if TYPE_CHECKING:
    # Only for annotations: core.scene imports this module, so a run-time import would be circular.
    from core.scene import PlannerSpec


@dataclass(frozen=True)
class Limit:
    """The closed range ``[minimum, maximum]`` (in ``unit``) a setting may take; ``integer`` settings are whole."""

    minimum: float
    maximum: float
    unit: str
    integer: bool = False

    def scaled(self, factor: float, unit: str) -> Limit:
        """The same range in another unit (``factor`` file units per field unit), for a key given in, say, degrees."""
        return Limit(self.minimum * factor, self.maximum * factor, unit, self.integer)

    def describe(self) -> str:
        """What a valid value is, e.g. ``a finite number in [0.05, 1.5] m/s``."""
        unit = f" {self.unit}" if self.unit else ""
        if self.integer:
            return f"an integer in [{int(self.minimum)}, {int(self.maximum)}]{unit}"
        return f"a finite number in [{self.minimum:g}, {self.maximum:g}]{unit}"

    def problem(self, value: object) -> str | None:
        """None when ``value`` is valid, else what is wrong, e.g. ``must be a finite number in [0.05, 1.5] m/s, got
        nan``.

        bool and str are not numbers; an integer setting accepts a whole float (a slider's 8.0) but not 8.5.
        """
        number = as_float(value)
        if number is not None and self.contains(number):
            return None
        return f"must be {self.describe()}, got {shown(value)}"

    def contains(self, number: float) -> bool:
        """Whether ``number`` is finite, inside the range and, for an integer limit, whole."""
        inside = math.isfinite(number) and self.minimum <= number <= self.maximum
        return inside and (not self.integer or number.is_integer())

    def check(self, value: object) -> float:
        """``value`` as a float when valid (a whole one for integer limits); ValueError saying why otherwise."""
        problem = self.problem(value)
        number = as_float(value)
        if problem is not None or number is None:
            raise ValueError(problem)
        return number


def as_float(value: object) -> float | None:
    """``value`` as a float if it is a real number (bool is not; an int too large for a float is inf), else None."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    try:
        return float(value)
    except OverflowError:
        # Only an int beyond float range overflows.
        return math.inf if isinstance(value, int) and value > 0 else -math.inf


def shown(value: object) -> str:
    """A short rendering of a rejected value for a one-line message: numbers as ``nan`` or ``1e+308``, others typed."""
    number = as_float(value)
    if number is not None and not isinstance(value, numbers.Integral):
        return f"{number:g}"
    text = repr(value)
    if number is not None:
        return text if len(text) <= 40 else f"{number:g}"
    return f"{type(value).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


#: PlannerSpec fields. The console's sliders span these ranges.
PLANNER_LIMITS: dict[str, Limit] = {
    "c": Limit(0.05, 1.5, "m/s"),
    "precision_goals": Limit(1, 500, "", integer=True),
    "clearance": Limit(0.0, 3.0, "m"),
    "visibility_margin": Limit(0.0, 1.5, "m"),
    "singular_band": Limit(0.0, 1.0, "m"),
    # The control stage must run at least as often as the base's watchdog expects, and no faster than a plan and a
    # control cycle can finish on two cores.
    "plan_rate_hz": Limit(0.1, 50.0, "Hz"),
    "control_rate_hz": Limit(0.1, 50.0, "Hz"),
}

#: SimulationSpec fields. The physics rate times the run's duration is the number of physics steps.
SIMULATION_LIMITS: dict[str, Limit] = {
    "bearing_noise": Limit(0.0, math.radians(45.0), "rad"),
    "physics_rate_hz": Limit(1.0, 1000.0, "Hz"),
}

#: RobotSpec fields; ``footprint`` bounds each side, ``yaw`` any start heading written as an angle.
ROBOT_LIMITS: dict[str, Limit] = {
    "yaw": Limit(-2 * math.pi, 2 * math.pi, "rad"),
    "footprint": Limit(0.05, 5.0, "m"),
    "inflation": Limit(0.0, 2.0, "m"),
    "max_speed": Limit(0.01, 5.0, "m/s"),
    "max_turn_rate": Limit(0.01, 20.0, "rad/s"),
    "max_accel": Limit(0.01, 20.0, "m/s^2"),
    "max_turn_accel": Limit(0.01, 50.0, "rad/s^2"),
    "camera_height": Limit(0.01, 10.0, "m"),
    # The robot camera's bearing σ: above 0 (the fusion weighs by 1/σ²) and below a bearing that says nothing.
    "heading_sigma": Limit(math.radians(0.01), math.radians(45.0), "rad"),
}

#: CameraSpec fields (the stationary camera).
CAMERA_LIMITS: dict[str, Limit] = {
    "yaw": Limit(-2 * math.pi, 2 * math.pi, "rad"),
    "height": Limit(0.01, 10.0, "m"),
    "heading_sigma": Limit(math.radians(0.01), math.radians(45.0), "rad"),
}

#: SubjectSpec fields; ``waypoint_count`` is the number of waypoints and ``walk_cells`` the walk's length in cells (the
#: loader samples it 8 times per cell to check that it crosses no wall: 200 000 cells is 0.2 s).
SUBJECT_LIMITS: dict[str, Limit] = {
    "waypoint_count": Limit(1, 1000, "", integer=True),
    "walk_cells": Limit(0, 200_000, "cells"),
    "speed": Limit(0.01, 5.0, "m/s"),
    "radius": Limit(0.01, 5.0, "m"),
    "start_delay": Limit(0.0, 3600.0, "s"),
    "height": Limit(0.1, 3.0, "m"),
}

#: GridSpec and map sizes. ``cells`` bounds each side and ``total_cells`` their product; ``origin`` each coordinate.
GRID_LIMITS: dict[str, Limit] = {
    "resolution": Limit(0.005, 10.0, "m"),
    "cells": Limit(2, 10_000, "", integer=True),
    "total_cells": Limit(4, 4_000_000, "", integer=True),
    "origin": Limit(-1e4, 1e4, "m"),
    "extent": Limit(0.01, 1e4, "m"),
}

#: Sizes of a scene's lists and of the work they derive, checked before anything is rasterised or inflated.
#: ``rasterize_cells`` is the sum over obstacles of the grid cells each one's bounding box covers;
#: ``inflation_reach_cells`` is the configuration-space radius in cells (the dilation kernel is its double plus one
#: squared: 100 cells is 1.3 s on a 2000 x 2000 map, 400 cells 33 s).
SCENE_SIZE_LIMITS: dict[str, Limit] = {
    "obstacles": Limit(0, 5000, "", integer=True),
    "obstacle_cells": Limit(1, 100_000, "", integer=True),
    "rasterize_cells": Limit(0, 50_000_000, "", integer=True),
    "inflation_reach_cells": Limit(0, 100, "", integer=True),
    # Observers: the fusion and κₙ field cost grow with the cameras (linearly), the planning round with the robots
    # (one plan each per cycle, so 8 robots is 8 plans in a 4 Hz cycle).
    "stationary_cameras": Limit(1, 16, "", integer=True),
    "robots": Limit(1, 8, "", integer=True),
}

#: TeamSpec fields (several robots): ``margin`` between two robots' configuration-space discs.
TEAM_LIMITS: dict[str, Limit] = {
    "margin": Limit(0.0, 2.0, "m"),
}

#: Rig ``[health]`` thresholds (``core.health.HealthLimits`` fields; each bounds both ``amber`` and ``red``). An age
#: limit under 10 ms is below one control cycle and over an hour never fires; a round trip under 0.1 ms is below
#: one byte's wire time at 115200 baud; a battery limit is inside the readings the driver accepts.
HEALTH_LIMITS: dict[str, Limit] = {
    "stationary_camera_age_s": Limit(0.01, 3600.0, "s"),
    "mobile_camera_age_s": Limit(0.01, 3600.0, "s"),
    "odometry_age_s": Limit(0.01, 3600.0, "s"),
    "plan_age_s": Limit(0.01, 3600.0, "s"),
    "fix_age_s": Limit(0.01, 3600.0, "s"),
    "latency_s": Limit(0.0001, 60.0, "s"),
    "battery_v": Limit(1.0, 100.0, "V"),
}

#: A battery voltage decoded from an rFLEX status reply outside this range is refused, not shown: no rFLEX base runs
#: on more than 100 V, and a base that talks has more than 1 V (a raw 0 means "no reading", fact sheet §4.6).
BATTERY_READING_V = Limit(1.0, 100.0, "V")

#: Command-line values of ``viewpoint headless`` and ``viewpoint console``.
CLI_LIMITS: dict[str, Limit] = {
    "duration": Limit(0.001, 3600.0, "s"),
    "seed": Limit(0, 2**32 - 1, "", integer=True),
    # 0 asks the operating system for any free port.
    "port": Limit(0, 65535, "", integer=True),
    "timeout": Limit(0.001, 600.0, "s"),
    # Recording (``--record-max-mb``, ``--record-camera-hz``, ``--record-grid-hz``): a run's run.mcap may not pass
    # the cap; camera views as JPEG at most this often (0: none); plan grids at most this often.
    "record_max_mb": Limit(1.0, 1_000_000.0, "MB"),
    "record_camera_hz": Limit(0.0, 10.0, "Hz"),
    "record_grid_hz": Limit(0.1, 10.0, "Hz"),
    # ``viewpoint node --sim-epoch``: the simulation's start, UNIX seconds (1970 to 2100).
    "sim_epoch": Limit(0.0, 4_102_444_800.0, "s"),
    # ``viewpoint node camera --view-hz``: reduced JPEG views per second (0: none); each costs a render (ms of CPU).
    "view_hz": Limit(0.0, 5.0, "Hz"),
    # ``--zenoh-wait``: how long a console or headless run waits for its robot node to be heard.
    "zenoh_wait": Limit(0.1, 60.0, "s"),
}


#: ``viewpoint replay``: the playback speed (recorded seconds per wall-clock second).
REPLAY_LIMITS: dict[str, Limit] = {
    "speed": Limit(0.25, 8.0, "x"),
}


#: Relative slack on the base limits in :func:`velocity_problem`: a command computed exactly at a limit may round a
#: few ulps above it, which is not a fault.
VELOCITY_TOLERANCE = 1e-9


def velocity_problem(v: object, omega: object, max_speed: float, max_turn_rate: float) -> str | None:
    """None if the command ``(v, omega)`` (m/s, rad/s) is finite and within the base's limits, else what is wrong.

    Checked, not clamped: NaN slips through any min/max clamp (``min(1.3, nan)`` is 1.3), and a value out of range
    means the stage that computed it is broken. Limits that are themselves not finite refuse every command.
    """
    for name, value, most, unit in (("v", v, max_speed, "m/s"), ("omega", omega, max_turn_rate, "rad/s")):
        number = as_float(value)
        if number is None or not math.isfinite(number):
            return f"{name} must be a finite number, got {shown(value)}"
        if not abs(number) <= most * (1.0 + VELOCITY_TOLERANCE):
            return f"|{name}| must be at most {most:g} {unit}, got {number:g}"
    return None


def margin_problem(margin: float, resolution: float) -> str | None:
    """Why a visibility margin (m) excludes nothing on a grid of ``resolution`` (m), or None.

    The margin is measured to the shadow's boundary, half a cell before the nearest invisible cell's centre
    (``core.objectives.visibility_constraints``): a margin of half a cell or less keeps even the cells next to shadow
    among the goals, so it would be a setting that does nothing (issue 10, item 4).
    """
    half = 0.5 * resolution
    if margin <= half + 1e-6:
        return f"must be more than half a cell ({half:g} m of {resolution:g} m) to exclude any cell, got {margin:g}"
    return None


def apply_settings(spec: PlannerSpec, changes: Mapping[str, object]) -> PlannerSpec:
    """``spec`` with ``changes`` (PlannerSpec field name -> new value) applied, all or nothing.

    Every change is checked: a known field; for ``ordering`` an ``Ordering`` or its value string; for the others a
    number (not bool, not str), finite, inside its ``PLANNER_LIMITS`` entry (whole for ``precision_goals``). The first
    bad change raises a one-line ``SettingsError`` such as ``c: must be a finite number in [0.05, 1.5] m/s, got nan``
    and nothing is changed.
    """
    known = {f.name for f in fields(spec)}
    checked: dict[str, object] = {}
    for key, value in changes.items():
        if key not in known:
            raise SettingsError(f"{key}: unknown setting (known: {', '.join(sorted(known))})")
        if key == "ordering":
            checked[key] = _ordering(spec, value)
            continue
        try:
            number = PLANNER_LIMITS[key].check(value)
        except ValueError as exc:
            raise SettingsError(f"{key}: {exc}") from None
        checked[key] = int(number) if PLANNER_LIMITS[key].integer else number
    return replace(spec, **checked)  # type: ignore[arg-type]


def _ordering(spec: PlannerSpec, value: object) -> object:
    """The Ordering ``value`` names (an Ordering or its value string), or SettingsError."""
    ordering_type = type(spec.ordering)  # core.scene.Ordering, taken from the spec to avoid a circular import
    if isinstance(value, ordering_type):
        return value
    choices = ", ".join(o.value for o in ordering_type)
    if isinstance(value, str):
        try:
            return ordering_type(value)
        except ValueError:
            pass
    raise SettingsError(f"ordering: must be one of {choices}, got {shown(value)}")
