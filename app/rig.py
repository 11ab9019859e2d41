"""``viewpoint check-rig``: validate a rig file, then probe its hardware: the rFLEX serial link and both cameras.

Each check gives one :class:`CheckResult` whose :attr:`~CheckResult.line` is printed as is ("OK   ..." or
"FAIL ..."), so an operator sees at once what is missing or wrong. The probes never move the robot: the brake is
not released, and the driver's shutdown sequence (zero velocity, streams off) is all that is sent after the
start-up's stream requests. Nothing here raises for a hardware problem; a bad rig file is a FAIL line too.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from app.robots import robot_from_rig
from core.errors import LinkError, ViewpointError
from core.rig import CameraRig, Rig, load_rig
from drivers.camera_opencv import OpenCVCamera

#: Below this battery voltage the base counts as flat (P rflex.cc l.1268-1273: 0 % at <= 20 V; fact sheet §4.6).
FLAT_BATTERY_V = 20.0


@dataclass(frozen=True, slots=True)
class CheckResult:
    """One check: ``name`` (e.g. "serial /dev/ttyS1"), whether it passed, and a one-line ``detail``."""

    name: str
    ok: bool
    detail: str

    @property
    def line(self) -> str:
        return f"{'OK  ' if self.ok else 'FAIL'} {self.name}: {self.detail}"


def check_rig(path: str | Path, *, timeout_s: float = 3.0) -> list[CheckResult]:
    """Validate the rig file at ``path``, then probe the serial link and each camera, waiting up to ``timeout_s``
    (s) for each; the results in that order (just the file's if it does not load)."""
    try:
        rig = load_rig(path)
    except ViewpointError as exc:
        return [CheckResult(f"rig {path}", False, str(exc))]
    results = [CheckResult(f"rig {path}", True, f"{rig.name}: port {rig.port}, scene {rig.scene_path}")]
    results.append(check_serial(rig, timeout_s))
    results += [check_camera(camera, timeout_s) for camera in rig.cameras]
    return results


def check_serial(rig: Rig, timeout_s: float) -> CheckResult:
    """Open the rFLEX port and wait for a status report (battery voltage, brake) and for odometry."""
    name = f"serial {rig.port}"
    try:
        robot = robot_from_rig(rig, sonar_on=False, release_brake=False, brake_on_close=False)
    except LinkError as exc:
        return CheckResult(name, False, f"cannot open: {_os_reason(exc)}")
    try:
        deadline = time.monotonic() + timeout_s
        while robot.status().battery_v is None and time.monotonic() < deadline:
            time.sleep(0.01)
        while robot.pose() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        status = robot.status()
        odometry = robot.pose() is not None
    finally:
        robot.close()
    if status.battery_v is None:
        if not status.link_ok:
            return CheckResult(name, False, f"opened, but no valid rFLEX frame within {timeout_s:g} s "
                                            f"(is the base powered, on this port, at {rig.baud} baud?)")
        return CheckResult(name, False, f"rFLEX frames arrive, but no status report within {timeout_s:g} s")
    brake = "unknown" if status.brake_on is None else ("on" if status.brake_on else "off")
    found = f"battery {status.battery_v:.1f} V, brake {brake}"
    if status.battery_v < FLAT_BATTERY_V:
        return CheckResult(name, False, f"{found}: battery flat (below {FLAT_BATTERY_V:g} V)")
    if not odometry:
        return CheckResult(name, False, f"{found}, but no odometry reports within {timeout_s:g} s")
    return CheckResult(name, True, f"rFLEX answering: {found}, odometry streaming")


def check_camera(camera: CameraRig, timeout_s: float) -> CheckResult:
    """Open the camera's source, wait for one frame and check its size against the calibration."""
    name = f"camera {camera.name} ({camera.source})"
    try:
        grabber = OpenCVCamera(camera.source, name=camera.name, timeout=timeout_s)
    except LinkError:
        return CheckResult(name, False, "cannot open (missing, busy or unsupported)")
    try:
        deadline = time.monotonic() + timeout_s
        while grabber.latest() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        frame = grabber.latest()
    finally:
        grabber.close()
    if frame is None:
        return CheckResult(name, False, f"no frame within {timeout_s:g} s")
    h, w = frame.image.shape[:2]
    want_h, want_w = camera.calibration.source_shape[:2]
    kind = "donut" if camera.calibration.donut is not None else "cylinder"
    if (h, w) != (want_h, want_w):
        return CheckResult(name, False, f"frames are {w}x{h} px, the {kind} calibration expects {want_w}x{want_h}")
    return CheckResult(name, True, f"{w}x{h} px frame, matches the {kind} calibration")


def _os_reason(exc: LinkError) -> str:
    """``[Errno N] text`` of the innermost OS error behind a LinkError (pyserial wraps the OS's own), else the
    LinkError's message."""
    reason = str(exc)
    cause: BaseException | None = exc
    while cause is not None:
        if isinstance(cause, OSError) and cause.errno is not None:
            reason = f"[Errno {cause.errno}] {cause.strerror}"
        cause = cause.__cause__ or cause.__context__
    return reason
