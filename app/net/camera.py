"""The camera node (``viewpoint node camera``) and the pipeline's bearing source over the bus, :class:`RemoteBearings`.

A camera node publishes, every frame (at the scene's control rate), the frame's bearing on
``camera/<name>/bearing``: a ``core.messages.Bearing`` stamped with the frame's time (UNIX s), or None when it saw
nobody, so silence always means the node is gone. In simulation the frame is the simulated world at the shared
simulation time ``clock() - sim_epoch`` (every process walks the same person: ``drivers.sim.subject``), observed
like ``drivers.sim.observations.SimulatedBearings`` (true bearing, the scene's noise, the live map's line of sight).
A camera named after a robot of the scene is that robot's (mobile) camera: its origin is the robot's pose from the
robot node's odometry at the frame's time (:class:`PoseHistory`); with no recent odometry it publishes None. With a
``ViewMaker`` it also publishes a reduced JPEG of the frame on ``camera/<name>/view`` at ``view_hz``
(``app.net.views``).

:class:`RemoteBearings` is the pipeline's ``BearingSource``: it keeps each camera's newest report and at each sense
step hands over the stationary and the mobile camera's bearing, re-stamped on the pipeline's clock by their age
(``stamp = now - (wall - frame time)``), so the estimator sees how old each is. Delay: a bearing older than
:data:`HORIZON_S` is dropped; of a pair whose frame times differ by more than :data:`PAIR_S`, the older is dropped
(triangulating frames taken far apart puts a walking person where they never were). Its ``frames_ok`` (health)
says which camera has reported, with or without a detection, within the horizon.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.net.envelope import Message
from app.net.keys import Kind, Topic, every, key
from app.net.messages import Alive, Odometry, View
from app.net.robot import ALIVE_HZ, Every, Transport, plausible
from app.net.views import ViewMaker
from core.messages import Bearing, Pose2D
from drivers.sim.observations import SimulatedBearings
from drivers.sim.world import SimWorld

#: A bearing older than this (s) when the pipeline senses is not used.
HORIZON_S = 0.3
#: The largest difference (s) between the frame times of a stationary and a mobile bearing that are paired.
PAIR_S = 0.15
#: A mobile camera node extrapolates the robot's odometry at most this far past its newest sample (s).
EXTRAPOLATE_S = 0.1
#: Odometry samples a mobile camera node keeps (at 20 Hz, 1 s).
HISTORY = 20


class PoseHistory:
    """The robot's recent odometry, to place a mobile camera at a frame's time (thread-safe: one writer)."""

    def __init__(self) -> None:
        self._samples: collections.deque[Odometry] = collections.deque(maxlen=HISTORY)

    def add(self, message: Message) -> None:
        odometry: Odometry = message.body
        if not plausible(odometry.pose.x, odometry.pose.y):  # as RemoteRobot refuses it: off any map
            return
        if not self._samples or odometry.stamp > self._samples[-1].stamp:
            self._samples.append(odometry)

    def at(self, t: float) -> Pose2D | None:
        """The pose (world m, rad) at ``t`` (UNIX s): interpolated between samples, extrapolated from the last two
        up to :data:`EXTRAPOLATE_S` past the newest; None with no sample that recent."""
        samples = list(self._samples)
        if not samples or t > samples[-1].stamp + EXTRAPOLATE_S:
            return None
        if t <= samples[0].stamp or len(samples) == 1:
            return samples[0].pose if t <= samples[0].stamp else samples[-1].pose
        index = next((i for i, s in enumerate(samples) if s.stamp >= t), len(samples) - 1)
        a, b = samples[index - 1], samples[index]
        f = (t - a.stamp) / (b.stamp - a.stamp)
        yaw = a.pose.yaw + f * math.remainder(b.pose.yaw - a.pose.yaw, math.tau)
        return Pose2D(a.pose.x + f * (b.pose.x - a.pose.x), a.pose.y + f * (b.pose.y - a.pose.y),
                      math.remainder(yaw, math.tau))


class CameraNode:
    """One camera on the bus, in simulation (see the module doc). Call :meth:`tick` at the frame rate (``run``).

    ``origin`` is a stationary camera's position (world m) and ``yaw`` its mount yaw (rad); ``mount`` the robot name
    of a mobile camera (then ``origin`` is None). ``clock`` is the wall clock (UNIX s). ``views`` renders a reduced
    view every 1 / ``view_hz`` s (0: none).
    """

    def __init__(self, bus: Transport, name: str, world: SimWorld, *, origin: tuple[float, float] | None,
                 mount: str | None, sim_epoch: float, rng: np.random.Generator,
                 clock: Callable[[], float] = time.time, yaw: float = 0.0, views: ViewMaker | None = None,
                 view_hz: float = 0.0) -> None:
        self.bus = bus
        self.name = name
        self.world = world
        self.origin = origin
        self.yaw = yaw
        self.sim_epoch = sim_epoch
        self._clock = clock
        self._observer = SimulatedBearings(world, world.scene.simulation.bearing_noise, rng)
        self._key = key(bus.site, Kind.CAMERA, name, Topic.BEARING)
        self._alive_key = key(bus.site, Kind.CAMERA, name, Topic.ALIVE)
        self._view_key = key(bus.site, Kind.CAMERA, name, Topic.VIEW)
        self._alive = Every(ALIVE_HZ)
        self._views = (views, Every(view_hz)) if views is not None and view_hz > 0.0 else None
        self.poses: PoseHistory | None = None
        if mount is not None:
            self.poses = PoseHistory()
            bus.subscribe(key(bus.site, Kind.ROBOT, mount, Topic.ODOMETRY), Odometry, self.poses.add)

    def pose(self, now: float) -> Pose2D | None:
        """The camera's pose (world m, rad: its heading zero) at ``now`` (UNIX s); None for a mobile camera without
        recent odometry."""
        if self.poses is not None:
            return self.poses.at(now)
        assert self.origin is not None
        return Pose2D(self.origin[0], self.origin[1], self.yaw)

    def frame(self, now: float) -> Bearing | None:
        """The bearing seen at ``now`` (UNIX s), or None (nobody in sight, or no recent pose of the robot)."""
        self.world.t = now - self.sim_epoch
        pose = self.pose(now)
        if pose is None:
            return None
        return self._observer.observe(self.name, (pose.x, pose.y), now)

    def tick(self) -> None:
        now = self._clock()
        self.bus.publish(self._key, Bearing | None, self.frame(now), now)
        # After the bearing, so rendering a view never delays it; the view shows the same instant.
        if self._views is not None and self._views[1].due(now) and (pose := self.pose(now)) is not None:
            world = self.world
            view = self._views[0].view(pose, world.subject_position(), world.t, world.occupied, now)
            self.bus.publish(self._view_key, View, view, now)
        if self._alive.due(now):
            self.bus.publish(self._alive_key, Alive, Alive(Kind.CAMERA.value, self.world.scene.name, self.sim_epoch),
                             now)

    def run(self, stop: threading.Event) -> None:
        period = 1.0 / self.world.scene.planner.control_rate_hz
        deadline = self._clock()
        while not stop.is_set():
            self.tick()
            deadline = max(deadline + period, self._clock())
            stop.wait(deadline - self._clock())


@dataclass(frozen=True, slots=True)
class _Report:
    """A camera's newest report: its frame time (UNIX s, the sender's clock) and bearing (None: nobody seen)."""

    stamp: float
    bearing: Bearing | None


class RemoteBearings:
    """The pipeline's bearing source from camera nodes (see the module doc). ``stationary`` and ``mobile`` name the
    camera nodes that play each part; the bearings handed on are named by part, like the in-process sources'."""

    def __init__(self, bus: Transport, stationary: str, mobile: str, clock: Callable[[], float] = time.time) -> None:
        self.parts = (stationary, mobile)
        self._clock = clock
        self._reports: dict[str, _Report] = {}
        self._frames_ok = (False, False)
        self._stepped: dict[str, float] = {}  # the frame time of each camera's report at the last step
        self.dropped: collections.Counter[str] = collections.Counter()
        self._unsubscribe = bus.subscribe(every(bus.site, Kind.CAMERA, Topic.BEARING), Bearing | None, self.receive)

    def close(self) -> None:
        """End the subscription (the bus is the set-up's to close)."""
        self._unsubscribe()

    def receive(self, message: Message) -> None:
        """Keep a camera node's report if it is newer than the one held (the bus's callback)."""
        name = message.sender  # the envelope checked that the sender is the node the key names
        if name not in self.parts:
            return
        b: Bearing | None = message.body
        if b is not None and (b.camera != name or not 0.0 <= b.score <= 1.0 or not plausible(*b.origin)):
            self.dropped["inconsistent"] += 1
            return
        stamp = message.stamp if b is None else b.stamp
        old = self._reports.get(name)
        if old is None or stamp > old.stamp:
            self._reports[name] = _Report(stamp, b)

    @property
    def frames_ok(self) -> tuple[bool, bool]:
        """(stationary, mobile): whether each camera node sent a new report (a frame, with or without a bearing)
        since the step before, within :data:`HORIZON_S`: the health gauges' "new usable frame"."""
        return self._frames_ok

    def ages(self) -> dict[str, float]:
        """Seconds since each camera node's newest frame (inf: never heard), for status lines."""
        wall = self._clock()
        return {name: wall - r.stamp if (r := self._reports.get(name)) else math.inf for name in self.parts}

    def step(self, robot_pose: Pose2D, now: float) -> tuple[Bearing | None, Bearing | None]:
        """The (stationary, mobile) bearings to use at ``now`` (s, the pipeline's clock)."""
        wall = self._clock()
        fresh: list[bool] = []
        out: list[Bearing | None] = []
        for part, name in zip(("stationary", "mobile"), self.parts, strict=True):
            report = self._reports.get(name)
            age = math.inf if report is None else wall - report.stamp
            new = report is not None and report.stamp > self._stepped.get(name, -math.inf)
            if report is not None:
                self._stepped[name] = report.stamp
            fresh.append(new and age <= HORIZON_S)
            b = report.bearing if report is not None and age <= HORIZON_S else None
            if new and report is not None and report.bearing is not None and b is None:
                self.dropped["too old"] += 1  # arrived too late to be used at all
            out.append(None if b is None else Bearing(part, b.origin, b.bearing, now - max(age, 0.0), b.score))
        self._frames_ok = (fresh[0], fresh[1])
        stationary, mobile = out
        if stationary is not None and mobile is not None and abs(stationary.stamp - mobile.stamp) > PAIR_S:
            self.dropped["unpaired"] += 1
            if stationary.stamp < mobile.stamp:
                stationary = None
            else:
                mobile = None
        return stationary, mobile
