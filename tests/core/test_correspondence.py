"""The correspondence stage: ACQUIRE → TRACK → LOST → reacquire, headings, and bad frames that never raise."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from core.correspondence import Correspondence, CorrespondenceConfig, StationarySource, TrackState
from core.frames import Frame
from core.motion import Blob, MotionDetector
from core.panorama import DonutGeometry, PanoramaCalibration, wrap_angle

H, W = 120, 360
WARMUP = 60  # background frames for MOG2 (see test_motion)
STATIONARY = PanoramaCalibration(width=W, height=H, theta0=0.0, direction=1)
MOBILE = PanoramaCalibration(width=W, height=H, theta0=1.0, direction=-1)
SHIRT, TROUSERS = (190, 50, 45), (40, 60, 170)


def _background(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    coarse = rng.integers(70, 170, (H // 10, W // 10, 3)).astype(np.uint8)
    texture = np.repeat(np.repeat(coarse, 10, axis=0), 10, axis=1)
    return (0.6 * texture.mean(axis=2, keepdims=True) + 0.4 * texture).astype(np.uint8)


class Room:
    """Both cameras' views: textured backgrounds with sensor noise and a 40×60 two-colour person."""

    def __init__(self) -> None:
        self.rng = np.random.default_rng(7)
        self.backgrounds = {"stationary": _background(8), "mobile": _background(9)}

    def view(self, camera: str, x: int | None, y: int = 30) -> np.ndarray:
        background = self.backgrounds[camera]
        frame = np.clip(background + self.rng.normal(0, 2, background.shape), 0, 255).astype(np.uint8)
        if x is not None:
            columns = np.arange(x, x + 40) % W
            frame[y : y + 30][:, columns] = SHIRT
            frame[y + 30 : y + 60][:, columns] = TROUSERS
        return frame


def _warm_up(stage: Correspondence, room: Room) -> None:
    for _ in range(WARMUP):
        result = stage.step(room.view("stationary", None), room.view("mobile", 200))
        assert result.state is TrackState.ACQUIRE and result.mobile is None
    assert "no motion blob" in result.reason and "no colour model" in result.reason


def _column_error(column: float, expected: float) -> float:
    return abs((column - expected + W / 2) % W - W / 2)


def test_acquire_track_lose_reacquire() -> None:
    room = Room()
    stage = Correspondence(STATIONARY, MOBILE, CorrespondenceConfig(min_score=0.6, lost_after=4))
    _warm_up(stage, room)
    xs = iter(range(20, 400, 4))  # the person keeps walking in the stationary view

    def step(mobile_x: int | None):
        return stage.step(room.view("stationary", next(xs)), room.view("mobile", mobile_x), now=1.5)

    first = step(200)
    assert first.state is TrackState.TRACK and first.reason.startswith("acquired") and first.has_fix
    assert first.search.area.nx == W  # acquisition searches the whole ring
    for k in range(1, 6):
        result = step(200 + 3 * k)
        assert result.state is TrackState.TRACK and result.reason.startswith("tracking")
        assert result.search.area.nx == 151  # 200-px area, 50-px windows
        assert _column_error(result.mobile.column, 200 + 3 * k + 19.5) <= 6
        expected = MOBILE.column_to_heading(200 + 3 * k + 19.5)
        assert abs(wrap_angle(result.mobile.heading_rad - expected)) <= 6 * MOBILE.rad_per_column
        assert result.mobile.score >= 0.79  # a 50-px window over a 40-px person: 40/50 of it
        # the stationary heading, refined inside the blob, is the centroid of a clean rectangular blob
        blob_column = result.blob.centroid[0]
        assert result.stationary.heading_rad == pytest.approx(STATIONARY.column_to_heading(blob_column))
        assert result.stamp == 1.5

    for k in range(1, 4):  # the person leaves the mobile view
        result = step(None)
        assert result.state is TrackState.TRACK and result.mobile is None and f"weak track {k}/4" in result.reason
    result = step(None)
    assert result.state is TrackState.LOST and result.reason.startswith("lost after 4")
    result = step(None)
    assert result.state is TrackState.LOST and result.search.area.nx == W  # keeps looking everywhere

    back = step(335)  # reappears across the seam
    assert back.state is TrackState.TRACK and back.reason.startswith("reacquired")
    assert _column_error(back.mobile.column, 335 + 19.5) <= 6


@pytest.mark.parametrize(
    "frame, words",
    [
        (None, "mobile frame missing"),
        ([[1, 2, 3]], "mobile frame is a list"),
        (np.zeros((H, W), np.uint8), "shape"),
        (np.zeros((H, W + 1, 3), np.uint8), "shape"),
        (np.full((H, W, 3), 100.0, np.float32), "dtype float32"),
        (np.zeros((H, W, 3), np.uint8), "all black"),
    ],
)
def test_bad_mobile_frames_give_a_reason(frame: object, words: str) -> None:
    room = Room()
    stage = Correspondence(STATIONARY, MOBILE, CorrespondenceConfig(lost_after=2))
    _warm_up(stage, room)
    assert stage.step(room.view("stationary", 20), room.view("mobile", 200)).state is TrackState.TRACK
    results = [stage.step(room.view("stationary", 24 + 4 * k), frame) for k in range(2)]
    assert all(words in result.reason and result.mobile is None for result in results)
    assert results[0].stationary is not None  # the stationary camera still sees the person
    assert [r.state for r in results] == [TrackState.TRACK, TrackState.LOST]  # a bad frame is a miss


@pytest.mark.parametrize("frame", [None, np.zeros((H, W, 3), np.uint8), np.zeros((H, W, 3), np.int32)])
def test_bad_stationary_frames_give_a_reason(frame: object) -> None:
    stage = Correspondence(STATIONARY, MOBILE)
    result = stage.step(frame, Room().view("mobile", 100))
    assert result.state is TrackState.ACQUIRE and result.stationary is None and result.reason.startswith("stationary")


def test_frames_and_donut_input() -> None:
    """The mobile camera delivers raw donut images; the heading comes from the donut azimuth of the person."""
    donut = DonutGeometry(image_width=301, image_height=301, cx=150.0, cy=150.0, r_inner=30.0, r_outer=140.0)
    mobile = PanoramaCalibration(width=W, height=H, theta0=0.5, direction=-1, donut=donut)
    stage = Correspondence(STATIONARY, mobile)
    room = Room()

    def donut_view(azimuth_deg: float) -> np.ndarray:
        image = np.full(mobile.source_shape, 120, np.uint8)
        # a person 40 columns (40°) wide: shirt on the outer half of the ring, trousers on the inner half
        for colour, radius in ((SHIRT, 110), (TROUSERS, 65)):
            cv2.ellipse(image, (150, 150), (radius, radius), 0, azimuth_deg - 20, azimuth_deg + 20, colour, 40)
        return image

    for seq in range(WARMUP):
        still = Frame(room.view("stationary", None), seq * 0.1, "stationary", seq)
        stage.step(still, Frame(donut_view(80.0), seq * 0.1, "mobile", seq))
    result = stage.step(room.view("stationary", 50), Frame(donut_view(80.0), 0.0, "mobile", 0))
    assert result.state is TrackState.TRACK, result.reason
    expected = wrap_angle(0.5 - math.radians(80.0))  # theta0 + s·azimuth
    assert abs(wrap_angle(result.mobile.heading_rad - expected)) <= math.radians(6)
    wrong = stage.step(room.view("stationary", 54), room.view("mobile", 100))  # a cylinder where a donut is due
    assert "mobile frame has shape" in wrong.reason


def test_window_must_fit() -> None:
    with pytest.raises(ValueError):
        Correspondence(STATIONARY, PanoramaCalibration(width=40, height=30))


def test_window_sizes_scale_with_the_cylinder_resolution():
    from core.correspondence import CorrespondenceConfig
    from core.panorama import PanoramaCalibration

    base = CorrespondenceConfig()
    assert base.scaled_to(PanoramaCalibration(width=1440, height=360)) == base
    half = base.scaled_to(PanoramaCalibration(width=720, height=180))
    assert half.window == (25, 25) and half.search_area == (100, 75)
    double = base.scaled_to(PanoramaCalibration(width=2880, height=720))
    assert double.window == (100, 100) and double.search_area == (400, 300)
    tiny = base.scaled_to(PanoramaCalibration(width=160, height=40))
    assert tiny.window == (8, 8) and tiny.search_area == (22, 17)


def test_the_stationary_ray_keeps_a_distractor_of_the_persons_colour_out_of_the_mobile_search() -> None:
    """The mobile view has the person at column 200 and a wider look-alike at column 20, which a full search prefers;
    with the cameras' poses and the map, only the columns the stationary ray can appear in are searched."""
    from core.grid import GridSpec
    from core.messages import Pose2D
    from core.sight import Sight

    room = Room()
    x_stationary = 100
    heading = float(STATIONARY.column_to_heading(x_stationary + 20 + 19.5))  # where the blob will be
    u = np.array([math.cos(heading), math.sin(heading)])
    camera = np.array([1.0, 1.0])
    person, robot = camera + 3.0 * u, camera + 5.0 * u
    grid = GridSpec((60, 60), 0.2, origin=(-6.0, -6.0))
    occupied = np.zeros(grid.shape, dtype=bool)
    ix, iy = grid.world_to_cell(camera + 4.0 * u)
    occupied[iy - 1 : iy + 2, ix - 1 : ix + 2] = True  # the ray's free part ends before the robot
    to_person = math.atan2(*(person - robot)[::-1])
    yaw = to_person - float(MOBILE.column_to_heading(200 + 19.5))
    sight = Sight(Pose2D(1.0, 1.0, 0.0), Pose2D(robot[0], robot[1], yaw), grid, occupied, 0.25, math.radians(1.0))

    def mobile_view() -> np.ndarray:
        frame = room.view("mobile", 200)
        frame[30:60, 20:70] = SHIRT  # the look-alike fills a whole window
        frame[60:90, 20:70] = TROUSERS
        return frame

    results = {}
    for name, given in (("without", None), ("with", sight)):
        stage = Correspondence(STATIONARY, MOBILE, CorrespondenceConfig(min_score=0.6))
        _warm_up(stage, room)
        results[name] = stage.step(room.view("stationary", x_stationary + 20), mobile_view(), 0.0, given)
    assert results["without"].mobile is not None and _column_error(results["without"].mobile.column, 44.5) <= 6
    best = results["with"].mobile
    assert best is not None and _column_error(best.column, 219.5) <= 6
    assert results["with"].search.area.nx < 90 and "along the stationary ray" in results["with"].reason


class _Quietable(MotionDetector):
    """A real motion detector that can be told to report no blob: a person who stood still long enough for the
    background to absorb them."""

    quiet = False

    def step(self, image: np.ndarray) -> Blob | None:
        blob = super().step(image)
        return None if self.quiet else blob


def test_the_mobile_ray_keeps_a_distractor_of_the_persons_colour_out_of_the_stationary_search() -> None:
    """The other way round: the stationary camera lost a still person (no blob, and they stand outside its tracking
    area); the mobile camera tracks them. A wider look-alike in the stationary view, which a whole-ring search
    prefers, is never matched: only the columns the free part of the mobile ray can appear in are searched."""
    from core.grid import GridSpec
    from core.messages import Pose2D
    from core.sight import Sight
    from core.window_search import full_area, search_image

    room = Room()
    x_person, x_distractor = 150, 240  # stationary columns; the person was first seen at 0
    heading = float(STATIONARY.column_to_heading(x_person + 19.5))
    u = np.array([math.cos(heading), math.sin(heading)])
    v = np.array([u[1], -u[0]])  # u turned clockwise
    camera = np.array([1.0, 1.0])
    person = camera + 3.0 * u
    robot = person + 2.0 * v
    grid = GridSpec((80, 80), 0.2, origin=(-8.0, -8.0))
    occupied = np.zeros(grid.shape, dtype=bool)
    ix, iy = grid.world_to_cell(person - 0.6 * v)
    occupied[iy - 1 : iy + 2, ix - 1 : ix + 2] = True  # the mobile ray's free part ends just past the person
    yaw = math.atan2(*(person - robot)[::-1]) - float(MOBILE.column_to_heading(200 + 19.5))
    sight = Sight(Pose2D(1.0, 1.0, 0.0), Pose2D(robot[0], robot[1], yaw), grid, occupied, 0.25, math.radians(1.0))

    def stationary_view() -> np.ndarray:
        frame = room.view("stationary", x_person)
        # Farther now, the person is 30 px wide (their 40-px window scores 0.75); the look-alike fills it (1.0).
        frame[:, x_person + 30 : x_person + 40] = room.backgrounds["stationary"][:, x_person + 30 : x_person + 40]
        frame[30:60, x_distractor : x_distractor + 50] = SHIRT
        frame[60:90, x_distractor : x_distractor + 50] = TROUSERS
        return frame

    motion = _Quietable()
    stage = Correspondence(STATIONARY, MOBILE, CorrespondenceConfig(min_score=0.6), motion)
    _warm_up(stage, room)
    first = stage.step(room.view("stationary", 0), room.view("mobile", 200), 0.0, None)
    assert first.stationary_source is StationarySource.MOTION and first.mobile is not None
    motion.quiet = True
    # The threat is real: searched over the whole ring, the stationary view's best window is the look-alike.
    window = first.stationary.window[2:]
    whole = search_image(stationary_view(), first.blob.counts, window, full_area(W, H, window))
    assert _column_error(whole.x + window[0] / 2, x_distractor + 25) <= 15
    for k in range(1, 11):
        result = stage.step(stationary_view(), room.view("mobile", 200), 0.1 * k, sight)
        assert result.mobile is not None and result.stationary is not None, result.reason
        assert _column_error(result.stationary.column, x_person + 14.5) <= 6, result.reason
        if k == 1:
            assert result.stationary_source is StationarySource.MOBILE_RAY and "along the mobile ray" in result.reason
    # Without the mobile ray the stationary camera has no heading (nothing searches the ring for it).
    blind = Correspondence(STATIONARY, MOBILE, CorrespondenceConfig(min_score=0.6), quiet := _Quietable())
    _warm_up(blind, room)
    blind.step(room.view("stationary", 0), room.view("mobile", 200), 0.0, None)
    quiet.quiet = True
    assert blind.step(stationary_view(), room.view("mobile", 200), 0.1, None).stationary is None
