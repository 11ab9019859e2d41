"""``viewpoint check-rig`` against the simulated rFLEX base on a pty and a video file standing in for both cameras."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main
from app.rig import check_rig
from core.scene import SCENES_DIR
from drivers.rflex.sim_base import SimRflexBase

# End to end on the wall clock: check-rig opens a real pty to the simulated base and waits for its reports.
pytestmark = pytest.mark.wallclock

SHIPPED_RIG = SCENES_DIR / "rigs" / "atrv_mini.rig.toml"


@pytest.fixture
def base(tmp_path: Path):
    with SimRflexBase(link_path=tmp_path / "ttyRFLEX", battery_v=24.6) as sim:
        yield sim


@pytest.fixture
def video(tmp_path: Path) -> Path:
    """A 640x480 MJPG clip: the size of the shipped rig's donut calibrations."""
    path = tmp_path / "donut.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    assert writer.isOpened()
    for k in range(20):
        frame = np.full((480, 640, 3), 40, np.uint8)
        cv2.circle(frame, (320, 240), 230, (80 + 5 * k, 120, 160), thickness=170)
        writer.write(frame)
    writer.release()
    return path


def write_rig(tmp_path: Path, port: str, stationary: str, mobile: str) -> Path:
    text = SHIPPED_RIG.read_text()
    text = text.replace('port = "/dev/ttyS1"', f'port = "{port}"')
    text = text.replace('source = "/dev/video0"', f'source = "{stationary}"')
    text = text.replace('source = "/dev/video1"', f'source = "{mobile}"')
    path = tmp_path / "lab.rig.toml"
    path.write_text(text)
    return path


def test_all_checks_pass_on_the_simulated_base_and_a_video_file(tmp_path, base, video, capsys) -> None:
    rig = write_rig(tmp_path, base.path, str(video), "donut.avi")  # the mobile one relative to the rig's folder
    results = check_rig(rig, timeout_s=3.0)
    assert [r.ok for r in results] == [True] * 4, [r.line for r in results]
    assert results[1].line == f"OK   serial {base.path}: rFLEX answering: battery 24.6 V, brake on, odometry streaming"
    assert results[3].line == f"OK   camera mobile ({video}): 640x480 px frame, matches the donut calibration"
    assert base.brake_on(), "the probe releases nothing: the base keeps its brake on"
    assert main(["check-rig", str(rig), "--timeout", "3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and all(line.startswith("OK   ") for line in lines)


def test_missing_port_and_camera_fail_clearly_and_exit_2(tmp_path, video, capsys) -> None:
    missing_port = tmp_path / "ttyNOPE"
    missing_camera = tmp_path / "nope.avi"
    rig = write_rig(tmp_path, str(missing_port), str(video), str(missing_camera))
    assert main(["check-rig", str(rig), "--timeout", "1"]) == 2
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"OK   rig {rig}: ")
    assert lines[1] == f"FAIL serial {missing_port}: cannot open: [Errno 2] No such file or directory"
    assert lines[2].startswith("OK   camera stationary")
    assert lines[3] == f"FAIL camera mobile ({missing_camera}): cannot open (missing, busy or unsupported)"


def test_silent_port_and_wrong_frame_size(tmp_path, base, capsys) -> None:
    """A port where nothing answers, and a camera whose frames do not fit the calibration."""
    small = tmp_path / "small.avi"
    writer = cv2.VideoWriter(str(small), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (320, 240))
    for _ in range(10):
        writer.write(np.zeros((240, 320, 3), np.uint8))
    writer.release()
    base.silence(10.0)
    results = check_rig(write_rig(tmp_path, base.path, str(small), str(small)), timeout_s=1.0)
    assert results[1].line == (f"FAIL serial {base.path}: opened, but no valid rFLEX frame within 1 s "
                               f"(is the base powered, on this port, at 115200 baud?)")
    assert results[2].line == (f"FAIL camera stationary ({small}): frames are 320x240 px, the donut calibration "
                               f"expects 640x480")


def test_a_bad_rig_file_is_one_fail_line(tmp_path, capsys) -> None:
    path = tmp_path / "bad.rig.toml"
    path.write_text(SHIPPED_RIG.read_text().replace("baud = 115200", "baud = 9600"))
    assert main(["check-rig", str(path)]) == 2
    out = capsys.readouterr().out.splitlines()
    assert out == [f"FAIL rig {path}: {path}: serial.baud: the rFLEX only speaks 115200 baud (fact sheet §1), got 9600"]


def test_console_runtime_on_a_rig_drives_the_rflex_link_and_reads_the_cameras(tmp_path, base, video) -> None:
    """``viewpoint console --rig``: the runtime talks rFLEX on the rig's port and reads frames from its cameras."""
    import time

    from app.runtime import Runtime
    from app.setup import SetupOptions, build_setup
    from app.vision import VisionBearings
    from core.rig import load_rig

    rig_path = write_rig(tmp_path, base.path, str(video), str(video))
    scene = load_rig(rig_path).run_scene()
    setup = build_setup(scene, SetupOptions(rig=rig_path))
    assert setup.world is None and setup.truth is None
    assert isinstance(setup.vision, VisionBearings) and setup.bearings.inner is setup.vision
    runtime = Runtime(setup)
    runtime.start()
    try:
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and (
            runtime.pipeline.snapshot is None or setup.vision.status.mobile_frame is None
        ):
            time.sleep(0.05)
        snapshot = runtime.pipeline.snapshot
        assert snapshot is not None and snapshot.robot_status.link_ok, snapshot
        assert setup.vision.status.mobile_frame is not None, setup.vision.status.reason
        assert base.motion_commands(), "the runtime must be commanding the base (zero while idle)"
    finally:
        runtime.stop()


@pytest.mark.parametrize("key, value, field", [
    ("ticks_per_m", "1e300", "robot.ticks_per_m"),
    ("trans_acc_mps2", "1e30", "robot.trans_acc_mps2"),
    ("odometry_period_us", "4294967296", "robot.odometry_period_us"),
    ("ticks_per_rad", "nan", "robot.ticks_per_rad"),
])
def test_rig_constants_that_cannot_fit_their_wire_fields_are_one_fail_line(tmp_path, capsys, key, value,
                                                                          field) -> None:
    """Before, these passed check-rig and then crashed the driver; now the file is refused, naming the field."""
    import re

    path = tmp_path / "bad.rig.toml"
    path.write_text(re.sub(rf"^{key} = .*$", f"{key} = {value}", SHIPPED_RIG.read_text(), count=1, flags=re.M))
    assert main(["check-rig", str(path)]) == 2
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith(f"FAIL rig {path}: {path}: {field}: "), out


def test_a_port_held_by_a_running_driver_fails_the_serial_check(tmp_path, base, video) -> None:
    """One robot, one port: probing a rig whose base a console is driving is refused, not a second link."""
    import os

    from drivers.rflex.driver import RflexRobot

    rig = write_rig(tmp_path, base.path, str(video), str(video))
    with RflexRobot(base.path):
        results = check_rig(rig, timeout_s=1.0)
    assert results[1].line == (f"FAIL serial {base.path}: cannot open: rFLEX port {base.path} is in use by another "
                               f"driver in this process (pid {os.getpid()})")
