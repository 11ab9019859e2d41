"""The correspondence stage: one heading per camera for the same moving person (paper §3, §8.1).

Each :meth:`Correspondence.step` takes one stationary and one mobile frame and does, in order:

1. **Frame checks.** A missing, wrong-shaped, wrong-typed or black image gives no heading for that camera and a
   one-line reason; nothing raises. Donut images are unwarped here with precomputed maps; the cylinders are in the
   result, for the console to draw on.
2. **The stationary heading.** The frame updates the motion model; its largest blob refreshes the colour model (the
   blob's rg histogram) every time, tracking or not, so a late start still has a model of the person as they look
   now. A motionless person is absorbed into the background within seconds, and a person who stops walking is
   still there: without a blob the model is searched for around the last stationary position (a tracking search).
3. **The mobile search.** The model is searched for in the mobile frame: over the whole ring while acquiring
   (ACQUIRE, LOST), around the last match while tracking (TRACK). Given a :class:`core.sight.Sight`, the search is
   cut to the columns where the stationary ray's free part can appear, so a distractor of the person's colour
   elsewhere cannot be matched. A track drops to LOST after ``lost_after`` consecutive steps without a match scoring
   at least ``min_score``; a LOST track is looked for with full searches until found again.
4. **The other way round.** When the stationary camera has lost the person (no motion blob, and its tracking
   search found nothing) and the mobile camera is tracking them, the stationary camera searches for the model over
   only the columns where the free part of the mobile ray can appear (:func:`core.sight.ray_arc` from the robot),
   so a look-alike elsewhere in its view is never matched either.
5. **Heading refinement** inside the best window of either camera (:func:`refine_column`).

Headings are in each camera's own frame (see :mod:`core.panorama`); world bearings need the camera's world yaw. What
happened is the result's :class:`Event` (for code) and ``reason`` (one line, for people).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from core.frames import Frame
from core.histogram import DARK, DEFAULT_SPEC, RgSpec, counts_from_bins, normalise, rg_bins_rect
from core.motion import Blob, MotionDetector
from core.panorama import PanoramaCalibration, Unwarper
from core.sight import Sight, arc_columns, constrain, ray_arc
from core.window_search import SearchArea, SearchResult, full_area, search_image, tracking_area

CAMERAS = ("stationary", "mobile")


class TrackState(enum.Enum):
    """Where the mobile camera's search stands."""

    ACQUIRE = "acquire"  # never matched yet (or reset): full search
    TRACK = "track"  # matched recently: search around the last match
    LOST = "lost"  # the match stayed weak for lost_after steps: full search to reacquire


class Event(enum.Enum):
    """What the mobile search did this step."""

    ACQUIRED = "acquired"  # first match (full search from ACQUIRE)
    TRACKING = "tracking"  # matched around the last match
    REACQUIRED = "reacquired"  # matched again after LOST
    WEAK = "weak"  # tracking, no match this step, not yet lost
    LOST = "lost"  # this step's miss dropped the track
    SEARCHING = "searching"  # a full search found nothing
    NO_MODEL = "no model"  # no colour model yet (the stationary camera has seen no motion)
    BAD_FRAME = "bad frame"  # the mobile frame was unusable (counts as a miss)

    @property
    def found(self) -> bool:
        return self in (Event.ACQUIRED, Event.TRACKING, Event.REACQUIRED)


class StationarySource(enum.Enum):
    """How the stationary heading was found."""

    NONE = ""
    MOTION = "motion"
    TRACKING = "tracking"
    MOBILE_RAY = "mobile ray"  # searched for along the mobile camera's ray, after motion and tracking found nothing


#: How a successful match is reported, by the state it was found in.
_FOUND = {TrackState.ACQUIRE: Event.ACQUIRED, TrackState.TRACK: Event.TRACKING, TrackState.LOST: Event.REACQUIRED}


@dataclass(frozen=True, slots=True)
class Match:
    """The person as seen by one camera.

    ``heading_rad`` is the camera-frame heading (rad, (−π, π]) of ``column``, the fractional cylinder column of the
    person (refined inside the window, see :func:`refine_column`). ``window`` = (x, y, w, h) px in the cylinder
    image, x in [0, W), possibly wrapping the seam (the blob's bounding box, or the best search window). ``score`` ∈
    [0, 1]: the histogram intersection of the window, or for a motion blob the fraction of its box that it fills.
    """

    heading_rad: float
    score: float
    window: tuple[int, int, int, int]
    column: float


@dataclass(frozen=True, slots=True, eq=False)
class CorrespondenceResult:
    """What one step saw.

    ``state`` is the state after this step, ``event`` what the mobile search did and ``reason`` a one-line
    explanation. ``stationary`` is None without a stationary heading this step (``stationary_source`` says how it
    was found); ``mobile`` is None unless this step's search matched at least ``min_score``. ``search`` is the
    mobile search (best window, score map, area) whenever one ran, ``blob`` the stationary motion blob.
    ``cylinders`` holds each camera's usable cylinder image of this step ((H, W, 3) uint8; absent when the frame
    was unusable). ``stamp`` (s) is the ``now`` given to :meth:`Correspondence.step`.
    """

    state: TrackState
    event: Event
    reason: str
    stationary: Match | None
    mobile: Match | None
    stamp: float = 0.0
    stationary_source: StationarySource = StationarySource.NONE
    search: SearchResult | None = field(default=None, repr=False)
    blob: Blob | None = field(default=None, repr=False)
    cylinders: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def has_fix(self) -> bool:
        """True when both headings are present, i.e. the step can be triangulated."""
        return self.stationary is not None and self.mobile is not None


#: The cylinder width (columns) at which the paper's window sizes are given: 0.25 degrees per column.
REFERENCE_WIDTH = 1440


@dataclass(frozen=True, slots=True)
class CorrespondenceConfig:
    """Parameters of the stage: ``window`` and ``search_area`` are (width, height) px; ``min_score`` ∈ [0, 1]."""

    window: tuple[int, int] = (50, 50)
    search_area: tuple[int, int] = (200, 150)
    min_score: float = 0.5
    lost_after: int = 5
    spec: RgSpec = DEFAULT_SPEC

    def scaled_to(
        self, calibration: PanoramaCalibration, reference_width: int = REFERENCE_WIDTH
    ) -> CorrespondenceConfig:
        """The same settings for a cylinder of ``calibration.width`` columns: pixel sizes scale with the angular
        resolution, so a window spans the same angle (50 px = 12.5 degrees at the reference 1440 columns).

        Sizes stay at least 8 px and within the image.
        """
        k = calibration.width / reference_width

        def scale(size: tuple[int, int]) -> tuple[int, int]:
            w, h = (max(8, round(v * k)) for v in size)
            return (min(w, calibration.width), min(h, calibration.height))

        return replace(self, window=scale(self.window), search_area=scale(self.search_area))


#: The closed loop's defaults: the paper's 50×50 windows and 200×150 tracking area. A window over a person half its
#: width scores about one half (the rest is background), so the acceptance threshold sits below that; a false match
#: on clutter scores far less because the model's shirt and skin bins are rare in a room.
DEFAULT_CONFIG = CorrespondenceConfig(window=(50, 50), search_area=(200, 150), min_score=0.3, lost_after=5)

#: MOG2's learning rate (per frame) in the closed loop's stationary camera. A motionless person is absorbed into the
#: background after about 0.1 / rate frames (MOG2's background ratio 0.9), 20 s at 10 Hz; any faster and a person
#: who waits a few seconds before walking off leaves a ghost blob that pulls the detection off them. Exposure
#: normalisation takes care of the light, which is what a faster rate would otherwise be needed for.
MOTION_LEARNING_RATE = 0.0005

#: The stationary tracking window is at least this many px on a side, and its area this much larger (w, h) px than
#: the window: room for a person who walks about 1 m/s at 1 m between two steps at 10 Hz.
_MIN_WINDOW = 8
_TRACK_MARGIN = (150, 100)


class ExposureNormalisedMotion(MotionDetector):
    """A :class:`MotionDetector` fed frames rescaled to a constant mean grey level (the first frame's).

    MOG2 follows a pixel's mean at 1/history per frame, far too slowly for a room whose light drifts (a 20 % dimming
    would turn the whole image into "motion"). A uniform scale leaves the rg chromaticity, and so the model
    histogram, unchanged; a person covers a few per cent of a panorama, so they move the mean, and hence the scale,
    by well under one grey level. Same arguments as :class:`MotionDetector`.
    """

    def __init__(self, **kwargs: Any) -> None:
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


class Correspondence:
    """The stationary → mobile correspondence stage (mobile state machine ACQUIRE → TRACK ⇄ LOST).

    ``stationary`` and ``mobile`` are the cameras' calibrations; a calibration with a donut means that camera's frames
    are raw donut images of ``calibration.source_shape``, unwarped here. ``motion`` defaults to a
    :class:`MotionDetector` with ``config.spec``.
    """

    def __init__(
        self,
        stationary: PanoramaCalibration,
        mobile: PanoramaCalibration,
        config: CorrespondenceConfig = CorrespondenceConfig(),
        motion: MotionDetector | None = None,
    ) -> None:
        for name, calibration in (("stationary", stationary), ("mobile", mobile)):
            if not (1 <= config.window[0] <= calibration.width and 1 <= config.window[1] <= calibration.height):
                raise ValueError(f"correspondence window {config.window} does not fit the {name} panorama")
        self._calibrations = {"stationary": stationary, "mobile": mobile}
        self._cylinders = {name: replace(cal, donut=None) for name, cal in self._calibrations.items()}
        self._unwarpers = {
            name: Unwarper.build(cal) for name, cal in self._calibrations.items() if cal.donut is not None
        }
        self._config = config
        self._motion = motion if motion is not None else MotionDetector(spec=config.spec)
        if self._motion.spec != config.spec:
            raise ValueError(f"motion detector bins {self._motion.spec} differ from the search's {config.spec}")
        self._model: np.ndarray | None = None  # (2B,) counts of the last motion blob
        self._state = TrackState.ACQUIRE
        self._last_xy: tuple[int, int] | None = None  # top-left of the last mobile match
        self._misses = 0
        self._stationary_xy: tuple[int, int] | None = None  # top-left of the window on the last stationary heading
        self._stationary_window = config.window  # (w, h) px of the still-person window: the last blob's size

    @property
    def state(self) -> TrackState:
        return self._state

    @property
    def config(self) -> CorrespondenceConfig:
        return self._config

    def learn_background(self, image: np.ndarray | Frame) -> str | None:
        """Feed one stationary frame of the empty room to the motion model; the reason it was unusable, or None."""
        cylinder, problem = self._cylinder("stationary", image)
        if cylinder is not None:
            self._motion.step(cylinder)
        return problem

    def step(
        self,
        stationary: np.ndarray | Frame | None,
        mobile: np.ndarray | Frame | None,
        now: float = 0.0,
        sight: Sight | None = None,
    ) -> CorrespondenceResult:
        """Process one frame pair (each (H, W, 3) uint8 RGB, a :class:`Frame`, or None) taken at ``now`` (s).

        With ``sight`` the mobile search is cut to the columns the stationary ray can appear in.
        """
        notes: list[str] = []
        cylinders: dict[str, np.ndarray] = {}
        for name, frame in zip(CAMERAS, (stationary, mobile), strict=True):
            image, problem = self._cylinder(name, frame)
            if image is None:
                notes.append(str(problem))
            else:
                cylinders[name] = image
        blob, stationary_match, source = None, None, StationarySource.NONE
        if "stationary" in cylinders:
            blob, stationary_match, source = self._stationary(cylinders["stationary"], notes)
        seen = _Seen(stationary_match, source, blob, cylinders, now)
        m_image = cylinders.get("mobile")
        if m_image is None:
            return self._miss(Event.BAD_FRAME, notes, seen, None)
        if self._model is None:
            return self._result(Event.NO_MODEL, notes + ["no colour model yet"], seen, None, None)

        W, H = m_image.shape[1], m_image.shape[0]
        window = self._config.window
        if self._state is TrackState.TRACK and self._last_xy is not None:
            area = tracking_area(W, H, self._last_xy, window, self._config.search_area)
        else:
            area = full_area(W, H, window)
        if sight is not None and stationary_match is not None:
            area = self._on_the_ray(area, stationary_match, sight, notes)
        found = search_image(m_image, self._model, window, area, self._config.spec)
        if found.score < self._config.min_score:
            notes.append(f"best mobile score {found.score:.2f} is below {self._config.min_score:.2f}")
            return self._miss(Event.SEARCHING, notes, seen, found)

        event = _FOUND[self._state]
        self._state, self._last_xy, self._misses = TrackState.TRACK, (found.x, found.y), 0
        column = refine_column(m_image, self._model, found.x, found.y, window, self._config.spec)
        mobile_match = Match(
            heading_rad=float(self._cylinders["mobile"].column_to_heading(column)),
            score=found.score,
            window=(found.x, found.y) + window,
            column=column,
        )
        notes.insert(0, f"{event.value} (score {found.score:.2f})")
        # Only a tracked match leads the stationary search: a first match from a full search may be a look-alike.
        if seen.stationary is None and event is Event.TRACKING and sight is not None and "stationary" in cylinders:
            match = self._along_the_mobile_ray(cylinders["stationary"], mobile_match, sight, notes)
            if match is not None:
                seen = replace(seen, stationary=match, source=StationarySource.MOBILE_RAY)
        return self._result(event, notes, seen, mobile_match, found)

    # ---- the stationary camera

    def _stationary(
        self, image: np.ndarray, notes: list[str]
    ) -> tuple[Blob | None, Match | None, StationarySource]:
        """The motion blob, and the stationary heading from it or (without one) from a tracking search."""
        cal = self._cylinders["stationary"]
        blob = self._motion.step(image)
        if blob is not None and blob.counts.sum() == 0:
            notes.append("motion blob is all dark pixels, no colour model")
            blob = None
        if blob is not None:
            self._model = blob.counts
            x, y, w, h = blob.bbox
            # A still person keeps the size they had when they stopped: track them with a window of that size, so a
            # far, narrow person still fills it (a 50-px window over a 17-px person scores under 0.3).
            self._stationary_window = (min(max(w, _MIN_WINDOW), cal.width), min(max(h, _MIN_WINDOW), cal.height))
            w, h = self._stationary_window
            self._stationary_xy = (x % cal.width, min(y, cal.height - h))
            # The blob's centroid is off when the blob is part of the person (a person being absorbed into the
            # background, a ghost merged with them); the colour run through the box is the whole person.
            column = refine_column(image, self._model, *self._stationary_xy, (w, h), self._config.spec)
            match = Match(float(cal.column_to_heading(column)), blob.area / float(blob.bbox[2] * blob.bbox[3]),
                          blob.bbox, column)
            return blob, match, StationarySource.MOTION
        notes.append("no motion blob in the stationary camera")
        if self._model is None or self._stationary_xy is None:
            return None, None, StationarySource.NONE
        w, h = self._stationary_window
        size = (w + _TRACK_MARGIN[0], h + _TRACK_MARGIN[1])
        area = tracking_area(cal.width, cal.height, self._stationary_xy, (w, h), size)
        tracked = self._stationary_search(image, area, "stationary tracking", "tracking a still person", notes)
        return None, tracked, StationarySource.NONE if tracked is None else StationarySource.TRACKING

    def _along_the_mobile_ray(self, image: np.ndarray, mobile: Match, sight: Sight, notes: list[str]) -> Match | None:
        """The stationary heading searched for over the stationary columns where the person on the mobile ray can
        appear (the stationary camera lost them, the mobile camera tracks them), or None."""
        cal = self._cylinders["stationary"]
        arc = ray_arc(sight, sight.mobile, mobile.heading_rad, sight.stationary)
        if arc is None:
            return None
        window = self._stationary_window
        columns = arc_columns(cal, arc, window[0])
        area = constrain(full_area(cal.width, cal.height, window), columns, cal.width)
        return self._stationary_search(image, area, f"stationary search of {area.nx} columns along the mobile ray",
                                       "found along the mobile ray", notes)

    def _stationary_search(
        self, image: np.ndarray, area: SearchArea, what: str, found_how: str, notes: list[str]
    ) -> Match | None:
        """The still-person window searched for over ``area`` of the stationary cylinder ``image``: its match if it
        scores at least ``min_score`` (the track then continues from it), else None. ``what`` and ``found_how``
        name the search in ``notes``."""
        assert self._model is not None
        cal = self._cylinders["stationary"]
        found = search_image(image, self._model, self._stationary_window, area, self._config.spec)
        if found.score < self._config.min_score:
            notes.append(f"{what}: score {found.score:.2f} is below {self._config.min_score:.2f}")
            return None
        self._stationary_xy = (found.x, found.y)
        notes.append(f"stationary camera {found_how} (score {found.score:.2f})")
        column = refine_column(image, self._model, found.x, found.y, found.window, self._config.spec)
        return Match(float(cal.column_to_heading(column)), found.score, (found.x, found.y) + found.window, column)

    # ---- the mobile camera

    def _on_the_ray(self, area: SearchArea, stationary: Match, sight: Sight, notes: list[str]) -> SearchArea:
        """``area`` cut to the mobile columns where the person on the stationary ray can appear."""
        arc = ray_arc(sight, sight.stationary, stationary.heading_rad, sight.mobile)
        if arc is None:
            return area
        cal = self._cylinders["mobile"]
        columns = arc_columns(cal, arc, self._config.window[0])
        if columns[1] >= cal.width:
            return area
        notes.append(f"searching {columns[1]} columns along the stationary ray")
        return constrain(area, columns, cal.width)

    def _miss(
        self, event: Event, notes: list[str], seen: _Seen, found: SearchResult | None
    ) -> CorrespondenceResult:
        """A step without a mobile match: counts towards LOST while tracking."""
        if self._state is TrackState.TRACK:
            self._misses += 1
            if self._misses >= self._config.lost_after:
                self._state = TrackState.LOST
                event = Event.LOST
                notes = [f"lost after {self._misses} steps without a match"] + notes
            else:
                event = Event.WEAK if event is Event.SEARCHING else event
                notes = [f"weak track {self._misses}/{self._config.lost_after}"] + notes
        return self._result(event, notes, seen, None, found)

    def _result(
        self, event: Event, notes: list[str], seen: _Seen, mobile: Match | None, found: SearchResult | None
    ) -> CorrespondenceResult:
        return CorrespondenceResult(self._state, event, "; ".join(notes), seen.stationary, mobile, seen.now,
                                    seen.source, found, seen.blob, seen.cylinders)

    def _cylinder(self, name: str, frame: np.ndarray | Frame | None) -> tuple[np.ndarray | None, str | None]:
        """The frame as a cylinder image, or None and a one-line reason why it cannot be used."""
        image = frame.image if isinstance(frame, Frame) else frame
        if image is None:
            return None, f"{name} frame missing"
        if not isinstance(image, np.ndarray):
            return None, f"{name} frame is a {type(image).__name__}, not an image array"
        expected = self._calibrations[name].source_shape
        if image.shape != expected:
            return None, f"{name} frame has shape {image.shape}, expected {expected}"
        if image.dtype != np.uint8:
            return None, f"{name} frame has dtype {image.dtype}, expected uint8"
        if 3 * int(image.max()) < self._config.spec.dark_threshold:
            return None, f"{name} frame is all black"
        unwarp = self._unwarpers.get(name)
        return (np.ascontiguousarray(image) if unwarp is None else unwarp(image)), None


@dataclass(frozen=True, slots=True, eq=False)
class _Seen:
    """What a step has found before its mobile search: the stationary heading and blob, the cylinders, the time."""

    stationary: Match | None
    source: StationarySource
    blob: Blob | None
    cylinders: dict[str, np.ndarray]
    now: float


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

    A 50×50 window over a person narrower than it scores the same wherever the person sits inside it, and ties go to
    the leftmost window, so the window centre is biased by up to half the spare width (±5 px = ±1.25° for a 40-px
    person). ``image`` is the (H, W, 3) uint8 RGB cylinder, ``model`` the (2B,) model histogram (any mass) binned by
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
        patch = rg_bins_rect(image, (start % W, y, span, h), spec)  # (h, span, 2): only the pixels looked at
        region = normalise(counts_from_bins(patch, spec.n_bins))
        ratio = np.minimum(np.divide(model, region, out=np.zeros_like(model), where=region > 0), 1.0)
        usable = patch[..., 0] != DARK
        r_weight = ratio[np.maximum(patch[..., 0], 0)]
        g_weight = ratio[np.maximum(patch[..., 1], 0)]
        profile = np.where(usable, np.minimum(r_weight, g_weight), 0.0).mean(axis=0)  # (span,)
        seed = (x - start) + int(np.argmax(profile[x - start : x - start + w]))
        if profile[seed] <= 0.0:
            return float((x + (w - 1) / 2.0) % W)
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
    return float((start + centre) % W)

