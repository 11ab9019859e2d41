"""The OpenCV camera driver on a video file the test writes: frames, RGB order, end of file, vanishing source."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from support import wait_for

from core.errors import LinkError
from core.frames import Frame
from drivers.camera_opencv import OpenCVCamera


def _write_video(path: Path, n: int = 10, fps: float = 25.0) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (64, 48))
    assert writer.isOpened()
    for _ in range(n):
        frame = np.zeros((48, 64, 3), np.uint8)
        frame[..., 2] = 220  # red, in OpenCV's BGR order
        writer.write(frame)
    writer.release()


def test_missing_source_raises_link_error(tmp_path: Path) -> None:
    with pytest.raises(LinkError, match="nowhere.avi"):
        OpenCVCamera(str(tmp_path / "nowhere.avi"), name="mobile")


@pytest.mark.wallclock  # the driver's reader thread plays the file at its own rate, in real time
def test_file_frames_end_of_file_and_vanishing_source(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    _write_video(path)
    with OpenCVCamera(str(path), name="stationary", stale_after=0.3, backoff=(0.2, 0.4)) as camera:
        assert wait_for(lambda: camera.latest() is not None)
        frame = camera.latest()
        assert isinstance(frame, Frame) and frame.camera == "stationary"
        assert frame.image.shape == (48, 64, 3) and frame.image.dtype == np.uint8
        assert frame.image[..., 0].mean() > 180 and frame.image[..., 2].mean() < 40  # RGB, not BGR
        assert camera.status().ok
        assert wait_for(lambda: camera.latest().seq >= 3)
        later = camera.latest()
        assert later.stamp > frame.stamp

        # the file plays at its own rate (10 frames at 25 fps), ends, and is reopened from the start
        assert wait_for(lambda: not camera.status().ok)
        assert "stopped delivering" in camera.status().message or "no frame" in camera.status().message
        assert wait_for(lambda: camera.status().reopens >= 1)

        path.unlink()  # the source vanishes
        assert wait_for(lambda: "cannot reopen" in camera.status().message)
        status = camera.status()
        assert not status.ok and "'stationary'" in status.message and "\n" not in status.message

        seq_before = camera.latest().seq
        _write_video(path)  # and comes back: frames resume, numbering continues
        assert wait_for(lambda: camera.latest().seq > seq_before and camera.status().ok)


@pytest.mark.wallclock  # the driver's reader thread plays the file at its own rate, in real time
def test_stale_frames_report_the_camera_down(tmp_path: Path) -> None:
    path = tmp_path / "one.avi"
    _write_video(path, n=2, fps=1.0)  # the second frame is a second away: long enough to look stale first
    now = [100.0]
    with OpenCVCamera(str(path), name="cam", stale_after=0.5, backoff=(5.0, 5.0), clock=lambda: now[0]) as camera:
        assert wait_for(lambda: camera.latest() is not None)
        assert camera.status().ok
        now[0] += 2.0  # the clock moves on without a new frame
        status = camera.status()
        assert not status.ok and status.message == "camera 'cam': no frame for 2.0 s"
