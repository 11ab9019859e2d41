"""``viewpoint replay FILE``: the console's view on a recording, on a replay clock, with no control that acts on a
robot.

The view (``app.console.app.Console``) draws from snapshots only, so a replay is one more snapshot source
(``app.console.source.ViewSource``): :class:`ReplaySource` answers "the snapshot now" with the recorded snapshot at
the :class:`ReplayClock`'s position, and the camera views and event log as they were then. :class:`ReplayControls`
adds the timeline (play, pause, a position slider, speed 0.25-8x) to the shared panel. Every control passes the gate
like any other (Host and Origin checked at the handshake, values checked against the control), and their callbacks
only queue: the console's updater thread is the one writer of the replay clock.

Threads: viser's callback pool (queues only) and the console's updater (clock, rewind, drawing).
"""

from __future__ import annotations

import bisect
import functools
import logging
import math
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import viser

from app.console.app import Console, serve_until_interrupted
from app.console.gate import Role
from app.console.layers import draw_camera_view
from app.events import RECENT
from app.pipeline import Snapshot
from app.recording.messages import CameraOverlay, heat_levels
from app.runtime import LoopStats
from core.errors import ViewpointError
from core.limits import REPLAY_LIMITS, as_float, shown
from core.scene import Scene, parse_scene

if TYPE_CHECKING:
    from app.recording.reader import Recording

log = logging.getLogger("viewpoint")

#: The speeds offered in the console (the limits are REPLAY_LIMITS["speed"]).
SPEEDS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
#: The position slider's step (s).
SLIDER_STEP_S = 0.1
#: After a seek, the trails and plots are rebuilt from at most this many snapshots before the new position (the
#: trail and plot buffers hold fewer, so this loses nothing the view could show).
REWIND_SNAPSHOTS = 1200


def speed_label(speed: float) -> str:
    return f"{speed:g}×"


class ReplayClock:
    """The playback position (s, on the recording's clock) in ``[start_s, end_s]``, moved by ``now`` (s, any
    monotonic clock: ``time.monotonic`` or an ``app.clock.ManualClock``) times the speed while playing.

    Playing stops at ``end_s``; ``play`` there starts again from ``start_s``. Not thread-safe: one writer (the
    console's updater thread, through queued actions).
    """

    def __init__(self, start_s: float, end_s: float, now: Callable[[], float] = time.monotonic):
        if not (math.isfinite(start_s) and math.isfinite(end_s) and end_s >= start_s):
            raise ViewpointError(f"replay: the recording's time span [{start_s}, {end_s}] s is not a finite span")
        self.start_s, self.end_s = float(start_s), float(end_s)
        self._now = now
        self._speed = 1.0
        self._playing = False
        self._anchor_position = self.start_s
        self._anchor_now = now()

    @property
    def speed(self) -> float:
        return self._speed

    @property
    def playing(self) -> bool:
        """Whether the position is moving (False once it has reached the end)."""
        return self._playing and self.position() < self.end_s

    def position(self) -> float:
        if not self._playing:
            return self._anchor_position
        moved = (self._now() - self._anchor_now) * self._speed
        return min(self.end_s, self._anchor_position + max(0.0, moved))

    def _anchor(self, position: float) -> None:
        self._anchor_position, self._anchor_now = position, self._now()

    def play(self) -> None:
        position = self.position()
        self._anchor(self.start_s if position >= self.end_s else position)
        self._playing = True

    def pause(self) -> None:
        self._anchor(self.position())
        self._playing = False

    def seek(self, position: object) -> float:
        """Jump to ``position`` (s), clamped into the recording; returns where it landed. A non-finite position or
        anything but a real number (a string, a bool) is a ViewpointError and changes nothing."""
        value = as_float(position)
        if value is None or not math.isfinite(value):
            raise ViewpointError(f"replay: seek position must be a finite number of seconds, got {shown(position)}")
        self._anchor(min(self.end_s, max(self.start_s, value)))
        return self._anchor_position

    def set_speed(self, speed: object) -> None:
        """Play at ``speed`` recorded seconds per second of ``now``; outside REPLAY_LIMITS a ViewpointError."""
        try:
            value = REPLAY_LIMITS["speed"].check(speed)
        except ValueError as exc:
            raise ViewpointError(f"replay: speed {exc}") from None
        self._anchor(self.position())
        self._speed = value


class Timeline:
    """Snapshots by time: ``at(t)`` is the last snapshot stamped at or before ``t`` (None before the first)."""

    def __init__(self, snapshots: Iterable[Snapshot]):
        self.snapshots: tuple[Snapshot, ...] = tuple(sorted(snapshots, key=_stamp))
        if not self.snapshots:
            raise ViewpointError("replay: the recording holds no control cycle")
        self.stamps = [s.stamp for s in self.snapshots]
        if not all(math.isfinite(t) for t in (self.stamps[0], self.stamps[-1])):
            raise ViewpointError("replay: the recording's snapshot times are not finite")

    @property
    def start_s(self) -> float:
        return self.stamps[0]

    @property
    def end_s(self) -> float:
        return self.stamps[-1]

    def index(self, t: float) -> int:
        """The index of ``at(t)``, or -1 before the first snapshot."""
        return bisect.bisect_right(self.stamps, t) - 1

    def at(self, t: float) -> Snapshot | None:
        i = self.index(t)
        return self.snapshots[i] if i >= 0 else None

    def before(self, t: float, count: int) -> tuple[Snapshot, ...]:
        """The last ``count`` snapshots stamped at or before ``t``, in time order."""
        end = self.index(t) + 1
        return self.snapshots[max(0, end - count):end]


def _stamp(snapshot: Snapshot) -> float:
    return snapshot.stamp


class CameraTrack:
    """One camera's recorded views by time, composed once ``width`` px wide in RGB with the overlays recorded beside
    them (``app.console.layers.draw_camera_view``, as the live console drew them), so memory stays bounded by the
    view's size rather than the cameras'."""

    def __init__(self, width: int):
        self.width = width
        self.stamps: list[float] = []
        self.images: list[np.ndarray] = []
        self.unfit_overlays = 0  # recorded overlays left out because they do not lie on their view

    def add(self, t: float, bgr: np.ndarray, overlay: CameraOverlay | None = None) -> None:
        if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8 or not bgr.size:
            raise ViewpointError(f"replay: camera frame at {t:.3f} s is not a BGR uint8 image (shape {bgr.shape})")
        marks: dict[str, Any] = {}
        if overlay is not None and not overlay.fits(bgr.shape[1], bgr.shape[0]):
            self.unfit_overlays += 1
        elif overlay is not None:
            scores = None if overlay.score_map is None else heat_levels(overlay.score_map)
            marks = {"detection": overlay.detection, "search": overlay.search, "best": overlay.best,
                     "score_map": scores}
        view = draw_camera_view(np.ascontiguousarray(bgr[..., ::-1]), width=self.width, **marks)
        i = bisect.bisect_right(self.stamps, t)
        self.stamps.insert(i, float(t))
        self.images.insert(i, view)

    def at(self, t: float) -> np.ndarray | None:
        i = bisect.bisect_right(self.stamps, t) - 1
        return self.images[i] if i >= 0 else None


@dataclass(frozen=True, slots=True)
class RecordedEvent:
    """An event-log entry with the time (s, on the recording's clock) it happened at."""

    t: float
    entry: dict[str, Any]


class ReplayEvents:
    """The event log as it stood at the replay clock's position."""

    def __init__(self, events: Iterable[RecordedEvent], clock: ReplayClock):
        self._events = sorted(events, key=lambda e: e.t)
        self._times = [e.t for e in self._events]
        self._clock = clock

    def recent(self, count: int = RECENT) -> list[dict[str, Any]]:
        end = bisect.bisect_right(self._times, self._clock.position())
        return [e.entry for e in self._events[max(0, end - count):end]] if count > 0 else []


class ReplaySource:
    """A recording as the console's view reads it (``app.console.source.ViewSource``), at ``clock``'s position.

    ``frames`` are ``(t s, camera name, BGR uint8 image)`` as ``app.recording.reader.camera_frames`` yields them,
    ``overlays`` what was drawn over each, by ``(t, camera name)`` (``app.recording.reader.camera_overlays``);
    ``events`` the event log with times on the recording's clock. ``name`` says what is replayed (the status note).
    """

    def __init__(
        self,
        scene: Scene,
        snapshots: Iterable[Snapshot],
        frames: Iterable[tuple[float, str, np.ndarray]] = (),
        events: Iterable[RecordedEvent] = (),
        overlays: Mapping[tuple[float, str], CameraOverlay] | None = None,
        name: str = "a recording",
        now: Callable[[], float] = time.monotonic,
        camera_width: int = 480,
    ):
        self.scene = scene
        self.timeline = Timeline(snapshots)
        self.clock = ReplayClock(self.timeline.start_s, self.timeline.end_s, now)
        self.cameras: dict[str, CameraTrack] = {}
        for t, camera, image in frames:
            overlay = overlays.get((t, camera)) if overlays else None
            self.cameras.setdefault(camera, CameraTrack(camera_width)).add(t, image, overlay)
        self.events = ReplayEvents(events, self.clock)
        self.name = name
        self.simulated = any(s.truth_subject is not None for s in self.timeline.snapshots)
        self.notes: tuple[str, ...] = (f"Replay of {name}: read-only, nothing here acts on a robot.",)
        unfit = sum(track.unfit_overlays for track in self.cameras.values())
        if unfit:
            self.notes += (f"{unfit} recorded camera overlays do not lie on their views and are left out.",)

    @property
    def snapshot(self) -> Snapshot | None:
        return self.timeline.at(self.clock.position())

    def stats(self) -> dict[str, LoopStats]:
        return {}  # a replay runs no loops: the recorded timings are in the snapshots

    def camera_images(self, width: int) -> dict[str, np.ndarray] | None:
        if not self.cameras:
            return None
        t = self.clock.position()
        out = {}
        for name, track in self.cameras.items():
            image = track.at(t)
            if image is not None:
                out[name] = image if image.shape[1] == width else _resize_rgb(image, width)
        return out

    def refused(self, who: str, why: str) -> None:
        log.warning("replay: refused from %s: %s", who, why)

    def start(self) -> None:
        """Nothing to start: the replay clock is paused at the start until Play."""

    def stop(self) -> None:
        """Nothing to stop: a replay holds no thread, device or file open."""


def _resize_rgb(image: np.ndarray, width: int) -> np.ndarray:
    h, w = image.shape[:2]
    return cv2.resize(image, (width, max(1, int(round(h * width / w)))), interpolation=cv2.INTER_AREA)


class ReplayControls:
    """The timeline in the shared panel: Play, Pause, the position slider and the speed. Callbacks queue on
    ``console`` (``Console.queue``); the actions run on its updater thread, which also moves the slider with the
    clock (``sync``, called from the console's status tick through ``on_tick``)."""

    def __init__(self, console: Console, source: ReplaySource):
        self.console = console
        self.source = source
        clock = source.clock
        gui = console.server.gui
        span = max(clock.end_s - clock.start_s, SLIDER_STEP_S)
        self._origin = clock.start_s
        with gui.add_folder("Replay", order=3):
            self.play = gui.add_button("Play", color="green", icon=viser.Icon.PLAYER_PLAY)
            self.pause = gui.add_button("Pause", color="gray", icon=viser.Icon.PLAYER_PAUSE)
            # Any: viser's stubs make ``value`` read-only, and the updater moves the slider with the clock.
            top = round(math.ceil(span / SLIDER_STEP_S) * SLIDER_STEP_S, 1)
            self.position: Any = gui.add_slider("Time (s)", min=0.0, max=top, step=SLIDER_STEP_S, initial_value=0.0,
                                                hint="recorded seconds since the first control cycle; drag to seek")
            self.speed: Any = gui.add_dropdown("Speed", tuple(speed_label(s) for s in SPEEDS),
                                               initial_value=speed_label(1.0))
            self.readout = gui.add_markdown(self._readout())
        for handle in (self.play, self.pause, self.position, self.speed):
            console.gate.declare(handle, Role.VIEW)
        self._shown_position = 0.0
        self.play.on_click(self._queued(lambda value: self.do_play()))
        self.pause.on_click(self._queued(lambda value: self.do_pause()))
        self.position.on_update(self._queued(self.do_seek))
        self.speed.on_update(self._queued(self.do_speed))

    def _queued(self, action: Callable[[Any], object]) -> Callable[[Any], None]:
        """A viser callback (pool thread) that queues ``action(value of the control)`` for the updater thread."""

        def callback(event: Any) -> None:
            self.console.queue(functools.partial(action, event.target.value))

        return callback

    # ---- actions (updater thread)

    def do_play(self) -> None:
        clock = self.source.clock
        was = clock.position()
        clock.play()
        if clock.position() < was:  # played again from the start: the trails and plots start again too
            self._rewind()
        self.sync()

    def do_pause(self) -> None:
        self.source.clock.pause()
        self.sync()

    def do_seek(self, value: float) -> None:
        """A slider move: ignored when it is the value ``sync`` just showed (viser calls back for that too)."""
        if abs(float(value) - self._shown_position) < SLIDER_STEP_S / 2:
            return
        self.source.clock.seek(self._origin + float(value))
        self._rewind()
        self.sync()

    def _rewind(self) -> None:
        self.console.rewind(self.source.timeline.before(self.source.clock.position(), REWIND_SNAPSHOTS))

    def do_speed(self, label: str) -> None:
        speeds = {speed_label(s): s for s in SPEEDS}
        if label in speeds:
            self.source.clock.set_speed(speeds[label])
        self.sync()

    def sync(self) -> None:
        """Show the clock's position on the slider and in the readout."""
        at = round(self.source.clock.position() - self._origin, 1)
        if at != self._shown_position:
            self._shown_position = at
            self.position.value = at
        label = speed_label(self.source.clock.speed)
        if label != self.speed.value and label in self.speed.options:  # e.g. --speed; another speed shows in text
            self.speed.value = label
        text = self._readout()
        if self.readout.content != text:
            self.readout.content = text

    def _readout(self) -> str:
        clock = self.source.clock
        state = "playing" if clock.playing else "at the end" if clock.position() >= clock.end_s else "paused"
        return (f"**{state}** at {clock.position() - clock.start_s:.1f} / {clock.end_s - clock.start_s:.1f} s, "
                f"{speed_label(clock.speed)} · {Path(self.source.name).name}")


#: The oldest recording format a replay reads (``app.recording.messages.FORMAT_VERSION`` is the newest; the reader
#: refuses newer ones).
OLDEST_REPLAYABLE = 1
#: The recorded camera names as the live console labels their views.
CAMERA_LABELS = {"stationary": "stationary camera", "mobile": "robot camera"}


def recorded_events(entries: Iterable[dict[str, Any]], start_s: float) -> list[RecordedEvent]:
    """Event-log entries placed on the recording's clock: an entry's numeric ``run_s`` (s) if it has one; entries
    without one (an event log written before runs carried it) are shown from ``start_s`` on."""
    out = []
    for entry in entries:
        t = entry.get("run_s")
        ok = isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)
        out.append(RecordedEvent(float(t) if ok else start_s, entry))  # type: ignore[arg-type]  # checked just above
    return out


def source_from_recording(rec: Recording, now: Callable[[], float] = time.monotonic) -> ReplaySource:
    """A ``ReplaySource`` on an opened ``app.recording.reader.Recording`` (one-line ViewpointErrors: a format older
    than ``OLDEST_REPLAYABLE``, a scene that does not load, no control cycle)."""
    from app.recording.reader import camera_frames, camera_overlays, snapshots

    if rec.format_version < OLDEST_REPLAYABLE:
        raise ViewpointError(f"{rec.path}: recorded in format {rec.format_version}, older than the oldest this "
                             f"viewpoint replays ({OLDEST_REPLAYABLE})")
    if not rec.scene_text.strip():
        raise ViewpointError(f"{rec.path}: the recording holds no scene")
    scene = parse_scene(rec.scene_text, source=rec.path)
    frames = ((t, CAMERA_LABELS.get(name, name), image) for t, name, image in camera_frames(rec))
    overlays = {(t, CAMERA_LABELS.get(name, name)): o for t, name, o in camera_overlays(rec)}
    events = recorded_events(rec.events, rec.start_s)
    return ReplaySource(scene, snapshots(rec), frames, events, overlays, name=str(rec.path.parent), now=now)


def serve_replay(args: Any) -> int:
    """``viewpoint replay FILE``: serve the console on a recording until interrupted."""
    from app.recording.reader import open_recording

    source = source_from_recording(open_recording(args.path))
    console = Console(source.scene, None, host=args.host, port=args.port, allowed_hosts=tuple(args.allow_host),
                      allowed_origins=tuple(args.allow_origin), source=source)
    controls = ReplayControls(console, source)
    console.on_tick = controls.sync
    source.clock.set_speed(args.speed)
    if args.play:
        source.clock.play()
    span = source.clock.end_s - source.clock.start_s

    def announce() -> None:
        print(f"viewpoint replay: {console.url}  ({source.name}, {span:.1f} s, scene {source.scene.name})", flush=True)

    return serve_until_interrupted(console, announce)
