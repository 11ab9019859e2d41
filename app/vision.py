"""Bearings from real pixels: two panoramic frame sources, the correspondence stage, world bearings (paper §3, §8.1).

:class:`VisionBearings` is a ``BearingSource`` (see :mod:`app.pipeline`): each :meth:`VisionBearings.step` takes the
latest frame of each camera, runs :class:`core.correspondence.Correspondence` on them, turns the camera-frame headings
into world bearings and returns them as :class:`core.messages.Bearing` messages. What it saw is kept in a
:class:`VisionStatus` for the console.

Around the core stage it adds four things, each because the closed loop needs it:

- **Frame checks.** A source that raises, returns nothing, returns the same frame over and over (a grabber that
  died), or returns a wrong-shaped, wrong-typed or black image gives no bearing for that camera and a one-line reason;
  nothing raises. Donut images are unwarped here once, so the status holds the cylinder images the console draws on.
- **Exposure normalisation before motion detection.** MOG2 follows a pixel's mean at 1/history per frame, far too
  slowly for a room whose light drifts (a 20 % dimming would turn the whole image into "motion"). The stationary frame
  is scaled so that its mean grey level stays at that of the first frame (:class:`ExposureNormalisedMotion`); a
  uniform scale leaves the rg chromaticity, and so the model histogram, unchanged.
- **Stationary tracking when the person stands still.** MOG2 absorbs a motionless person into the background in a few
  seconds, and a person who stops walking is still there. When there is no motion blob, the last blob's colour model
  is searched for around the last stationary position (a 200×150 tracking search, as in the mobile camera).
- **Heading refinement inside the best window.** A 50×50 window over a person narrower than it scores the same
  wherever the person sits inside it, and ties go to the leftmost window, so the window centre is biased by up to
  half the spare width (±5 px = ±1.25° for a 40-px person; more for a far one). The heading is instead taken from
  the back-projection of the model histogram (see :func:`refine_column`): the weighted centroid of the contiguous
  run of model-coloured columns through the window, in the window's rows.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Callable, Protocol

import cv2
import numpy as np

from core.correspondence import Correspondence, CorrespondenceConfig, CorrespondenceResult, TrackState
from core.frames import Frame
from core.histogram import DARK, DEFAULT_SPEC, RgSpec, counts_from_bins, normalise, rg_bins
from core.messages import Bearing, Pose2D
from core.motion import Blob, MotionDetector
from core.panorama import PanoramaCalibration, Unwarper, world_bearing
from core.scene import Scene
from core.window_search import search, tracking_area

if TYPE_CHECKING:
    from drivers.sim.panoramic import Lighting, SimPanoramicCamera
    from drivers.sim.world import SimWorld

CAMERAS = ("stationary", "mobile")


class FrameSource(Protocol):
    """A camera as the vision stage sees it: the latest frame, or None when there is none (yet, or any more).

    ``drivers.camera_opencv.OpenCVCamera`` and ``drivers.sim.panoramic.SimPanoramicCamera`` both satisfy it.
    """

    def latest(self) -> Frame | None: ...


class ExposureNormalisedMotion(MotionDetector):
    """A :class:`MotionDetector` fed frames rescaled to a constant mean grey level (the first frame's).

    Cancels global illumination and exposure drift, which MOG2 cannot follow; a person covers a few per cent of a
    panorama, so it moves the mean, and hence the scale, by well under one grey level. Same arguments as
    :class:`MotionDetector`.
    """

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self._reference: float | None = None

    def step(self, image: np.ndarray) -> Blob | None:
        """Rescale the (H, W, 3) uint8 RGB frame to the reference mean, then detect as :meth:`MotionDetector.step`."""
        mean = float(image[::4, ::4].mean())  # a 1/16 subsample: the mean to ~0.1 grey level at 1/16 the cost
        if self._reference is None:
            self._reference = mean
        if mean > 0.0 and abs(mean - self._reference) > 1e-6:
            image = cv2.convertScaleAbs(image, alpha=self._reference / mean)
        return super().step(image)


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


#: The stationary tracking window is at least this many px on a side, and its area this much larger (w, h) px than
#: the window: room for a person who walks about 1 m/s at 1 m between two steps at 10 Hz.
_MIN_WINDOW = 8
_TRACK_MARGIN = (150, 100)

#: MOG2's learning rate (per frame) in the stationary camera. A motionless person is absorbed into the background
#: after about 0.1 / rate frames (MOG2's background ratio 0.9), 20 s at 10 Hz; any faster and a person who waits a
#: few seconds before walking off leaves a ghost blob that pulls the detection off them. Exposure normalisation
#: takes care of the light, which is what a faster rate would otherwise be needed for.
MOTION_LEARNING_RATE = 0.0005

#: The stage's defaults: the paper's 50×50 windows and 200×150 tracking area. A window over a person half its width
#: scores about one half (the rest is background), so the acceptance threshold sits below that; a false match on
#: clutter scores far less because the model's shirt and skin bins are rare in a room.
DEFAULT_CONFIG = CorrespondenceConfig(window=(50, 50), search_area=(200, 150), min_score=0.3, lost_after=5)


class VisionBearings:
    """A ``BearingSource`` from two panoramic cameras: stationary motion blob → model → mobile window search.

    ``scene`` gives the stationary camera's position and mount yaw. ``stationary``/``mobile`` are the frame sources,
    ``*_calibration`` their calibrations (a donut calibration means raw donut frames). ``config`` parameterises the
    correspondence (default: ``DEFAULT_CONFIG`` scaled to the mobile cylinder's width); ``motion`` replaces the exposure-normalised MOG2 detector; ``stale_after`` is how many steps in a
    row the same frame (same ``seq``) may come back before its camera counts as gone.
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
    ) -> None:
        self.scene = scene
        self._sources = {"stationary": stationary, "mobile": mobile}
        self._calibrations = {"stationary": stationary_calibration, "mobile": mobile_calibration}
        self._unwarpers = {
            name: Unwarper.build(cal) for name, cal in self._calibrations.items() if cal.donut is not None
        }
        cylinders = {name: replace(cal, donut=None) for name, cal in self._calibrations.items()}
        if config is None:
            # The paper's 50x50 windows and 200x150 area are for a 1440-column cylinder; keep the same angles.
            config = DEFAULT_CONFIG.scaled_to(cylinders["mobile"])
        if motion is None:
            motion = ExposureNormalisedMotion(learning_rate=MOTION_LEARNING_RATE, spec=config.spec)
        self.motion = motion
        self.correspondence = Correspondence(cylinders["stationary"], cylinders["mobile"], config, self.motion)
        self.config = config
        self._stale_after = stale_after
        self._last_seq: dict[str, int | None] = {name: None for name in CAMERAS}
        self._repeats = {name: 0 for name in CAMERAS}
        self._frames: dict[str, Frame | None] = {name: None for name in CAMERAS}
        self._model: np.ndarray | None = None  # the last motion blob's counts, for stationary tracking
        self._stationary_xy: tuple[int, int] | None = None  # top-left of the window on the last stationary fix
        self._stationary_window = config.window  # (w, h) px of the still-person window: the last blob's size
        self._acquisitions = 0
        self.status = VisionStatus()

    def learn_background(self, frames: list[Frame]) -> None:
        """Feed stationary frames of the empty room to the motion detector (as the stationary camera would idle).

        Without it MOG2 learns whoever stands in view at start-up as background and reports a ghost where they were.
        """
        for frame in frames:
            image, problem = self._check("stationary", frame)
            if problem is None:
                self.motion.step(image)

    def step(self, robot_pose: Pose2D, now: float) -> tuple[Bearing | None, Bearing | None]:
        """This step's (stationary, mobile) world bearings at ``now`` (s), each None when that camera has no fix.

        The mobile bearing's origin is the robot's reported position and its bearing the reported yaw plus the
        camera-frame heading; the stationary one's is the scene's camera position and mount yaw. The mobile bearing
        is None while the track is LOST; both are None while either camera gives no usable frame.
        """
        images: dict[str, np.ndarray | None] = {}
        problems: list[str] = []
        down = False
        for name in CAMERAS:
            image, problem, failed = self._read(name)
            images[name] = image
            down |= failed
            if problem is not None:
                problems.append(problem)
        result = self.correspondence.step(images["stationary"], images["mobile"], now)
        if result.reason.startswith(("acquired", "reacquired")):
            self._acquisitions += 1
        # The core stage says "<camera> frame missing" for the frames withheld above; the problems say why.
        notes = [n for n in result.reason.split("; ") if n and not (n.endswith("frame missing") and problems)]

        stationary_heading, detection, source = self._stationary(result, images["stationary"], notes)
        mobile_heading = None
        if result.mobile is not None and images["mobile"] is not None:
            found = result.search
            # _stationary() has just set the model to the one the core stage searched with (this blob's, or the last)
            column = refine_column(images["mobile"], self._model, found.x, found.y, found.window, self.config.spec)
            mobile_heading = float(self._calibrations["mobile"].column_to_heading(column))

        cam = self.scene.camera
        stationary = mobile = None
        if stationary_heading is not None:
            score = result.stationary.score if result.stationary is not None else 0.0
            stationary = Bearing("stationary", cam.position, world_bearing(cam.yaw, stationary_heading), now, score)
        if mobile_heading is not None and result.state is not TrackState.LOST:
            bearing = world_bearing(robot_pose.yaw, mobile_heading)
            mobile = Bearing("mobile", (robot_pose.x, robot_pose.y), bearing, now, result.mobile.score)
        if down and (stationary is not None or mobile is not None):
            # A camera is down: report no target at all, so the pipeline holds the robot still (one bearing alone
            # means "hidden from the other camera", and the robot would go on looking for the target).
            stationary = mobile = None
            problems.append("holding: no bearings while a camera is down")

        found = result.search
        W = self._calibrations["mobile"].width
        self.status = VisionStatus(
            stamp=now,
            state=result.state,
            reason="; ".join(problems + notes),
            stationary_frame=self._frames["stationary"],
            mobile_frame=self._frames["mobile"],
            stationary_ok=images["stationary"] is not None,
            mobile_ok=images["mobile"] is not None,
            detection=detection,
            stationary_source=source,
            search_area=None if found is None else found.area.pixel_rect(found.window, W),
            best_window=None if found is None else (found.x, found.y) + found.window,
            best_score=None if found is None else found.score,
            score_map=None if found is None else found.scores,
            stationary_heading=stationary_heading,
            mobile_heading=mobile_heading,
            stationary=stationary,
            mobile=mobile,
            acquisitions=self._acquisitions,
            result=result,
        )
        return stationary, mobile

    # ---- helpers

    def _stationary(
        self, result: CorrespondenceResult, image: np.ndarray | None, notes: list[str]
    ) -> tuple[float | None, tuple[int, int, int, int] | None, str]:
        """The stationary heading (rad), detection box and how it was found: the motion blob, else tracking."""
        cal = self._calibrations["stationary"]
        if result.blob is not None:
            self._model = result.blob.counts
            x, y, w, h = result.blob.bbox
            # A still person keeps the size they had when they stopped: track them with a window of that size, so a
            # far, narrow person still fills it (a 50-px window over a 17-px person scores under 0.3).
            self._stationary_window = (min(max(w, _MIN_WINDOW), cal.width), min(max(h, _MIN_WINDOW), cal.height))
            w, h = self._stationary_window
            self._stationary_xy = (x % cal.width, min(y, cal.height - h))
            # The blob's centroid is off when the blob is part of the person (a person being absorbed into the
            # background, a ghost merged with them); the colour run through the box is the whole person.
            column = refine_column(image, self._model, x % cal.width, min(y, cal.height - h), (w, h), self.config.spec)
            return float(cal.column_to_heading(column)), result.blob.bbox, "motion"
        if image is None or self._model is None or self._stationary_xy is None:
            return None, None, ""
        w, h = self._stationary_window
        size = (w + _TRACK_MARGIN[0], h + _TRACK_MARGIN[1])
        area = tracking_area(cal.width, cal.height, self._stationary_xy, (w, h), size)
        found = search(rg_bins(image, self.config.spec), self._model, (w, h), area)
        if found.score < self.config.min_score:
            notes.append(f"stationary tracking score {found.score:.2f} is below {self.config.min_score:.2f}")
            return None, None, ""
        self._stationary_xy = (found.x, found.y)
        notes.append(f"stationary camera tracking a still person (score {found.score:.2f})")
        column = refine_column(image, self._model, found.x, found.y, found.window, self.config.spec)
        return float(cal.column_to_heading(column)), (found.x, found.y) + found.window, "tracking"

    def _read(self, name: str) -> tuple[np.ndarray | None, str | None, bool]:
        """The latest frame of camera ``name`` as a cylinder image, or None and a one-line reason.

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
        image, problem = self._check(name, frame)
        if problem is None:
            self._frames[name] = frame if name not in self._unwarpers else replace(frame, image=image)
        return image, problem, problem is not None

    def _check(self, name: str, frame: Frame) -> tuple[np.ndarray | None, str | None]:
        """Validate a frame's image against camera ``name``'s calibration and unwarp it if it is a donut."""
        image = frame.image
        expected = self._calibrations[name].source_shape
        if not isinstance(image, np.ndarray):
            return None, f"{name} frame is a {type(image).__name__}, not an image array"
        if image.shape != expected:
            return None, f"{name} frame has shape {image.shape}, expected {expected}"
        if image.dtype != np.uint8:
            return None, f"{name} frame has dtype {image.dtype}, expected uint8"
        if 3 * int(image.max()) < self.config.spec.dark_threshold:
            return None, f"{name} frame is all black"
        unwarp = self._unwarpers.get(name)
        return (np.ascontiguousarray(image) if unwarp is None else unwarp(image)), None


def refine_column(
    image: np.ndarray,
    model: np.ndarray,
    x: int,
    y: int,
    window: tuple[int, int],
    spec: RgSpec = DEFAULT_SPEC,
    threshold: float = 0.35,
) -> float:
    """The person's centre column (fractional, [0, W)) near a best window at top-left (``x``, ``y``) of size ``window``.

    ``image`` is the (H, W, 3) uint8 RGB cylinder, ``model`` the (2B,) model histogram (any mass) binned by
    ``spec``. The pixels of the window's rows, from one window width left of it to one right (wrapping the seam), are
    back-projected through Swain & Ballard's ratio histogram R = min(M / I, 1), M the model and I the histogram of
    those pixels, both at unit mass: colours of the person score near 1, colours the surroundings have more of than
    the person (a wall, a floor) near 0. A pixel weighs min(R[r bin], R[g bin]) (0 when dark). The column profile
    (mean weight per column) is followed from its peak inside the window outwards while it stays above
    ``threshold`` × the peak, and the result is the profile-weighted centroid of that run. This finds the person's
    centre whether they are narrower than the window (where the window's place in the plateau of equal scores is
    arbitrary) or wider; a run that reaches the end of the span is looked at again over twice the span.
    """
    W = image.shape[1]
    w, h = window
    model = normalise(np.ravel(model))
    span = min(W, 3 * w)
    while True:
        start = x - (span - w) // 2
        columns = np.arange(start, start + span) % W
        patch = rg_bins(image[y : y + h][:, columns], spec)  # (h, span, 2): only the pixels looked at are binned
        region = normalise(counts_from_bins(patch, spec.n_bins))
        ratio = np.minimum(np.divide(model, region, out=np.zeros_like(model), where=region > 0), 1.0)
        usable = patch[..., 0] != DARK
        r_weight = ratio[np.maximum(patch[..., 0], 0)]
        g_weight = ratio[np.maximum(patch[..., 1], 0)]
        profile = np.where(usable, np.minimum(r_weight, g_weight), 0.0).mean(axis=0)  # (span,)
        seed = (x - start) + int(np.argmax(profile[x - start : x - start + w]))
        if profile[seed] <= 0.0:
            return (x + (w - 1) / 2.0) % W
        level = threshold * profile[seed]
        lo = seed
        while lo > 0 and profile[lo - 1] >= level:
            lo -= 1
        hi = seed
        while hi < span - 1 and profile[hi + 1] >= level:
            hi += 1
        if (lo > 0 and hi < span - 1) or span == W:
            break
        span = min(W, 2 * span)
    run = profile[lo : hi + 1]
    centre = lo + float(np.dot(np.arange(run.shape[0]), run) / run.sum())
    return (start + centre) % W


#: Empty-room frames a simulated stationary camera learns its background from before a run (5 s at 10 Hz).
BACKGROUND_FRAMES = 50


def simulated_vision(
    world: "SimWorld",
    seed: int,
    lighting: "Lighting | None" = None,
    calibration: PanoramaCalibration = PanoramaCalibration(),
    cameras: Callable[[str, FrameSource], FrameSource] | None = None,
) -> tuple[VisionBearings, "SimPanoramicCamera", "SimPanoramicCamera"]:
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
