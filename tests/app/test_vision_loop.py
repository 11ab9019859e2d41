"""The closed loop on real pixels: rendered cameras, correspondence, world bearings, and bad or vanishing cameras."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from support import control_cycles

from app.headless import run_headless
from app.vision import FrameSource, VisionBearings, simulated_vision
from core.angles import wrap_angle
from core.correspondence import TrackState, refine_column
from core.frames import Frame
from core.geometry import bearing
from core.histogram import rg_counts
from core.panorama import DonutGeometry, PanoramaCalibration
from core.scene import load_scene
from drivers.sim.world import SimWorld

PAPER = load_scene("paper_room")
#: Simulated seconds of the closed-loop run.
DURATION_S = 120.0


@pytest.fixture(scope="module")
def paper_run() -> dict:
    """The paper's scene for 120 s of simulated time with vision and drifting light (gain 0.6-1.2)."""
    return run_headless(PAPER, duration=DURATION_S, seed=0, progress=False, observations="vision")


def test_paper_scene_headings_and_triangulation(paper_run: dict) -> None:
    assert paper_run["heading_error_deg_p95_stationary"] <= 1.0
    assert paper_run["heading_error_deg_p95_mobile"] <= 1.0
    assert paper_run["heading_error_deg_p95"] == max(
        paper_run["heading_error_deg_p95_stationary"], paper_run["heading_error_deg_p95_mobile"]
    )
    assert paper_run["triangulation_rmse_m"] <= 0.10
    assert paper_run["lost_fraction"] <= 0.02
    assert paper_run["acquisitions"] >= 1
    assert paper_run["bearing_fraction_mobile"] >= 0.95  # bearings all along, not a few lucky ones


def test_paper_scene_closed_loop_with_vision(paper_run: dict) -> None:
    assert paper_run["collisions"] == 0
    assert paper_run["visible_fraction"] >= 0.95
    assert paper_run["final_kappa_percentile"] <= 0.10
    assert paper_run["cycles"] == control_cycles(DURATION_S, PAPER.planner.control_rate_hz)
    for key in ("duration_s", "min_clearance_m", "mean_kappa", "leaves", "mean_cycle_ms", "p95_cycle_ms"):
        assert key in paper_run


def _person_image(x: int, width: int = 22, shift: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A 360×120 textured grey room with a red-over-blue person ``width`` px wide at columns x … x + width − 1."""
    rng = np.random.default_rng(1)
    image = np.clip(rng.normal(140, 12, (120, 360, 1)) + rng.normal(0, 4, (120, 360, 3)), 0, 255).astype(np.uint8)
    columns = np.arange(x, x + width) % 360
    image[20:60][:, columns] = (190, 50, 45)
    image[60:110][:, columns] = (40, 55, 120)
    model = rg_counts(image[20:110][:, columns])
    return image, model


@pytest.mark.parametrize("x, window_x", [(100, 100), (100, 72), (348, 330), (100, 90)])
def test_refine_column_finds_the_centre_inside_a_loose_window(x: int, window_x: int) -> None:
    """A 50-px window anywhere over a 22-px person: the refined centre is the person's, whatever the window."""
    image, model = _person_image(x)
    refined = refine_column(image, model, window_x, 40, (50, 50))
    centre = (x + 10.5) % 360
    assert abs((refined - centre + 180) % 360 - 180) <= 0.5


def test_refine_column_person_wider_than_the_window() -> None:
    image, model = _person_image(100, width=130)
    assert abs(refine_column(image, model, 100, 40, (50, 50)) - 164.5) <= 0.5


class Faulty:
    """Wraps a rendered camera; between ``start`` and ``end`` (s, world time) it misbehaves, one way per segment.

    Kinds: "none" (no frame), "shape", "dtype", "black", "raise", "stale" (the same frame over and over).
    """

    def __init__(self, camera, start: float, end: float, kinds: tuple[str, ...]):
        self.camera = camera
        self.start, self.end, self.kinds = start, end, kinds
        self._stale: Frame | None = None

    def latest(self) -> Frame | None:
        t = self.camera.world.t
        if not self.start <= t < self.end:
            return self.camera.latest()
        kind = self.kinds[min(int((t - self.start) / (self.end - self.start) * len(self.kinds)), len(self.kinds) - 1)]
        frame = self.camera.latest()
        if kind == "none":
            return None
        if kind == "shape":
            return replace(frame, image=frame.image[:, :-8])
        if kind == "dtype":
            return replace(frame, image=frame.image.astype(np.float32))
        if kind == "black":
            return replace(frame, image=np.zeros_like(frame.image))
        if kind == "raise":
            raise RuntimeError("framegrabber gone")
        if self._stale is None:
            self._stale = frame
        return self._stale


def _run_with_faults(name: str, start: float, end: float, kinds: tuple[str, ...], duration: float = 20.0) -> list:
    """Run the paper scene with camera ``name`` faulty in [start, end); one record per control cycle."""
    records = []

    def cameras(camera_name: str, camera: FrameSource) -> FrameSource:
        return Faulty(camera, start, end, kinds) if camera_name == name else camera

    def on_cycle(pipeline, world) -> None:
        status = pipeline.bearings.inner.status
        records.append(
            {"t": world.t, "v": world.v, "xy": (world.pose.x, world.pose.y), "yaw": world.pose.yaw,
             "status": status, "holding": pipeline.holding, "ok": pipeline.estimate.ok,
             "command": pipeline.output.command}
        )  # fmt: skip

    run_headless(PAPER, duration=duration, progress=False, observations="vision", cameras=cameras, on_cycle=on_cycle)
    return records


def test_bad_mobile_frames_hold_the_robot_and_it_reacquires() -> None:
    kinds = ("none", "shape", "dtype", "black", "raise", "stale")
    start, end = 1.0, 4.0  # the robot drives to its first vantage point meanwhile
    records = _run_with_faults("mobile", start, end, kinds, duration=9.0)
    before = [r for r in records if start - 0.3 <= r["t"] < start]  # a new track is confirmed by its third fix
    assert all(r["ok"] for r in before) and max(abs(r["v"]) for r in before) > 0.1  # tracking and driving
    during = [r for r in records if start <= r["t"] < end]
    reasons = " | ".join(r["status"].reason for r in during)
    for words in ("mobile camera delivers no frames", "mobile frame has shape (360, 1432, 3)", "dtype float32",
                  "mobile frame is all black", "mobile camera failed: RuntimeError: framegrabber gone",
                  "mobile camera: no new frame for 3 steps", "holding"):  # fmt: skip
        assert words in reasons
    assert all(r["status"].mobile is None and r["status"].stationary is None for r in during[:24])
    assert all(not r["status"].mobile_ok for r in during[:24])
    # holds still: the base has braked within a second and does not creep
    settled = [r for r in during if start + 1.0 <= r["t"] < 3.5]
    assert all(r["holding"] for r in settled) and len(settled) >= 14
    assert max(abs(r["v"]) for r in settled) < 1e-6 and max(abs(r["command"].v) for r in settled) < 1e-6
    assert math.dist(settled[0]["xy"], settled[-1]["xy"]) < 1e-3
    # a repeated frame carries nothing new (no mobile bearing) but is only a dead camera from the third repeat on
    stale = [r for r in during if r["t"] >= 3.5]
    assert all(r["status"].mobile is None for r in stale[1:])
    assert "mobile camera repeated its last frame" in reasons and stale[-1]["holding"]
    # the frames come back: reacquired by a full search, bearings and driving again
    after = [r for r in records if r["t"] >= end]
    found = next(i for i, r in enumerate(after) if r["status"].mobile is not None)
    assert after[found]["t"] < end + 1.0
    # (the first two repeats of a stale frame still count as frames, so the full search may already succeed on one)
    assert any(r["status"].reason.startswith("reacquired") for r in during + after[: found + 1])
    assert after[found]["status"].acquisitions == 2
    assert any(r["ok"] for r in after[found:]) and max(abs(r["v"]) for r in after) > 0.05
    lost = [r["status"].state for r in during]
    assert TrackState.LOST in lost and "lost after 5 steps" in reasons


def test_vanishing_stationary_camera_holds_the_robot_until_it_returns() -> None:
    start, end = 14.0, 16.5  # the robot is driving after the walking person (who is hidden from it at 8-12.5 s)
    records = _run_with_faults("stationary", start, end, ("none",), duration=19.0)
    during = [r for r in records if start <= r["t"] < end]
    assert all("stationary camera delivers no frames" in r["status"].reason for r in during)
    assert all(r["holding"] and r["status"].stationary is None and not r["status"].stationary_ok for r in during)
    settled = [r for r in during if r["t"] >= start + 1.0]
    assert max(abs(r["v"]) for r in settled) < 1e-6 and math.dist(settled[0]["xy"], settled[-1]["xy"]) < 1e-3
    # the console still has the last good stationary view to show
    assert during[-1]["status"].stationary_frame is not None and during[-1]["status"].stationary_frame.stamp < start
    after = [r for r in records if r["t"] >= end]
    first = next(r for r in after if r["ok"])
    assert first["t"] < end + 1.0 and first["status"].stationary_source in ("motion", "tracking")
    assert max(abs(r["v"]) for r in after) > 0.05


def test_status_holds_what_the_console_draws() -> None:
    world = SimWorld(PAPER)
    vision, _, _ = simulated_vision(world, seed=1)
    for _ in range(10):
        stationary, mobile = vision.step(world.pose, world.t)
        for _ in range(5):
            world.step(0.02)
    status = vision.status
    assert status.state is TrackState.TRACK and status.reason.startswith("tracking")
    assert status.stationary is stationary and status.mobile is mobile and status.acquisitions == 1
    assert status.stationary_frame.image.shape == status.mobile_frame.image.shape == (360, 1440, 3)
    assert status.stationary_source == "motion" and len(status.detection) == 4
    _, _, w, h = status.search_area
    # The 200x150 tracking area, cut to the columns where the person on the stationary ray can appear.
    assert w <= 200 and h == 150 and status.best_window[2:] == (50, 50) and "along the stationary ray" in status.reason
    assert status.score_map.shape == (101, w - 49) and status.score_map.max() == pytest.approx(status.best_score)
    assert mobile.origin == (world.pose.x, world.pose.y) and stationary.origin == PAPER.camera.position
    subject = world.subject_position()
    for b in (stationary, mobile):
        assert abs(wrap_angle(b.bearing - bearing(b.origin, subject))) < math.radians(0.5)


def test_donut_cameras_give_the_same_bearings() -> None:
    """Raw donut frames are unwarped by the stage; headings still come out right, and the status shows cylinders."""
    donut = DonutGeometry(image_width=900, image_height=900, cx=449.5, cy=449.5, r_inner=235.0, r_outer=445.0)
    calibration = PanoramaCalibration(theta0=0.3, direction=-1, donut=donut)
    world = SimWorld(PAPER)
    vision, _, mobile_camera = simulated_vision(world, seed=2, calibration=calibration)
    assert mobile_camera.latest().image.shape == (900, 900, 3)
    errors = []
    for _ in range(10):
        stationary, mobile = vision.step(world.pose, world.t)
        subject = world.subject_position()
        for b in (stationary, mobile):
            errors.append(abs(math.degrees(wrap_angle(b.bearing - bearing(b.origin, subject)))))
        for _ in range(5):
            world.step(0.02)
    assert max(errors) < 0.5
    assert vision.status.mobile_frame.image.shape == (360, 1440, 3)


def test_vision_bearings_is_a_bearing_source_for_any_frame_source() -> None:
    """Anything with latest() will do (the OpenCV camera has the same method); a source that never delivers is
    reported, not raised."""

    class Nothing:
        def latest(self) -> Frame | None:
            return None

    vision = VisionBearings(PAPER, Nothing(), Nothing())
    world = SimWorld(PAPER)
    assert vision.step(world.pose, 0.0) == (None, None)
    assert "stationary camera delivers no frames" in vision.status.reason
    assert "mobile camera delivers no frames" in vision.status.reason
    assert vision.status.state is TrackState.ACQUIRE
