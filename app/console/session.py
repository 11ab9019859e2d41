"""The console's session: it owns the runtime, scene loading and saving, the command inbox, the E-STOP latch and the
event log. Views and panels talk to it through the methods below, and never hold a runtime themselves.

Why a session and not the console's view: a scene reload replaces the runtime. Callbacks that looked up "the
runtime" could reach the one shutting down, and an E-STOP pressed during the reload was lost while the new runtime
started un-stopped. The latch (``app.estop.EStopLatch``) now belongs to the session, and every runtime it builds
reads that same latch, so a press at any moment holds the robot until a deliberate reset, across reloads.

Threads: ``estop`` may be called from any thread (viser's event loop calls it directly, nothing queued ahead of it);
``submit``, ``teleop`` likewise (they only queue). ``load_scene`` and ``save_scene`` run on the console's updater
thread. The runtime reference is swapped under ``_swap``; readers take it once per call.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from app.console.layers import camera_images
from app.console.scenefile import save_path, scene_to_toml, write_atomically
from app.console.walk import reroute
from app.estop import EStopLatch
from app.events import EventKind, EventLog
from app.pipeline import OperatorCommand, ResetEStop, Snapshot
from app.recording.recorder import ThreadedRecorder
from app.recording.run import EVENTS_NAME, RecordSpec, run_directory, start_recorder
from app.runtime import LoopStats, Runtime
from app.setup import Setup
from app.vision import VisionBearings
from core.errors import ViewpointError
from core.scene import SCENES_DIR, Scene, parse_scene
from core.scene import load_scene as read_scene

log = logging.getLogger("viewpoint")


@dataclass(frozen=True, slots=True)
class Outcome:
    """What a save or load did: ``ok``, a one-line ``message`` for the operator, and the file involved."""

    ok: bool
    message: str
    path: Path | None = None
    warning: bool = False  # saved, but with something the operator should know (said in ``message``)


class Session:
    """One operator session: a runtime at a time, one latch and one event log for all of them.

    ``make_setup(scene)`` builds the robot, bearing source and world for a scene with the command-line options, so a
    scene loaded from the console runs on the same set-up as the first. ``runs_dir`` holds
    ``<UTC time>-<scene>/events.jsonl``; ``save_dir`` the operator's saved scenes.
    """

    def __init__(
        self,
        scene: Scene,
        make_setup: Callable[[Scene], Setup],
        save_dir: Path | None = None,
        runs_dir: Path | None = None,
        record: RecordSpec | None = None,
    ):
        self.make_setup = make_setup
        self.scene = scene
        self.save_dir = save_dir if save_dir is not None else Path.cwd() / "runs" / "scenes"
        runs = runs_dir if runs_dir is not None else Path.cwd() / "runs"
        self.record = record if record is not None else RecordSpec(root=runs)
        # Later scenes' run directories: beside the first (under --record PATH's parent) or under the root.
        self._runs_root = self.record.path.parent if self.record.path is not None else self.record.root
        self.dir = run_directory(self.record, scene.name)
        self.events = EventLog(self.dir / EVENTS_NAME)
        #: Why the recording stopped early (size cap, disk), for the view to tell every tab; None while it runs.
        self.recording_stopped: str | None = None
        self.latch = EStopLatch()
        self.scene_names = sorted(p.stem for p in SCENES_DIR.glob("*.toml"))
        self._runtime = self._build(scene)
        self.events.record(EventKind.SESSION, f"session opened on scene {scene.name}", scene=scene.name)

    def _build(self, scene: Scene, directory: Path | None = None) -> Runtime:
        """A runtime for ``scene`` recording to ``directory`` (default: the session's current run directory)."""
        recording = None
        if self.record.enabled:
            def recording(runtime: Runtime) -> ThreadedRecorder:
                target = directory if directory is not None else self.dir
                recorder = start_recorder(target, runtime.setup, self.record, self._recording_stopped,
                                          {"console": "1"})
                threaded = ThreadedRecorder(recorder, clock=runtime.now)
                self.events.subscribe(threaded.event)
                return threaded
        return Runtime(self.make_setup(scene), latch=self.latch, events=self.events, recording=recording)

    def _recording_stopped(self, reason: str) -> None:
        """The recorder stopped early (its thread): log it and leave it for the view to tell every tab."""
        self.recording_stopped = reason
        self.events.record(EventKind.FAULT, f"recording stopped: {reason}", reason=reason)

    def _end_recording(self, runtime: Runtime) -> None:
        if runtime.recorder is not None:
            self.events.unsubscribe(runtime.recorder.event)

    # ---- what views read

    @property
    def runtime(self) -> Runtime:
        """The running runtime (tests and benchmarks read its stages; views use the methods below)."""
        return self._runtime

    @property
    def snapshot(self) -> Snapshot | None:
        return self._runtime.snapshot

    def stats(self) -> dict[str, LoopStats]:
        return self._runtime.stats()

    @property
    def notes(self) -> tuple[str, ...]:
        return self._runtime.setup.notes

    @property
    def simulated(self) -> bool:
        return self._runtime.setup.world is not None

    @property
    def vision(self) -> VisionBearings | None:
        """The vision bearing source (its ``status`` holds the camera views), or None on simulated bearings."""
        return self._runtime.setup.vision

    def camera_images(self, width: int) -> dict[str, np.ndarray] | None:
        """The camera views as the view shows them: the vision stage's with their overlays
        (``app.console.layers.camera_images``), or the camera nodes' latest (``--zenoh``)."""
        remote = self._runtime.setup.remote_views
        return remote.images(width) if remote is not None else camera_images(self.vision, width)

    # ---- what panels do (any thread)

    def estop(self, who: str) -> None:
        """Engage the latch now; the control stage commands zero on its next cycle, whatever runtime is running."""
        if self.latch.engage("E-STOP pressed", who):
            self.events.record(EventKind.ESTOP, f"E-STOP pressed by {who}", source=who)

    def reset_estop(self, who: str) -> None:
        """Release the engagement the operator sees now; a press after this one is not released by it."""
        state = self.latch.state
        self.events.record(EventKind.OPERATOR, f"Reset E-STOP by {who}", source=who)
        self._runtime.submit(ResetEStop(state.serial if state is not None else None))

    def submit(self, command: OperatorCommand, who: str) -> bool:
        """Queue an operator command for the control stage (logged with who sent it)."""
        self.events.record(EventKind.OPERATOR, f"{type(command).__name__} by {who}", source=who,
                           command=repr(command)[:200])
        return self._runtime.submit(command)

    def teleop(self, v: float, omega: float) -> None:
        self._runtime.teleop(v, omega)

    def refused(self, who: str, why: str) -> None:
        self.events.record(EventKind.REFUSED, why, source=who)

    # ---- scene files (updater thread)

    def save_scene(self, file_name: str, who: str) -> Outcome:
        """Write the edited map and current settings as a scene file under ``save_dir``, atomically; it must load
        back. A failure leaves any earlier file of that name untouched."""
        try:
            path = save_path(self.save_dir, file_name)
            snap = self.snapshot
            settings = snap.settings if snap is not None else self.scene.planner
            occupied = snap.occupied if snap is not None else self.scene.obstacle_mask()
            scene = self.scene
            walk = reroute(scene.grid, occupied, scene.subject.waypoints)
            if walk is not None:  # the edits cross the simulated person's walk: save it re-routed around them
                scene = replace(scene, subject=replace(scene.subject, waypoints=walk))
            text = scene_to_toml(scene, occupied, settings, name=path.stem)
            parse_scene(text, source=path)  # refuse to write a file that would not load back
            write_atomically(path, text)
        except (ViewpointError, OSError) as exc:
            message = _one_line(exc)
            self.events.record(EventKind.REFUSED, f"save refused: {message}", source=who)
            return Outcome(False, message)
        self.events.record(EventKind.OPERATOR, f"scene saved to {path} by {who}", source=who, path=str(path))
        if walk is not None:
            note = f"{path} (the person's walk crossed the edits: saved re-routed around them, {len(walk)} waypoints)"
            self.events.record(EventKind.OPERATOR, f"walk re-routed in {path.name}", waypoints=len(walk))
            return Outcome(True, note, path, warning=True)
        return Outcome(True, str(path), path)

    def load_scene(self, name_or_path: str, who: str) -> Outcome:
        """Replace the running scene. A bad file changes nothing. The latch carries over: E-stopped stays E-stopped."""
        try:
            scene = read_scene(name_or_path.strip())
            directory = (run_directory(replace(self.record, path=None, root=self._runs_root), scene.name)
                         if self.record.enabled else self.dir)
            runtime = self._build(scene, directory)
        except (ViewpointError, OSError) as exc:
            message = _one_line(exc)
            self.events.record(EventKind.REFUSED, f"load refused: {message}", source=who)
            return Outcome(False, message)
        old = self._runtime
        old.stop()
        self._end_recording(old)
        if directory != self.dir:  # one run directory per scene: the log follows the recording
            self.events.record(EventKind.SESSION, f"scene {scene.name}: the run continues in {directory}",
                               dir=str(directory))
            self.events.move_to(directory / EVENTS_NAME)
            self.dir = directory
        self.recording_stopped = None
        self.scene, self._runtime = scene, runtime
        runtime.start()
        self.events.record(EventKind.SESSION, f"scene {scene.name} loaded by {who}", source=who, scene=scene.name)
        return Outcome(True, scene.name, scene.source)

    # ---- lifecycle

    def start(self) -> None:
        self._runtime.start()

    def stop(self) -> None:
        try:
            self._runtime.stop()
            self._end_recording(self._runtime)
        finally:
            self.events.record(EventKind.SESSION, "session closed")
            self.events.close()


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
