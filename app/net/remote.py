"""The pipeline's set-up from the nodes of a site (``--zenoh``): a :class:`RemoteRobot` and :class:`RemoteBearings`.

``build_setup`` calls :func:`remote_setup` when ``SetupOptions.net`` is given. The pipeline is the one of every
other way of running; only its robot and bearing source are twins over the bus, and the camera views the console
shows are the camera nodes' (``app.net.views.RemoteViews``). The scene says which nodes play
which part: the robot node named like the scene's robot, the camera node named like its stationary camera, and the
camera node named like the robot (the camera on it). The set-up waits up to ``SetupOptions.net_wait_s`` for the
robot node (no pose, no pipeline); camera nodes may come and go (their gauges show it). In simulation the nodes
hold the world, so there is no ground truth here (``Setup.world`` is None). Set-ups on the same session options share
one bus (a scene loaded in the console is built while the old one still runs).

A node that stops publishing is shown lost within 1 s: the robot's link within :data:`app.net.robot.LINK_TIMEOUT_S`
(the pipeline then ends tracking and holds the robot), each camera's gauge RED after :data:`CAMERA_RED_S`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING

from app.net.camera import RemoteBearings
from app.net.robot import RemoteRobot
from app.net.session import Bus, NetOptions
from app.net.views import RemoteViews
from core.errors import ViewpointError
from core.health import DEFAULT_HEALTH_LIMITS, Threshold
from core.scene import Scene

if TYPE_CHECKING:
    from app.setup import Setup, SetupOptions

#: The name a console or headless run uses on the bus (the sender of the robot's orders).
PIPELINE_NAME = "console"

#: A camera node unheard for longer than this (s) is RED ("lost"); AMBER after half of it. Below 1 s by two
#: control periods: the gauge is measured at sense steps and graded at control steps (10 Hz each by default).
CAMERA_RED_S = 0.8


def remote_setup(scene: Scene, options: SetupOptions) -> Setup:
    """The set-up of ``scene`` on the nodes of ``options.net``'s site. Raises a one-line ViewpointError when Zenoh
    cannot open or the robot node is not heard within ``options.net_wait_s``."""
    from app.observations import Observations
    from app.setup import BearingTap, Setup

    assert options.net is not None
    bus, release = _acquire(options.net)
    try:
        robot = RemoteRobot(bus, scene.robot.name)
        bearings = RemoteBearings(bus, scene.camera.name, scene.robot.name)
        # Named as the in-process vision mode names its views (app.console.layers.camera_views).
        views = RemoteViews(bus, {scene.camera.name: "stationary camera", scene.robot.name: "robot camera"})
        deadline = time.monotonic() + options.net_wait_s
        while not robot.status().link_ok and time.monotonic() < deadline:
            time.sleep(0.05)
        if not robot.status().link_ok:
            raise ViewpointError(f"--zenoh: no robot node {scene.robot.name!r} heard on site {bus.site} within "
                                 f"{options.net_wait_s:g} s (start it with: viewpoint node robot --name "
                                 f"{scene.robot.name} ...)")
    except BaseException:
        release()
        raise
    heard = ", ".join(f"{n} {'heard' if a < CAMERA_RED_S else 'not heard yet'}" for n, a in bearings.ages().items())
    camera_age = Threshold(CAMERA_RED_S / 2, CAMERA_RED_S)
    limits = replace(DEFAULT_HEALTH_LIMITS, stationary_camera_age_s=camera_age, mobile_camera_age_s=camera_age)
    note = f"zenoh site {bus.site}: robot node {scene.robot.name}; camera nodes {heard}"
    return Setup(scene, options, robot, BearingTap(bearings), None, Observations.REMOTE, notes=(note,),
                 closers=(bearings.close, views.close, release), health_limits=limits, remote_views=views)


#: The open bus of each session's options, with how many set-ups use it (guarded by ``_lock``).
_buses: dict[NetOptions, tuple[Bus, int]] = {}
_lock = threading.Lock()


def _acquire(options: NetOptions) -> tuple[Bus, Callable[[], None]]:
    """The pipeline's bus for ``options`` and the function that gives it back (closed with its last user).

    Set-ups of the same options share one bus: the console builds a loaded scene's set-up before it stops the
    running one, and a second session could not listen on the same endpoint."""
    with _lock:
        bus, users = _buses.get(options, (None, 0))
        if bus is None:
            bus = Bus(options, PIPELINE_NAME)
        _buses[options] = (bus, users + 1)
    released = threading.Event()

    def release() -> None:
        if released.is_set():
            return
        released.set()
        with _lock:
            shared, count = _buses[options]
            if count > 1:
                _buses[options] = (shared, count - 1)
                return
            del _buses[options]
        shared.close()

    return bus, release
