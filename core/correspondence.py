"""The correspondence stage: one heading per camera for the same moving person (paper §3, §8.1).

Each :meth:`Correspondence.step` takes one stationary and one mobile frame. The stationary frame updates the motion
model; its largest blob gives the stationary heading and the model rg histogram. The model is then searched for in
the mobile frame: over the whole ring while acquiring (ACQUIRE, LOST), in a 200×150 area around the last match while
tracking (TRACK). A track is dropped to LOST after ``lost_after`` consecutive steps without a match scoring at least
``min_score``; a LOST track is looked for with full searches until it is found again.

Headings are in each camera's own frame (see :mod:`core.panorama`); world bearings need the camera's world yaw.
Bad frames never raise: the result's ``reason`` says what was wrong, and a bad mobile frame counts as a miss.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

import numpy as np

from core.frames import Frame
from core.histogram import DEFAULT_SPEC, RgSpec, rg_bins
from core.motion import Blob, MotionDetector
from core.panorama import PanoramaCalibration, Unwarper
from core.window_search import SearchResult, full_area, search, tracking_area


class TrackState(enum.Enum):
    """Where the mobile camera's search stands."""

    ACQUIRE = "acquire"  # never matched yet (or reset): full search
    TRACK = "track"  # matched recently: search around the last match
    LOST = "lost"  # the match stayed weak for lost_after steps: full search to reacquire


#: How a successful match is reported, by the state it was found in.
_VERBS = {TrackState.ACQUIRE: "acquired", TrackState.TRACK: "tracking", TrackState.LOST: "reacquired"}


@dataclass(frozen=True, slots=True)
class Match:
    """The person as seen by one camera.

    ``heading_rad`` is the camera-frame heading (rad, (−π, π]) of ``column``, the fractional cylinder column of the
    person (blob centroid in the stationary camera, best window centre in the mobile one). ``window`` = (x, y, w, h)
    px in the cylinder image, x in [0, W), possibly wrapping the seam (blob bounding box / best search window).
    ``score`` ∈ [0, 1]: for the mobile camera the histogram intersection, for the stationary camera the fraction of
    the bounding box that the blob fills.
    """

    heading_rad: float
    score: float
    window: tuple[int, int, int, int]
    column: float


@dataclass(frozen=True, slots=True, eq=False)
class CorrespondenceResult:
    """What one step saw.

    ``state`` is the state after this step and ``reason`` a one-line explanation. ``stationary`` is None without a
    usable motion blob this step; ``mobile`` is None unless this step's search matched at least ``min_score``.
    ``search`` is the mobile search (best window, score map, area) whenever one ran, ``blob`` the stationary blob.
    ``stamp`` (s) is the ``now`` given to :meth:`Correspondence.step`.
    """

    state: TrackState
    reason: str
    stationary: Match | None
    mobile: Match | None
    stamp: float = 0.0
    search: SearchResult | None = field(default=None, repr=False)
    blob: Blob | None = field(default=None, repr=False)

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

    def scaled_to(self, calibration: PanoramaCalibration, reference_width: int = REFERENCE_WIDTH) -> "CorrespondenceConfig":
        """The same settings for a cylinder of ``calibration.width`` columns: pixel sizes scale with the angular
        resolution, so a window spans the same angle (50 px = 12.5 degrees at the reference 1440 columns).

        Sizes stay at least 8 px and within the image.
        """
        k = calibration.width / reference_width

        def scale(size: tuple[int, int]) -> tuple[int, int]:
            w, h = (max(8, round(v * k)) for v in size)
            return (min(w, calibration.width), min(h, calibration.height))

        return replace(self, window=scale(self.window), search_area=scale(self.search_area))


class Correspondence:
    """The stationary-blob → mobile-window correspondence stage (state machine ACQUIRE → TRACK ⇄ LOST).

    ``stationary`` and ``mobile`` are the cameras' calibrations; a calibration with a donut means that camera's frames
    are raw donut images of ``calibration.source_shape``, unwarped here with precomputed maps. ``motion`` defaults to
    a :class:`MotionDetector` with ``config.spec``.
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
        self._unwarpers = {
            name: Unwarper.build(cal) for name, cal in self._calibrations.items() if cal.donut is not None
        }
        self._config = config
        self._motion = motion if motion is not None else MotionDetector(spec=config.spec)
        if self._motion.spec != config.spec:
            raise ValueError(f"motion detector bins {self._motion.spec} differ from the search's {config.spec}")
        self._model: np.ndarray | None = None
        self._state = TrackState.ACQUIRE
        self._last_xy: tuple[int, int] | None = None
        self._misses = 0

    @property
    def state(self) -> TrackState:
        return self._state

    def step(
        self, stationary: np.ndarray | Frame | None, mobile: np.ndarray | Frame | None, now: float = 0.0
    ) -> CorrespondenceResult:
        """Process one frame pair (each (H, W, 3) uint8 RGB, a :class:`Frame`, or None) taken at ``now`` (s)."""
        notes: list[str] = []
        stationary_image, problem = self._cylinder("stationary", stationary)
        blob = None
        if problem:
            notes.append(problem)
        else:
            blob = self._motion.step(stationary_image)
            if blob is None:
                notes.append("no motion blob in the stationary camera")
            elif blob.counts.sum() == 0:
                notes.append("motion blob is all dark pixels, no colour model")
                blob = None
            else:
                self._model = blob.counts
        stationary_match = None if blob is None else self._stationary_match(blob)

        mobile_image, problem = self._cylinder("mobile", mobile)
        if problem:
            return self._miss(notes + [problem], stationary_match, None, blob, now)
        if self._model is None:
            return self._result(notes + ["no colour model yet"], stationary_match, None, None, blob, now)

        W, H = mobile_image.shape[1], mobile_image.shape[0]
        window = self._config.window
        if self._state is TrackState.TRACK:
            area = tracking_area(W, H, self._last_xy, window, self._config.search_area)
        else:
            area = full_area(W, H, window)
        found = search(rg_bins(mobile_image, self._config.spec), self._model, window, area)
        if found.score < self._config.min_score:
            notes.append(f"best mobile score {found.score:.2f} is below {self._config.min_score:.2f}")
            return self._miss(notes, stationary_match, found, blob, now)

        verb = _VERBS[self._state]
        self._state, self._last_xy, self._misses = TrackState.TRACK, (found.x, found.y), 0
        column = found.centre_column
        mobile_match = Match(
            heading_rad=float(self._calibrations["mobile"].column_to_heading(column)),
            score=found.score,
            window=(found.x, found.y) + window,
            column=column,
        )
        notes.insert(0, f"{verb} (score {found.score:.2f})")
        return self._result(notes, stationary_match, mobile_match, found, blob, now)

    def _miss(
        self, notes: list[str], stationary: Match | None, found: SearchResult | None, blob: Blob | None, now: float
    ) -> CorrespondenceResult:
        """A step without a mobile match: counts towards LOST while tracking."""
        if self._state is TrackState.TRACK:
            self._misses += 1
            if self._misses >= self._config.lost_after:
                self._state = TrackState.LOST
                notes = [f"lost after {self._misses} steps without a match"] + notes
            else:
                notes = [f"weak track {self._misses}/{self._config.lost_after}"] + notes
        return self._result(notes, stationary, None, found, blob, now)

    def _result(
        self,
        notes: list[str],
        stationary: Match | None,
        mobile: Match | None,
        found: SearchResult | None,
        blob: Blob | None,
        now: float,
    ) -> CorrespondenceResult:
        return CorrespondenceResult(self._state, "; ".join(notes), stationary, mobile, now, found, blob)

    def _stationary_match(self, blob: Blob) -> Match:
        x, y, w, h = blob.bbox
        return Match(
            heading_rad=float(self._calibrations["stationary"].column_to_heading(blob.centroid[0])),
            score=blob.area / float(w * h),
            window=blob.bbox,
            column=blob.centroid[0],
        )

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
