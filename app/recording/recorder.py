"""The recorder: turns each control cycle's snapshot, the bearings, the camera views and the event log into the
topics of ``app.recording.messages`` in a run's ``run.mcap``.

Two ways to drive it, one encoder:

* ``Recorder`` writes on the caller's thread. The headless runner calls ``cycle`` after every control cycle, so
  what a recording holds is deterministic for a seed (but for the measured timings and the wall-clock epoch) and
  costs the loop only its encoding and writing (measured in docs/architecture.md, Recordings).
* ``ThreadedRecorder`` (the console) only queues: ``cycle`` and ``event`` put a reference on a bounded queue and
  return at once; the recorder's own thread encodes and writes. A full queue drops the item and counts it, so a
  slow disk can never stall the control stage.

The recorder never raises into its caller once started: a failure (size cap, disk full, a bug in an encoder) stops
the recording, reports the reason once through ``on_stop`` (the console notifies and logs it, headless prints a
line on stderr) and leaves a valid file of what was written.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from app.pipeline import Snapshot
from app.recording import codec
from app.recording import foxglove as fg
from app.recording.messages import (
    ROLES,
    CameraOverlay,
    CycleExtras,
    ObjectiveRecord,
    PlanRecord,
    VisionSummary,
    cycle_message,
    dumps,
    heat_levels_png,
)
from app.recording.sink import McapSink
from app.vision import VisionBearings, VisionStatus
from core.messages import Bearing
from core.planner import Plan
from core.scene import Scene

log = logging.getLogger("viewpoint")

#: Items the console's recorder queue holds at most (about 20 s of cycles); beyond it items are dropped, counted.
QUEUE_SIZE = 256
#: JPEG quality of the recorded camera views (OpenCV's scale, 0-100).
JPEG_QUALITY = 75

_EVENT_LEVEL = {"fault": "error", "estop": "warning", "refused": "warning", "link": "warning"}


@dataclass(frozen=True, slots=True)
class Rates:
    """How often the heavy topics are recorded (Hz): camera views (0: never) and plan grids."""

    camera_hz: float
    grid_hz: float


def _due(now: float, due: float) -> bool:
    return now + 1e-9 >= due


def _next_due(now: float, due: float, rate_hz: float) -> float:
    """The next time a topic at ``rate_hz`` is due after one was recorded at ``now`` (s): on the schedule, so a 4 Hz
    topic sampled by a 10 Hz cycle still averages 4 Hz; after a stall the schedule restarts at ``now``."""
    after = due + 1.0 / rate_hz
    return after if after > now else now + 1.0 / rate_hz


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def covariance_disc(x: float, y: float, cov: tuple[tuple[float, float], tuple[float, float]] | None,
                    ok: bool) -> dict[str, Any]:
    """A disc of the estimate's 2-sigma ellipse (a 0.2 m disc without a usable covariance)."""
    colour = fg.color(0.9, 0.3, 0.1, 0.6) if ok else fg.color(0.6, 0.6, 0.6, 0.6)
    if cov is not None and _finite(*cov[0], *cov[1]):
        # Eigen-decomposition of the symmetric 2x2 [[a, b], [b, c]] in closed form.
        a, b, c = cov[0][0], 0.5 * (cov[0][1] + cov[1][0]), cov[1][1]
        mean, spread = 0.5 * (a + c), math.hypot(0.5 * (a - c), b)
        major, minor = mean + spread, mean - spread
        if minor >= 0.0 and math.isfinite(major):
            yaw = 0.5 * math.atan2(2.0 * b, a - c)  # direction of the major axis
            # 2 sigma each side: a diameter of 4 sigma along each axis (capped: a lost track's is huge)
            return fg.sphere(x, y, min(4.0 * math.sqrt(major), 1e3), min(4.0 * math.sqrt(minor), 1e3), yaw,
                             colour)
    return fg.sphere(x, y, 0.2, 0.2, 0.0, colour)



class Recorder:
    """Encodes and writes one run's topics to ``sink`` on the calling thread.

    ``scene`` gives the grid, the stationary camera and the footprint; ``epoch_ns`` is the wall time (ns since the
    Unix epoch) of run time 0, so a message at run time t has log time ``epoch_ns + t·1e9``. ``vision`` is the vision
    stage whose camera views are recorded (None on simulated bearings).
    """

    def __init__(self, sink: McapSink, scene: Scene, epoch_ns: int, rates: Rates,
                 vision: VisionBearings | None = None) -> None:
        self.sink = sink
        self.scene = scene
        self.epoch_ns = epoch_ns
        self.rates = rates
        self.vision = vision
        self._last_ns = epoch_ns
        self._map_version: int | None = None
        self._plan_stamp: float | None = None
        self._plan_due = -math.inf
        self._plans = 0
        self._camera_due = -math.inf
        self._camera_seq: dict[str, int] = {}
        self.now = 0.0  # run time (s) of the latest cycle, for events that carry no run time

    @property
    def stopped(self) -> str | None:
        return self.sink.stopped

    def _ns(self, t: float) -> int:
        """Log time of run time ``t`` (s), never before the previous message's (a bad stamp keeps the last)."""
        if math.isfinite(t) and abs(t) < 1e9:
            self._last_ns = max(self._last_ns, self.epoch_ns + round(t * 1e9))
        return self._last_ns

    def _write(self, topic: str, ns: int, message: dict[str, Any], sequence: int = 0) -> None:
        self.sink.write(topic, ns, dumps(message), sequence)

    def cycle(self, snap: Snapshot, bearings: tuple[Bearing | None, Bearing | None]) -> None:
        """Record one control cycle: ``snap`` and the (stationary, mobile) bearings it was sensed from."""
        if not self.sink.open:
            return
        try:
            self._cycle(snap, bearings)
        except Exception as exc:  # never into the control loop: stop, say why, keep what was written
            log.exception("recorder failed")
            self.sink.stop(f"recording failed: {type(exc).__name__}: {exc}")

    def _cycle(self, snap: Snapshot, bearings: tuple[Bearing | None, Bearing | None]) -> None:
        self.now = snap.stamp
        ns = self._ns(snap.stamp)
        if snap.map_version != self._map_version:
            self._map_version = snap.map_version
            cells = np.zeros(snap.occupied.shape, dtype=[("occupied", "u1")])
            cells["occupied"] = snap.occupied
            self._write("/map", ns, self._grid(ns, cells), snap.map_version)
        plan = snap.plan
        if plan is not None and plan.stamp != self._plan_stamp and _due(snap.stamp, self._plan_due):
            self._plan_stamp = plan.stamp
            self._plan(ns, plan)
            self._plan_due = _next_due(snap.stamp, self._plan_due, self.rates.grid_hz)
        extras = CycleExtras(plan.stamp if plan is not None else None, bearings[0], bearings[1], self._vision())
        self._write("/cycle", ns, cycle_message(snap, extras))
        self._foxglove(ns, snap, bearings)
        if self.vision is not None and self.rates.camera_hz > 0 and _due(snap.stamp, self._camera_due):
            self._camera_due = _next_due(snap.stamp, self._camera_due, self.rates.camera_hz)
            self._cameras(ns)
        self.sink.tick(snap.stamp)

    def _vision(self) -> VisionSummary | None:
        if self.vision is None:
            return None
        s = self.vision.status
        return VisionSummary(s.state.name, s.reason, s.best_score, s.acquisitions, s.stationary_ok, s.mobile_ok)

    def _grid(self, ns: int, cells: np.ndarray) -> dict[str, Any]:
        g = self.scene.grid
        return fg.grid(ns, g.origin, g.resolution, cells)

    def _plan(self, ns: int, plan: Plan) -> None:
        objectives = [(role, o) for role, o in zip(ROLES, (plan.dominant, plan.subordinate, plan.subordinate_within),
                                                   strict=True) if o is not None]
        record = PlanRecord(plan.stamp, plan.target, plan.ordering,
                            tuple(ObjectiveRecord(role, o.name) for role, o in objectives), dict(plan.sweeps),
                            plan.converged)
        layout = [(f"{role}_v", "<f8") for role, _ in objectives] + [(f"{role}_labels", "i1") for role, _ in objectives]
        layout += [("kappa", "<f8"), ("kappa_valid", "u1"), ("visible", "u1"), ("cspace", "u1")]
        cells = np.zeros(plan.kappa.shape, dtype=layout)
        for role, o in objectives:
            cells[f"{role}_v"] = o.v
            cells[f"{role}_labels"] = o.labels
        cells["kappa"], cells["kappa_valid"] = plan.kappa, plan.kappa_valid
        cells["visible"], cells["cspace"] = plan.visible, plan.cspace
        self._plans += 1
        self._write("/plan", ns, codec.encode(record, PlanRecord), self._plans)
        self._write("/plan/fields", ns, self._grid(ns, cells), self._plans)

    def _foxglove(self, ns: int, snap: Snapshot, bearings: tuple[Bearing | None, Bearing | None]) -> None:
        """The viewing topics; any primitive with a non-finite number is left out (``/cycle`` keeps the values)."""
        entities = []
        pose = snap.pose
        if pose is not None and _finite(pose.x, pose.y, pose.yaw):
            self._write("/robot/pose", ns, fg.pose_in_frame(ns, pose.x, pose.y, pose.yaw))
            self._write("/tf", ns, fg.frame_transform(ns, "base_link", pose.x, pose.y, pose.yaw))
            length, width = self.scene.robot.footprint
            entities.append(fg.entity(ns, "robot", cubes=[fg.cube(pose.x, pose.y, pose.yaw, length, width,
                                                                  fg.color(0.1, 0.4, 0.9))]))
        cam = self.scene.camera
        entities.append(fg.entity(ns, "stationary camera", cubes=[fg.cube(*cam.position, cam.yaw, 0.2, 0.2,
                                                                          fg.color(0.2, 0.2, 0.2))]))
        estimate = snap.estimate
        if estimate is not None and estimate.position is not None and _finite(*estimate.position):
            x, y = estimate.position
            self._write("/target/estimate", ns, fg.pose_in_frame(ns, x, y, 0.0))
            entities.append(fg.entity(ns, "estimate", spheres=[covariance_disc(x, y, estimate.covariance,
                                                                              estimate.ok)]))
        if snap.truth_subject is not None and _finite(*snap.truth_subject):
            tx, ty = snap.truth_subject
            self._write("/target/truth", ns, fg.pose_in_frame(ns, tx, ty, 0.0))
            entities.append(fg.entity(ns, "truth", spheres=[fg.sphere(tx, ty, 0.15, 0.15, 0.0,
                                                                      fg.color(0.1, 0.7, 0.2))]))
        rays = [self._ray(b) for b in bearings if b is not None and _finite(b.bearing, *b.origin)]
        entities.append(fg.entity(ns, "bearings", lines=rays))
        self._write("/scene", ns, {"deletions": [], "entities": entities})

    def _ray(self, b: Bearing) -> dict[str, Any]:
        g = self.scene.grid
        reach = math.hypot(g.nx * g.resolution, g.ny * g.resolution)
        ox, oy = b.origin
        end = (ox + reach * math.cos(b.bearing), oy + reach * math.sin(b.bearing))
        return fg.line([(ox, oy), end], fg.color(0.8, 0.1, 0.8, 0.4 + 0.6 * min(max(b.score, 0.0), 1.0)))

    def _cameras(self, ns: int) -> None:
        assert self.vision is not None
        status = self.vision.status
        for name, frame in (("stationary", status.stationary_frame), ("mobile", status.mobile_frame)):
            if frame is None or self._camera_seq.get(name) == frame.seq:
                continue  # no frame yet, or the same one as last time
            self._camera_seq[name] = frame.seq
            ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR),
                                    [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            if ok:
                self._write(f"/camera/{name}", ns, fg.compressed_image(ns, f"{name}_camera", jpeg.tobytes()))
                overlay = codec.encode(_overlay(status, name), CameraOverlay)
                self._write(f"/camera/{name}/overlay", ns, overlay, frame.seq)

    def event(self, entry: dict[str, Any], t: float | None = None) -> None:
        """Record an event-log entry (``app.events`` dict) at run time ``t`` (default: the latest cycle's)."""
        if not self.sink.open:
            return
        try:
            ns = self._ns(self.now if t is None else t)
            kind = str(entry.get("kind", ""))
            message = fg.log(ns, _EVENT_LEVEL.get(kind, "info"), str(entry.get("message", "")), f"viewpoint.{kind}")
            self._write("/events", ns, message)
        except Exception as exc:
            log.exception("recorder failed")
            self.sink.stop(f"recording failed: {type(exc).__name__}: {exc}")

    def close(self, reason: str = "run ended") -> None:
        """Write a last ``/events`` entry saying why recording ends, then finish the file."""
        if self.sink.open:
            self.event({"kind": "session", "message": f"recording ends: {reason}"})
        self.sink.close()


class ThreadedRecorder:
    """A ``Recorder`` on its own thread behind a bounded queue: ``cycle`` and ``event`` never block the caller.

    ``clock`` reads the run time (s) for events (the runtime's ``now``). ``dropped`` counts items a full queue
    refused. ``close`` drains what is queued, finishes the file and joins the thread.
    """

    def __init__(self, recorder: Recorder, clock: Callable[[], float]) -> None:
        self.recorder = recorder
        self._clock = clock
        self._queue: queue.Queue[tuple[str, Any, Any] | None] = queue.Queue(maxsize=QUEUE_SIZE)
        self.dropped = 0
        self._abandoned: str | None = None
        self._thread = threading.Thread(target=self._run, name="viewpoint-recorder", daemon=True)
        self._thread.start()

    @property
    def stopped(self) -> str | None:
        return self.recorder.stopped

    def _offer(self, item: tuple[str, Any, Any]) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def cycle(self, snap: Snapshot, bearings: tuple[Bearing | None, Bearing | None]) -> None:
        if self.recorder.sink.open:
            self._offer(("cycle", snap, bearings))

    def event(self, entry: dict[str, Any]) -> None:
        if self.recorder.sink.open:
            self._offer(("event", entry, self._clock()))

    def _run(self) -> None:
        while True:
            try:
                item = self._queue.get(timeout=0.25)
            except queue.Empty:
                self.recorder.sink.tick(self._clock())  # flush on time even when no cycle comes (a stall)
                continue
            if item is None:
                if self._abandoned is not None:
                    self.recorder.close(self._abandoned)
                return
            kind, a, b = item
            if kind == "cycle":
                self.recorder.cycle(a, b)
            else:
                self.recorder.event(a, b)

    def close(self, reason: str = "run ended", timeout: float = 5.0) -> None:
        """Record what is queued, then finish the file (idempotent). A writer still stuck after ``timeout`` s (a hung
        disk) is left to finish on its own: the file is never written from two threads, and what reached it reads."""
        if self._thread.is_alive():
            try:
                self._queue.put(None, timeout=timeout)
            except queue.Full:
                pass
            self._thread.join(timeout)
            if self._thread.is_alive():
                self._abandoned = reason  # the writer finishes the file itself once it gets past the hang
                log.error("recording: the writer did not finish within %g s; it finishes the file when it can",
                          timeout)
                return
        if self.dropped:
            self.recorder.event({"kind": "fault", "message": f"recorder queue full: {self.dropped} items dropped"})
        self.recorder.close(reason)


def _box(box: tuple[int, int, int, int] | None) -> tuple[int, int, int, int] | None:
    return None if box is None else (int(box[0]), int(box[1]), int(box[2]), int(box[3]))


def _overlay(status: VisionStatus, camera: str) -> CameraOverlay:
    """The overlays the live console draws on ``camera``'s view (``app.console.layers.camera_views``): the detection
    on the stationary one; the search area, best window and score map on the robot's."""
    if camera == "stationary":
        return CameraOverlay(_box(status.detection), None, None, None)
    scores = status.score_map
    levels = None if scores is None or not np.size(scores) else heat_levels_png(scores)
    return CameraOverlay(None, _box(status.search_area), _box(status.best_window), levels)
