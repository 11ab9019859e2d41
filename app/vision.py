"""Bearings from real pixels: two panoramic frame sources, the correspondence stage, world bearings (paper §3, §8.1).

:class:`VisionBearings` is a ``BearingSource`` (see :mod:`app.pipeline`): each :meth:`VisionBearings.step` takes the
latest frame of each camera, runs the core stage :class:`core.correspondence.Correspondence` on them (the vision
algorithm lives there), turns the camera-frame headings into world bearings and returns them as
:class:`core.messages.Bearing` messages. What it saw is kept in a :class:`VisionStatus` for the console.

What it adds is about frame *sources*, not images: a source that raises, returns nothing, or returns the same frame
over and over (a grabber that died) gives no bearing for that camera and a one-line reason, and while a camera is
down no bearing at all is reported, so the pipeline holds the robot. It also hands the core stage the cameras' poses
and the map (a :class:`core.sight.Sight`), so that the mobile search is cut to the stationary ray.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np

from core.correspondence import (
    DEFAULT_CONFIG,
    MOTION_LEARNING_RATE,
    Correspondence,
    CorrespondenceConfig,
    CorrespondenceResult,
    Event,
    ExposureNormalisedMotion,
    TrackState,
)
from core.estimator import TrackerConfig
from core.frames import Frame
from core.messages import Bearing, Pose2D
from core.motion import MotionDetector
from core.panorama import PanoramaCalibration, world_bearing
from core.scene import Scene
from core.sight import Sight

if TYPE_CHECKING:
    from drivers.sim.panoramic import Lighting, SimPanoramicCamera
    from drivers.sim.world import SimWorld

CAMERAS = ("stationary", "mobile")


class FrameSource(Protocol):
    """A camera as the vision stage sees it: the latest frame, or None when there is none (yet, or any more).

    ``drivers.camera_opencv.OpenCVCamera`` and ``drivers.sim.panoramic.SimPanoramicCamera`` both satisfy it.
    """

    def latest(self) -> Frame | None: ...


@dataclass(frozen=True, slots=True, eq=False)
class VisionStatus:
    """What the vision stage saw in its latest step, for the console and the metrics.

    ``state`` is the mobile search's :class:`TrackState` and ``reason`` one line saying what happened (frame
    problems first). Per camera: ``*_frame`` the latest usable frame as a **cylinder** image (donuts unwarped; it may
    be from an earlier step when this step's frame was bad), ``*_ok`` whether this step's frame was usable,
    ``*_heading`` the camera-frame heading (rad) and ``stationary``/``mobile`` the world bearing produced (None when
    none was). Boxes are (x, y, w, h) px in the cylinder; x in [0, W), x + w may pass W (the seam).
    ``detection`` is the stationary detection box (the motion blob's bounding box, or the tracked window when the
    person stood still), ``stationary_source`` how it was found ("motion", "tracking" or ""). For the mobile camera:
    ``search_area`` the area searched, ``best_window`` the best window found (also when it scored too low),
    ``best_score`` its score, ``score_map`` (ny, nx) float32 the match distribution over ``search_area``'s window
    positions. ``acquisitions`` counts successful full searches (acquired or reacquired) since start; ``result`` is
    the core stage's last :class:`CorrespondenceResult`.
    """

    stamp: float = 0.0
    state: TrackState = TrackState.ACQUIRE
    reason: str = "no step yet"
    stationary_frame: Frame | None = field(default=None, repr=False)
    mobile_frame: Frame | None = field(default=None, repr=False)
    stationary_ok: bool = False
    mobile_ok: bool = False
    detection: tuple[int, int, int, int] | None = None
    stationary_source: str = ""
    search_area: tuple[int, int, int, int] | None = None
    best_window: tuple[int, int, int, int] | None = None
    best_score: float | None = None
    score_map: np.ndarray | None = field(default=None, repr=False)
    stationary_heading: float | None = None
    mobile_heading: float | None = None
    stationary: Bearing | None = None
    mobile: Bearing | None = None
    acquisitions: int = 0
    result: CorrespondenceResult | None = field(default=None, repr=False)


class VisionBearings:
    """A ``BearingSource`` from two panoramic cameras: frame sources → the core correspondence stage → world bearings.

    ``scene`` gives the stationary camera's position and mount yaw, the person's radius and the map. ``stationary``/
    ``mobile`` are the frame sources, ``*_calibration`` their calibrations (a donut calibration means raw donut
    frames). ``config`` parameterises the correspondence (default: ``DEFAULT_CONFIG`` scaled to the mobile cylinder's
    width); ``motion`` replaces the exposure-normalised MOG2 detector; ``stale_after`` is how many steps in a row the
    same frame (same ``seq``) may come back before its camera counts as gone; ``heading_sigma`` (rad) is the heading
    noise the ray constraint allows for. ``occupied`` (bool (ny, nx)) is the map the stationary ray is cut on: whoever
    edits the map sets it.
    """

    def __init__(
        self,
        scene: Scene,
        stationary: FrameSource,
        mobile: FrameSource,
        *,
        stationary_calibration: PanoramaCalibration = PanoramaCalibration(),
        mobile_calibration: PanoramaCalibration = PanoramaCalibration(),
        config: CorrespondenceConfig | None = None,
        motion: MotionDetector | None = None,
        stale_after: int = 3,
        heading_sigma: float = TrackerConfig().heading_sigma,
    ) -> None:
        self.scene = scene
        self._sources = {"stationary": stationary, "mobile": mobile}
        self._calibrations = {"stationary": stationary_calibration, "mobile": mobile_calibration}
        if config is None:
            # The paper's 50x50 windows and 200x150 area are for a 1440-column cylinder; keep the same angles.
            config = DEFAULT_CONFIG.scaled_to(replace(mobile_calibration, donut=None))
        if motion is None:
            motion = ExposureNormalisedMotion(learning_rate=MOTION_LEARNING_RATE, spec=config.spec)
        self.correspondence = Correspondence(stationary_calibration, mobile_calibration, config, motion)
        self.config = config
        self.heading_sigma = heading_sigma
        self.occupied = scene.obstacle_mask()
        self._stale_after = stale_after
        self._last_seq: dict[str, int | None] = dict.fromkeys(CAMERAS)
        self._repeats = dict.fromkeys(CAMERAS, 0)
        self._frames: dict[str, Frame | None] = dict.fromkeys(CAMERAS)
        self._acquisitions = 0
        self.status = VisionStatus()

    @property
    def frames_ok(self) -> tuple[bool, bool]:
        """(stationary, mobile): whether the latest step had a new, usable frame of each camera (the console's
        health gauges; ``app.health.CameraFreshness``)."""
        return self.status.stationary_ok, self.status.mobile_ok

    def learn_background(self, frames: list[Frame]) -> None:
        """Feed stationary frames of the empty room to the motion detector (as the stationary camera would idle).

        Without it MOG2 learns whoever stands in view at start-up as background and reports a ghost where they were.
        """
        for frame in frames:
            self.correspondence.learn_background(frame)

    def step(self, robot_pose: Pose2D, now: float) -> tuple[Bearing | None, Bearing | None]:
        """This step's (stationary, mobile) world bearings at ``now`` (s), each None when that camera has no fix.

        The mobile bearing's origin is the robot's reported position and its bearing the reported yaw plus the
        camera-frame heading; the stationary one's is the scene's camera position and mount yaw. The mobile bearing
        is None while the track is LOST; both are None while either camera gives no usable frame.
        """
        frames: dict[str, Frame | None] = {}
        problems: list[str] = []
        down = False
        for name in CAMERAS:
            frame, problem, failed = self._read(name)
            frames[name] = frame
            down |= failed
            if problem is not None:
                problems.append(problem)
        cam = self.scene.camera
        sight = Sight(Pose2D(cam.position[0], cam.position[1], cam.yaw), robot_pose, self.scene.grid, self.occupied,
                      self.scene.subject.radius, self.heading_sigma)
        result = self.correspondence.step(frames["stationary"], frames["mobile"], now, sight)
        for name, frame in frames.items():
            if frame is None:
                continue
            if name in result.cylinders:
                # Kept as a cylinder (donuts unwarped), the image the console draws on.
                self._frames[name] = replace(frame, image=result.cylinders[name])
            else:
                down = True  # the core stage refused the image (shape, type, all black): the camera is not usable
        if result.event in (Event.ACQUIRED, Event.REACQUIRED):
            self._acquisitions += 1
        # The core stage says "<camera> frame missing" for the frames withheld above; the problems say why.
        notes = [n for n in result.reason.split("; ") if n and not (n.endswith("frame missing") and problems)]

        stationary = mobile = None
        if result.stationary is not None:
            heading = result.stationary.heading_rad
            stationary = Bearing("stationary", cam.position, world_bearing(cam.yaw, heading), now,
                                 result.stationary.score)
        if result.mobile is not None:
            bearing = world_bearing(robot_pose.yaw, result.mobile.heading_rad)
            mobile = Bearing("mobile", (robot_pose.x, robot_pose.y), bearing, now, result.mobile.score)
        if down and (stationary is not None or mobile is not None):
            # A camera is down: report no target at all, so the pipeline holds the robot still (one bearing alone
            # means "hidden from the other camera", and the robot would go on looking for the target).
            stationary = mobile = None
            problems.append("holding: no bearings while a camera is down")
        self.status = self._status(result, problems + notes, stationary, mobile)
        return stationary, mobile

    # ---- helpers

    def _status(
        self, result: CorrespondenceResult, notes: list[str], stationary: Bearing | None, mobile: Bearing | None
    ) -> VisionStatus:
        found = result.search
        W = self._calibrations["mobile"].width
        return VisionStatus(
            stamp=result.stamp,
            state=result.state,
            reason="; ".join(notes),
            stationary_frame=self._frames["stationary"],
            mobile_frame=self._frames["mobile"],
            stationary_ok="stationary" in result.cylinders,
            mobile_ok="mobile" in result.cylinders,
            detection=result.stationary.window if result.stationary is not None else None,
            stationary_source=result.stationary_source.value,
            search_area=None if found is None else found.area.pixel_rect(found.window, W),
            best_window=None if found is None else (found.x, found.y) + found.window,
            best_score=None if found is None else found.score,
            score_map=None if found is None else found.scores,
            stationary_heading=result.stationary.heading_rad if result.stationary is not None else None,
            mobile_heading=result.mobile.heading_rad if result.mobile is not None else None,
            stationary=stationary,
            mobile=mobile,
            acquisitions=self._acquisitions,
            result=result,
        )

    def _read(self, name: str) -> tuple[Frame | None, str | None, bool]:
        """The latest frame of camera ``name``, or None and a one-line reason.

        The flag says whether the camera counts as down (everything but a frame repeated fewer than ``stale_after``
        times, which only carries nothing new: an old mobile frame with a new robot pose would give a wrong bearing).
        """
        try:
            frame = self._sources[name].latest()
        except Exception as exc:  # a driver failing must not take the control loop down with it
            return None, f"{name} camera failed: {type(exc).__name__}: {exc}", True
        if frame is None:
            return None, f"{name} camera delivers no frames", True
        if not isinstance(frame, Frame):
            return None, f"{name} camera delivered a {type(frame).__name__}, not a Frame", True
        if frame.seq == self._last_seq[name]:
            self._repeats[name] += 1
            if self._repeats[name] >= self._stale_after:
                return None, f"{name} camera: no new frame for {self._repeats[name]} steps", True
            return None, f"{name} camera repeated its last frame", False
        self._last_seq[name], self._repeats[name] = frame.seq, 0
        return frame, None, False


#: Empty-room frames a simulated stationary camera learns its background from before a run (5 s at 10 Hz).
BACKGROUND_FRAMES = 50


def simulated_vision(
    world: SimWorld,
    seed: int,
    lighting: Lighting | None = None,
    calibration: PanoramaCalibration = PanoramaCalibration(),
    cameras: Callable[[str, FrameSource], FrameSource] | None = None,
) -> tuple[VisionBearings, SimPanoramicCamera, SimPanoramicCamera]:
    """Rendered cameras on a simulated ``world`` and the vision stage on them, with the stationary background learnt.

    The one set-up of simulated vision, for the headless runner and the console alike. Both cameras share one
    renderer (one room, one light); each draws its own sensor noise from a generator seeded by ``seed``.
    ``lighting`` defaults to the renderer's drifting light. ``cameras`` optionally wraps each camera (called with its
    name and the camera: tests feed bad frames or make a camera vanish). Returns the stage and the (stationary,
    mobile) rendered cameras.
    """
    from drivers.sim.panoramic import Lighting, PanoramaRenderer, SimPanoramicCamera

    scene = world.scene
    renderer = PanoramaRenderer(scene, calibration, lighting=lighting or Lighting(), seed=seed)
    stationary = SimPanoramicCamera.stationary(world, renderer, np.random.default_rng([seed, 1]))
    mobile = SimPanoramicCamera.mobile(world, renderer, np.random.default_rng([seed, 2]))
    wrap = cameras if cameras is not None else (lambda name, camera: camera)
    vision = VisionBearings(
        scene,
        wrap("stationary", stationary),
        wrap("mobile", mobile),
        stationary_calibration=calibration,
        mobile_calibration=calibration,
    )
    # The stationary camera idles in the empty room before the person walks in (at times before the run's t = 0).
    stationary.subject_visible = False
    dt = 1.0 / scene.planner.control_rate_hz
    vision.learn_background([stationary.render((k - BACKGROUND_FRAMES) * dt) for k in range(BACKGROUND_FRAMES)])
    stationary.subject_visible = True
    return vision, stationary, mobile
